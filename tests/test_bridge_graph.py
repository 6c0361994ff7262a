"""The G1 bridge over DDS with the simulated G1: arm, a verified clip executes and the robot ends
standing, a forged clip is refused, cancel blends back, e-stop damps at the next command, and a
silent robot latches damping. One graph for the module (tests run in file order).

Every failure says what the bridge was doing: the last BridgeStates (state, reason), the last
execution statuses and the tail of the sim's and bridge's logs (``Graph.explain``)."""

import io
import signal
import time

import numpy as np
import pytest

from conftest import ROOT  # noqa: F401  (sets the ROS domain)
from s3 import criteria
from s3.launcher import Launcher, NodeSpec
from s3.outcome import Outcome
from s3.robot_reference import reference_hash

rclpy = pytest.importorskip("rclpy")
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from s3_msgs.msg import BridgeState, ClipStream, RequestStatus, Selection  # noqa: E402
from s3_msgs.srv import CancelClip, SetArmed  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402
from unitree_hg.msg import LowCmd, LowState  # noqa: E402

from ros_graph import QOS, wait_for  # noqa: E402
from s3.selection import SelectionResult  # noqa: E402
from s3_ros.convert import (clip_stream_from_message, clip_stream_to_message,  # noqa: E402
                            selection_to_message)

ROBOT_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
SELECTION_QOS = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL,
                           history=HistoryPolicy.KEEP_LAST)
# The machine has 2 cores and tests run beside other load: the sim's 500 Hz timer slips by up
# to ~50 ms at times (it logs "physics fell N ms behind"), which the real 20 ms LowState
# watchdog reports as a stale robot. The graph tests therefore run the watchdog at 150 ms (and
# allow the sim's base state, sent with each LowState, the same age);
# tests/test_bridge_core.py and test_safety.py check the 20 ms default on a virtual clock.
# (The stream watchdog keeps its 100 ms default: the bridge itself never blocks its executor;
# a clip start used to, for 50-160 ms under load, and latched DAMPING here: policy_missed_tick.)
LOWSTATE_TIMEOUT = 0.15
POLICY_TIMEOUT = 0.15
STATE_NAMES = {BridgeState.DISARMED: "DISARMED", BridgeState.DAMPING: "DAMPING",
               BridgeState.ARMED: "ARMED", BridgeState.STREAMING: "STREAMING",
               BridgeState.ARMING: "ARMING"}
EXEC_NAMES = {RequestStatus.EXECUTING: "EXECUTING", RequestStatus.DONE: "DONE",
              RequestStatus.FAILED: "FAILED", RequestStatus.CANCELLED: "CANCELLED"}


@pytest.fixture(scope="module")
def wave_reference():
    from s3.g1_model import load_g1
    from s3.generation import make_backend
    from s3.retarget.direction_matching import DirectionMatchingRetargeter
    g1 = load_g1()
    return DirectionMatchingRetargeter(g1).retarget(
        make_backend("procedural").generate("a person waves", 0))


class Graph:
    def __init__(self, node, sim, bridge, out):
        self.node, self.sim, self.bridge, self.out = node, sim, bridge, out
        self.states: list = []
        self.executions: list = []
        self.lowcmds: list = []  # (receive time, all kp zero, all kd zero)
        self.base: list = []
        node.create_subscription(BridgeState, "/s3/bridge/state", self.states.append, LATCHED)
        node.create_subscription(RequestStatus, "/s3/execution", self.executions.append, QOS)
        node.create_subscription(LowCmd, "lowcmd", self.on_lowcmd, ROBOT_QOS)
        node.create_subscription(Odometry, "/s3/sim/base_state", self.base.append, ROBOT_QOS)
        self.selection_pub = node.create_publisher(Selection, "/s3/selection", SELECTION_QOS)
        self.clip_pub = node.create_publisher(ClipStream, "/s3/clip", QOS)
        self.arm_client = node.create_client(SetArmed, "/s3/bridge/arm")
        self.estop_client = node.create_client(Trigger, "/s3/bridge/estop")
        self.cancel_client = node.create_client(CancelClip, "/s3/bridge/cancel_clip")

    def explain(self, what: str = "") -> str:
        """The context of a failure: recent bridge states and executions, the nodes' log tail."""
        states = "\n".join(
            f"  {STATE_NAMES.get(st.state, st.state)} latched={st.estop_latched} "
            f"lowstate_age={st.lowstate_age * 1e3:.0f} ms: {st.reason}" for st in self.states[-6:])
        execs = "\n".join(f"  {e.request_id} {EXEC_NAMES.get(e.state, e.state)}: {e.message}"
                          for e in self.executions[-6:])
        logs = "\n".join(self.out.getvalue().splitlines()[-40:])
        return (f"{what}\nlast BridgeStates:\n{states or '  (none)'}\nlast executions:\n"
                f"{execs or '  (none)'}\nnode logs (tail):\n{logs}")

    def wait(self, predicate, timeout: float, what: str) -> None:
        try:
            wait_for(self.node, predicate, timeout)
        except AssertionError:
            raise AssertionError(self.explain(f"timed out after {timeout:g} s waiting for "
                                              f"{what}")) from None

    def on_lowcmd(self, msg: LowCmd) -> None:
        kp = [m.kp for m in msg.motor_cmd[:29]]
        kd = [m.kd for m in msg.motor_cmd[:29]]
        self.lowcmds.append((time.monotonic(), not any(kp), not any(kd)))

    def call(self, client, request, timeout=20.0):
        assert client.wait_for_service(timeout_sec=timeout), self.explain(
            f"service {client.srv_name} not available")
        future = client.call_async(request)
        self.wait(future.done, timeout, f"the reply of {client.srv_name}")
        return future.result()

    def wait_state(self, state, timeout=30.0):
        self.wait(lambda: self.states and self.states[-1].state == state, timeout,
                  f"BridgeState {STATE_NAMES[state]}")
        return self.states[-1]

    def wait_execution(self, request_id, state, timeout=60.0):
        def seen():
            return [e for e in self.executions if e.request_id == request_id and e.state == state]
        self.wait(lambda: bool(seen()), timeout, f"execution {request_id!r} {EXEC_NAMES[state]}")
        return seen()[-1]

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.01)

    def standing(self) -> bool:
        return bool(self.base) and self.base[-1].pose.pose.position.z > 0.6

    def arm(self):
        r = self.call(self.arm_client, SetArmed.Request(arm=True))
        assert r.success, self.explain(f"arm refused: {r.message}")
        state = self.wait_state(BridgeState.ARMED, timeout=30)
        self.spin(1.0)  # the band is released: the policy holds the robot alone
        assert self.states[-1].state == BridgeState.ARMED, self.explain("left ARMED after arming")
        return state

    def send_clip(self, ref, request_id, tamper=False, policy="wbc", prompt="a person waves"):
        outcome = Outcome(request_id=request_id, candidate_index=0, retargeter=ref.retargeter,
                          gate=criteria.CAUTION, upright=True, tracked=True,
                          above_export_floor=True, policy=policy, policy_is_deployment=True)
        msg = clip_stream_to_message(ref, outcome, 3.0, 2.0)
        outcome.reference_hash = reference_hash(clip_stream_from_message(msg))
        msg.reference_hash = outcome.reference_hash
        self.selection_pub.publish(selection_to_message(SelectionResult(
            request_id=request_id, prompt=prompt, criterion="paper", chosen=outcome,
            reason="test", outcomes=[outcome], num_expected=1)))
        self.spin(0.2)
        if tamper:  # same claimed hash, different motion
            values = np.asarray(msg.joint_positions, dtype=np.float32)
            values[29 * 10 + 18] += 0.5
            msg.joint_positions = values
        t_sent = time.monotonic()
        self.clip_pub.publish(msg)
        return t_sent

    def worst_lowcmd_gap(self, start: float, seconds: float) -> float:
        """s, the longest interval between LowCmds received in [start, start + seconds]."""
        t = [c[0] for c in self.lowcmds if start <= c[0] <= start + seconds]
        return max(np.diff(t)) if len(t) > 1 else float("inf")


@pytest.fixture(scope="module")
def graph():
    yield from bridge_graph("wbc")


def bridge_graph(policy: str):
    """The simulated G1 and a bridge running ``policy``, as a Graph (a generator for a fixture)."""
    out = io.StringIO()
    sim = Launcher([NodeSpec(name="sim_g1", command=["sim_g1"], package="s3_bridge_g1",
                             parameters={"band": True}, ready_timeout=90)], out=out)
    assert sim.start() is None, out.getvalue()
    bridge = Launcher([NodeSpec(name="bridge", command=["bridge"], package="s3_bridge_g1",
                                parameters={"robot": "sim", "policy": policy,
                                            "lowstate_timeout": LOWSTATE_TIMEOUT,
                                            "policy_timeout": POLICY_TIMEOUT,
                                            "base_state_timeout": LOWSTATE_TIMEOUT},
                                ready_timeout=90)], out=out)
    assert bridge.start() is None, out.getvalue()
    rclpy.init()
    node = rclpy.create_node("bridge_test_client")
    g = Graph(node, sim, bridge, out)
    try:
        g.wait(lambda: g.states and g.states[-1].lowstate_age >= 0
               and g.clip_pub.get_subscription_count() > 0 and len(g.lowcmds) > 0,
               timeout=30, what="the bridge receiving LowState and sending LowCmd")
        yield g
    finally:
        node.destroy_node()
        rclpy.shutdown()
        bridge.stop()
        sim.stop()
        # shown by pytest when a test failed: what the bridge said
        print("\n".join(line for line in out.getvalue().splitlines()
                        if line.startswith("[bridge]")))


def test_bridge_subscribes_the_sim_base_state_best_effort(graph):
    def endpoints():
        topic = "/s3/sim/base_state"
        return ([i for i in graph.node.get_subscriptions_info_by_topic(topic)
                 if i.node_name == "bridge"],
                [i for i in graph.node.get_publishers_info_by_topic(topic)
                 if i.node_name == "sim_g1"])
    graph.wait(lambda: all(endpoints()), timeout=20,
               what="discovery of the bridge's and the sim's /s3/sim/base_state endpoints")
    subs, pubs = endpoints()
    assert subs[0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT, subs[0].qos_profile
    assert pubs[0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT, pubs[0].qos_profile


def test_arm_reaches_armed_standing(graph):
    s = graph.states[-1]
    assert s.state == BridgeState.DISARMED and s.robot == "sim" and s.policy == "wbc", \
        graph.explain()
    assert graph.lowcmds and graph.lowcmds[-1][1] and graph.lowcmds[-1][2], \
        graph.explain("DISARMED but the LowCmds are not zero torque")
    state = graph.arm()
    assert "stance_reached" in state.reason and not state.estop_latched, graph.explain()
    assert any(st.state == BridgeState.ARMING and "arm" in st.reason for st in graph.states), \
        graph.explain("no ARMING state was published")
    assert graph.standing(), graph.explain("not standing after arming")
    assert not graph.lowcmds[-1][1], graph.explain("ARMED but kp is zero")


def test_verified_clip_executes_and_ends_standing(graph, wave_reference):
    t_sent = graph.send_clip(wave_reference, "wave-1")
    graph.wait_execution("wave-1", RequestStatus.EXECUTING, timeout=20)
    graph.wait_state(BridgeState.STREAMING, timeout=5)
    graph.spin(0.5)
    # The clip's decoding, hashing and policy reset run off the bridge's executor.
    gap = graph.worst_lowcmd_gap(t_sent - 0.2, 1.0)
    print(f"worst gap between received LowCmds across the clip start: {gap * 1e3:.1f} ms")
    assert gap < LOWSTATE_TIMEOUT, graph.explain(f"the LowCmd stream paused {gap * 1e3:.0f} ms")
    done = graph.wait_execution("wave-1", RequestStatus.DONE,
                                timeout=3.0 + wave_reference.duration + 2.0 + 30.0)
    assert "standing" in done.message, graph.explain()
    assert graph.states[-1].state == BridgeState.ARMED, graph.explain("not ARMED after DONE")
    graph.spin(0.5)
    assert graph.standing(), graph.explain("not standing after the clip")


def test_forged_clip_refused(graph, wave_reference):
    refused = graph.states[-1].clips_refused
    graph.send_clip(wave_reference, "forged-1", tamper=True)
    failed = graph.wait_execution("forged-1", RequestStatus.FAILED, timeout=20)
    assert "forged or corrupted" in failed.message, graph.explain()
    graph.wait(lambda: graph.states[-1].clips_refused == refused + 1, timeout=10,
               what=f"clips_refused == {refused + 1}")
    assert graph.states[-1].state == BridgeState.ARMED, graph.explain()
    assert not [e for e in graph.executions
                if e.request_id == "forged-1" and e.state == RequestStatus.EXECUTING], \
        graph.explain("the forged clip executed")


def test_cancel_blends_back(graph, wave_reference):
    graph.send_clip(wave_reference, "cancel-1")
    graph.wait_execution("cancel-1", RequestStatus.EXECUTING, timeout=20)
    graph.spin(1.5)
    t0 = time.monotonic()
    r = graph.call(graph.cancel_client, CancelClip.Request(request_id="cancel-1"))
    assert r.success, graph.explain(f"cancel refused: {r.message}")
    graph.wait_execution("cancel-1", RequestStatus.CANCELLED, timeout=30)
    assert time.monotonic() - t0 < 2.0 + 10.0, graph.explain("the blend back took too long")
    gap = graph.worst_lowcmd_gap(t0 - 0.1, 0.6)
    print(f"worst gap between received LowCmds across the cancel: {gap * 1e3:.1f} ms")
    assert gap < LOWSTATE_TIMEOUT, graph.explain(f"the LowCmd stream paused {gap * 1e3:.0f} ms")
    assert graph.states[-1].state == BridgeState.ARMED, graph.explain()
    graph.spin(0.5)
    assert graph.standing(), graph.explain("not standing after the cancel")


def test_estop_mid_clip_damps_within_one_command_period(graph, wave_reference):
    graph.send_clip(wave_reference, "estop-1")
    graph.wait_execution("estop-1", RequestStatus.EXECUTING, timeout=20)
    graph.spin(1.0)
    assert not graph.lowcmds[-1][1], graph.explain("streaming but kp is zero")
    t_sent = time.monotonic()
    r = graph.call(graph.estop_client, Trigger.Request())
    t_reply = time.monotonic()
    assert r.success, graph.explain(f"e-stop failed: {r.message}")
    graph.spin(0.3)
    after = [c for c in graph.lowcmds if c[0] >= t_reply]
    assert after and all(c[1] for c in after), graph.explain("kp != 0 after the e-stop reply")
    assert all(not c[2] for c in after), graph.explain("zero torque, not damping")
    first_damping = next(c[0] for c in graph.lowcmds if c[0] >= t_sent and c[1])
    print(f"e-stop: first damping LowCmd {1e3 * (first_damping - t_sent):.1f} ms after the "
          f"request, reply after {1e3 * (t_reply - t_sent):.1f} ms")
    failed = graph.wait_execution("estop-1", RequestStatus.FAILED, timeout=10)
    assert "estop" in failed.message, graph.explain()
    s = graph.wait_state(BridgeState.DAMPING, timeout=5)
    assert s.estop_latched, graph.explain()
    r = graph.call(graph.arm_client, SetArmed.Request(arm=True))
    assert not r.success and "disarm first" in r.message, graph.explain(r.message)
    r = graph.call(graph.arm_client, SetArmed.Request(arm=False))
    assert r.success, graph.explain(r.message)
    graph.wait_state(BridgeState.DISARMED, timeout=5)


def test_stale_lowstate_latches_damping(graph):
    # The e-stop left the robot on the floor: the sim's band lifts it back, like a gantry.
    band = graph.node.create_client(SetBool, "/s3/sim/set_band")
    assert graph.call(band, SetBool.Request(data=True)).success, graph.explain("set_band")
    graph.spin(3.0)
    graph.arm()
    graph.sim.process("sim_g1").send_signal(signal.SIGINT)  # the robot goes silent
    s = graph.wait_state(BridgeState.DAMPING, timeout=10)
    assert s.estop_latched and "lowstate_stale" in s.reason, graph.explain()
    graph.spin(0.3)
    recent = [c for c in graph.lowcmds if c[0] > time.monotonic() - 0.2]
    assert recent and all(c[1] and not c[2] for c in recent), \
        graph.explain("not sending damping after the robot went silent")
