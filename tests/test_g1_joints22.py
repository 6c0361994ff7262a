"""G1 motion back to HumanML3D's 22 joints (s3.g1_joints22), and the feature conversion both ways."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from s3 import g1_spec
from s3 import humanml3d as hm
from s3 import humanml3d_features as F
from s3.g1_joints22 import KEYPOINT_BODIES, qpos_to_joints22, resample_joints
from s3.g1_model import G1Model, load_g1
from s3.t2m_evaluator import motion_features
from s3.generation import make_backend

CMU = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu"


@pytest.fixture(scope="module")
def g1() -> G1Model:
    return load_g1()


def stance_qpos(g1: G1Model, frames: int) -> np.ndarray:
    q = np.tile(g1.model.qpos0, (frames, 1))
    q[:, 2] = g1.nominal_pelvis_height
    q[:, 3:7] = (1.0, 0.0, 0.0, 0.0)
    q[:, g1.qpos_adr] = g1_spec.DEFAULT_STANCE
    return q


def test_shapes_and_frames(g1):
    assert g1.model.nq == 36
    j = qpos_to_joints22(g1, stance_qpos(g1, 101), fps=50.0)
    assert j.shape == (40, 22, 3)                        # floor(101 * 20 / 50 + 0.5)
    assert qpos_to_joints22(g1, stance_qpos(g1, 10), fps=50.0, fps_out=50.0).shape == (10, 22, 3)
    with pytest.raises(ValueError, match=r"\(T, 36\)"):
        qpos_to_joints22(g1, np.zeros((5, 35)), fps=50.0)
    bad = stance_qpos(g1, 3)
    bad[1, 10] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        qpos_to_joints22(g1, bad, fps=50.0)


def test_the_stance_is_an_upright_human_facing_x(g1):
    j = qpos_to_joints22(g1, stance_qpos(g1, 5), fps=50.0)[0]
    assert tuple(k[0] for k in KEYPOINT_BODIES) == hm.JOINT_NAMES
    assert j[hm.PELVIS, 2] == pytest.approx(g1.nominal_pelvis_height)
    # Up the chain in z, left on +y, toes ahead (+x) of the ankles, about on the floor.
    assert j[hm.L_ANKLE, 2] < j[hm.L_KNEE, 2] < j[hm.L_HIP, 2] < j[hm.SPINE3, 2] < j[hm.HEAD, 2]
    assert j[hm.L_HIP, 1] > 0 > j[hm.R_HIP, 1] and j[hm.L_SHOULDER, 1] > 0 > j[hm.R_SHOULDER, 1]
    assert j[hm.L_FOOT, 0] - j[hm.L_ANKLE, 0] > 0.05
    assert abs(j[hm.L_FOOT, 2]) < 0.03
    assert hm.facing_yaw(j) == pytest.approx(0.0, abs=0.02)


def test_the_base_pose_moves_every_joint_rigidly(g1):
    q = stance_qpos(g1, 2)
    yaw = 0.7
    q[1, 0:3] += (1.0, -2.0, 0.1)
    q[1, 3:7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    a, b = qpos_to_joints22(g1, q, fps=20.0)
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    base = q[0, 0:3]
    np.testing.assert_allclose(b, (a - base) @ rot.T + base + (1.0, -2.0, 0.1), atol=1e-9)


def test_resampling_is_linear_in_time():
    t = np.arange(11) / 50.0
    j = np.broadcast_to(t[:, None, None], (11, 22, 3)) * np.array([1.0, 2.0, 3.0])
    out = resample_joints(j, 50.0, 20.0)
    assert out.shape == (4, 22, 3)
    np.testing.assert_allclose(out[:, 0, 0], np.arange(4) / 20.0, atol=1e-12)


@pytest.fixture(scope="module")
def cmu_retargeted(g1):
    if not CMU.is_dir():
        pytest.skip(f"{CMU} is absent (a user's clone has no ../shared test data)")
    from s3.retarget.position_matching import PositionMatchingRetargeter
    from s3.retarget.robot_to_human import qpos_from_reference
    retargeter = PositionMatchingRetargeter(g1)
    backend = make_backend("file", root=CMU)
    out = {}
    for name in ("07_01", "13_32"):
        clip = backend.generate(str(CMU / f"{name}.bvh"), 0)
        ref = retargeter.retarget(clip)
        qpos = qpos_from_reference(g1, ref.joint_pos, ref.base_pos, ref.base_quat)
        targets = retargeter.scaled_targets(clip.joints, clip.fps, clip.ballistic).keypoints
        out[name] = (clip, ref, qpos_to_joints22(g1, qpos, ref.fps), targets)
    return out


def root_aligned(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = min(len(a), len(b))
    return np.linalg.norm((a[:n] - a[:n, :1]) - (b[:n] - b[:n, :1]), axis=-1)


def test_cmu_reference_projects_onto_its_scaled_source(cmu_retargeted):
    # Measured (position retargeter): mean 2.6 cm (07_01 walk), 2.2 cm (13_32); the hips
    # (the G1's are 4 cm wider than the scaled human's) and collars are the largest.
    for name, (clip, ref, joints, targets) in cmu_retargeted.items():
        assert joints.shape == (int(np.floor(ref.num_frames * 20 / 50 + 0.5)), 22, 3)
        assert abs(joints.shape[0] - clip.num_frames) <= 1
        err = root_aligned(joints, targets)
        print(f"{name}: root-aligned distance to the scaled source mean {err.mean() * 100:.1f} "
              f"cm, p95 {np.percentile(err, 95) * 100:.1f} cm")
        assert err.mean() < 0.04, name
        assert np.percentile(err, 95) < 0.08, name


def test_cmu_reference_at_humanml3d_scale(cmu_retargeted):
    # Both through the evaluator's conversion (onto HumanML3D's skeleton) and back: the
    # projected reference stays near the source. Measured mean 3.9 cm (07_01), 3.2 cm (13_32).
    for name, (clip, _, joints, _) in cmu_retargeted.items():
        src = F.recover_from_ric(motion_features(clip.joints))
        proj = F.recover_from_ric(motion_features(joints))
        err = root_aligned(src, proj)
        print(f"{name}: at HumanML3D scale, mean {err.mean() * 100:.1f} cm")
        assert err.mean() < 0.05, name


# --- the feature conversion, features -> joints -> features ----------------------------------

@pytest.mark.parametrize("prompt", ["a person walks forward", "a person walks in a circle"])
def test_features_recover_and_convert_back(prompt):
    # The other direction of the round trip that s3_generator's tests check (joints ->
    # features -> joints): features of a clip, recovered to joints, give the same features.
    # The circle turns past 180 degrees, so both use continuous_yaw (the original's glitch
    # there is in humanml3d_features' doc). The heading is Gaussian-smoothed (sigma 20
    # frames) over a clip one frame shorter the second time: that is what is left.
    # Measured: root channels 2.4e-6, ric 3.2e-5 m, rot6d 1.1e-4, velocities 3.2e-6.
    walk = make_backend("procedural").generate(prompt, 0).joints
    feats = F.joints_to_features(hm.zup_to_yup(walk), continuous_yaw=True)
    joints = F.recover_from_ric(feats)                    # (T - 1, 22, 3), canonical frame
    again = F.joints_to_features(joints, continuous_yaw=True)
    n = again.shape[0]
    assert n == walk.shape[0] - 2
    for part, bound in ((F.ROOT_ROT_VEL, 1e-5), (F.ROOT_LIN_VEL, 1e-5), (F.ROOT_Y, 1e-12),
                        (F.RIC, 1e-4), (F.ROT6D, 5e-4), (F.LOCAL_VEL, 1e-5)):
        np.testing.assert_allclose(again[:, part], feats[:n, part], atol=bound, rtol=0)
    np.testing.assert_array_equal(again[:, F.FOOT_CONTACT], feats[:n, F.FOOT_CONTACT])
