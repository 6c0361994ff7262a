"""The operator console without ROS: input checks, the request queue, the candidate table rows,
the token rule, and the web server on loopback with a fake backend (every request and the
websocket refused without the token when bound to another address)."""

import asyncio
import json
import threading
import urllib.error
import urllib.request

import pytest
from websockets.asyncio.client import connect
from websockets.exceptions import InvalidStatus

from s3 import criteria
from s3.console_access import Access, is_loopback, token_of
from s3.console_queue import (MAX_CANDIDATES, MAX_PROMPT_CHARS, ConsoleInputError, ConsoleQueue,
                              check_prompt, parse_options, table_rows)
from s3.console_server import run_server
from s3.outcome import Outcome
from s3.request_progress import DONE, GENERATING, SELECTING, VERIFYING


# --- input checks ----------------------------------------------------------------------------

@pytest.mark.parametrize("text, n, message", [
    ("", 4, "the prompt is empty"),
    ("   \n", 4, "the prompt is empty"),
    ("x" * 10_000, 4, "10000 characters"),
    ("a person\x00 waves", 4, r"control character U\+0000"),
    ("a person waves", 0, "N = 0"),
    ("a person waves", MAX_CANDIDATES + 1, f"N = {MAX_CANDIDATES + 1}"),
    ("a person waves", "four", "N must be a whole number"),
    ("a person waves", 2.5, "N must be a whole number"),
    ("a person waves", True, "N must be a whole number"),
])
def test_bad_prompts_are_refused_with_the_reason(text, n, message):
    with pytest.raises(ConsoleInputError, match=message):
        check_prompt(text, n, 0)


def test_good_prompt_is_trimmed_and_numbers_parsed():
    assert check_prompt("  a person waves ", "8", "-3") == ("a person waves", 8, -3)
    assert check_prompt("x" * MAX_PROMPT_CHARS, 1, 0)[1] == 1


def test_options_parse_and_refuse_malformed_lines():
    assert parse_options("generator=procedural\n\n retargeters = a,b \n") == {
        "generator": "procedural", "retargeters": "a,b"}
    for bad in ("generator", "=x", "generator=", "1abc=x"):
        with pytest.raises(ConsoleInputError, match="not KEY=VALUE"):
            parse_options(bad)


# --- the queue -------------------------------------------------------------------------------

def _outcome(i, retargeter="direction_matching", gate=criteria.PASS, error="", **kw):
    return Outcome(request_id="r", candidate_index=i, retargeter=retargeter, gate=gate,
                   upright=True, tracked=gate == criteria.PASS, tracking_error=0.1 * (i + 1),
                   error=error, **kw)


def test_queue_follows_a_request_to_its_table():
    q = ConsoleQueue(clock=lambda: 0.0, wall=lambda: 100.0)
    view = q.submit("a person waves", 2, 0, "", False)
    q.on_status(view.request_id, "generator", GENERATING, 0, "")
    q.on_status(view.request_id, "dispatcher", VERIFYING, 0, "")
    snap = q.snapshot()["requests"][0]
    assert snap["state"] == "verifying" and snap["verified"] == 1
    outcomes = [_outcome(1), _outcome(0, gate=criteria.REJECT)]
    q.on_result(view.request_id, DONE, "selected", outcomes, (1, "direction_matching"), "best e")
    snap = q.snapshot()["requests"][0]
    assert snap["state"] == "done" and snap["can_execute"]
    assert [r["key"] for r in snap["rows"]] == [[0, "direction_matching"], [1, "direction_matching"]]
    assert [r["chosen"] for r in snap["rows"]] == [False, True]
    assert [r["executable"] for r in snap["rows"]] == [False, True]
    events = [json.loads(line)["event"] for line in q.log_text().splitlines()]
    assert events == ["sent", "ended"]


def test_a_terminal_status_before_the_result_does_not_end_the_request():
    # /s3/status and the action's result travel separately: DONE on the topic first must not
    # show a finished request without its table (seen in a fresh-clone run of test_console_up).
    q = ConsoleQueue(clock=lambda: 0.0, wall=lambda: 100.0)
    view = q.submit("a person waves", 1, 0, "", False)
    q.on_status(view.request_id, "selector", SELECTING, -1, "")
    q.on_status(view.request_id, "selector", DONE, -1, "selected candidate 0")
    snap = q.snapshot()["requests"][0]
    assert snap["state"] == "selected" and not snap["can_execute"]
    q.on_result(view.request_id, DONE, "selected", [_outcome(0)], (0, "direction_matching"), "")
    snap = q.snapshot()["requests"][0]
    assert snap["state"] == "done" and snap["can_execute"] and len(snap["rows"]) == 1


def test_execute_once_and_never_a_stale_or_unfinished_request():
    q = ConsoleQueue()
    view = q.submit("a person waves", 1)
    with pytest.raises(ConsoleInputError, match="has no choice to execute"):
        q.execution_of(view.request_id)
    q.on_result(view.request_id, DONE, "ok", [_outcome(0)], (0, "direction_matching"), "")
    run = q.execution_of(view.request_id)
    assert run.execute and run.text == view.text and run.request_id == view.request_id + "-x"
    with pytest.raises(ConsoleInputError, match="executed already"):
        q.execution_of(view.request_id)
    with pytest.raises(ConsoleInputError, match="sent for execution already"):
        q.execution_of(run.request_id)
    with pytest.raises(ConsoleInputError, match="stale id"):
        q.execution_of("0123456789ab")
    assert [r["request_id"] for r in q.snapshot()["requests"]] == [run.request_id, view.request_id]


def test_the_operator_may_execute_another_non_reject_row_once():
    q = ConsoleQueue()
    view = q.submit("a person waves", 2, 5, "generator=procedural")
    rows = [_outcome(0), _outcome(1, reference_hash="0123abcd"),
            _outcome(1, "position_matching", gate=criteria.REJECT),
            _outcome(0, "position_matching", error="boom")]
    q.on_result(view.request_id, DONE, "ok", rows, (0, "direction_matching"), "")
    for key, words in (([1, "position_matching"], "is REJECT"),
                       ([0, "position_matching"], "is REJECT"),
                       ([4, "direction_matching"], "has no candidate 4"),
                       (["1", "direction_matching"], r"is \[candidate index, retargeter\]"),
                       ([1], r"is \[candidate index, retargeter\]")):
        with pytest.raises(ConsoleInputError, match=words):
            q.execution_of(view.request_id, key)
    run = q.execution_of(view.request_id, [1, "direction_matching"])
    assert run.execute and run.seed == 5 and run.operator_choice == (1, "direction_matching")
    assert run.options == {"generator": "procedural", "choose": "1:direction_matching:0123abcd"}
    with pytest.raises(ConsoleInputError, match="executed already"):
        q.execution_of(view.request_id, [0, "direction_matching"])
    q.on_result(run.request_id, DONE, "executed", rows, (1, "direction_matching"), "operator's")
    snap = q.snapshot()["requests"][0]
    assert snap["operator_choice"] == [1, "direction_matching"]
    log = [json.loads(line) for line in q.log_text().splitlines()]
    assert log[-2]["event"] == "sent" and log[-2]["operator_choice"] == [1, "direction_matching"]
    assert log[-1]["event"] == "executed" and log[-1]["operator_choice"] is True
    assert log[-1]["chosen"] == [1, "direction_matching"]


def test_the_selectors_own_row_executes_without_a_forced_choice():
    q = ConsoleQueue()
    view = q.submit("a person waves", 1)
    q.on_result(view.request_id, DONE, "ok", [_outcome(0)], (0, "direction_matching"), "")
    run = q.execution_of(view.request_id, [0, "direction_matching"])
    assert run.operator_choice is None and "choose" not in run.options


def test_a_failed_request_has_no_choice_to_execute():
    q = ConsoleQueue()
    view = q.submit("a person waves", 1)
    q.on_result(view.request_id, 11, "no candidate passed", [_outcome(0, error="boom")], None, "")
    assert q.snapshot()["requests"][0]["state"] == "failed"
    with pytest.raises(ConsoleInputError, match="no choice"):
        q.execution_of(view.request_id)


def test_table_rows_mark_errors_not_executable():
    rows = table_rows([_outcome(0, error="rollout failed")], None)
    assert rows[0]["cells"][2] == "ERROR" and not rows[0]["executable"]


def test_rows_are_executable_under_the_selectors_criterion():
    still = _outcome(0, gate_strict=criteria.REJECT)  # paper PASS, base did not follow
    assert table_rows([still], None, "paper")[0]["executable"]
    assert not table_rows([still], None, "strict")[0]["executable"]
    assert table_rows([still], None, "a newer one")[0]["executable"]  # the paper's then


def test_bridge_shows_its_lowstate_age_and_how_old_its_message_is():
    now = [10.0]
    q = ConsoleQueue(clock=lambda: now[0])
    assert q.snapshot()["bridge"]["bridge_message_age"] == -1.0
    q.on_bridge(state="ARMED", lowstate_age=0.01)
    now[0] = 10.5
    bridge = q.snapshot()["bridge"]
    assert bridge["lowstate_age"] == pytest.approx(0.01)
    assert bridge["bridge_message_age"] == pytest.approx(0.5)


def test_bridge_health_is_null_when_not_reported():
    q = ConsoleQueue()
    bridge = q.snapshot()["bridge"]
    assert bridge["max_motor_temperature"] is None and bridge["supply_voltage"] is None
    q.on_bridge(max_motor_temperature=float("nan"), supply_voltage=float("nan"))
    assert json.loads(json.dumps(q.snapshot()))["bridge"]["supply_voltage"] is None
    q.on_bridge(max_motor_temperature=61.25, supply_voltage=50.4321)
    bridge = q.snapshot()["bridge"]
    assert bridge["max_motor_temperature"] == 61.2 and bridge["supply_voltage"] == 50.43


# --- access ----------------------------------------------------------------------------------

def test_token_rule():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.0.2.7")
    assert not Access("127.0.0.1").needs_token
    wide = Access("0.0.0.0")
    assert wide.needs_token and len(wide.token) >= 40
    assert wide.allows(f"/?token={wide.token}") and not wide.allows("/")
    assert not wide.allows("/?token=" + wide.token[:-1]) and not wide.allows("/ws?token=")
    assert token_of("/log?a=1&token=abc") == "abc"
    assert wide.allows("/view", f"a=1; s3_console_token={wide.token}")
    assert not wide.allows("/view", "s3_console_token=x") and not wide.allows("/view", "bad\x00")
    assert wide.set_cookie()["Set-Cookie"].startswith("s3_console_token=")
    assert Access("127.0.0.1").set_cookie() == {}
    assert Access("127.0.0.1", "given").needs_token  # a token given is asked for on loopback too


# --- the server ------------------------------------------------------------------------------

class FakeBackend:
    def __init__(self):
        self.queue = ConsoleQueue()
        self.sent, self.armed, self.estops = [], [], 0

    def send(self, view):
        self.sent.append(view)

    def set_armed(self, arm):
        self.armed.append(arm)

    def estop(self):
        self.estops += 1

    def session_info(self):
        return {"mcap": "/tmp/rec"}

    def view_port(self):
        return getattr(self, "viser_port", None)


@pytest.fixture
def served():
    """Start the server on a free loopback port in a thread; yields (backend, access, port)."""
    def start(host):
        backend, access = FakeBackend(), Access(host)
        loop = asyncio.new_event_loop()
        started, box = threading.Event(), {}

        async def main():
            box["stop"] = asyncio.Event()
            ev = asyncio.Event()
            task = asyncio.create_task(run_server(backend, access, 0, ev, box["stop"],
                                                  bound=box))
            await ev.wait()
            started.set()
            await task

        thread = threading.Thread(target=loop.run_until_complete, args=(main(),), daemon=True)
        thread.start()
        assert started.wait(10)
        stops.append((loop, box, thread))
        return backend, access, box["port"]

    stops = []
    yield start
    for loop, box, thread in stops:
        loop.call_soon_threadsafe(box["stop"].set)
        thread.join(10)


def _get(url):
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode()


async def _command(url, cmd):
    """Send one command; return (its reply, the last state pushed before the reply)."""
    async with connect(url) as ws:
        await ws.send(json.dumps(cmd))
        state = None
        while True:
            m = json.loads(await ws.recv())
            if m["type"] == "state":
                state = m
            else:
                return m, state


def test_wide_binding_refuses_every_request_without_the_token(served):
    backend, access, port = served("0.0.0.0")
    base = f"http://127.0.0.1:{port}"
    for path in ("/", "/log", "/ws", "/nothing", "/?token=wrong", "/log?token="):
        status, body = _get(base + path)
        assert status == 403 and "token" in body, path
    with pytest.raises(InvalidStatus, match="403"):
        asyncio.run(_command(f"ws://127.0.0.1:{port}/ws", {"op": "estop"}))
    assert backend.estops == 0 and backend.sent == []
    status, body = _get(f"{base}/?token={access.token}")
    assert status == 200 and "E-STOP" in body
    reply, _ = asyncio.run(_command(f"ws://127.0.0.1:{port}/ws?token={access.token}",
                                    {"op": "estop"}))
    assert reply["type"] == "ok" and backend.estops == 1


def test_commands_over_the_websocket(served):
    backend, _, port = served("127.0.0.1")
    url = f"ws://127.0.0.1:{port}/ws"
    reply, state = asyncio.run(_command(url, {"op": "submit", "text": "", "n": 4}))
    assert reply["type"] == "error" and "empty" in reply["message"] and backend.sent == []
    assert state["bridge"]["state"] == "unknown" and state["session"] == {"mcap": "/tmp/rec"}
    reply, _ = asyncio.run(_command(url, {"op": "submit", "text": "a person waves", "n": "2",
                                          "options": "generator=procedural"}))
    assert reply["type"] == "ok" and len(backend.sent) == 1
    assert backend.sent[0].options == {"generator": "procedural"} and not backend.sent[0].execute
    reply, _ = asyncio.run(_command(url, {"op": "execute", "request_id": "stale"}))
    assert reply["type"] == "error" and "stale" in reply["message"] and len(backend.sent) == 1
    reply, _ = asyncio.run(_command(url, {"op": "arm"}))
    assert reply["type"] == "ok" and backend.armed == [True]
    reply, _ = asyncio.run(_command(url, {"op": "fly"}))
    assert reply["type"] == "error" and "unknown command" in reply["message"]
    status, body = _get(f"http://127.0.0.1:{port}/log")
    assert status == 200 and json.loads(body.splitlines()[0])["text"] == "a person waves"


@pytest.fixture
def fake_viser():
    """A stand-in for viser on loopback: its page at / and a websocket that echoes frames
    prefixed with the subprotocol it was opened with; yields its port."""
    from websockets.asyncio.server import serve
    from websockets.datastructures import Headers
    from websockets.http11 import Response

    def page(connection, request):
        if request.headers.get("Upgrade", "").lower() == "websocket":
            return None
        body = f"<title>Viser</title> asked {request.path}".encode()
        return Response(200, "OK", Headers({"Content-Type": "text/html",
                                            "Content-Length": str(len(body))}), body)

    async def echo(ws):
        async for frame in ws:
            await ws.send(f"{ws.subprotocol}:{frame}")

    loop = asyncio.new_event_loop()
    box, started = {}, threading.Event()

    async def main():
        box["stop"] = asyncio.Event()
        async with serve(echo, "127.0.0.1", 0, process_request=page,
                         select_subprotocol=lambda c, offered: offered[0] if offered else None
                         ) as server:
            box["port"] = next(iter(server.sockets)).getsockname()[1]
            started.set()
            await box["stop"].wait()

    thread = threading.Thread(target=loop.run_until_complete, args=(main(),), daemon=True)
    thread.start()
    assert started.wait(10)
    yield box["port"]
    loop.call_soon_threadsafe(box["stop"].set)
    thread.join(10)


async def _view_echo(url, **kw):
    async with connect(url, subprotocols=["viser-v1.1.1"], **kw) as ws:
        await ws.send("camera")
        return await ws.recv()


def test_the_3d_view_is_relayed_behind_the_token(served, fake_viser):
    backend, access, port = served("0.0.0.0")
    backend.viser_port = fake_viser
    base, token = f"127.0.0.1:{port}", access.token
    for path in ("/view/", "/view", "/view/assets/x.js", f"/view/?token={token[:-1]}"):
        status, body = _get(f"http://{base}{path}")
        assert status == 403 and "token" in body, path
    with pytest.raises(InvalidStatus, match="403"):
        asyncio.run(_view_echo(f"ws://{base}/view"))
    with pytest.raises(InvalidStatus, match="403"):
        asyncio.run(_view_echo(f"ws://{base}/view", additional_headers={
            "Cookie": "s3_console_token=wrong"}))
    # With the token: viser's files (the token is not passed on) and its websocket, which the
    # viser client opens on /view without a query: the cookie the page set carries the token.
    status, body = _get(f"http://{base}/view/?token={token}&x=1")
    assert status == 200 and body == "<title>Viser</title> asked /?x=1"
    with urllib.request.urlopen(f"http://{base}/?token={token}", timeout=10) as r:
        cookie = r.headers["Set-Cookie"]
    assert cookie.startswith(f"s3_console_token={token};") and "HttpOnly" in cookie
    reply = asyncio.run(_view_echo(f"ws://{base}/view", additional_headers={
        "Cookie": cookie.split(";")[0]}))
    assert reply == "viser-v1.1.1:camera"
    assert asyncio.run(_view_echo(f"ws://{base}/view?token={token}")) == "viser-v1.1.1:camera"
    assert backend.sent == [] and backend.estops == 0


def test_no_3d_view_is_a_clear_404(served):
    backend, _, port = served("127.0.0.1")
    status, body = _get(f"http://127.0.0.1:{port}/view/")
    assert status == 404 and "no 3D view" in body


def test_view_command_checks_its_arguments(served):
    backend, _, port = served("127.0.0.1")
    shown = []
    backend.show = lambda rid, cand, ret: shown.append((rid, cand, ret)) or "showing"
    url = f"ws://127.0.0.1:{port}/ws"
    reply, _ = asyncio.run(_command(url, {"op": "view", "request_id": "r", "key": [1, "pos"]}))
    assert reply == {"type": "ok", "op": "view", "message": "showing"} and shown == [("r", 1, "pos")]
    for bad in ({"op": "view"}, {"op": "view", "request_id": "r", "key": ["1", "pos"]},
                {"op": "view", "request_id": 3, "key": [1, "pos"]}):
        reply, _ = asyncio.run(_command(url, bad))
        assert reply["type"] == "error" and "view needs" in reply["message"]
    assert len(shown) == 1
