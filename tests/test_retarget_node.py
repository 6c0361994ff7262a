"""The retargeter node: one reference per candidate; bad candidates fail alone."""

import itertools
import time

import numpy as np
import pytest

from s3 import g1_spec
from s3.launcher import NodeSpec

rclpy = pytest.importorskip("rclpy")
from ros_graph import QOS, running, set_parameters, wait_for  # noqa: E402
from s3_msgs.msg import MotionCandidate, PromptRequest, RequestStatus, RobotReference  # noqa: E402


@pytest.fixture(scope="module")
def graph():
    specs = [
        NodeSpec(name="generator", command=["generator"], package="s3_generator", ready_timeout=60),
        NodeSpec(name="retargeter", command=["retargeter"], package="s3_retarget",
                 parameters={"retargeters": ["direction", "position"]}, ready_timeout=60),
    ]
    with running(specs, "retarget_client") as (node, out):
        statuses, refs = [], []
        node.create_subscription(RequestStatus, "/s3/status", statuses.append, QOS)
        node.create_subscription(RobotReference, "/s3/references", refs.append, QOS)
        prompt = node.create_publisher(PromptRequest, "/s3/prompt", QOS)
        cand = node.create_publisher(MotionCandidate, "/s3/candidates", QOS)
        wait_for(node, lambda: prompt.get_subscription_count() > 0 and cand.get_subscription_count() > 0
                 and node.count_publishers("/s3/references") > 0, timeout=30)
        warm_up(node, prompt, refs)
        yield node, prompt, cand, statuses, refs, out


def warm_up(node, prompt, refs, timeout: float = 90.0) -> None:
    """Send one-candidate prompts until one comes back as a reference: every link of
    generator -> retargeter -> this client is then matched. Our own matches say nothing of
    the generator's publisher and the retargeter's subscription, and a message sent before
    they match is lost (on a loaded host discovery takes seconds: a test once waited 120 s for
    references of a prompt sent too early)."""
    deadline = time.monotonic() + timeout
    for k in itertools.count():
        rid = f"warm-up-{k}"
        prompt.publish(PromptRequest(request_id=rid, text="a person waves", num_candidates=1))
        resend = time.monotonic() + 5.0
        while time.monotonic() < resend:
            if any(r.request_id.startswith("warm-up-") for r in refs):
                return
            rclpy.spin_once(node, timeout_sec=0.05)
        assert time.monotonic() < deadline, f"no reference for any warm-up prompt in {timeout} s"


def test_each_candidate_gets_a_reference_per_retargeter(graph):
    node, prompt, _, statuses, refs, out = graph
    prompt.publish(PromptRequest(request_id="rt1", text="a person waves", num_candidates=2, seed=4))
    wait_for(node, lambda: len([r for r in refs if r.request_id == "rt1"]) == 4)
    mine = sorted((r.candidate_index, r.retargeter) for r in refs if r.request_id == "rt1")
    assert mine == [(0, "direction"), (0, "position"), (1, "direction"), (1, "position")]
    for r in refs:
        q = np.asarray(r.joint_positions).reshape(r.num_frames, 29)
        assert r.fps == 50.0 and list(r.joint_names) == list(g1_spec.JOINT_NAMES)
        assert np.all(q >= g1_spec.JOINT_LOWER - 1e-5) and np.all(q <= g1_spec.JOINT_UPPER + 1e-5)
        quat = np.asarray(r.base_orientation).reshape(r.num_frames, 4)
        np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-4)


def candidate(rid, joints, index=0, num_joints=22):
    msg = MotionCandidate(request_id=rid, candidate_index=index, num_candidates=5, fps=20.0,
                          num_frames=joints.shape[0], num_joints=num_joints, generator="test")
    msg.joint_positions = joints.astype(np.float32).ravel()
    return msg


def test_bad_candidates_fail_alone(graph):
    from s3.generation import make_backend
    node, _, cand, statuses, refs, _ = graph
    good = make_backend("procedural").generate("a person squats", 0).joints
    nan = good.copy()
    nan[5, 3, 1] = np.nan
    bad = {
        0: candidate("rt2", nan, 0),
        1: candidate("rt2", good[:, :21], 1, num_joints=21),
        2: candidate("rt2", good[:1], 2),
        3: candidate("rt2", good * 10.0, 3),
    }
    for msg in bad.values():
        cand.publish(msg)
    cand.publish(candidate("rt2", good, 4))
    wait_for(node, lambda: any(r.request_id == "rt2" and r.candidate_index == 4 for r in refs))
    reasons = {}
    for s in statuses:
        if s.request_id == "rt2" and s.state == RequestStatus.CANDIDATE_FAILED:
            reasons.setdefault(s.candidate_index, s.message)
    assert "NaN" in reasons[0]
    assert "22" in reasons[1]
    assert "at least 2 frames" in reasons[2]
    assert "human size" in reasons[3]
    assert not any(r.request_id == "rt2" and r.candidate_index < 4 for r in refs)


def failures(statuses, rid):
    """candidate index -> CANDIDATE_FAILED messages of request ``rid``."""
    out = {}
    for s in statuses:
        if s.request_id == rid and s.state == RequestStatus.CANDIDATE_FAILED:
            out.setdefault(s.candidate_index, []).append(s.message)
    return out


def test_candidates_out_of_bounds_fail_once_per_retargeter_and_the_node_serves_on(graph):
    from s3.generation import make_backend
    node, _, cand, statuses, refs, _ = graph
    good = make_backend("procedural").generate("a person squats", 0).joints
    slow = candidate("rt3", good, 0)
    slow.fps = 0.001
    zero = candidate("rt3", good, 1)
    zero.fps = 0.0
    long = candidate("rt3", good[np.arange(2000) % good.shape[0]], 2)  # 100 s at 20 fps
    up = candidate("rt3", good + np.array([0.0, 0.0, 1e6]), 3)
    for msg in (slow, zero, long, up):
        cand.publish(msg)
    cand.publish(candidate("rt3", good, 4))
    wait_for(node, lambda: any(r.request_id == "rt3" and r.candidate_index == 4 for r in refs)
             and len(failures(statuses, "rt3")) == 4)
    reasons = failures(statuses, "rt3")
    assert all(len(m) == 2 for m in reasons.values()), reasons  # direction and position
    assert "fps is 0.001; it must be 20" in reasons[0][0]
    assert "fps is 0; it must be 20" in reasons[1][0]
    assert "lasts 100.0 s" in reasons[2][0] and "at most 60 s" in reasons[2][0]
    assert "not grounded" in reasons[3][0]
    assert not any(r.request_id == "rt3" and r.candidate_index < 4 for r in refs)


def test_parameters_apply_live_or_are_refused(graph):
    from s3.generation import make_backend
    node, _, cand, statuses, refs, _ = graph
    (ok,) = set_parameters(node, "retargeter", max_duration_s=2.0)
    assert ok.successful
    good = make_backend("procedural").generate("a person squats", 0).joints
    assert good.shape[0] > 41  # longer than 2 s
    cand.publish(candidate("rt4", good, 0))
    wait_for(node, lambda: 0 in failures(statuses, "rt4"))
    assert "at most 2 s" in failures(statuses, "rt4")[0][0]
    for values, reason in [({"retargeters": ["direction"]}, "cannot change while"),
                           ({"mjcf": "/x.xml"}, "loaded once"),
                           ({"max_duration_s": 600.0}, "outside (0, 60]")]:
        (refused,) = set_parameters(node, "retargeter", **values)
        assert not refused.successful and reason in refused.reason, refused.reason
    (ok,) = set_parameters(node, "retargeter", max_duration_s=60.0)
    assert ok.successful
    cand.publish(candidate("rt4", good, 1))
    wait_for(node, lambda: len([r for r in refs if r.request_id == "rt4"]) == 2)


def test_degenerate_skeletons_fail_by_name_and_the_next_candidate_is_retargeted(graph):
    from s3 import humanml3d as hm
    from s3.generation import make_backend
    node, _, cand, statuses, refs, _ = graph
    good = make_backend("procedural").generate("a person squats", 0).joints
    spine1 = hm.JOINT_NAMES.index("spine1")
    on_pelvis = good.copy()
    on_pelvis[:, spine1] = on_pelvis[:, hm.PELVIS]  # the pelvis frame has no up axis
    hips = good.copy()
    hips[:, hm.L_HIP] = hips[:, hm.R_HIP]
    cand.publish(candidate("rt5", on_pelvis, 0))
    cand.publish(candidate("rt5", hips, 1))
    cand.publish(candidate("rt5", good, 2))
    wait_for(node, lambda: len([r for r in refs if r.request_id == "rt5"]) == 2
             and len(failures(statuses, "rt5")) == 2)
    reasons = failures(statuses, "rt5")
    for index, problem in ((0, "bone pelvis -> spine1 is 0.0 mm long"),
                           (1, "pelvis frame has no left axis")):
        assert sorted(m.split(":")[0] for m in reasons[index]) == ["direction", "position"]
        assert all("degenerate skeleton" in m and problem in m for m in reasons[index]), reasons
    assert sorted(r.retargeter for r in refs if r.request_id == "rt5") == ["direction", "position"]
    assert all(r.candidate_index == 2 for r in refs if r.request_id == "rt5")
