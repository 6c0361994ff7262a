"""The operator console's web server: one page, a websocket for live state and operator
commands, and the session log as a download.

It knows nothing of ROS: a :class:`Backend` (``s3_ros.console_node`` for the real graph, a fake
in tests) sends what the operator asked for and feeds the :class:`~s3.console_queue.ConsoleQueue`.
Every HTTP request and websocket handshake passes :class:`~s3.console_access.Access` first.

The 3D view (viser, ``s3.console_view``) listens on loopback only; the page reaches it under
this server's own origin at ``/view/``: its HTTP requests are fetched from viser and its
websocket (``/view``) is piped to viser's, both behind the same token check, so a console bound
to another address shows the view to whoever has the token and to nobody else.

Websocket protocol (JSON text frames). The page sends ``{"op": "submit", "text", "n", "seed",
"options", "execute"}``, ``{"op": "execute", "request_id"[, "key": [candidate, retargeter]]}``
(without a key the selector's choice, with one the operator's), ``{"op": "arm"}``,
``{"op": "disarm"}``, ``{"op": "estop"}`` or ``{"op": "view", "request_id", "key":
[candidate, retargeter]}``; the server answers each with ``{"type": "ok",
"op", "message"}`` or ``{"type": "error", "op", "message"}`` and pushes ``{"type": "state",
...}`` (:meth:`ConsoleQueue.snapshot`) whenever the state changed.
"""

from __future__ import annotations

import asyncio
import json
import urllib.error
import urllib.request
from http import HTTPStatus
from typing import Protocol
from urllib.parse import parse_qsl, urlencode, urlsplit

from websockets.asyncio.client import connect
from websockets.asyncio.server import ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed, WebSocketException
from websockets.http11 import Request, Response
from websockets.typing import Subprotocol

from s3.console_access import Access
from s3.console_page import PAGE
from s3.console_queue import ConsoleInputError, ConsoleQueue, RequestView

PUSH_PERIOD_S = 0.1
"""How often each page's connection checks for a changed state."""
MAX_FRAME_BYTES = 64 * 1024
"""A command frame is small; a 10,000-character prompt fits, a flood does not (the 3D view's
client sends small frames too: camera and control updates)."""
VIEW_PATH = "/view"
"""Where the page reaches the 3D view (viser) through this server."""
VIEW_FETCH_TIMEOUT_S = 30.0


class Backend(Protocol):
    queue: ConsoleQueue

    def send(self, view: RequestView) -> None:
        """Send request ``view`` to the graph (answers arrive through ``queue``)."""

    def set_armed(self, arm: bool) -> None:
        """Ask the bridge to arm or disarm (the answer arrives as ``queue.note_operator``)."""

    def estop(self) -> None:
        """Ask the bridge to latch damping at once."""

    def session_info(self) -> dict:
        """What the page shows beside the queue: ``mcap`` path, ``view`` (a 3D view runs) etc."""

    def show(self, request_id: str, candidate: int, retargeter: str) -> str:
        """Put a candidate in the 3D view; raises ConsoleInputError when it cannot."""

    def view_port(self) -> int | None:
        """The loopback port of the 3D view's viser server (None: no 3D view)."""


def _response(status: HTTPStatus, body: bytes, content_type: str,
              extra: dict[str, str] | None = None) -> Response:
    headers = Headers({"Content-Type": content_type, "Content-Length": str(len(body)),
                       "Cache-Control": "no-store", **(extra or {})})
    return Response(status.value, status.phrase, headers, body)


def is_view_path(path: str) -> bool:
    return path == VIEW_PATH or path.startswith(VIEW_PATH + "/")


def select_subprotocol(connection: ServerConnection, offered) -> Subprotocol | None:
    """The 3D view's client offers its viser version as a subprotocol: accept it so the pipe
    to viser can offer the same; the console's own page offers none."""
    return next((Subprotocol(p) for p in offered if p.startswith("viser-v")), None)


class ConsoleServer:
    def __init__(self, backend: Backend, access: Access) -> None:
        self.backend = backend
        self.access = access

    async def process_request(self, connection: ServerConnection,
                              request: Request) -> Response | None:
        """Refuse without the token; serve the page, the log and the 3D view's files; let the
        websockets (/ws, /view) through."""
        if not self.access.allows(request.path, request.headers.get("Cookie", "")):
            return _response(HTTPStatus.FORBIDDEN, b"403: this console needs its token "
                             b"(?token=...)\n", "text/plain; charset=utf-8")
        path = urlsplit(request.path).path
        if path == "/ws":
            return None
        if is_view_path(path):
            if request.headers.get("Upgrade", "").lower() == "websocket":
                return None
            return await asyncio.to_thread(self.view_file, request.path)
        if path == "/":
            return _response(HTTPStatus.OK, PAGE.encode(), "text/html; charset=utf-8",
                             self.access.set_cookie())
        if path == "/log":
            return _response(HTTPStatus.OK, self.backend.queue.log_text().encode(),
                             "application/x-ndjson",
                             {"Content-Disposition": 'attachment; filename="console_log.jsonl"'})
        return _response(HTTPStatus.NOT_FOUND, b"404\n", "text/plain; charset=utf-8")

    def view_file(self, request_path: str) -> Response:
        """GET ``request_path`` (under /view, the token left out) from the 3D view's server."""
        port = self.backend.view_port()
        if port is None:
            return _response(HTTPStatus.NOT_FOUND, b"404: this console has no 3D view\n",
                             "text/plain; charset=utf-8")
        parts = urlsplit(request_path)
        rest = parts.path[len(VIEW_PATH):] or "/"
        query = urlencode([(k, v) for k, v in parse_qsl(parts.query) if k != "token"])
        url = f"http://127.0.0.1:{port}{rest}" + (f"?{query}" if query else "")
        try:
            with urllib.request.urlopen(url, timeout=VIEW_FETCH_TIMEOUT_S) as r:
                return _response(HTTPStatus(r.status), r.read(),
                                 r.headers.get("Content-Type", "application/octet-stream"))
        except urllib.error.HTTPError as exc:
            return _response(HTTPStatus(exc.code), exc.read(), "text/plain; charset=utf-8")
        except (OSError, ValueError) as exc:
            return _response(HTTPStatus.BAD_GATEWAY, f"502: the 3D view does not answer: "
                             f"{exc}\n".encode(), "text/plain; charset=utf-8")

    async def view_pipe(self, ws: ServerConnection) -> None:
        """Pipe the 3D view client's websocket to viser's, frame for frame, both ways."""
        port = self.backend.view_port()
        if port is None:
            await ws.close(1011, "this console has no 3D view")
            return
        offered = [ws.subprotocol] if ws.subprotocol else None
        try:
            async with connect(f"ws://127.0.0.1:{port}/", subprotocols=offered, max_size=None,
                               compression=None, open_timeout=VIEW_FETCH_TIMEOUT_S) as up:
                async def carry(source, sink) -> None:
                    async for frame in source:
                        await sink.send(frame)

                tasks = [asyncio.create_task(carry(up, ws)), asyncio.create_task(carry(ws, up))]
                try:
                    await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
                finally:
                    for t in tasks:
                        t.cancel()
                    await asyncio.gather(*tasks, return_exceptions=True)
        except (OSError, WebSocketException, asyncio.TimeoutError) as exc:
            await ws.close(1011, f"the 3D view does not answer: {exc}"[:120])

    def command(self, msg: dict) -> str:
        """Carry out one operator command; returns what to tell the page, raises
        ConsoleInputError for a refusal."""
        op = msg.get("op")
        q = self.backend.queue
        if op == "submit":
            view = q.submit(msg.get("text"), msg.get("n"), msg.get("seed", 0),
                            msg.get("options", ""), bool(msg.get("execute", False)))
            self.backend.send(view)
            return f"request {view.request_id} sent"
        if op == "execute":
            view = q.execution_of(msg.get("request_id"), msg.get("key"))
            self.backend.send(view)
            if view.operator_choice is not None:
                c, r = view.operator_choice
                return (f"request {view.request_id} sent for execution of the operator's "
                        f"choice, candidate {c} / {r}")
            return f"request {view.request_id} sent for execution"
        if op in ("arm", "disarm"):
            self.backend.set_armed(op == "arm")
            return f"{op} asked"
        if op == "view":
            rid, key = msg.get("request_id"), msg.get("key")
            if (not isinstance(rid, str) or not isinstance(key, list) or len(key) != 2
                    or not isinstance(key[0], int) or not isinstance(key[1], str)):
                raise ConsoleInputError("view needs a request id and a [candidate, retargeter]")
            return self.backend.show(rid, key[0], key[1])
        if op == "estop":
            self.backend.estop()
            return "e-stop sent"
        raise ConsoleInputError(f"unknown command {str(op)[:20]!r}")

    async def handler(self, ws: ServerConnection) -> None:
        if is_view_path(urlsplit(ws.request.path).path):
            await self.view_pipe(ws)
            return
        sent = -1

        async def push() -> None:
            nonlocal sent
            while True:
                q = self.backend.queue
                if q.version != sent:
                    sent = q.version
                    state = q.snapshot({"session": self.backend.session_info()})
                    await ws.send(json.dumps({"type": "state", **state}))
                await asyncio.sleep(PUSH_PERIOD_S)

        pusher = asyncio.create_task(push())
        try:
            async for frame in ws:
                msg = None
                try:
                    msg = json.loads(frame)
                    if not isinstance(msg, dict):
                        raise ConsoleInputError("a command must be a JSON object")
                    # off the event loop: a command may wait for its service
                    message = await asyncio.to_thread(self.command, msg)
                    reply = {"type": "ok", "op": msg.get("op"), "message": message}
                except (ConsoleInputError, json.JSONDecodeError) as exc:
                    reply = {"type": "error", "op": msg.get("op") if isinstance(msg, dict)
                             else None, "message": str(exc)}
                await ws.send(json.dumps(reply))
        except ConnectionClosed:
            pass
        finally:
            pusher.cancel()


async def run_server(backend: Backend, access: Access, port: int,
                     started: asyncio.Event | None = None,
                     stop: asyncio.Event | None = None, bound: dict | None = None) -> None:
    """Serve until ``stop`` is set (forever without one); ``started`` is set once listening,
    with the port bound (``port`` 0: a free one) in ``bound["port"]``."""
    server = ConsoleServer(backend, access)
    async with serve(server.handler, access.host, port, process_request=server.process_request,
                     select_subprotocol=select_subprotocol,
                     max_size=MAX_FRAME_BYTES) as ws_server:
        if bound is not None:
            bound["port"] = next(iter(ws_server.sockets)).getsockname()[1]
        if started is not None:
            started.set()
        await (stop.wait() if stop is not None else ws_server.serve_forever())


def page_url(access: Access, port: int) -> str:
    host = "127.0.0.1" if access.host in ("0.0.0.0", "::") else access.host
    return f"http://{host}:{port}/" + (f"?token={access.token}" if access.needs_token else "")
