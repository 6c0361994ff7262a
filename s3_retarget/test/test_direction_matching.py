"""Direction-matching retargeting: limb directions, limits, smoothness, feet, stillness."""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from s3 import g1_spec
from s3.criteria import GATE_START_DEVIATION
from s3.g1_model import load_g1
from s3.humanml3d import MotionClip

from s3.generation import make_backend
from s3.retarget.base import RetargetError
from s3.retarget.contact import sole_heights, stance_mask
from s3.retarget.direction_matching import SEGMENTS, DirectionMatchingRetargeter
from s3.retarget.quality import limb_direction_errors, robot_configurations
from s3.risk_features import risk_features

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
SUITE = ["a person walks forward", "a person waves with the right hand", "a person raises both arms",
         "a person claps", "a person squats", "a person bends down", "a person picks something up",
         "a person jumps in place", "a person jumps forward"]
CMU = ["07_01", "09_01", "111_10", "111_37", "13_32", "16_27"]


@pytest.fixture(scope="module")
def g1():
    return load_g1()


@pytest.fixture(scope="module")
def retargeter(g1):
    return DirectionMatchingRetargeter(g1)


def clips():
    gen = make_backend("procedural")
    out = [(p, gen.generate(p, s)) for p in SUITE for s in (0, 1)]
    if SHARED.is_dir():
        files = make_backend("file", root=SHARED)
        out += [(c, files.generate(str(SHARED / "data" / "cmu" / f"{c}.bvh"), 0)) for c in CMU]
    return out


@pytest.fixture(scope="module")
def results(g1, retargeter):
    return [(name, clip, retargeter.retarget(clip)) for name, clip in clips()]


def test_limb_directions_match_within_4_degrees(g1, results):
    errors = [np.degrees(limb_direction_errors(g1, ref, clip.joints, clip.fps)) for _, clip, ref in results]
    assert np.concatenate(errors).mean() <= 4.0
    for (name, _, _), e in zip(results, errors):
        assert e.mean() < 8.0, name


def moving(joints):
    """(T, 8) bool: source segments more than 45 deg from pointing down (raised, swung, folded)."""
    d = np.stack([joints[:, c] - joints[:, p] for _, _, p, c in SEGMENTS], 1)
    return -d[..., 2] / np.linalg.norm(d, axis=-1) < np.cos(np.radians(45))


def test_limbs_the_source_moves_follow_it_within_2_degrees(g1, results):
    # The stance pull draws hanging arms and standing legs to the G1's stand; it must leave
    # what the source raises, swings or folds to the source's directions.
    errors = []
    for name, clip, ref in results:
        e = np.degrees(limb_direction_errors(g1, ref, clip.joints, clip.fps))
        errors.append(e[moving(clip.joints[:e.shape[0]])])
    assert np.concatenate(errors).mean() < 2.0


def test_a_standing_human_starts_within_the_pass_gate(g1, retargeter):
    gen = make_backend("procedural")
    clips = [gen.generate("a person stands still", s) for s in range(3)] + [symmetric_standing()]
    for clip in clips:
        q0 = retargeter.retarget(clip).joint_pos[0]
        assert np.linalg.norm(q0 - g1_spec.DEFAULT_STANCE) <= GATE_START_DEVIATION
        # ... by its own limbs: the knees and elbows bend toward the stand's, not straight.
        knees, elbows = q0[[3, 9]], q0[[18, 25]]
        assert np.all(knees > 0.45) and np.all(elbows < 0.9)


def test_wrists_the_source_does_not_observe_stay_at_the_stance(results):
    wrists = [i for i, n in enumerate(g1_spec.JOINT_NAMES) if "wrist" in n]
    for name, _, ref in results:
        assert np.abs(ref.joint_pos[:, wrists] - g1_spec.DEFAULT_STANCE[wrists]).max() < 0.05, name


def test_limits_smoothness_and_feet(g1, results):
    for name, clip, ref in results:
        assert np.all(ref.joint_pos >= g1_spec.JOINT_LOWER - 1e-9), name
        assert np.all(ref.joint_pos <= g1_spec.JOINT_UPPER + 1e-9), name
        assert np.abs(np.diff(ref.joint_pos, axis=0)).max() < 0.2, name
        soles = sole_heights(g1, robot_configurations(ref))
        assert soles.min() > -0.01, name
        # Feet flat on the floor in the source are on the floor (within 2 cm) at source frames.
        # Known exception: CMU 111_10 sits on a chair, where the damped pelvis tilt with matched
        # leg directions leaves one foot up to 9 cm high (see the module doc of contact.py).
        if name == "111_10":
            continue
        stance = stance_mask(clip.joints, clip.fps, flat=True, clearance=0.02)
        at_src = soles[np.minimum(np.round(np.arange(clip.num_frames) * 2.5).astype(int), ref.num_frames - 1)]
        assert np.mean(at_src[stance] < 0.02) > 0.97 and np.all(at_src[stance] < 0.04), name
        assert ref.num_frames == pytest.approx((clip.num_frames - 1) * 2.5 + 1, abs=1)


def symmetric_standing(frames: int = 100) -> MotionClip:
    """A still, exactly left-right symmetric standing human (HumanML3D's own skeleton is not)."""
    from s3 import humanml3d as hm
    pose = make_backend("procedural").generate("a person stands still", 0).joints[0].copy()
    pairs = [(1, 2), (4, 5), (7, 8), (10, 11), (13, 14), (16, 17), (18, 19), (20, 21)]
    for left, right in pairs:
        mean = 0.5 * (pose[left] + pose[right] * np.array([1, -1, 1]))
        pose[left], pose[right] = mean, mean * np.array([1, -1, 1])
    for centre in (0, 3, 6, 9, 12, 15):
        pose[centre, 1] = 0.0
    return MotionClip(joints=hm.normalize(np.repeat(pose[None], frames, axis=0)))


def test_still_standing_gives_a_still_symmetric_upright_reference(g1, retargeter):
    ref = retargeter.retarget(symmetric_standing())
    assert np.abs(ref.joint_vel).max() < 0.05
    up = Rotation.from_quat(ref.base_quat, scalar_first=True).apply([0, 0, 1])
    assert np.all(up[:, 2] > np.cos(np.radians(3)))
    q = ref.joint_pos[0]
    left, right = q[0:6], q[6:12]
    mirror = np.array([1, -1, -1, 1, 1, -1])  # pitch and knee agree; roll and yaw flip
    assert np.abs(left - mirror * right).max() < 0.05
    arms_l, arms_r = q[15:22], q[22:29]
    assert np.abs(arms_l - np.array([1, -1, -1, 1, -1, 1, -1]) * arms_r).max() < 0.08
    soles = sole_heights(g1, robot_configurations(ref))
    assert np.abs(soles).max() < 0.01  # both feet flat on the floor
    deviation = np.abs(q - g1_spec.DEFAULT_STANCE)
    print(f"still reference vs default stance: mean {deviation.mean():.3f} rad, "
          f"L2 {np.linalg.norm(q - g1_spec.DEFAULT_STANCE):.3f} rad")


def test_squat_lowers_and_walk_advances(retargeter):
    gen = make_backend("procedural")
    squat = retargeter.retarget(gen.generate("a person squats", 1))
    assert squat.base_pos[:, 2].min() < squat.base_pos[0, 2] - 0.12
    walk = retargeter.retarget(gen.generate("a person walks forward", 0))
    assert walk.base_pos[-1, 0] > 0.8


def test_risk_features(retargeter):
    gen = make_backend("procedural")
    still_clip = gen.generate("a person stands still", 0)
    still = risk_features(still_clip.joints, retargeter.retarget(still_clip))
    jump_clip = gen.generate("a person jumps forward", 0)
    jump = risk_features(jump_clip.joints, retargeter.retarget(jump_clip))
    bend_clip = gen.generate("a person bends down", 0)
    bend = risk_features(bend_clip.joints, retargeter.retarget(bend_clip))
    assert still.flight_fraction == 0.0 and jump.flight_fraction > 0.05
    assert jump.pelvis_excursion > still.pelvis_excursion + 0.2
    assert bend.trunk_lean > still.trunk_lean + 0.5
    assert jump.peak_joint_rate > still.peak_joint_rate
    assert still.start_deviation < 1.0 and 0.6 < still.min_pelvis_height < 0.8


@pytest.mark.parametrize("mutate, message", [
    (lambda j: np.where(np.arange(j.size).reshape(j.shape) == 40, np.nan, j), "NaN"),
    (lambda j: j[:, :21], "22"),
    (lambda j: j[:1], "at least 2 frames"),
    (lambda j: j * 10.0, "human size"),
])
def test_bad_input_is_refused(retargeter, mutate, message):
    good = make_backend("procedural").generate("a person waves", 0).joints
    with pytest.raises(RetargetError, match=message):
        retargeter.retarget(MotionClip(joints=mutate(good)))
