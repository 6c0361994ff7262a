"""The operator console end to end in a real browser: Debian's headless Chromium driven by
Playwright against the page served with the simulated-G1 graph (lean: one verifier; the sim's
elastic band is kept so the test is about the console, not about balance).

Bad input from the page shows its error and sends nothing to the graph; a prompt fills the
candidate table; arm (with its confirmation), execute once (a second click is refused), and the
space bar's e-stop latches the bridge in DAMPING. The operator executes another non-REJECT row
than the selector's choice and exactly that candidate reaches the bridge; the replay report of
the executed clip appears on the page; the robot panel says the sim reports no motor
temperature or voltage. The console is bound beyond loopback: without its token nothing is
served, the 3D view included; with it the page and the relayed 3D view work. Screenshots go to out/console_browser/.
"""

import io
import re
import shutil
import socket
import sys
import threading

import pytest
import yaml

from conftest import ROOT

pytest.importorskip("rclpy")
sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is not "
                               "installed (requirements.txt pins it; ./s3 setup installs it)")
CHROMIUM = shutil.which("chromium")
if CHROMIUM is None:
    pytest.skip("Debian's chromium is not installed (./s3 setup installs it with apt-get when "
                "it can: as root with apt; else 'apt-get install chromium')",
                allow_module_level=True)

SHOTS = ROOT / "out" / "console_browser"
TOKEN = "console-browser-test-token"
WAIT_MS = 300_000
"""Generous: on a loaded 2-core machine a dry run of N = 2 takes a minute or more."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class GraphWatch:
    """What reaches the graph, seen from a node of this test: request ids on /s3/status and
    clips on /s3/clip."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from s3_msgs.msg import ClipStream, RequestStatus

        from s3_ros.node_runner import RELIABLE
        rclpy.init()
        self.node = rclpy.create_node("console_test_watch")
        self.request_ids: set[str] = set()
        self.clips: list[str] = []
        self.clip_keys: dict[str, tuple[int, str]] = {}
        self.node.create_subscription(RequestStatus, "/s3/status",
                                      lambda m: self.request_ids.add(m.request_id), RELIABLE)
        self.node.create_subscription(ClipStream, "/s3/clip", self.on_clip, RELIABLE)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def on_clip(self, m):
        self.clips.append(m.request_id)
        self.clip_keys[m.request_id] = (int(m.candidate_index), m.retargeter)

    def stop(self):
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    from s3.graph import load_config, node_specs
    from s3.launcher import Launcher, NodeSpec
    tmp = tmp_path_factory.mktemp("console")
    params = tmp / "PARAMS.yaml"
    params.write_text(yaml.safe_dump({
        "verifiers": 1, "record": True, "record_output": str(tmp / "rec"),
        "session_dir": str(tmp / "session"),
        "parameters": {"bridge": {"release_sim_band": False}}}))
    port = _free_port()
    specs = node_specs(load_config(params), ROOT)
    # Bound beyond loopback, so the page, its websocket and the 3D view relayed under /view all
    # pass the token check (with the token in the URL, then the cookie the page sets).
    specs.append(NodeSpec(name="console", command=[sys.executable, "-m", "s3_ros.console_node",
                                                   "--host", "0.0.0.0", "--token", TOKEN,
                                                   "--port", str(port),
                                                   "--view-port", str(_free_port())]))
    out = io.StringIO()
    launcher = Launcher(specs, out=out)
    assert launcher.start() is None, out.getvalue()[-4000:]
    watch = GraphWatch()
    try:
        yield f"http://127.0.0.1:{port}/?token={TOKEN}", tmp, watch
    finally:
        watch.stop()
        launcher.stop()


@pytest.fixture(scope="module")
def page(console):
    SHOTS.mkdir(parents=True, exist_ok=True)
    with sync_api.sync_playwright() as p:
        # WebGL for the 3D view on a machine without a GPU: Chromium's software renderer.
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                    args=["--use-gl=swiftshader", "--enable-unsafe-swiftshader"])
        page = browser.new_page(viewport={"width": 1500, "height": 950})
        page.goto(console[0])
        sync_api.expect(page.locator("#link-state")).to_have_text("connected", timeout=60_000)
        yield page
        # Leave the page (its WebGL scene renders in software) before closing the browser.
        page.goto("about:blank", timeout=30_000)
        browser.close()


def _error_after(page, action, text):
    """Run ``action`` and wait for the page's error box to say ``text``."""
    page.evaluate("document.getElementById('error').textContent = ''")
    action()
    sync_api.expect(page.locator("#error")).to_contain_text(text, timeout=30_000)


def test_without_the_token_nothing_is_served_not_even_the_3d_view(console, page):
    import urllib.error
    import urllib.request
    base = console[0].split("?")[0]
    for path in ("", "log", "view/", "view/?token=wrong"):
        with pytest.raises(urllib.error.HTTPError, match="403"):
            urllib.request.urlopen(base + path, timeout=30)
    with urllib.request.urlopen(f"{base}view/?token={TOKEN}", timeout=60) as r:
        assert r.status == 200 and b"Viser" in r.read()


def test_bad_input_shows_the_error_and_sends_nothing(console, page):
    _, _, watch = console
    expect = sync_api.expect
    expect(page.locator("#bridge-state")).to_have_text("DISARMED", timeout=60_000)
    page.fill("#text", "")
    page.fill("#n", "4")
    _error_after(page, lambda: page.click("#submit"), "the prompt is empty")
    page.fill("#text", "a person waves")
    page.fill("#n", "0")
    _error_after(page, lambda: page.click("#submit"), "N = 0")
    page.fill("#n", "2")
    page.fill("#text", "x" * 10_000)
    _error_after(page, lambda: page.click("#submit"), "the prompt has 10000 characters")
    _error_after(page, lambda: page.evaluate(
        "window.consoleSend({op: 'execute', request_id: '0123456789ab'})"), "stale id")
    page.screenshot(path=str(SHOTS / "bad_input.png"), full_page=True)
    expect(page.locator("#requests")).to_have_text("none yet")
    expect(page.locator("#bridge-state")).to_have_text("DISARMED")
    assert watch.request_ids == set() and watch.clips == []


def test_prompt_table_execute_once_and_estop(console, page):
    _, tmp, watch = console
    expect = sync_api.expect
    page.fill("#text", "a person waves")
    page.fill("#n", "2")
    page.click("#submit")
    table = page.locator("table.candidates")
    expect(table).to_be_visible(timeout=WAIT_MS)
    expect(table.locator("tr")).to_have_count(1 + 4)  # N = 2 x two retargeters
    expect(table.locator("tr.chosen")).to_have_count(1)
    expect(page.locator("#mcap")).to_have_text(str(tmp / "rec"))
    page.locator("th", has_text="e [rad]").click()
    expect(page.locator("th", has_text="e [rad]")).to_contain_text("▲")
    page.screenshot(path=str(SHOTS / "table.png"), full_page=True)

    # The 3D view: the chosen candidate's reference beside its rollout; scrub its time slider.
    page.locator("tr.chosen button.view").first.click()
    expect(page.locator("#info")).to_contain_text("showing candidate", timeout=30_000)
    expect(page.locator("#info")).not_to_contain_text("no simulated trajectory")
    view = page.frame_locator("#view")
    expect(view.get_by_text("simulated rollout")).to_be_visible(timeout=60_000)
    expect(view.get_by_text("tracking: base (m) and mean joint (rad) error")).to_be_visible()
    thumb = view.locator("[role=slider] >> visible=true").first
    thumb.focus(timeout=60_000)
    for _ in range(25):
        thumb.press("ArrowRight")
    expect(thumb).not_to_have_attribute("aria-valuenow", "0", timeout=10_000)
    page.screenshot(path=str(SHOTS / "view.png"), full_page=True)

    # Arm, through its confirmation; the bridge may refuse a stale LowState on a loaded host.
    state = page.locator("#bridge-state")
    for _ in range(3):
        page.click("#arm")
        expect(page.locator("#confirm")).to_have_text("Confirm arm")
        page.click("#confirm")
        expect(page.locator("#notices")).to_contain_text("arm: ", timeout=30_000)
        expect(state).not_to_have_text("DISARMED", timeout=60_000)
        if state.text_content() in ("ARMING", "ARMED"):
            break
        page.click("#disarm")
        page.click("#confirm")
        expect(state).to_have_text("DISARMED", timeout=30_000)
    expect(state).to_have_text("ARMED", timeout=60_000)

    # Execute another non-REJECT row than the selector's choice (the operator's choice).
    others = table.locator("tr:not(.chosen) button.execute-row")
    assert others.count() >= 1, "every candidate but the chosen one is REJECT: nothing to test"
    cand = int(others.first.get_attribute("data-cand"))
    ret = others.first.get_attribute("data-ret")
    others.first.click()
    expect(page.locator("#info")).to_contain_text(
        f"operator's choice, candidate {cand} / {ret}", timeout=30_000)
    _error_after(page, page.locator("button.execute").first.click, "executed already")
    _error_after(page, others.first.click, "executed already")
    run = page.locator(".req", has_text="execute ·").first
    expect(run.locator(".operator-choice")).to_have_text(
        f"operator's choice: candidate {cand} / {ret}")
    expect(run.locator(".state")).to_have_text(re.compile("executing|done|failed|cancelled"),
                                               timeout=WAIT_MS)
    page.screenshot(path=str(SHOTS / "executing.png"), full_page=True)
    assert run.locator(".state").text_content() in ("executing", "done"), run.text_content()
    executions = [r for r in watch.request_ids if r.endswith("-x")]
    assert len(executions) == 1
    for _ in range(100):  # the watch's copy of /s3/clip may come a moment later
        if executions[0] in watch.clip_keys:
            break
        page.wait_for_timeout(100)
    assert watch.clip_keys.get(executions[0]) == (cand, ret)

    page.mouse.click(1400, 900)  # focus off the text fields: space is the e-stop
    page.keyboard.press("Space")
    expect(state).to_have_text("DAMPING", timeout=30_000)
    expect(page.locator("#bridge-detail")).to_contain_text("E-STOP LATCHED")
    # The simulated G1 models neither motor heat nor a battery: the panel says so.
    expect(page.locator("#motor-temperature")).to_have_text("temperature not reported")
    expect(page.locator("#supply-voltage")).to_have_text("voltage not reported")
    page.screenshot(path=str(SHOTS / "estop.png"), full_page=True)

    # The replay report of the executed clip (ended by the e-stop), read from the recording.
    replay = page.locator("table.replay")
    expect(replay).to_contain_text(executions[0], timeout=120_000)
    expect(page.locator("#replay .pearson")).to_contain_text("Pearson r")
    page.evaluate("window.scrollTo(0, 0)")  # the sticky header stays on top of the shot
    page.screenshot(path=str(SHOTS / "replay.png"), full_page=True)
    (SHOTS / "replay.txt").write_text(page.locator("#replay").inner_text())
    with page.expect_download() as download:
        page.click("#log-link")
    log = download.value.path().read_text()
    assert '"event": "sent"' in log and '"event": "e-stop"' in log
