"""The verifier pool: the dispatcher spreads references over the verifiers it finds in the
graph, in order of arrival; a verifier that joins takes work, one that dies has its work
redone, and every reference gets exactly one outcome."""

import signal
import time

import numpy as np
import pytest

from s3.g1_model import load_g1
from s3.launcher import Launcher, NodeSpec
from s3_verifier.dispatch import DispatchQueue

# --- the dispatch rule, without ROS -------------------------------------------------------


def queue_of(*requests, max_batch=8, gather_window=0.3):
    q = DispatchQueue(max_batch=max_batch, gather_window=gather_window)
    for rid, n in requests:
        for i in range(n):
            assert q.add((rid, i, "direction"), None, n, now=0.0) == ""
    return q


def test_free_verifiers_share_the_oldest_request_equally():
    q = queue_of(("a", 8))
    plans = q.plan(["v1", "v2"], alive=2, now=0.0)
    assert [(v, [w.key[1] for w in ws]) for v, ws in plans] == [("v1", [0, 1, 2, 3]),
                                                               ("v2", [4, 5, 6, 7])]
    q = queue_of(("a", 8))
    assert [len(ws) for _, ws in q.plan(["v1", "v2", "v3"], alive=3, now=0.0)] == [3, 3, 2]
    q = queue_of(("a", 20), max_batch=4)
    assert [len(ws) for _, ws in q.plan(["v1", "v2"], alive=2, now=0.0)] == [4, 4]
    # One free of two alive takes its share only; the rest waits for the busy one.
    q = queue_of(("a", 8))
    assert [len(ws) for _, ws in q.plan(["v1"], alive=2, now=0.0)] == [4]


def test_a_later_request_never_overtakes_an_earlier_one():
    q = queue_of(("a", 2), ("b", 8))
    plans = q.plan(["v1", "v2", "v3"], alive=3, now=0.0)
    assert [({w.key[0] for w in ws}, len(ws)) for _, ws in plans] == [({"a"}, 1), ({"a"}, 1),
                                                                      ({"b"}, 3)]
    # Requeued work of the earlier request goes out first again, at its place.
    q = queue_of(("a", 4), ("b", 4))
    (_, first), = q.plan(["v1"], alive=1, now=0.0)
    (_, second), = q.plan(["v2"], alive=1, now=0.0)
    assert {w.key[0] for w in second} == {"b"}
    for w in reversed(first):
        q.requeue(w)
    (_, again), = q.plan(["v3"], alive=1, now=0.0)
    assert [w.key for w in again] == [w.key for w in first]
    # A request still arriving is gathered for gather_window, and so is every later one.
    q = DispatchQueue(gather_window=0.3)
    q.add(("c", 0, "direction"), None, 4, now=0.0)
    q.add(("d", 0, "direction"), None, 1, now=0.0)
    assert q.plan(["v1", "v2"], alive=2, now=0.1) == []
    assert [ws[0].key[0] for _, ws in q.plan(["v1", "v2"], alive=2, now=0.35)] == ["c", "d"]


def test_each_reference_is_published_once():
    q = queue_of(("a", 2))
    (_, works), = q.plan(["v1"], alive=1, now=0.0)
    for w in works:
        q.requeue(w)  # v1 went silent
    assert q.complete(("a", 0, "direction"))  # ... but its late result still comes first
    assert not q.complete(("a", 0, "direction"))  # the redone one is dropped
    (_, redo), = q.plan(["v2"], alive=1, now=0.0)
    assert [w.key[1] for w in redo] == [1]
    assert q.complete(("a", 1, "direction")) and not q.requests  # request finished
    assert not q.complete(("a", 1, "direction"))
    assert "duplicate" in q.add(("a", 1, "direction"), None, 2, now=1.0)
    assert not q.complete(("x", 0, "direction"))  # never seen


def test_references_fail_after_waiting_too_long_without_verifiers():
    q = queue_of(("a", 2))
    assert q.waited_too_long(now=5.0, no_verifier_since=3.0, timeout=4.0) == []
    assert len(q.waited_too_long(now=7.0, no_verifier_since=3.0, timeout=4.0)) == 2
    assert q.pending_count() == 0


# --- the pool in a graph: real verifier nodes (pd policy) and the dispatcher ---------------

rclpy = pytest.importorskip("rclpy")
from ros_graph import QOS, wait_for  # noqa: E402
from s3_msgs.action import VerifyReference  # noqa: E402
from s3_msgs.msg import MotionCandidate, RequestStatus, RolloutOutcome  # noqa: E402
from s3_msgs.msg import RobotReference as RobotReferenceMsg  # noqa: E402

from s3.policies.pd import PDPolicy  # noqa: E402
from s3.generation import make_backend  # noqa: E402
from s3.retarget.direction_matching import DirectionMatchingRetargeter  # noqa: E402
from s3_ros.convert import reference_from_message, reference_to_message  # noqa: E402
from s3.rollout import rollout_batch  # noqa: E402

DISPATCHER = {"max_batch": 4, "heartbeat_timeout": 3.0, "suspect_retry": 120.0,
              "waiting_status_after": 0.5, "no_verifier_timeout": 3.0}


def verifier_spec(name: str, policy: str = "pd") -> NodeSpec:
    return NodeSpec(name=name, command=["verifier"], package="s3_verifier",
                    parameters={"policy": policy}, ready_timeout=90)


@pytest.fixture(scope="module")
def clips():
    g1 = load_g1()
    retarget = DirectionMatchingRetargeter(g1).retarget
    backend = make_backend("procedural")
    refs = [retarget(backend.generate(text, 0)) for text in ("a person waves", "a person walks forward")]
    return g1, refs


class Pool:
    def __init__(self, node, out, launcher, clips):
        self.node, self.out, self.launcher = node, out, launcher
        self.g1, self.refs = clips
        self.outcomes, self.statuses = [], []
        node.create_subscription(RolloutOutcome, "/s3/outcomes", self.outcomes.append, QOS)
        node.create_subscription(RequestStatus, "/s3/status", self.statuses.append, QOS)
        self.pub = node.create_publisher(RobotReferenceMsg, "/s3/references", QOS)
        wait_for(node, lambda: self.pub.get_subscription_count() >= 1, timeout=30)
        self.extra: list[Launcher] = []

    def reference(self, rid: str, i: int, n: int) -> RobotReferenceMsg:
        cand = MotionCandidate(request_id=rid, candidate_index=i, num_candidates=n,
                               generator="procedural")
        return reference_to_message(self.refs[i % 2], cand, num_retargeters=1)

    def send(self, rid: str, indices, n: int) -> None:
        for i in indices:
            self.pub.publish(self.reference(rid, i, n))

    def of(self, rid: str) -> list:
        return [o for o in self.outcomes if o.request_id == rid]

    def wait_outcomes(self, rid: str, n: int, timeout: float = 120.0) -> list:
        wait_for(self.node, lambda: len(self.of(rid)) >= n, timeout=timeout)
        end = time.monotonic() + 1.0  # a duplicate would come now
        wait_for(self.node, lambda: time.monotonic() > end)
        return self.of(rid)

    def start(self, spec: NodeSpec) -> Launcher:
        launcher = Launcher([spec], out=self.out)
        assert launcher.start() is None, self.out.getvalue()[-3000:]
        self.extra.append(launcher)
        wait_for(self.node, lambda: f"verifier {spec.name} joined the pool" in self.out.getvalue(),
                 timeout=30)
        return launcher


@pytest.fixture(scope="module")
def pool(clips):
    import io
    out = io.StringIO()
    launcher = Launcher([NodeSpec(name="dispatcher", command=["dispatcher"], package="s3_verifier",
                                  parameters=DISPATCHER, ready_timeout=60),
                         verifier_spec("verifier_a"), verifier_spec("verifier_b")], out=out)
    assert launcher.start() is None, out.getvalue()
    rclpy.init()
    node = rclpy.create_node("pool_client")
    p = Pool(node, out, launcher, clips)
    try:
        wait_for(node, lambda: all(f"verifier {v} joined the pool" in out.getvalue()
                                   for v in ("verifier_a", "verifier_b")), timeout=30)
        yield p
    finally:
        node.destroy_node()
        rclpy.shutdown()
        for extra in p.extra:
            extra.stop()
        launcher.stop()


def keys(outcomes) -> list:
    return [(o.request_id, o.candidate_index, o.retargeter) for o in outcomes]


def test_eight_references_with_two_verifiers_use_both(pool):
    pool.send("p1", range(8), 8)
    got = pool.wait_outcomes("p1", 8)
    assert sorted(keys(got)) == [("p1", i, "direction") for i in range(8)]  # each exactly once
    assert {o.verifier_id for o in got} == {"verifier_a", "verifier_b"}
    # Lockstep batches of four give what one rollout at a time gives, bit for bit.
    alone = [rollout_batch(pool.g1, PDPolicy(), [reference_from_message(pool.reference("p1", i, 8))])[0]
             for i in range(2)]
    for o in got:
        assert o.error == "" and o.policy == "pd"
        v = alone[o.candidate_index % 2].verdict
        assert o.tracking_error == np.float32(v.tracking_error)
        assert o.max_tilt == np.float32(v.max_tilt)
    done = [s for s in pool.statuses if s.request_id == "p1" and s.node == "dispatcher"]
    assert max(s.progress for s in done) == pytest.approx(1.0)


def test_a_bad_reference_still_gets_its_outcome(pool):
    bad = pool.reference("p2", 0, 2)
    q = np.asarray(bad.joint_positions).copy()
    q[10] = np.nan
    bad.joint_positions = q.astype(np.float32)
    pool.pub.publish(bad)
    pool.send("p2", [1], 2)
    got = {o.candidate_index: o for o in pool.wait_outcomes("p2", 2)}
    assert len(pool.of("p2")) == 2
    assert "NaN" in got[0].error and got[1].error == ""
    assert any(s.state == RequestStatus.CANDIDATE_FAILED and s.request_id == "p2"
               for s in pool.statuses)


def test_requests_are_served_in_order_of_arrival(pool):
    pool.send("early", range(8), 8)
    pool.send("late", range(8), 8)
    pool.wait_outcomes("late", 8)
    order = [(o.request_id, o.verifier_id) for o in pool.outcomes
             if o.request_id in ("early", "late")]
    assert len(order) == 16
    # On every verifier, all its references of the earlier request came before any later one.
    for verifier in {v for _, v in order}:
        mine = [rid for rid, v in order if v == verifier]
        assert mine == sorted(mine, key=lambda rid: rid != "early"), (verifier, mine)
    assert order[-1][0] == "late" and order[0][0] == "early"


def test_a_verifier_started_during_a_request_takes_work(pool):
    pool.send("p3", range(2), 8)  # the request has begun: two of eight references are in
    pool.wait_outcomes("p3", 2)
    pool.start(verifier_spec("verifier_c"))
    pool.send("p3", range(2, 8), 8)
    got = pool.wait_outcomes("p3", 8)
    assert sorted(keys(got)) == [("p3", i, "direction") for i in range(8)]
    assert "verifier_c" in {o.verifier_id for o in got}


def test_killing_a_verifier_mid_request_still_gives_every_outcome_once(pool):
    # The victim runs wbc, slow enough to be killed mid-rollout; it has never been used, so it
    # is served first.
    victim = pool.start(verifier_spec("victim", policy="wbc"))
    rolling = []
    pool.node.create_subscription(VerifyReference.Impl.FeedbackMessage,
                                  "/s3/verifiers/victim/verify/_action/feedback",
                                  lambda m: rolling.append(m.feedback.stage == "rolling out"), QOS)
    pool.send("p4", range(8), 8)
    wait_for(pool.node, lambda: any(rolling), timeout=60)
    victim.process("victim").send_signal(signal.SIGKILL)
    got = pool.wait_outcomes("p4", 8)
    assert sorted(keys(got)) == [("p4", i, "direction") for i in range(8)]  # each exactly once
    assert "victim" not in {o.verifier_id for o in got}
    assert all(o.error == "" for o in got)
    assert any("verifier victim lost" in s.message for s in pool.statuses if s.request_id == "p4")


def test_with_no_verifier_references_wait_then_fail_with_the_reason(pool):
    for launcher in pool.extra:
        launcher.stop()
    pool.extra.clear()
    for name in ("verifier_a", "verifier_b"):
        pool.launcher.process(name).send_signal(signal.SIGINT)
    pool.send("p5", [0], 1)
    got = pool.wait_outcomes("p5", 1, timeout=60)
    assert "no verifier in the graph" in got[0].error
    waiting = [s for s in pool.statuses if s.request_id == "p5" and "waiting for a verifier" in s.message]
    assert waiting and waiting[0].state == RequestStatus.VERIFYING
