"""The verifier node: one outcome per goal of its action /s3/verifiers/<id>/verify; bad
references and a missing policy fail alone, and the node keeps serving."""

import numpy as np
import pytest

from s3.g1_model import load_g1
from s3.launcher import NodeSpec

rclpy = pytest.importorskip("rclpy")
from rclpy.action import ActionClient  # noqa: E402
from ros_graph import running, set_parameters, wait_for  # noqa: E402
from s3_msgs.action import VerifyReference  # noqa: E402
from s3_msgs.msg import MotionCandidate, RolloutOutcome  # noqa: E402

from s3.generation import make_backend  # noqa: E402
from s3.retarget.direction_matching import DirectionMatchingRetargeter  # noqa: E402
from s3_ros.convert import reference_to_message  # noqa: E402


@pytest.fixture(scope="module")
def reference_msg():
    g1 = load_g1()
    ref = DirectionMatchingRetargeter(g1).retarget(make_backend("procedural").generate("a person waves", 0))
    return lambda rid, i: reference_to_message(ref, MotionCandidate(request_id=rid, candidate_index=i,
                                                          num_candidates=4, generator="procedural"))


@pytest.fixture(scope="module")
def graph():
    specs = [
        NodeSpec(name="verifier_pd", command=["verifier"], package="s3_verifier",
                 parameters={"policy": "pd", "batch_window": 0.3}, ready_timeout=60),
        NodeSpec(name="verifier_sonic", command=["verifier"], package="s3_verifier",
                 parameters={"policy": "sonic", "sonic_model_dir": "/no/such/sonic"}, ready_timeout=60),
    ]
    with running(specs, "verifier_client") as (node, out):
        clients = {name: ActionClient(node, VerifyReference, f"/s3/verifiers/{name}/verify")
                   for name in ("verifier_pd", "verifier_sonic")}
        wait_for(node, lambda: all(c.server_is_ready() for c in clients.values()), timeout=30)
        yield node, clients, out


def verify(node, client, refs, trajectory=False) -> list[RolloutOutcome]:
    """Send ``refs`` as goals together (one batch) and return their outcomes in order."""
    goals = [client.send_goal_async(VerifyReference.Goal(reference=r, publish_trajectory=trajectory,
                                                         batch_size=len(refs))) for r in refs]
    wait_for(node, lambda: all(g.done() for g in goals), timeout=30)
    results = [g.result().get_result_async() for g in goals]
    wait_for(node, lambda: all(r.done() for r in results))
    return [r.result().result.outcome for r in results]


def test_outcome_per_goal_and_the_policy_is_named(graph, reference_msg):
    node, clients, out = graph
    mine = verify(node, clients["verifier_pd"], [reference_msg("v1", 0), reference_msg("v1", 1)],
                  trajectory=True)
    assert [o.candidate_index for o in mine] == [0, 1]
    for o in mine:
        assert o.error == "" and o.verifier_id == "verifier_pd" and o.policy == "pd"
        assert not o.policy_is_deployment
        assert o.gate in (0, 1, 2) and o.num_frames > 0
        assert len(o.achieved_joint_positions) == o.num_frames * 29
        assert o.compute_time > 0
    # The lockstep batch of two equals one at a time, bit for bit.
    alone = verify(node, clients["verifier_pd"], [reference_msg("v1", 0)])[0]
    assert alone.tracking_error == mine[0].tracking_error
    assert alone.max_tilt == mine[0].max_tilt and alone.time_of_fall == mine[0].time_of_fall
    assert not alone.achieved_joint_positions.tolist()  # trajectory only when asked for
    assert "NOT THE DEPLOYMENT POLICY" in out.getvalue()


def test_bad_references_and_missing_policy_fail_alone(graph, reference_msg):
    node, clients, _ = graph
    nan = reference_msg("v2", 0)
    q = np.asarray(nan.joint_positions).copy()
    q[10] = np.nan
    nan.joint_positions = q.astype(np.float32)
    short = reference_msg("v2", 1)
    short.joint_names = list(short.joint_names)[:28]
    outcomes = verify(node, clients["verifier_pd"], [nan, short, reference_msg("v2", 2)])
    assert "NaN" in outcomes[0].error
    assert "29 G1 joints" in outcomes[1].error
    assert outcomes[2].error == "" and outcomes[2].policy == "pd"
    # The verifier without its SONIC files serves too, failing each reference with the fix.
    sonic = verify(node, clients["verifier_sonic"], [reference_msg("v2", 2)])[0]
    assert "model_encoder.onnx" in sonic.error and sonic.gate == RolloutOutcome.GATE_REJECT
    assert sonic.verifier_id == "verifier_sonic"


def test_references_out_of_bounds_are_refused_before_any_rollout(graph, reference_msg):
    node, clients, _ = graph
    slow = reference_msg("v3", 0)
    slow.fps = 0.001
    up = reference_msg("v3", 1)
    base = np.asarray(up.base_position).reshape(-1, 3).copy()
    base[:, 2] += 1e6
    up.base_position = base.astype(np.float32).ravel()
    long = reference_msg("v3", 2)
    long.num_frames = 2_500_000  # the fields alone refuse it: no array is built
    outcomes = verify(node, clients["verifier_pd"], [slow, up, long, reference_msg("v3", 3)])
    assert "fps is 0.001; it must be 50" in outcomes[0].error
    assert "not grounded" in outcomes[1].error
    assert "at most 60 s" in outcomes[2].error
    assert outcomes[3].error == ""


def test_parameters_apply_live_or_are_refused(graph, reference_msg):
    node, clients, _ = graph
    (ok,) = set_parameters(node, "verifier_pd", max_duration_s=1.0)
    assert ok.successful
    assert "at most 1 s" in verify(node, clients["verifier_pd"], [reference_msg("v4", 0)])[0].error
    for values, reason in [({"policy": "wbc"}, "cannot change while"),
                           ({"max_batch": 0}, "at least 1"),
                           ({"max_duration_s": 100.0}, "outside (0, 60]")]:
        (refused,) = set_parameters(node, "verifier_pd", **values)
        assert not refused.successful and reason in refused.reason, refused.reason
    assert all(r.successful for r in set_parameters(node, "verifier_pd", max_duration_s=60.0,
                                                     publish_trajectory=True))
    o = verify(node, clients["verifier_pd"], [reference_msg("v4", 1)])[0]
    assert o.error == "" and len(o.achieved_joint_positions) == o.num_frames * 29
