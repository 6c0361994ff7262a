"""Stance blends that keep the feet on the floor, as the whole-body controller sees them: both
feet scheduled in stance at frame 0 of a crouched, tilted start (and however deep a later frame
sinks), the robot standing through the blend-in there and on the real captures whose blend-in
it used to drop in (CMU 16_27 walk and turn, 111_10 get-up); the controller's clock lag."""

import sys
from pathlib import Path

import numpy as np
import pytest

from s3.g1_model import load_g1
from s3.policies.wbc import WBCPolicy
from s3.stance_blend import with_stance_blends
from s3.rollout import rollout_batch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "helpers"))
from crouched_start import crouched_and_tilted  # noqa: E402
from reference_suite import standing  # noqa: E402

CMU = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "cmu"
BLEND_IN_DROP = 0.05
"""m, the simulated pelvis stays this close to the reference's during the blend-in (the
controller dropped 0.4-0.6 m within 0.4 s when the blend sank the soles)."""


@pytest.fixture(scope="module")
def g1():
    return load_g1()


def test_both_feet_stand_at_frame_0_of_a_crouched_tilted_start(g1):
    # A linear blend sank these soles 4.5 cm, the controller took that for the ground and
    # scheduled no stance foot at frame 0.
    timeline = with_stance_blends(crouched_and_tilted(g1), g1)
    policy = WBCPolicy(g1)
    policy.reset([timeline.reference])
    assert policy._robots[0].kin.contact[0].all()


def test_a_sunk_frame_later_does_not_lift_frame_0_off_the_ground(g1):
    ref = standing(g1, seconds=6.0)
    ref.base_pos[200:210, 2] -= 0.05   # four seconds in, the soles 5 cm under the floor
    policy = WBCPolicy(g1)
    policy.reset([ref])
    assert policy._robots[0].kin.contact[:50].all()


def test_stands_through_the_blend_in_of_a_crouched_tilted_start(g1):
    result = rollout_batch(g1, WBCPolicy(g1), [crouched_and_tilted(g1)])[0]
    v = result.verdict
    assert v.upright and v.tracked, v.fallen_reason
    n = result.achieved_q.shape[0]
    blend_in = result.timeline.phase[:n] == 0
    drop = result.timeline.reference.base_pos[:n, 2] - result.achieved_base_pos[:, 2]
    assert drop[blend_in].max() < BLEND_IN_DROP


def cmu_references(g1, name: str):
    if not CMU.is_dir():
        pytest.skip(f"{CMU} is absent (a user's clone has no ../shared test data)")
    from s3.generation.file import FileBackend
    from s3.retarget.direction_matching import DirectionMatchingRetargeter
    from s3.retarget.position_matching import PositionMatchingRetargeter
    clip = FileBackend(CMU).generate(f"{name}.bvh", 0)
    return [DirectionMatchingRetargeter(g1).retarget(clip),
            PositionMatchingRetargeter(g1).retarget(clip)]


@pytest.mark.parametrize("name", ["16_27", "111_10"])
def test_real_captures_stand_through_the_blend_in(g1, name):
    refs = cmu_references(g1, name)
    results = rollout_batch(g1, WBCPolicy(g1), refs)
    for ref, result in zip(refs, results):
        tl = result.timeline
        n = result.achieved_q.shape[0]
        n_in = int(np.count_nonzero(tl.phase == 0))
        assert n > n_in and result.verdict.failed_part != "blend_in", (ref.retargeter, n)
        drop = tl.reference.base_pos[:n_in, 2] - result.achieved_base_pos[:n_in, 2]
        assert drop.max() < BLEND_IN_DROP, (ref.retargeter, float(drop.max()))


def test_wbc_reports_its_reference_clock_lag_per_robot(g1):
    policy = WBCPolicy(g1)
    policy.reset([standing(g1, 1.0), standing(g1, 1.0)])
    assert policy.reference_lag(2).tolist() == [0, 0]
    with pytest.raises(ValueError, match="3 robots; the policy tracks 2"):
        policy.reference_lag(3)
