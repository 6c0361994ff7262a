"""The position-matching (GMR-style) retargeter and the robot -> HumanML3D forward kinematics."""

from __future__ import annotations

import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from s3 import g1_spec
from s3 import humanml3d as hm
from s3.g1_model import G1Model, load_g1
from s3.humanml3d import MotionClip
from s3.robot_reference import RobotReference
from s3.generation import make_backend
from s3.retarget.base import RetargetError
from s3.retarget.position_matching import PositionMatchingRetargeter, root_aligned_distance
from s3.retarget.robot_to_human import qpos_from_reference, robot_to_humanml3d

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
CMU = SHARED / "data" / "cmu"
CMU_CLIPS = ("07_01", "09_01", "111_10", "111_37", "13_32", "16_27")

PROMPTS = ("a person stands still", "a person walks forward", "a person squats",
           "a person waves", "a person jumps", "a person turns around", "a person kicks",
           "a person sits down and stands up", "a person runs forward")
SMOOTH = PROMPTS[:-1]
"""Prompts slow enough for the 0.2 rad per 50 Hz frame bound (running is faster than that)."""


# --- fixtures: the G1, the retargeter and each reference are built once per module ----------

@pytest.fixture(scope="module")
def g1() -> G1Model:
    return load_g1()


@pytest.fixture(scope="module")
def retargeter(g1: G1Model) -> PositionMatchingRetargeter:
    return PositionMatchingRetargeter(g1)


@pytest.fixture(scope="module")
def procedural():
    return make_backend("procedural")


@pytest.fixture(scope="module")
def results(retargeter, procedural):
    """prompt -> (clip, reference), computed on first use."""
    cache: dict[str, tuple[MotionClip, RobotReference]] = {}

    def get(prompt: str) -> tuple[MotionClip, RobotReference]:
        if prompt not in cache:
            clip = procedural.generate(prompt, 0)
            cache[prompt] = (clip, retargeter.retarget(clip))
        return cache[prompt]
    return get


@pytest.fixture(scope="module")
def cmu_results(retargeter):
    if not CMU.is_dir():
        pytest.skip(f"{CMU} is absent (a user's clone has no ../shared test data)")
    backend = make_backend("file", root=CMU)
    cache: dict[str, tuple[MotionClip, RobotReference]] = {}

    def get(name: str) -> tuple[MotionClip, RobotReference]:
        if name not in cache:
            clip = backend.generate(str(CMU / f"{name}.bvh"), 0)
            cache[name] = (clip, retargeter.retarget(clip))
        return cache[name]
    return get


# --- helpers ---------------------------------------------------------------------------------

def sole_heights(g1: G1Model, ref: RobotReference) -> np.ndarray:
    """(T, 2) m, lowest point of each foot's collision geoms above the floor (mj_geomDistance)."""
    qpos = qpos_from_reference(g1, ref.joint_pos, ref.base_pos, ref.base_quat)
    data = mujoco.MjData(g1.model)
    fromto = np.zeros(6)
    out = np.empty((len(qpos), 2))
    for t, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(g1.model, data)
        for side in (0, 1):
            out[t, side] = min(mujoco.mj_geomDistance(g1.model, data, g, g1.floor_geom_id, 10.0,
                                                      fromto) for g in g1.foot_geom_ids[side])
    return out


def body_axes(g1: G1Model, ref: RobotReference, frame: int, body: int) -> np.ndarray:
    """(3, 3) world rotation of ``body`` at ``frame`` (columns: its x, y, z axes)."""
    qpos = qpos_from_reference(g1, ref.joint_pos[frame:frame + 1], ref.base_pos[frame:frame + 1],
                               ref.base_quat[frame:frame + 1])
    data = mujoco.MjData(g1.model)
    data.qpos[:] = qpos[0]
    mujoco.mj_kinematics(g1.model, data)
    return data.xmat[body].reshape(3, 3).copy()


def mirrored(q: np.ndarray) -> np.ndarray:
    """(..., 29) joint angles of the left-right mirror pose (roll and yaw change sign)."""
    names = g1_spec.JOINT_NAMES
    out = np.empty_like(q)
    for i, name in enumerate(names):
        if name.startswith("left_"):
            k = names.index("right_" + name[5:])
        elif name.startswith("right_"):
            k = names.index("left_" + name[6:])
        else:
            k = i
        out[..., i] = (-1.0 if ("roll" in name or "yaw" in name) else 1.0) * q[..., k]
    return out


def keypoint_distance(retargeter: PositionMatchingRetargeter, clip: MotionClip,
                      ref: RobotReference) -> float:
    targets = retargeter.scaled_targets(clip.joints, clip.fps, clip.ballistic)
    return root_aligned_distance(robot_to_humanml3d(retargeter.g1, ref), targets.keypoints)


# --- output contract -------------------------------------------------------------------------

@pytest.mark.parametrize("prompt", PROMPTS)
def test_shapes_and_contract(results, prompt):
    clip, ref = results(prompt)
    ref.validate()
    assert ref.retargeter == "position" and ref.fps == 50.0
    assert ref.num_frames == int(clip.num_frames * 2.5 + 0.5)
    assert ref.joint_pos.shape == ref.joint_vel.shape == (ref.num_frames, 29)
    assert ref.base_pos.shape == (ref.num_frames, 3) and ref.base_quat.shape == (ref.num_frames, 4)
    np.testing.assert_allclose(np.linalg.norm(ref.base_quat, axis=1), 1.0, atol=1e-9)
    assert abs(ref.duration - clip.duration) <= 0.5 / 50.0 + 1e-9


@pytest.mark.parametrize("prompt", PROMPTS)
def test_joint_limits_never_exceeded(results, prompt):
    _, ref = results(prompt)
    assert (ref.joint_pos >= g1_spec.JOINT_LOWER - 1e-6).all()
    assert (ref.joint_pos <= g1_spec.JOINT_UPPER + 1e-6).all()
    assert (np.abs(ref.joint_vel) <= g1_spec.VELOCITY_LIMIT).all()


@pytest.mark.parametrize("prompt", SMOOTH)
def test_no_joint_jumps(results, prompt):
    _, ref = results(prompt)
    jump = np.abs(np.diff(ref.joint_pos, axis=0)).max()
    assert jump < 0.2, f"{prompt}: {jump:.3f} rad between two 50 Hz frames"


@pytest.mark.parametrize("prompt", PROMPTS)
def test_feet_stay_above_the_floor(g1, results, prompt):
    _, ref = results(prompt)
    lowest = sole_heights(g1, ref).min()
    assert lowest > -0.01, f"{prompt}: a sole reaches {lowest * 100:.1f} cm below the floor"


def test_straight_arm_circles_do_not_flip_the_shoulder(retargeter, procedural):
    # Straight arms held sideways pass the shoulder's singularity (pitch and yaw axes align);
    # the step damping keeps the IK on one branch instead of whipping the arm round.
    ref = retargeter.retarget(procedural.generate("a person does arm circles", 1))
    assert np.abs(np.diff(ref.joint_pos, axis=0)).max() < 0.2


# --- behaviour -------------------------------------------------------------------------------

def test_sloped_capture_floor_is_levelled(g1, retargeter, procedural):
    clip = procedural.generate("a person walks forward", 0)
    sloped = clip.joints.copy()
    sloped[..., 2] += np.linspace(0.0, 0.06, clip.num_frames)[:, None]  # floor rises 6 cm
    flat_ref = retargeter.retarget(clip)
    sloped_ref = retargeter.retarget(MotionClip(joints=sloped))
    assert np.abs(sloped_ref.base_pos[:, 2] - flat_ref.base_pos[:, 2]).max() < 0.01
    assert np.abs(sloped_ref.joint_pos - flat_ref.joint_pos).max() < 0.05
    assert sole_heights(g1, sloped_ref).min() > -0.01


def test_still_standing_is_still_upright_symmetric_and_flat(g1, results):
    clip, ref = results("a person stands still")
    assert np.abs(ref.joint_vel).max() < 0.05
    assert np.ptp(ref.base_pos, axis=0).max() < 0.01
    for frame in (0, ref.num_frames // 2, ref.num_frames - 1):
        asymmetry = np.abs(ref.joint_pos[frame] - mirrored(ref.joint_pos[frame])).max()
        assert asymmetry < 0.05, f"frame {frame}: left and right differ by {asymmetry:.3f} rad"
        for body in (g1.pelvis_id, g1.torso_id):
            up = body_axes(g1, ref, frame, body)[:, 2]
            assert up[2] > np.cos(0.06), f"body {body} tilts {np.degrees(np.arccos(up[2])):.1f} deg"
        for foot in g1.foot_ids:
            assert body_axes(g1, ref, frame, foot)[2, 2] > np.cos(0.02), "a foot is not level"
    soles = sole_heights(g1, ref)
    assert np.abs(soles).max() < 0.005, f"soles {soles.min():.4f}..{soles.max():.4f} m"
    assert abs(ref.base_pos[0, 2] - g1.nominal_pelvis_height) < 0.02
    deviation = np.abs(ref.joint_pos[0] - g1_spec.DEFAULT_STANCE).mean()
    print(f"still: mean |q - DEFAULT_STANCE| = {deviation:.3f} rad, "
          f"asymmetry {np.abs(ref.joint_pos[0] - mirrored(ref.joint_pos[0])).max():.3f} rad")
    assert deviation < 0.1


def test_walking_moves_the_base_forward(results, retargeter):
    clip, ref = results("a person walks forward")
    travel = ref.base_pos[-1] - ref.base_pos[0]
    human = clip.joints[-1, hm.PELVIS] - clip.joints[0, hm.PELVIS]
    scale = retargeter.scaled_targets(clip.joints, clip.fps).scale
    assert travel[0] > 1.0 and abs(travel[1]) < 0.1
    assert abs(travel[0] - scale * human[0]) < 0.05
    assert np.all(np.diff(ref.base_pos[:, 0]) > -0.005), "the base walks backwards somewhere"


def test_squat_lowers_the_pelvis(results, retargeter):
    clip, ref = results("a person squats")
    scale = retargeter.scaled_targets(clip.joints, clip.fps).scale
    bottom = int(np.argmin(ref.base_pos[:, 2]))
    drop = ref.base_pos[0, 2] - ref.base_pos[bottom, 2]
    human_drop = clip.joints[0, hm.PELVIS, 2] - clip.joints[:, hm.PELVIS, 2].min()
    assert drop > 0.2 and abs(drop - scale * human_drop) < 0.05
    knees = ref.joint_pos[bottom, [3, 9]]
    assert (knees > 1.2).all(), f"knees {knees} at the bottom: not a squat"
    # Still a squat, not a fall or a sit-back: the pelvis stays over the feet and upright-ish.
    assert abs(ref.base_pos[bottom, 0] - ref.base_pos[0, 0]) < 0.15
    assert ref.base_pos[-1, 2] > ref.base_pos[0, 2] - 0.02, "it does not stand back up"


@pytest.mark.parametrize("prompt, bound", [("a person walks forward", 0.03),
                                           ("a person waves", 0.03),
                                           ("a person squats", 0.04)])
def test_root_aligned_keypoint_distance(results, retargeter, prompt, bound):
    clip, ref = results(prompt)
    distance = keypoint_distance(retargeter, clip, ref)
    print(f"{prompt}: mean root-aligned keypoint distance {distance * 100:.1f} cm")
    assert distance < bound


def test_default_stance_is_a_plausible_standing_human(g1):
    n = 4
    ref = RobotReference(
        joint_pos=np.tile(g1_spec.DEFAULT_STANCE, (n, 1)), joint_vel=np.zeros((n, 29)),
        base_pos=np.tile([0.0, 0.0, g1.nominal_pelvis_height], (n, 1)),
        base_quat=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)))
    j = robot_to_humanml3d(g1, ref)
    assert j.shape == (int(n * 20 / 50 + 0.5), 22, 3)
    p = j[0]
    z = p[:, 2]
    assert z[hm.HEAD] > z[hm.NECK] > z[[hm.L_SHOULDER, hm.R_SHOULDER]].max()
    assert z[[hm.L_SHOULDER, hm.R_SHOULDER]].min() > z[hm.SPINE3] > z[hm.PELVIS]
    assert z[hm.PELVIS] > z[[hm.L_HIP, hm.R_HIP]].max()
    assert z[[hm.L_HIP, hm.R_HIP]].min() > z[[hm.L_KNEE, hm.R_KNEE]].max()
    assert z[[hm.L_KNEE, hm.R_KNEE]].min() > z[[hm.L_ANKLE, hm.R_ANKLE]].max()
    assert z[[hm.L_ANKLE, hm.R_ANKLE]].min() > z[[hm.L_FOOT, hm.R_FOOT]].max() >= 0.0
    assert (p[[hm.L_FOOT, hm.R_FOOT], 0] > p[[hm.L_ANKLE, hm.R_ANKLE], 0] + 0.05).all()
    for left, right in ((hm.L_HIP, hm.R_HIP), (hm.L_SHOULDER, hm.R_SHOULDER),
                        (hm.L_WRIST, hm.R_WRIST), (hm.L_FOOT, hm.R_FOOT)):
        assert p[left, 1] > 0.05 and p[right, 1] < -0.05
        np.testing.assert_allclose(p[left] * [1, -1, 1], p[right], atol=1e-3)
    assert 0.2 < z[[hm.L_WRIST, hm.R_WRIST]].min() < z[[hm.L_ELBOW, hm.R_ELBOW]].min()
    assert 1.1 < z[hm.HEAD] < 1.35  # the G1 is 1.32 m tall


def test_robot_to_humanml3d_resamples_to_the_source_rate(g1, results):
    clip, ref = results("a person walks forward")
    j = robot_to_humanml3d(g1, ref)
    assert j.shape == (clip.num_frames, 22, 3)
    assert robot_to_humanml3d(g1, ref, fps=50.0).shape == (ref.num_frames, 22, 3)
    np.testing.assert_allclose(j[0, hm.PELVIS], ref.base_pos[0], atol=1e-9)


# --- bad input -------------------------------------------------------------------------------

def _walk(procedural) -> np.ndarray:
    return procedural.generate("a person walks forward", 0).joints


@pytest.mark.parametrize("make, message", [
    (lambda j: np.where(np.arange(j.shape[0])[:, None, None] == 5, np.nan, j), "NaN or inf"),
    (lambda j: np.where(np.arange(j.shape[0])[:, None, None] == 5, np.inf, j), "NaN or inf"),
    (lambda j: j[:, :21], "shape"),
    (lambda j: j[:, :, :2], "shape"),
    (lambda j: j[0], "shape"),
    (lambda j: j[:1], "at least 2 frames"),
    (lambda j: j[:0], "at least 2 frames"),
    (lambda j: j * 100.0, "human size"),
    (lambda j: j * 0.01, "human size"),
])
def test_bad_input_raises_retarget_error(retargeter, procedural, make, message):
    clip = MotionClip(joints=make(_walk(procedural)))
    with pytest.raises(RetargetError, match=message):
        retargeter.retarget(clip)


def test_bad_frame_rate_raises_retarget_error(retargeter, procedural):
    with pytest.raises(RetargetError, match="frame rate"):
        retargeter.retarget(MotionClip(joints=_walk(procedural), fps=0.0))


# --- real motion capture ---------------------------------------------------------------------

@pytest.mark.parametrize("name", CMU_CLIPS)
def test_cmu_clips_retarget_within_limits(g1, retargeter, cmu_results, name):
    clip, ref = cmu_results(name)
    ref.validate()
    assert ref.num_frames == int(clip.num_frames * 2.5 + 0.5)
    assert (ref.joint_pos >= g1_spec.JOINT_LOWER - 1e-6).all()
    assert (ref.joint_pos <= g1_spec.JOINT_UPPER + 1e-6).all()
    assert (np.abs(ref.joint_vel) <= g1_spec.VELOCITY_LIMIT).all()
    assert sole_heights(g1, ref).min() > -0.01
    distance = keypoint_distance(retargeter, clip, ref)
    print(f"CMU {name}: mean root-aligned keypoint distance {distance * 100:.1f} cm")
    assert distance < 0.06


def test_cmu_walk_travels_like_the_human(cmu_results, retargeter):
    clip, ref = cmu_results("07_01")
    scale = retargeter.scaled_targets(clip.joints, clip.fps, clip.ballistic).scale
    human = clip.joints[-1, hm.PELVIS, :2] - clip.joints[0, hm.PELVIS, :2]
    robot = ref.base_pos[-1, :2] - ref.base_pos[0, :2]
    assert np.linalg.norm(robot - scale * human) < 0.1


# --- speed -----------------------------------------------------------------------------------

def test_cpu_time_per_five_second_clip(retargeter, procedural):
    clip = procedural.generate("a person walks forward for five seconds", 0)
    retargeter.retarget(clip)  # warm caches
    start = time.process_time()
    retargeter.retarget(clip)
    per_5s = (time.process_time() - start) * 5.0 / clip.duration
    print(f"position retargeter: {per_5s:.3f} s CPU per 5 s clip ({clip.num_frames} frames)")
    # The project's budget is 0.3 s; the bound leaves room for a loaded test machine.
    assert per_5s < 0.6
