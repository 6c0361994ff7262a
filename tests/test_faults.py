"""Faults of the running graph, under the supervised launcher of ``./s3 up``: each request
still ends in exactly one terminal status with the reason, and the graph keeps serving.

- a verifier killed mid-request: tests/test_verifier_pool.py (every reference still gets
  exactly one outcome; the dispatcher redoes the dead verifier's work);
- the recorder killed with SIGKILL: tests/test_recorder_graph.py (the bag stays readable, at
  most one flush period is lost);
- the generator restarted between requests (the next request is served), the generator killed
  while it held a request (the request ends FAILED naming the generator, the next is served),
  a generator that never answers (SIGSTOP: FAILED with the reason within the deadline),
  the bridge restarted while ARMED (it comes back DISARMED, and arms again once the robot is
  back on the band): here.

Lean graphs: generator, one retargeter method, dispatcher, one verifier under the PD policy,
selector (dry runs); the bridge test runs only sim_g1 and the bridge."""

import io
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

from conftest import ROOT
from s3.launcher import Launcher, NodeSpec, SupervisionPolicy

rclpy = pytest.importorskip("rclpy")
from rclpy.action import ActionClient  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from s3_msgs.action import ExecutePrompt  # noqa: E402
from s3_msgs.msg import BridgeState, PromptRequest, RequestStatus  # noqa: E402
from s3_msgs.srv import SetArmed  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from ros_graph import QOS, wait_for  # noqa: E402

TERMINAL = (RequestStatus.DONE, RequestStatus.FAILED, RequestStatus.CANCELLED)
DEADLINE_S = 25.0
POLICY = SupervisionPolicy(max_restarts=5, backoff_s=0.5, backoff_max_s=2.0)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)


def spec(name, package, executable=None, **parameters):
    return NodeSpec(name=name, command=[executable or name], package=package,
                    parameters=parameters, ready_timeout=120)


class Supervised:
    """A supervised launcher serving in a thread, and a client node in this process."""

    def __init__(self, specs, client_name):
        self.out = io.StringIO()
        self.launcher = Launcher(specs, out=self.out, grace_period=3, supervise=POLICY)
        assert self.launcher.start() is None, self.logs()
        self.thread = threading.Thread(target=self.launcher.wait, daemon=True)
        self.thread.start()
        rclpy.init()
        self.node = rclpy.create_node(client_name)

    def logs(self):
        if os.environ.get("S3_TEST_LOGS"):  # the whole graph's log, for a failure's post-mortem
            Path(os.environ["S3_TEST_LOGS"]).write_text(self.out.getvalue())
        return self.out.getvalue()[-6000:]

    def pid(self, name):
        return self.launcher.process(name).pid

    def wait_restarted(self, name, count, timeout=120):
        text = f"{name} is up again"
        wait_for(self.node, lambda: self.out.getvalue().count(text) >= count, timeout)

    def close(self):
        self.node.destroy_node()
        rclpy.shutdown()
        self.launcher.request_stop()
        self.thread.join(60)


class Pipeline(Supervised):
    def __init__(self):
        super().__init__([
            spec("generator", "s3_generator"),
            spec("retargeter", "s3_retarget", retargeters=["direction"]),
            spec("dispatcher", "s3_verifier", heartbeat_timeout=3.0),
            spec("verifier_1", "s3_verifier", "verifier", policy="pd", verifier_id="verifier_1"),
            spec("selector", "s3_selector", deadline_s=DEADLINE_S)], "faults_client")
        self.statuses: list = []
        self.node.create_subscription(RequestStatus, "/s3/status", self.statuses.append, QOS)
        self.action = ActionClient(self.node, ExecutePrompt, "/s3/execute")
        assert self.action.wait_for_server(timeout_sec=30), self.logs()
        wait_for(self.node, lambda: "verifier verifier_1 joined the pool" in self.out.getvalue(),
                 60)
        self.settle()

    def settle(self, seconds=4.0):
        """Let discovery match the selector's /s3/prompt with a (new) generator: a goal sent
        before that is lost on the way and fails only at the deadline (the selector publishes
        the prompt once; see the report)."""
        end = time.monotonic() + seconds
        wait_for(self.node, lambda: time.monotonic() > end, seconds + 5)

    def send(self, request_id, text="a person waves", n=2):
        goal = ExecutePrompt.Goal(request=PromptRequest(request_id=request_id, text=text,
                                                        num_candidates=n, execute=False))
        sent = self.action.send_goal_async(goal)
        wait_for(self.node, sent.done, 30)
        handle = sent.result()
        assert handle.accepted, f"goal {request_id} refused"
        return handle

    def result(self, handle, timeout=120):
        future = handle.get_result_async()
        wait_for(self.node, future.done, timeout)
        return future.result().result

    def terminal(self, rid):
        return [s for s in self.statuses if s.request_id == rid and s.state in TERMINAL]

    def exactly_one_terminal(self, rid, settle=3.0):
        wait_for(self.node, lambda: self.terminal(rid), 30)
        end = time.monotonic() + settle  # a second terminal status would come now
        wait_for(self.node, lambda: time.monotonic() > end, settle + 5)
        return len(self.terminal(rid)) == 1

    def served(self, rid):
        """The request went through every stage: all its outcomes were selected among (under
        PD the candidates may all fall: then FAILED with the fall, still served)."""
        result = self.result(self.send(rid))
        sel = result.selection
        assert len(sel.outcomes) == 2 and sel.num_missing == 0, (result.message, self.logs())
        assert result.state == RequestStatus.DONE or (
            result.state == RequestStatus.FAILED and "REJECT" in result.message), result.message
        assert self.exactly_one_terminal(rid)


@pytest.fixture(scope="class")
def pipeline():
    p = Pipeline()
    try:
        yield p
    finally:
        p.close()


class TestStageFaults:
    def test_generator_restarted_between_requests_the_next_is_served(self, pipeline):
        pipeline.served("before_restart")
        os.killpg(pipeline.pid("generator"), signal.SIGINT)  # exits 0 on its own: a death
        pipeline.wait_restarted("generator", 1)
        assert "node generator exited (code 0); restarting it" in pipeline.out.getvalue()
        pipeline.settle()  # and the selector looks at the stages once a second
        pipeline.served("after_restart")

    def test_status_lists_the_nodes_and_requests(self, pipeline):
        done = subprocess.run([str(ROOT / "s3"), "status"], capture_output=True, text=True,
                              timeout=120)
        assert done.returncode == 0, done.stdout + done.stderr
        lines = done.stdout.splitlines()
        for name in ("generator", "retargeter", "dispatcher", "verifier_1", "selector"):
            assert any(l.split()[:3] == [name, "in", "graph"] for l in lines), done.stdout
        assert any(l.split()[:2] == ["sim_g1", "NOT"] for l in lines)  # not in this lean graph
        requests = lines[lines.index("requests (most recently updated first):") + 1:]
        ids = [l.split()[0] for l in requests]
        assert ids.index("after_restart") < ids.index("before_restart"), done.stdout

    def test_a_request_the_killed_generator_held_ends_failed_with_the_reason(self, pipeline):
        gen = pipeline.pid("generator")
        os.killpg(gen, signal.SIGSTOP)  # the prompt stays with this process
        try:
            handle = pipeline.send("held")
            t0 = time.monotonic()
            time.sleep(1.0)
        finally:
            os.killpg(gen, signal.SIGKILL)
        result = pipeline.result(handle, timeout=60)
        assert result.state == RequestStatus.FAILED
        assert "generator" in result.message and "lost" in result.message, result.message
        assert time.monotonic() - t0 < DEADLINE_S, "failed by the deadline, not by the loss"
        assert pipeline.exactly_one_terminal("held")
        pipeline.wait_restarted("generator", 2)
        pipeline.settle()
        pipeline.served("after_kill")

    def test_a_generator_that_never_answers_fails_the_request_within_the_deadline(
            self, pipeline):
        gen = pipeline.pid("generator")
        os.killpg(gen, signal.SIGSTOP)
        try:
            t0 = time.monotonic()
            handle = pipeline.send("silent")
            result = pipeline.result(handle, timeout=DEADLINE_S + 20)
            elapsed = time.monotonic() - t0
            assert result.state == RequestStatus.FAILED
            assert "generator" in result.message, result.message
            assert elapsed < DEADLINE_S + 5, elapsed
            assert pipeline.exactly_one_terminal("silent")
        finally:
            os.killpg(gen, signal.SIGCONT)
        # Woken up, it may serve the stale prompt: still no second terminal status.
        assert pipeline.exactly_one_terminal("silent", settle=5.0)


@pytest.fixture(scope="class")
def robot():
    watchdog = 0.15  # the 2-core machine (see tests/test_chain.py)
    r = Supervised([spec("sim_g1", "s3_bridge_g1", band=True),
                    spec("bridge", "s3_bridge_g1", robot="sim", policy="pd",
                         lowstate_timeout=watchdog, policy_timeout=watchdog,
                         base_state_timeout=watchdog)], "faults_robot_client")
    r.states = []
    r.node.create_subscription(BridgeState, "/s3/bridge/state", r.states.append, LATCHED)
    r.arm = r.node.create_client(SetArmed, "/s3/bridge/arm")
    try:
        yield r
    finally:
        r.close()


def arm(r):
    assert r.arm.wait_for_service(timeout_sec=30), r.logs()
    # A (re)started bridge arms only on a fresh LowState: wait until it reports one.
    wait_for(r.node, lambda: r.states and r.states[-1].lowstate_age >= 0, 30)
    future = r.arm.call_async(SetArmed.Request(arm=True))
    wait_for(r.node, future.done, 30)
    assert future.result().success, future.result().message
    wait_for(r.node, lambda: r.states and r.states[-1].state == BridgeState.ARMED, 30)


class TestBridgeFault:
    def test_bridge_restarted_while_armed_comes_back_disarmed(self, robot):
        arm(robot)   # the robot stands on the floor under the bridge's PD, the band released
        os.killpg(robot.pid("bridge"), signal.SIGKILL)
        robot.wait_restarted("bridge", 1)
        n = len(robot.states)
        wait_for(robot.node, lambda: len(robot.states) > n + 2, 20)  # the new one's 2 Hz
        assert all(s.state == BridgeState.DISARMED for s in robot.states[n:]), [
            (s.state, s.reason) for s in robot.states[n:]]
        # The sim held the dead bridge's last command; the new one's DISARMED zero torque
        # drops the robot (as it would a real G1 off its gantry), and arming a fallen robot
        # fails (ARMING -> DAMPING: fell). The operator's recovery: stand it up on the band.
        reset = robot.node.create_client(Trigger, "/s3/sim/reset")
        assert reset.wait_for_service(timeout_sec=30), robot.logs()
        future = reset.call_async(Trigger.Request())
        wait_for(robot.node, future.done, 30)
        assert future.result().success, future.result().message
        arm(robot)  # the restarted bridge serves: arming works again


@pytest.mark.parametrize("path, test", [
    ("tests/test_verifier_pool.py", "test_killing_a_verifier_mid_request_still_gives_every_outcome_once"),
    ("tests/test_recorder_graph.py", "test_sigkill_loses_at_most_one_flush_period"),
])
def test_the_other_faults_are_covered_where_their_node_is_tested(path, test):
    assert f"def {test}(" in (ROOT / path).read_text(), f"{path}::{test} is gone"


def test_stage_watch_notices_a_node_that_left_or_was_restarted():
    from s3_selector.stage_watch import Lost, StageWatch
    w = StageWatch(("generator", "retargeter", "dispatcher"))
    assert w.update([("generator", b"g1"), ("retargeter", b"r1"), ("selector", b"s")]) == []
    assert w.update([("generator", b"g1"), ("retargeter", b"r1")]) == []
    # SIGKILL + restart: the dead one's endpoint lingers until its lease ends.
    assert w.update([("generator", b"g1"), ("generator", b"g2"), ("retargeter", b"r1")]) == [
        Lost("generator", "generator", "was restarted")]
    assert w.update([("generator", b"g1"), ("generator", b"g2"), ("retargeter", b"r1")]) == []
    assert w.update([("generator", b"g2"), ("retargeter", b"r1")]) == []  # lease ended: known
    assert w.update([("generator", b"g2")]) == [Lost("retargeter", "retargeter", "left the graph")]
    assert w.update([("generator", b"g2"), ("retargeter", b"r2")]) == []  # came back
