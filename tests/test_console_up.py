"""``./s3 console`` on a machine where no graph runs: it starts ``./s3 up`` (here on a lean
PARAMS.yaml: one verifier) and its page then serves a session on the
simulated G1: the bridge's state from the sim, the recording's path, and a dry run that ends
with a candidate table. Ctrl-C stops the console and the graph it started."""

import asyncio
import json
import os
import signal
import socket
import subprocess
import threading
import time

import pytest
import yaml

from conftest import ROOT

pytest.importorskip("rclpy")
from websockets.asyncio.client import connect  # noqa: E402

from s3.cli import _health_file, _up_health  # noqa: E402

WAIT_S = 300.0
"""Generous: the graph's start and a dry run on a loaded 2-core machine."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _session(url: str, deadline: float) -> dict:
    """Wait for the sim's bridge state on the page, send a dry run of N = 1, return the state
    pushed when that request ended."""
    async with connect(url, open_timeout=60) as ws:
        sent = False
        while time.monotonic() < deadline:
            m = json.loads(await asyncio.wait_for(ws.recv(), deadline - time.monotonic()))
            if m["type"] == "error":
                raise AssertionError(m["message"])
            if m["type"] != "state":
                continue
            if not sent and m["bridge"]["robot"] == "sim":
                await ws.send(json.dumps({"op": "submit", "text": "a person waves", "n": 1}))
                sent = True
            done = [r for r in m["requests"] if r["state"] in ("done", "failed", "refused")]
            if done:
                return m
    raise AssertionError("the page did not serve a session in time")


def _interrupt(proc: subprocess.Popen, lines: list[str], how: str) -> int:
    """Stop ``./s3 console``: ``ctrl-c`` is SIGINT to its process group (the console and the
    ./s3 up it started, as a terminal sends it), ``sigterm`` is SIGTERM to the command alone
    (``kill PID``); the exit code. Fails naming the processes still running and the last
    output when they do not stop."""
    if proc.poll() is None:
        if how == "ctrl-c":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            os.kill(proc.pid, signal.SIGTERM)
    try:
        return proc.wait(90)
    except subprocess.TimeoutExpired:
        left = subprocess.run(["ps", "-o", "pid,stat,etime,args", "-g", str(proc.pid)],
                              capture_output=True, text=True).stdout
        os.killpg(proc.pid, signal.SIGKILL)
        raise AssertionError(f"./s3 console did not stop within 90 s of {how}; still "
                             f"running:\n{left}\nlast output:\n{''.join(lines)[-4000:]}") from None


def _ignoring_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# "sigterm": started as `nohup ./s3 console &` starts it, SIGINT ignored (inherited by every
# child), and stopped with kill: the console and its graph still stop (two fresh-clone suite
# runs launched in the background once left the console serving after Ctrl-C).
@pytest.mark.parametrize("how", ["ctrl-c", "sigterm"])
def test_s3_console_starts_the_graph_and_serves_a_session_on_the_sim(tmp_path, how):
    if _up_health() is not None:
        pytest.skip("a ./s3 up of this checkout runs already (another session's test?): "
                    "./s3 console would use it instead of starting one")
    params = tmp_path / "PARAMS.yaml"
    params.write_text(yaml.safe_dump({"verifiers": 1, "record_output": str(tmp_path / "rec"),
                                      "session_dir": str(tmp_path / "session")}))
    port = _free_port()
    proc = subprocess.Popen([str(ROOT / "s3"), "console", "--params", str(params), "--port",
                             str(port), "--view-port", str(_free_port())],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True,
                            preexec_fn=_ignoring_sigint if how == "sigterm" else None)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + WAIT_S
        for ready in ("S3_READY console: http://127.0.0.1", "selector is up"):
            while not any(ready in line for line in lines):
                assert proc.poll() is None and time.monotonic() < deadline, "".join(lines)[-4000:]
                time.sleep(0.2)
        assert any("no graph runs here; starting ./s3 up" in line for line in lines)
        try:
            state = asyncio.run(_session(f"ws://127.0.0.1:{port}/ws", deadline))
        except (TimeoutError, asyncio.TimeoutError) as exc:   # name what the graph last said
            raise AssertionError("the page served no finished request in time; the console's "
                                 "last output:\n" + "".join(lines)[-6000:]) from exc
        request = state["requests"][0]
        assert request["state"] == "done", (request, "".join(lines)[-4000:])
        assert len(request["rows"]) == 2 and request["chosen"][0] == 0  # two retargeters
        assert state["bridge"]["state"] == "DISARMED" and state["bridge"]["policy"]
        assert state["session"]["mcap"].startswith(str(tmp_path / "rec"))
        assert _up_health() is not None  # the graph the console started
    finally:
        _interrupt(proc, lines, how)
        reader.join(5)
    text = "".join(lines)
    assert "stopped on request" in text, text[-4000:]
    assert not _health_file().exists()
