"""Rollouts: the executed timeline with stance blends, determinism, lockstep batching, and a
policy whose reference clock lags simulated until its clock has reached the end (bounded)."""

import sys
from pathlib import Path

import numpy as np
import pytest

from s3 import g1_spec
from s3.g1_model import load_g1
from s3.stance_blend import MAX_CLOCK_LAG_SECONDS, held_to, with_stance_blends

from s3.generation import make_backend
from s3.retarget.direction_matching import DirectionMatchingRetargeter
from s3.policies.base import PolicyError
from s3.policies.pd import PDPolicy
from s3.policies.registry import make_policy
from s3.rollout import rollout_batch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "helpers"))
from pausing_policy import PausingPolicy  # noqa: E402


@pytest.fixture(scope="module")
def g1():
    return load_g1()


@pytest.fixture(scope="module")
def refs(g1):
    r = DirectionMatchingRetargeter(g1)
    gen = make_backend("procedural")
    return [r.retarget(gen.generate(p, 0)) for p in ("a person waves", "a person squats")]


def test_timeline_blends_in_and_out_of_the_stance(g1, refs):
    ref = refs[0]
    tl = with_stance_blends(ref, g1)
    full = tl.reference
    assert full.num_frames == ref.num_frames + 151 + 101
    assert list(np.unique(tl.phase)) == [0, 1, 2] and tl.clip_frames().sum() == ref.num_frames
    np.testing.assert_allclose(full.joint_pos[0], g1_spec.DEFAULT_STANCE)
    np.testing.assert_allclose(full.joint_pos[-1], g1_spec.DEFAULT_STANCE)
    np.testing.assert_allclose(full.joint_pos[tl.phase == 1], ref.joint_pos)
    assert abs(full.base_pos[0, 2] - g1.nominal_pelvis_height) < 1e-9
    steps = np.abs(np.diff(full.joint_pos, axis=0)).max()
    assert steps < 0.2  # the cosine blends add no jumps
    assert np.abs(full.joint_vel[0]).max() < 0.05  # starts at rest


def test_same_reference_gives_bit_identical_rollouts(g1, refs):
    a = rollout_batch(g1, PDPolicy(), refs[:1])[0]
    b = rollout_batch(g1, PDPolicy(), refs[:1])[0]
    assert np.array_equal(a.achieved_q, b.achieved_q)
    assert np.array_equal(a.achieved_base_pos, b.achieved_base_pos)
    assert a.verdict == b.verdict


def test_lockstep_batch_equals_one_at_a_time(g1, refs):
    batch = rollout_batch(g1, PDPolicy(), refs)
    for ref, together in zip(refs, batch):
        alone = rollout_batch(g1, PDPolicy(), [ref])[0]
        assert np.array_equal(alone.achieved_q, together.achieved_q)


def test_pd_alone_falls_and_says_where(g1, refs):
    # The naive baseline: PD to the reference with no balance tips over during the blend-in.
    result = rollout_batch(g1, PDPolicy(), refs[:1])[0]
    v = result.verdict
    assert result.policy == "pd"
    assert v.fallen and v.gate == 2 and v.failed_part == "blend_in" and v.time_of_fall > 0.5
    assert result.achieved_q.shape[0] < result.timeline.reference.num_frames


@pytest.mark.parametrize("name, message", [
    ("sonic", "model_encoder.onnx"),
    ("nope", "unknown policy"),
])
def test_unavailable_policies_say_why(name, message):
    with pytest.raises(PolicyError, match=message):
        make_policy(name)


def test_every_policy_is_named_in_its_results(g1, refs):
    policy = make_policy("wbc", g1=g1)
    assert rollout_batch(g1, policy, refs[:1])[0].policy == "wbc"


def test_a_policy_without_a_private_clock_ends_at_the_timeline_end(g1, refs):
    result = rollout_batch(g1, PDPolicy(), refs[:1], stop_after_fall=False)[0]
    n = with_stance_blends(refs[0], g1).reference.num_frames
    assert result.achieved_q.shape[0] == result.timeline.reference.num_frames == n
    assert result.reference_lag == 0.0 and not result.lag_bound_hit


def test_a_lagging_clock_is_simulated_to_the_end_and_judged_on_the_timeline(g1, refs):
    policy = PausingPolicy(30)
    result = rollout_batch(g1, policy, refs[:1], stop_after_fall=False)[0]
    tl = with_stance_blends(refs[0], g1)
    n = tl.reference.num_frames
    assert result.achieved_q.shape[0] == n + 30
    assert result.reference_lag == pytest.approx(30 / 50.0) and not result.lag_bound_hit
    # Every timeline frame was tracked, the last one at the last tick.
    assert policy.tracked[0][-1] == n - 1 and sorted(set(policy.tracked[0])) == list(range(n))
    assert policy.given[0] == list(range(n + 30))
    # Judged against the timeline held on its final stance, phase blend-out.
    judged = result.timeline
    assert judged.reference.num_frames == n + 30 and (judged.phase[n:] == 2).all()
    np.testing.assert_array_equal(judged.reference.joint_pos,
                                  held_to(tl, n + 30).reference.joint_pos)


def test_a_clock_that_never_catches_up_stops_at_the_bound_and_says_so(g1, refs):
    policy = PausingPolicy(10 ** 6, at=200)   # paused from frame 200 on, for good
    result = rollout_batch(g1, policy, refs[:1], stop_after_fall=False)[0]
    n = with_stance_blends(refs[0], g1).reference.num_frames
    extra = int(round(MAX_CLOCK_LAG_SECONDS * 50))
    assert result.achieved_q.shape[0] == n + extra
    assert result.lag_bound_hit and policy.tracked[0][-1] == 200
    assert result.reference_lag == pytest.approx((n + extra - 200) / 50.0)


def test_lagging_clocks_in_lockstep_equal_one_at_a_time(g1, refs):
    pauses = [40, 5]
    batch = rollout_batch(g1, PausingPolicy(pauses), refs, stop_after_fall=False)
    for ref, pause, together in zip(refs, pauses, batch):
        alone = rollout_batch(g1, PausingPolicy(pause), [ref], stop_after_fall=False)[0]
        assert np.array_equal(alone.achieved_q, together.achieved_q)
        assert alone.reference_lag == together.reference_lag == pause / 50.0
