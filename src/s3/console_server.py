"""The operator console's web server: one page, a websocket for live state and operator
commands, and the session log as a download.

It knows nothing of ROS: a :class:`Backend` (``s3_ros.console_node`` for the real graph, a fake
in tests) sends what the operator asked for and feeds the :class:`~s3.console_queue.ConsoleQueue`.
Every HTTP request and websocket handshake passes :class:`~s3.console_access.Access` first.

Websocket protocol (JSON text frames). The page sends ``{"op": "submit", "text", "n", "seed",
"options", "execute"}``, ``{"op": "execute", "request_id"}``, ``{"op": "arm"}``,
``{"op": "disarm"}``, ``{"op": "estop"}`` or ``{"op": "view", "request_id", "key":
[candidate, retargeter]}``; the server answers each with ``{"type": "ok",
"op", "message"}`` or ``{"type": "error", "op", "message"}`` and pushes ``{"type": "state",
...}`` (:meth:`ConsoleQueue.snapshot`) whenever the state changed.
"""

from __future__ import annotations

import asyncio
import json
from http import HTTPStatus
from typing import Protocol
from urllib.parse import urlsplit

from websockets.asyncio.server import ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from s3.console_access import Access
from s3.console_page import PAGE
from s3.console_queue import ConsoleInputError, ConsoleQueue, RequestView

PUSH_PERIOD_S = 0.1
"""How often each page's connection checks for a changed state."""
MAX_FRAME_BYTES = 64 * 1024
"""A command frame is small; a 10,000-character prompt fits, a flood does not."""


class Backend(Protocol):
    queue: ConsoleQueue

    def send(self, view: RequestView) -> None:
        """Send request ``view`` to the graph (answers arrive through ``queue``)."""

    def set_armed(self, arm: bool) -> None:
        """Ask the bridge to arm or disarm (the answer arrives as ``queue.note_operator``)."""

    def estop(self) -> None:
        """Ask the bridge to latch damping at once."""

    def session_info(self) -> dict:
        """What the page shows beside the queue: ``mcap`` path, ``view_port`` etc."""

    def show(self, request_id: str, candidate: int, retargeter: str) -> str:
        """Put a candidate in the 3D view; raises ConsoleInputError when it cannot."""


def _response(status: HTTPStatus, body: bytes, content_type: str,
              extra: dict[str, str] | None = None) -> Response:
    headers = Headers({"Content-Type": content_type, "Content-Length": str(len(body)),
                       "Cache-Control": "no-store", **(extra or {})})
    return Response(status.value, status.phrase, headers, body)


class ConsoleServer:
    def __init__(self, backend: Backend, access: Access) -> None:
        self.backend = backend
        self.access = access

    def process_request(self, connection: ServerConnection, request: Request) -> Response | None:
        """Refuse without the token; serve the page and the log; let /ws through."""
        if not self.access.allows(request.path):
            return _response(HTTPStatus.FORBIDDEN, b"403: this console needs its token "
                             b"(?token=...)\n", "text/plain; charset=utf-8")
        path = urlsplit(request.path).path
        if path == "/ws":
            return None
        if path == "/":
            return _response(HTTPStatus.OK, PAGE.encode(), "text/html; charset=utf-8")
        if path == "/log":
            return _response(HTTPStatus.OK, self.backend.queue.log_text().encode(),
                             "application/x-ndjson",
                             {"Content-Disposition": 'attachment; filename="console_log.jsonl"'})
        return _response(HTTPStatus.NOT_FOUND, b"404\n", "text/plain; charset=utf-8")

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
            view = q.execution_of(msg.get("request_id"))
            self.backend.send(view)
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
                     max_size=MAX_FRAME_BYTES) as ws_server:
        if bound is not None:
            bound["port"] = next(iter(ws_server.sockets)).getsockname()[1]
        if started is not None:
            started.set()
        await (stop.wait() if stop is not None else ws_server.serve_forever())


def page_url(access: Access, port: int) -> str:
    host = "127.0.0.1" if access.host in ("0.0.0.0", "::") else access.host
    return f"http://{host}:{port}/" + (f"?token={access.token}" if access.needs_token else "")
