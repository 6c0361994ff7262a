"""Who may use the operator console: a token, required on every request when it is not bound to
the loopback address.

On 127.0.0.1 (or ::1, localhost) only processes of this machine reach the page, so no token is
asked. Bound to any other address the console asks for the token on every HTTP request and every
websocket handshake, as ``?token=...`` in the URL; a request without it, or with a wrong one, is
refused with 403 before anything else is read.
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
from urllib.parse import parse_qs, urlsplit

LOOPBACK_NAMES = frozenset({"localhost"})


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

    def allows(self, path: str) -> bool:
        """Whether a request for ``path`` (with its query) may be served."""
        if not self.token:
            return True
        return hmac.compare_digest(token_of(path).encode(), self.token.encode())
