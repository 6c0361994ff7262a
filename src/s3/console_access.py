"""Who may use the operator console: a token, required on every request when it is not bound to
the loopback address.

On 127.0.0.1 (or ::1, localhost) only processes of this machine reach the page, so no token is
asked. Bound to any other address the console asks for the token on every HTTP request and every
websocket handshake, as ``?token=...`` in the URL or as the cookie the page's answer sets
(:data:`COOKIE`: the 3D view's own client opens its websocket on a URL without the query); a
request without it, or with a wrong one, is refused with 403 before anything else is read.
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
from http.cookies import CookieError, SimpleCookie
from urllib.parse import parse_qs, urlsplit

LOOPBACK_NAMES = frozenset({"localhost"})
COOKIE = "s3_console_token"
"""The cookie that carries the token once the page was opened with it."""


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or 'localhost') is reachable from this machine only."""
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def new_token() -> str:
    """A fresh random token (URL-safe, 32 bytes of entropy)."""
    return secrets.token_urlsafe(32)


def token_of(path: str) -> str:
    """The ``token`` query parameter of a request path ('' when absent)."""
    values = parse_qs(urlsplit(path).query).get("token", [])
    return values[0] if values else ""


def cookie_token(cookie_header: str) -> str:
    """The :data:`COOKIE` of a ``Cookie`` request header ('' when absent or unreadable)."""
    try:
        morsel = SimpleCookie(cookie_header or "").get(COOKIE)
    except CookieError:
        return ""
    return morsel.value if morsel is not None else ""


class Access:
    """The console's access rule: ``token`` '' means none is needed (loopback only)."""

    def __init__(self, host: str, token: str | None = None) -> None:
        if not is_loopback(host) and not token:
            token = new_token()
        self.host = host
        self.token = token or ""

    @property
    def needs_token(self) -> bool:
        return bool(self.token)

    def allows(self, path: str, cookie_header: str = "") -> bool:
        """Whether a request for ``path`` (with its query), with the ``Cookie`` header
        ``cookie_header``, may be served."""
        if not self.token:
            return True
        want = self.token.encode()
        return (hmac.compare_digest(token_of(path).encode(), want)
                or hmac.compare_digest(cookie_token(cookie_header).encode(), want))

    def set_cookie(self) -> dict[str, str]:
        """The header that hands the token to the browser as a cookie ({} without a token)."""
        if not self.token:
            return {}
        return {"Set-Cookie": f"{COOKIE}={self.token}; Path=/; HttpOnly; SameSite=Strict"}
