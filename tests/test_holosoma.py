"""holosoma's trained G1 policies: observation assembly (no files needed), set-up of the
assets, and with the cached files the tracker dancing its embedded clip and the locomotion
policy walking on command in S3's G1 model."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from s3 import g1_spec
from s3.assets import HOLOSOMA_G1_FILES, holosoma_asset_dir, holosoma_policy_path
from s3.errors import SetupError
from s3.policies.base import PolicyError
from s3.policies.holosoma_obs import (LOCO_LAYOUT, TRACKER_LAYOUT, ObsLayout, ObsTerm,
                                      gait_phase_step, projected_gravity,
                                      relative_orientation_6d)
from s3.policies.holosoma_onnx import joint_maps, tracker_action_scale


def test_layouts_are_the_files_sizes_in_alphabetical_term_order():
    assert LOCO_LAYOUT.size == 100 and TRACKER_LAYOUT.size == 154
    assert [t.name for t in LOCO_LAYOUT.terms] == [
        "actions", "base_ang_vel", "command_ang_vel", "command_lin_vel", "cos_phase",
        "dof_pos", "dof_vel", "projected_gravity", "sin_phase"]
    assert [t.name for t in TRACKER_LAYOUT.terms] == [
        "actions", "base_ang_vel", "dof_pos", "dof_vel", "motion_command", "motion_ref_ori_b"]
    s = LOCO_LAYOUT.slices()
    assert s["actions"] == slice(0, 29) and s["base_ang_vel"] == slice(29, 32)
    assert s["projected_gravity"] == slice(95, 98) and s["sin_phase"] == slice(98, 100)
    assert TRACKER_LAYOUT.slices()["motion_ref_ori_b"] == slice(148, 154)


def test_assemble_scales_orders_and_clips_each_term():
    layout = ObsLayout((ObsTerm("b", 2, 0.5), ObsTerm("a", 1)))
    obs = layout.assemble({"b": np.array([[2.0, 400.0]]), "a": np.array([[-3.0]])}, clip=100.0)
    assert obs.dtype == np.float32
    np.testing.assert_array_equal(obs, [[-3.0, 1.0, 100.0]])
    with pytest.raises(PolicyError, match="'a' is missing"):
        layout.assemble({"b": np.zeros((1, 2))}, clip=1.0)
    with pytest.raises(PolicyError, match="'b' has shape"):
        layout.assemble({"a": np.zeros((1, 1)), "b": np.zeros((1, 3))}, clip=1.0)


def test_joint_mapping_round_trips_a_permuted_order():
    names = list(g1_spec.JOINT_NAMES)
    rng = np.random.default_rng(3)
    perm = rng.permutation(29)
    file_names = [names[i] for i in perm]
    to_mujoco, to_file = joint_maps(file_names)
    q = rng.normal(size=(2, 29))
    q_file = q[:, to_file]
    np.testing.assert_array_equal(q_file[:, 0], q[:, perm[0]])
    np.testing.assert_array_equal(q_file[:, to_mujoco], q)
    with pytest.raises(PolicyError, match="missing"):
        joint_maps(file_names[:-1] + ["head_joint"])


def test_gravity_and_orientation_terms_use_the_body_frames():
    # Pitched +90 deg about y, the body x-axis points down: world -z is body +x.
    pitch = Rotation.from_euler("y", 90, degrees=True).as_quat(scalar_first=True)[None]
    np.testing.assert_allclose(projected_gravity(pitch), [[1.0, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(projected_gravity(np.array([[1.0, 0, 0, 0]])), [[0, 0, -1.0]])
    same = relative_orientation_6d(pitch, pitch)
    np.testing.assert_allclose(same, [[1, 0, 0, 1, 0, 0]], atol=1e-12)
    # Reference yawed +90 deg from the robot: its x-axis is the robot's +y (column 0 = 0,1,0).
    yaw = Rotation.from_euler("z", 90, degrees=True).as_quat(scalar_first=True)[None]
    np.testing.assert_allclose(relative_orientation_6d(np.array([[1.0, 0, 0, 0]]), yaw),
                               [[0, -1, 1, 0, 0, 0]], atol=1e-12)


def test_gait_phase_stands_restarts_and_advances():
    phase, standing = np.array([[0.0, np.pi]]), np.array([False])
    phase, standing = gait_phase_step(phase, standing, np.array([False]), 0.02, 1.0)
    np.testing.assert_allclose(phase, [[np.pi, np.pi]])
    phase, standing = gait_phase_step(phase, standing, np.array([True]), 0.02, 1.0)
    np.testing.assert_allclose(phase, [[0.0, np.pi]])
    phase, standing = gait_phase_step(phase, standing, np.array([True]), 0.02, 1.0)
    np.testing.assert_allclose(phase, [[2 * np.pi * 0.02, -np.pi + 2 * np.pi * 0.02]])


def test_tracker_action_scale_is_a_quarter_effort_over_kp():
    kp = np.full(29, 10.0)
    scale = tracker_action_scale(kp)
    assert scale[0] == pytest.approx(0.25 * 88 / 10) and scale[1] == pytest.approx(0.25 * 139 / 10)


def test_missing_assets_name_the_setup_command(tmp_path, monkeypatch):
    monkeypatch.setenv("S3_CACHE", str(tmp_path))
    with pytest.raises(SetupError, match=r"\./s3 setup"):
        holosoma_policy_path(HOLOSOMA_G1_FILES[0])
    with pytest.raises(SetupError, match="not one of"):
        holosoma_policy_path("wbt/other.onnx")


# ---- with the cached files (./s3 setup fetches them; CI runs it) ----

def _need_files():
    missing = [f for f in HOLOSOMA_G1_FILES if not (holosoma_asset_dir() / f).is_file()]
    if missing:
        pytest.skip(f"holosoma policies not in the cache ({holosoma_asset_dir()}); "
                    "run ./s3 setup to fetch them")


@pytest.fixture(scope="module")
def tracker(g1):
    _need_files()
    from s3.policies.holosoma_wbt import HolosomaTrackerPolicy
    return HolosomaTrackerPolicy(g1=g1)


@pytest.fixture(scope="module")
def dance(tracker):
    return tracker.embedded_reference()


def test_files_carry_the_g1_joint_names_and_gains(tracker):
    np.testing.assert_array_equal(tracker.file.to_mujoco, np.arange(29))
    # kp = armature (2 pi 10 Hz)^2: hip pitch on the 7520-14 (40.2), knee on the 7520-22 (99.1).
    assert tracker.file.kp[0] == pytest.approx(40.18, abs=0.01)
    assert tracker.file.kp[3] == pytest.approx(99.10, abs=0.01)
    np.testing.assert_allclose(tracker.action_scale[:6],
                               [0.5475, 0.3507, 0.5475, 0.3507, 0.4386, 0.4386], atol=1e-4)


def test_tracker_actions_do_not_depend_on_time_step(tracker):
    obs = np.random.default_rng(0).normal(size=(1, 154)).astype(np.float32)
    run = tracker.file.session.run
    a0 = run(["actions"], {"obs": obs, "time_step": np.array([[0.0]], np.float32)})[0]
    a1 = run(["actions"], {"obs": obs, "time_step": np.array([[500.0]], np.float32)})[0]
    np.testing.assert_array_equal(a0, a1)


def test_embedded_reference_stands_on_the_floor(dance, g1):
    import mujoco
    dance.validate()
    assert dance.num_frames == 6574  # 131.5 s at 50 Hz
    d = mujoco.MjData(g1.model)
    lowest = []
    for k in range(0, dance.num_frames, 100):
        d.qpos[0:3], d.qpos[3:7] = dance.base_pos[k], dance.base_quat[k]
        d.qpos[g1.qpos_adr] = dance.joint_pos[k]
        mujoco.mj_kinematics(g1.model, d)
        lowest.append(min(d.xpos[f][2] for f in g1.foot_ids))
    # The pelvis recovered from the file's torso pose puts an ankle near the floor every frame.
    assert 0.0 < np.median(lowest) < 0.12


def test_tracker_dances_the_whole_embedded_clip_upright(tracker, dance, g1):
    from s3.rollout import rollout_batch
    v = rollout_batch(g1, tracker, [dance])[0].verdict
    assert not v.fallen and v.upright
    assert v.tracking_error < 0.13  # measured 0.096 rad
    assert v.tracked


@pytest.fixture(scope="module")
def loco():
    _need_files()
    from s3.policies.holosoma_loco import HolosomaLocoPolicy
    return HolosomaLocoPolicy()


def test_loco_walks_forward_on_command(loco, g1):
    from s3.policies.holosoma_loco import velocity_reference
    from s3.rollout import rollout_batch
    ref = velocity_reference(0.5, 0.0, 0.0, 10.0, g1.nominal_pelvis_height)
    res = rollout_batch(g1, loco, [ref])[0]
    assert not res.verdict.fallen and res.verdict.upright
    clip = np.flatnonzero(res.timeline.phase[:len(res.achieved_base_pos)] == 1)
    travel = res.achieved_base_pos[clip[-1], :2] - res.achieved_base_pos[clip[0], :2]
    assert travel[0] > 3.5  # measured 3.90 m in the 10 s clip (0.41 m/s steady)
    assert abs(travel[1]) < 0.6


def test_rollouts_do_not_depend_on_batch_composition(loco, tracker, dance, g1):
    from s3.policies.holosoma_loco import velocity_reference
    from s3.robot_reference import RobotReference
    from s3.rollout import rollout_batch
    walk = velocity_reference(0.5, 0.0, 0.0, 1.0, g1.nominal_pelvis_height)
    turn = velocity_reference(0.0, 0.0, 0.5, 1.0, g1.nominal_pelvis_height)
    alone = rollout_batch(g1, loco, [turn])[0]
    both = rollout_batch(g1, loco, [walk, turn])[1]
    np.testing.assert_array_equal(alone.achieved_q, both.achieved_q)
    part = RobotReference(dance.joint_pos[:50], dance.joint_vel[:50], dance.base_pos[:50],
                          dance.base_quat[:50])
    alone = rollout_batch(g1, tracker, [part])[0]
    both = rollout_batch(g1, tracker, [walk, part])[1]
    np.testing.assert_array_equal(alone.achieved_q, both.achieved_q)
