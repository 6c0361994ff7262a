"""The selector node against hand-published requests, references and outcomes and a fake bridge
in this process: choice and table, dry run, deadline, all REJECT, execution with the bridge,
queueing, cancel in every state, duplicate ids, and exactly one terminal status each time."""

import time
from collections import Counter

import numpy as np
import pytest

from s3 import g1_spec
from s3.launcher import NodeSpec
from s3.outcome import Outcome
from s3.robot_reference import RobotReference, joint_velocities, reference_hash

rclpy = pytest.importorskip("rclpy")
from rclpy.action import ActionClient  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from ros_graph import QOS, running, wait_for  # noqa: E402
from s3_msgs.action import ExecutePrompt  # noqa: E402
from s3_msgs.msg import (BridgeState, ClipStream, MotionCandidate, PromptRequest,  # noqa: E402
                         RequestStatus, RolloutOutcome, Selection)
from s3_msgs.msg import RobotReference as RobotReferenceMsg  # noqa: E402
from s3_msgs.srv import CancelClip, GetRequestStatus  # noqa: E402

from s3_ros.convert import (outcome_to_message, reference_from_message,  # noqa: E402
                            reference_to_message)

DEADLINE = 3.0
BRIDGE_TIMEOUT = 1.5
TERMINAL = (RequestStatus.DONE, RequestStatus.FAILED, RequestStatus.CANCELLED)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.TRANSIENT_LOCAL)
RETARGETERS = ("direction", "position")


def make_reference(index: int, retargeter: str, frames: int = 10) -> RobotReference:
    q = np.tile(g1_spec.DEFAULT_STANCE, (frames, 1)) + 0.01 * (index + 1)
    q[:, 3] += 0.002 * RETARGETERS.index(retargeter) + np.linspace(0.0, 0.05, frames)
    base = np.tile([0.0, 0.0, 0.78], (frames, 1))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1))
    return RobotReference(joint_pos=q, joint_vel=joint_velocities(q, 50.0), base_pos=base,
                          base_quat=quat, fps=50.0, retargeter=retargeter)


class Graph:
    """The client side: publishers standing in for generator/retargeter/verifier and a bridge."""

    def __init__(self, node, tmp):
        self.node = node
        self.tmp = tmp
        self.statuses: list = []
        self.selections: list = []
        self.clips: list = []
        self.prompts: list = []
        self.cancel_calls: list = []
        node.create_subscription(RequestStatus, "/s3/status", self.statuses.append, QOS)
        node.create_subscription(Selection, "/s3/selection", self.selections.append, QOS)
        node.create_subscription(ClipStream, "/s3/clip", self.clips.append, QOS)
        node.create_subscription(PromptRequest, "/s3/prompt", self.prompts.append, QOS)
        self.request_pub = node.create_publisher(PromptRequest, "/s3/requests", QOS)
        self.ref_pub = node.create_publisher(RobotReferenceMsg, "/s3/references", QOS)
        self.outcome_pub = node.create_publisher(RolloutOutcome, "/s3/outcomes", QOS)
        self.status_pub = node.create_publisher(RequestStatus, "/s3/status", QOS)
        self.exec_pub = node.create_publisher(RequestStatus, "/s3/execution", QOS)
        self.bridge_pub = node.create_publisher(BridgeState, "/s3/bridge/state", LATCHED)
        self.bridge = BridgeState(state=BridgeState.ARMED, robot="sim", policy="wbc")
        self.bridge_alive = True
        node.create_timer(0.25, self.publish_bridge)
        self.cancel_ok = True
        node.create_service(CancelClip, "/s3/bridge/cancel_clip", self.on_cancel)
        self.action = ActionClient(node, ExecutePrompt, "/s3/execute")
        self.status_client = node.create_client(GetRequestStatus, "/s3/get_request_status")
        for pub in (self.request_pub, self.ref_pub, self.outcome_pub, self.status_pub,
                    self.exec_pub, self.bridge_pub):
            wait_for(node, lambda pub=pub: pub.get_subscription_count() > 0, timeout=20)
        assert self.action.wait_for_server(timeout_sec=10)
        assert self.status_client.wait_for_service(timeout_sec=10)

    # the fake bridge
    def publish_bridge(self):
        if self.bridge_alive:
            self.bridge_pub.publish(self.bridge)

    def set_bridge(self, state, request_id="", reason=""):
        self.bridge = BridgeState(state=state, request_id=request_id, reason=reason,
                                  robot="sim", policy="wbc")
        self.bridge_alive = True
        self.publish_bridge()

    def on_cancel(self, request, response):
        self.cancel_calls.append(request.request_id)
        response.success = self.cancel_ok
        response.message = "blending back" if self.cancel_ok else "no such clip"
        return response

    def execution(self, rid, state, message=""):
        self.exec_pub.publish(RequestStatus(request_id=rid, state=state, node="bridge_g1",
                                            candidate_index=-1, message=message))

    # the pipeline stand-ins
    def request(self, rid, n, execute=False, text="a person waves"):
        self.request_pub.publish(PromptRequest(request_id=rid, text=text, num_candidates=n,
                                               execute=execute))

    def publish_candidate(self, rid, index, retargeter, gate=0, e=0.1, n=2, r=2, error="",
                          features=None, reference=True, outcome=True):
        ref = make_reference(index, retargeter)
        cand = MotionCandidate(request_id=rid, candidate_index=index, num_candidates=n,
                               generator="procedural")
        f = np.full(6, 0.1 * index) if features is None else np.asarray(features, float)
        msg = reference_to_message(ref, cand, num_retargeters=r, risk_features=f)
        if reference:
            self.ref_pub.publish(msg)
        if outcome:
            o = Outcome(request_id=rid, candidate_index=index, retargeter=retargeter, gate=gate,
                        tracking_error=e, upright=gate != 2, error=error, policy="wbc",
                        reference_hash=reference_hash(reference_from_message(msg)),
                        num_candidates=n, num_retargeters=r, risk_features=f,
                        fallen_reason="pelvis below 0.25 m" if gate == 2 else "",
                        failed_part="clip" if gate == 2 else "")
            self.outcome_pub.publish(outcome_to_message(o))
        return msg

    def drop(self, rid, index, node):
        self.status_pub.publish(RequestStatus(request_id=rid, state=RequestStatus.CANDIDATE_FAILED,
                                              node=node, candidate_index=index, message="bad"))

    # queries
    def mine(self, rid):
        return [s for s in self.statuses if s.request_id == rid and s.node == "selector"]

    def terminal(self, rid):
        return [s for s in self.statuses if s.request_id == rid and s.state in TERMINAL]

    def wait_terminal(self, rid, timeout=15.0):
        wait_for(self.node, lambda: self.terminal(rid), timeout=timeout)
        return self.terminal(rid)[0]

    def selection(self, rid):
        found = [s for s in self.selections if s.request_id == rid]
        return found[0] if found else None

    def wait_selection(self, rid, timeout=10.0):
        """The request's Selection (its topic is not ordered with /s3/status)."""
        wait_for(self.node, lambda: self.selection(rid) is not None, timeout=timeout)
        return self.selection(rid)

    def settle(self, seconds=0.5):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def send_goal(self, request):
        feedback = []
        future = self.action.send_goal_async(ExecutePrompt.Goal(request=request),
                                             feedback_callback=lambda f: feedback.append(f.feedback.status))
        wait_for(self.node, future.done, timeout=10)
        return future.result(), feedback

    def result(self, handle, timeout=20.0):
        future = handle.get_result_async()
        wait_for(self.node, future.done, timeout=timeout)
        return future.result()


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("session")
    specs = [NodeSpec(name="selector", command=["selector"], package="s3_selector",
                      parameters={"deadline_s": DEADLINE, "bridge_timeout_s": BRIDGE_TIMEOUT,
                                  "queue_timeout_s": 30.0, "execution_margin_s": 5.0,
                                  "session_dir": str(tmp)}, ready_timeout=30)]
    with running(specs, "selector_client") as (node, out):
        g = Graph(node, tmp)
        yield g
        g.settle(0.3)
        # Exactly one terminal status per request, whatever happened.
        counts = Counter(s.request_id for s in g.statuses if s.state in TERMINAL)
        assert all(c == 1 for c in counts.values()), (counts, out.getvalue()[-3000:])


def test_dry_run_chooses_over_the_whole_pool_then_done(graph):
    g = graph
    g.request("dry", 2)
    g.publish_candidate("dry", 0, "direction", gate=1, e=0.01)
    g.publish_candidate("dry", 0, "position", gate=0, e=0.20)
    g.publish_candidate("dry", 1, "direction", gate=0, e=0.15)
    g.publish_candidate("dry", 1, "position", gate=2, e=0.001)
    end = g.wait_terminal("dry", timeout=DEADLINE - 0.5)  # complete: no waiting for the deadline
    assert end.state == RequestStatus.DONE and end.node == "selector" and "dry run" in end.message
    s = g.wait_selection("dry")
    assert s is not None and s.has_choice and (s.chosen_index, s.chosen_retargeter) == (1, "direction")
    assert s.num_expected == 4 and s.num_missing == 0 and len(s.outcomes) == 4
    assert s.first_sample_retargeter == "direction" and s.first_sample_gate == 1
    assert s.kinematic_best_index == 0 and s.criterion == "paper"
    assert s.chosen_reference_hash == [o for o in s.outcomes if o.candidate_index == 1
                                       and o.retargeter == "direction"][0].reference_hash
    states = [x.state for x in g.mine("dry")]
    assert states == [RequestStatus.SELECTING, RequestStatus.DONE]
    assert not [c for c in g.clips if c.request_id == "dry"]
    # The session log holds the chosen clip.
    from s3.session_log import read_session
    clips = [c for c in read_session(g.tmp) if c.request_id == "dry"]
    assert len(clips) == 1 and clips[0].outcome.key == (1, "direction") and not clips[0].executed


def test_dropped_candidates_lower_the_expected_count(graph):
    g = graph
    g.request("drops", 3)
    g.drop("drops", 2, "generator")      # R = 2 outcomes of candidate 2 will not come
    g.drop("drops", 1, "retargeter")     # one of candidate 1's
    g.drop("drops", 0, "verifier_pd")    # a verifier's failure comes as an outcome: no drop
    g.drop("drops", -1, "generator")     # a whole-request remark: no drop
    g.publish_candidate("drops", 0, "direction", n=3)
    g.publish_candidate("drops", 0, "position", n=3)
    g.publish_candidate("drops", 1, "position", n=3, error="policy diverged")
    end = g.wait_terminal("drops", timeout=DEADLINE - 0.5)
    assert end.state == RequestStatus.DONE
    s = g.wait_selection("drops")
    assert s.num_expected == 3 and s.num_missing == 0 and s.chosen_index == 0


def test_deadline_selects_among_what_arrived(graph):
    g = graph
    t0 = time.monotonic()
    g.request("late", 2)
    g.publish_candidate("late", 1, "direction", r=2, gate=1, e=0.2)
    g.publish_candidate("late", 1, "position", r=2, gate=2)
    end = g.wait_terminal("late", timeout=DEADLINE + 5)
    assert time.monotonic() - t0 >= DEADLINE - 0.5
    s = g.wait_selection("late")
    assert s.num_expected == 4 and s.num_missing == 2 and "2 of 4 missing" in s.reason
    assert s.first_sample_gate == -1 and end.state == RequestStatus.DONE


def test_nothing_arrives_fails_at_the_deadline(graph):
    g = graph
    g.request("empty", 2)
    end = g.wait_terminal("empty", timeout=DEADLINE + 5)
    assert end.state == RequestStatus.FAILED and "no outcome arrived" in end.message


def test_generator_failure_is_the_one_terminal_status(graph):
    g = graph
    g.request("genfail", 2)
    g.publish_candidate("genfail", 0, "direction")
    g.status_pub.publish(RequestStatus(request_id="genfail", state=RequestStatus.FAILED,
                                       node="generator", candidate_index=-1, message="backend died"))
    g.settle(DEADLINE + 0.5)
    assert [s.node for s in g.terminal("genfail")] == ["generator"]
    assert g.selection("genfail") is None


def test_all_reject_executes_nothing_and_fails_with_the_best_reason(graph):
    g = graph
    g.set_bridge(BridgeState.ARMED)
    g.request("rej", 1, execute=True)
    g.publish_candidate("rej", 0, "direction", n=1, gate=2, e=0.3)
    g.publish_candidate("rej", 0, "position", n=1, gate=2, e=0.2)
    end = g.wait_terminal("rej")
    assert end.state == RequestStatus.FAILED and end.node == "selector"
    assert "REJECT" in end.message and "pelvis below 0.25 m" in end.message
    assert "candidate 0 / position" in end.message
    assert not g.wait_selection("rej").has_choice
    g.settle(0.5)
    assert not [c for c in g.clips if c.request_id == "rej"]


def play(g, rid, message="standing"):
    """The fake bridge plays ``rid``'s clip to its end (once the selector sent it)."""
    wait_for(g.node, lambda: [c for c in g.clips if c.request_id == rid], 10)
    g.set_bridge(BridgeState.STREAMING, rid)
    g.execution(rid, RequestStatus.EXECUTING, "blend in")
    wait_for(g.node, lambda: any(s.state == RequestStatus.EXECUTING for s in g.mine(rid)), 10)
    g.execution(rid, RequestStatus.DONE, message)
    g.set_bridge(BridgeState.ARMED)


def test_execute_streams_the_verified_clip_and_ends_with_the_bridge(graph):
    g = graph
    g.set_bridge(BridgeState.ARMED)
    g.request("exe", 1, execute=True)
    g.publish_candidate("exe", 0, "direction", n=1, gate=1, e=0.1)
    g.publish_candidate("exe", 0, "position", n=1, gate=0, e=0.3)
    wait_for(g.node, lambda: [c for c in g.clips if c.request_id == "exe"], 10)
    clip = [c for c in g.clips if c.request_id == "exe"][0]
    s = g.wait_selection("exe")
    assert s is not None and (clip.candidate_index, clip.retargeter) == (0, "position")
    assert clip.reference_hash == s.chosen_reference_hash and clip.verified
    assert clip.reference_hash == reference_hash(make_reference_roundtrip(0, "position"))
    assert clip.blend_in_duration == pytest.approx(3.0) and clip.blend_out_duration == pytest.approx(2.0)
    play(g, "exe")
    end = g.wait_terminal("exe")
    assert end.state == RequestStatus.DONE and "standing" in end.message
    assert [x.state for x in g.mine("exe")] == [RequestStatus.SELECTING, RequestStatus.EXECUTING,
                                               RequestStatus.DONE]
    from s3.session_log import read_session
    logged = [c for c in read_session(g.tmp) if c.request_id == "exe"][0]
    assert logged.executed and logged.execution_state == "DONE"


def make_reference_roundtrip(index, retargeter):
    msg = reference_to_message(make_reference(index, retargeter),
                               MotionCandidate(request_id="x", candidate_index=index))
    return reference_from_message(msg)


def test_bridge_failure_and_refusals(graph):
    g = graph
    g.set_bridge(BridgeState.ARMED)
    g.request("bfail", 1, execute=True)
    g.publish_candidate("bfail", 0, "direction", n=1, r=1)
    wait_for(g.node, lambda: [c for c in g.clips if c.request_id == "bfail"], 10)
    g.set_bridge(BridgeState.STREAMING, "bfail")
    g.execution("bfail", RequestStatus.EXECUTING)
    g.execution("bfail", RequestStatus.FAILED, "e-stop")
    g.set_bridge(BridgeState.DAMPING, reason="e-stop")
    end = g.wait_terminal("bfail")
    assert end.state == RequestStatus.FAILED and "e-stop" in end.message
    # A damping bridge gets no clip.
    g.request("damp", 1, execute=True)
    g.publish_candidate("damp", 0, "direction", n=1, r=1)
    end = g.wait_terminal("damp")
    assert end.state == RequestStatus.FAILED and "DAMPING" in end.message and "e-stop" in end.message
    assert not [c for c in g.clips if c.request_id == "damp"]
    # No bridge state for longer than the timeout.
    g.bridge_alive = False
    g.settle(BRIDGE_TIMEOUT + 0.3)
    g.request("nobridge", 1, execute=True)
    g.publish_candidate("nobridge", 0, "direction", n=1, r=1)
    end = g.wait_terminal("nobridge", timeout=BRIDGE_TIMEOUT + 10)
    assert end.state == RequestStatus.FAILED and "bridge" in end.message
    assert not [c for c in g.clips if c.request_id == "nobridge"]
    g.set_bridge(BridgeState.ARMED)


def test_requests_queue_while_the_bridge_streams(graph):
    g = graph
    g.set_bridge(BridgeState.STREAMING, "someone_else")
    for rid in ("q1", "q2"):
        g.request(rid, 1, execute=True)
        g.publish_candidate(rid, 0, "direction", n=1, r=1)
    wait_for(g.node, lambda: g.selection("q1") and g.selection("q2"), 10)
    g.settle(0.5)
    assert not [c for c in g.clips if c.request_id in ("q1", "q2")]
    g.set_bridge(BridgeState.ARMED)
    wait_for(g.node, lambda: [c for c in g.clips if c.request_id == "q1"], 10)
    g.settle(0.3)
    assert not [c for c in g.clips if c.request_id == "q2"]  # one at a time
    play(g, "q1")
    wait_for(g.node, lambda: [c for c in g.clips if c.request_id == "q2"], 10)
    play(g, "q2")
    assert g.wait_terminal("q1").state == RequestStatus.DONE
    assert g.wait_terminal("q2").state == RequestStatus.DONE
    order = [c.request_id for c in g.clips if c.request_id in ("q1", "q2")]
    assert order == ["q1", "q2"]


def test_action_dry_run_feedback_and_result(graph):
    g = graph
    handle, feedback = g.send_goal(PromptRequest(text="a person bows", num_candidates=1))
    assert handle.accepted
    wait_for(g.node, lambda: [p for p in g.prompts if p.text == "a person bows"], 10)
    rid = [p for p in g.prompts if p.text == "a person bows"][0].request_id
    assert rid  # assigned by the selector
    g.status_pub.publish(RequestStatus(request_id=rid, state=RequestStatus.GENERATING,
                                       node="generator", candidate_index=-1, message="go"))
    wait_for(g.node, lambda: any(f.node == "generator" for f in feedback), 10)
    g.request(rid, 1, text="a person bows")
    g.publish_candidate(rid, 0, "direction", n=1, r=1)
    res = g.result(handle)
    assert res.result.state == RequestStatus.DONE and res.result.request_id == rid
    assert res.result.selection.has_choice and res.result.selection.request_id == rid
    g.settle(0.2)
    states = [(f.node, f.state) for f in feedback]
    assert ("generator", RequestStatus.GENERATING) in states
    assert ("selector", RequestStatus.SELECTING) in states
    assert states[-1] == ("selector", RequestStatus.DONE)
    # The status service knows it.
    fut = g.status_client.call_async(GetRequestStatus.Request(request_id=rid))
    wait_for(g.node, fut.done, 10)
    assert fut.result().found and fut.result().status.state == RequestStatus.DONE
    fut = g.status_client.call_async(GetRequestStatus.Request(request_id="never-seen"))
    wait_for(g.node, fut.done, 10)
    assert not fut.result().found


def test_cancel_before_the_generator_accepted(graph):
    g = graph
    handle, _ = g.send_goal(PromptRequest(request_id="c0", text="a person jumps", num_candidates=1))
    assert handle.accepted
    wait_for(g.node, lambda: [p for p in g.prompts if p.request_id == "c0"], 10)
    cancel = handle.cancel_goal_async()
    wait_for(g.node, cancel.done, 10)
    res = g.result(handle)
    assert res.result.state == RequestStatus.CANCELLED
    # The generator's late acceptance and outcomes are ignored.
    g.request("c0", 1)
    g.publish_candidate("c0", 0, "direction", n=1, r=1)
    g.settle(1.0)
    assert g.selection("c0") is None and len(g.terminal("c0")) == 1


def test_cancel_while_collecting(graph):
    g = graph
    handle, _ = g.send_goal(PromptRequest(request_id="c1", text="a person kicks", num_candidates=2))
    wait_for(g.node, lambda: [p for p in g.prompts if p.request_id == "c1"], 10)
    g.request("c1", 2, execute=True)
    g.publish_candidate("c1", 0, "direction", n=2, r=1)
    g.settle(0.3)
    cancel = handle.cancel_goal_async()
    wait_for(g.node, cancel.done, 10)
    res = g.result(handle)
    assert res.result.state == RequestStatus.CANCELLED
    g.publish_candidate("c1", 1, "direction", n=2, r=1)
    g.settle(0.5)
    assert g.selection("c1") is None and not [c for c in g.clips if c.request_id == "c1"]


def test_cancel_while_queued(graph):
    g = graph
    g.set_bridge(BridgeState.STREAMING, "someone_else")
    handle, _ = g.send_goal(PromptRequest(request_id="c2", text="a person sits", num_candidates=1,
                                          execute=True))
    wait_for(g.node, lambda: [p for p in g.prompts if p.request_id == "c2"], 10)
    g.request("c2", 1, execute=True)
    g.publish_candidate("c2", 0, "direction", n=1, r=1)
    wait_for(g.node, lambda: g.selection("c2"), 10)
    cancel = handle.cancel_goal_async()
    wait_for(g.node, cancel.done, 10)
    res = g.result(handle)
    assert res.result.state == RequestStatus.CANCELLED and res.result.selection.has_choice
    g.set_bridge(BridgeState.ARMED)
    g.settle(0.5)
    assert not [c for c in g.clips if c.request_id == "c2"]


def test_cancel_while_executing_goes_through_the_bridge(graph):
    g = graph
    g.set_bridge(BridgeState.ARMED)
    handle, _ = g.send_goal(PromptRequest(request_id="c3", text="a person spins", num_candidates=1,
                                          execute=True))
    wait_for(g.node, lambda: [p for p in g.prompts if p.request_id == "c3"], 10)
    g.request("c3", 1, execute=True)
    g.publish_candidate("c3", 0, "direction", n=1, r=1)
    wait_for(g.node, lambda: [c for c in g.clips if c.request_id == "c3"], 10)
    g.set_bridge(BridgeState.STREAMING, "c3")
    g.execution("c3", RequestStatus.EXECUTING)
    wait_for(g.node, lambda: any(s.state == RequestStatus.EXECUTING for s in g.mine("c3")), 10)
    g.cancel_ok = False  # the first answer refuses: the selector asks again
    cancel = handle.cancel_goal_async()
    wait_for(g.node, lambda: "c3" in g.cancel_calls, 10)
    g.cancel_ok = True
    wait_for(g.node, lambda: g.cancel_calls.count("c3") >= 2, 10)
    g.settle(0.3)
    assert not g.terminal("c3")  # not before the bridge reports it blended back
    g.execution("c3", RequestStatus.CANCELLED, "blended back")
    g.set_bridge(BridgeState.ARMED)
    wait_for(g.node, cancel.done, 10)
    res = g.result(handle)
    assert res.result.state == RequestStatus.CANCELLED
    assert g.wait_terminal("c3").node == "selector"


def test_a_live_id_is_refused(graph):
    g = graph
    g.request("live", 2, text="first")
    g.publish_candidate("live", 0, "direction", n=2, r=1)
    g.request("live", 1, text="second")  # on /s3/requests: ignored, said so
    wait_for(g.node, lambda: any(s.state == RequestStatus.CANDIDATE_FAILED
                                 and s.candidate_index == -1 for s in g.mine("live")), 10)
    handle, _ = g.send_goal(PromptRequest(request_id="live", text="third"))
    assert not handle.accepted
    g.publish_candidate("live", 1, "direction", n=2, r=1)
    end = g.wait_terminal("live")
    assert end.state == RequestStatus.DONE
    s = g.wait_selection("live")
    assert s.prompt == "first" and s.num_expected == 2


def test_bad_messages_are_refused_alone_and_the_node_serves_on(graph):
    g = graph
    g.set_bridge(BridgeState.ARMED)
    g.request("bad", 1, execute=True)
    g.publish_candidate("bad", 0, "direction", n=1, gate=1, e=0.2)
    # A malformed outcome (trajectory of the wrong size) counts as a failed rollout.
    ref = g.publish_candidate("bad", 0, "position", n=1, outcome=False)
    o = Outcome(request_id="bad", candidate_index=0, retargeter="position", gate=0,
                tracking_error=0.01, reference_hash=reference_hash(reference_from_message(ref)),
                num_candidates=1, num_retargeters=2)
    msg = outcome_to_message(o)
    msg.num_frames = 3
    msg.achieved_joint_positions = [0.0] * 10
    g.outcome_pub.publish(msg)
    wait_for(g.node, lambda: g.selection("bad"), 10)
    s = g.wait_selection("bad")
    assert (s.chosen_index, s.chosen_retargeter) == (0, "direction")
    bad = [x for x in s.outcomes if x.retargeter == "position"][0]
    assert "malformed outcome" in bad.error and "achieved_joint_positions" in bad.error
    play(g, "bad")
    assert g.wait_terminal("bad").state == RequestStatus.DONE


def test_a_chosen_reference_that_never_arrived_is_not_streamed(graph):
    g = graph
    g.set_bridge(BridgeState.ARMED)
    g.request("noref", 1, execute=True)
    ref = g.publish_candidate("noref", 0, "direction", n=1, r=1, reference=False)
    broken = RobotReferenceMsg()
    broken.request_id, broken.retargeter, broken.num_retargeters = "noref", "direction", 1
    g.ref_pub.publish(broken)  # a malformed reference is not cached
    end = g.wait_terminal("noref")
    assert end.state == RequestStatus.FAILED and "never arrived" in end.message
    assert not [c for c in g.clips if c.request_id == "noref"] and ref is not None


def test_traffic_before_its_request_is_kept(graph):
    g = graph
    g.publish_candidate("early", 0, "direction", n=1, r=1)
    g.settle(0.3)
    g.request("early", 1)
    end = g.wait_terminal("early", timeout=DEADLINE - 0.5)
    assert end.state == RequestStatus.DONE and g.wait_selection("early").num_missing == 0


# --- the operator's forced choice (option choose) --------------------------------------------

def request_choosing(g, rid, choose, n=1):
    from s3_msgs.msg import Option
    g.request_pub.publish(PromptRequest(request_id=rid, text="a person waves", num_candidates=n,
                                        execute=True, options=[Option(key="choose", value=choose)]))


def test_a_forced_choice_executes_that_candidate_not_the_criterions(graph):
    g = graph
    g.set_bridge(BridgeState.ARMED)
    request_choosing(g, "force", "0:direction")
    g.publish_candidate("force", 0, "direction", n=1, gate=1, e=0.3)  # CAUTION: not the best
    g.publish_candidate("force", 0, "position", n=1, gate=0, e=0.1)
    wait_for(g.node, lambda: [c for c in g.clips if c.request_id == "force"], 10)
    clip = [c for c in g.clips if c.request_id == "force"][0]
    assert (clip.candidate_index, clip.retargeter) == (0, "direction")
    s = g.wait_selection("force")
    assert s.has_choice and (s.chosen_index, s.chosen_retargeter) == (0, "direction")
    assert "operator's choice 0:direction" in s.reason
    assert "chose candidate 0 / position" in s.reason
    play(g, "force")
    assert g.wait_terminal("force").state == RequestStatus.DONE
    from s3.session_log import read_session
    logged = [c for c in read_session(g.tmp) if c.request_id == "force"][0]
    assert logged.executed and logged.outcome.key == (0, "direction")
    assert logged.selection_summary["operator_choice"] is True


@pytest.mark.parametrize("rid, choose, words", [
    ("force_rej", "0:direction", ["REJECT under the criterion 'paper'", "pelvis below 0.25 m"]),
    ("force_unknown", "4:position", ["no such outcome in this request", "candidates 0"]),
])
def test_a_forced_reject_or_unknown_choice_fails_and_the_robot_gets_nothing(graph, rid, choose,
                                                                            words):
    g = graph
    g.set_bridge(BridgeState.ARMED)
    request_choosing(g, rid, choose)
    g.publish_candidate(rid, 0, "direction", n=1, gate=2, e=0.3)
    g.publish_candidate(rid, 0, "position", n=1, gate=0, e=0.1)
    end = g.wait_terminal(rid)
    assert end.state == RequestStatus.FAILED and end.node == "selector"
    for w in words + ["nothing executed"]:
        assert w in end.message
    assert not g.wait_selection(rid).has_choice
    g.settle(0.5)
    assert not [c for c in g.clips if c.request_id == rid]


def test_a_malformed_choice_fails_at_once(graph):
    g = graph
    g.set_bridge(BridgeState.ARMED)
    request_choosing(g, "force_bad", "five:position")
    end = g.wait_terminal("force_bad", timeout=DEADLINE - 0.5)
    assert end.state == RequestStatus.FAILED and "malformed choose option" in end.message
    g.publish_candidate("force_bad", 0, "position", n=1, r=1)  # late traffic is ignored
    g.settle(0.5)
    assert not [c for c in g.clips if c.request_id == "force_bad"]
    assert g.selection("force_bad") is None
