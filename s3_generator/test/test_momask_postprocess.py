"""MoMask's joint post-processing: HumanML3D's 263-d features (both ways) and the foot-IK refit.

``s3.humanml3d_features``: joints -> features -> joints round trips on synthetic and CMU
motion, batching, the feature layout. ``s3.momask.foot_ik``: template bone lengths,
foot locking, near-identity refits, bad input.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from s3 import humanml3d as h
from s3 import humanml3d_features as F
from s3.generation.file import FileBackend
from s3.momask import foot_ik as K

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
CMU = SHARED / "data" / "cmu"
CMU_NAMES = ("07_01", "09_01", "111_10", "111_37", "13_32", "16_27")


# --- synthetic motion -------------------------------------------------------------------------

def _rot_x(a: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations by ``a`` rad about +X (the subject's left): + tips +Y toward +Z."""
    c, s = np.cos(a), np.sin(a)
    m = np.zeros(np.shape(a) + (3, 3))
    m[..., 0, 0] = 1.0
    m[..., 1, 1], m[..., 1, 2], m[..., 2, 1], m[..., 2, 2] = c, -s, s, c
    return m


def _rot_y(a: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations by ``a`` rad about +Y (up): + turns +Z toward +X."""
    c, s = np.cos(a), np.sin(a)
    m = np.zeros(np.shape(a) + (3, 3))
    m[..., 1, 1] = 1.0
    m[..., 0, 0], m[..., 0, 2], m[..., 2, 0], m[..., 2, 2] = c, s, -s, c
    return m


def _fk(offsets: np.ndarray, parents: np.ndarray, local: np.ndarray,
        root: np.ndarray) -> np.ndarray:
    """(T, J, 3) positions from offsets (J, 3), local rotations (T, J, 3, 3), root (T, 3)."""
    n, joints = local.shape[:2]
    glob = np.empty_like(local)
    pos = np.empty((n, joints, 3))
    glob[:, 0], pos[:, 0] = local[:, 0], root
    for j in range(1, joints):
        p = parents[j]
        pos[:, j] = pos[:, p] + glob[:, p] @ offsets[j]
        glob[:, j] = glob[:, p] @ local[:, j]
    return pos


def _humanml3d_walk(frames: int = 120, turn_deg_s: float = 25.0, yaw0_deg: float = 127.0,
                    start=(0.7, 0.05, -1.3)) -> np.ndarray:
    """(T, 22, 3) m, Y-up: HumanML3D's skeleton walking 1.2 m/s while turning, 20 fps.

    Bone lengths ``h.BONE_LENGTHS``, rest directions ``F.RAW_OFFSETS`` except the head (up)
    and toes (forward-down); legs and arms swing at 1 stride/s, the swing knee bends, the
    torso twists. Starts at ``start`` (floor 5 cm up) facing ``yaw0_deg`` from +Z.
    """
    t = np.arange(frames) / 20.0
    phase = 2 * np.pi * t
    dirs = F.RAW_OFFSETS.copy()
    dirs[h.HEAD] = (0, 1, 0)
    dirs[[h.L_FOOT, h.R_FOOT]] = np.array([0, -0.4, 0.92]) / np.linalg.norm([0, -0.4, 0.92])
    offsets = h.BONE_LENGTHS[:, None] * dirs
    local = np.tile(np.eye(3), (frames, 22, 1, 1))
    yaw = np.radians(yaw0_deg) + np.radians(turn_deg_s) * t
    local[:, 0] = _rot_y(yaw) @ _rot_x(0.05 * np.sin(2 * phase))
    swing = 0.45 * np.sin(phase)
    local[:, h.L_HIP] = _rot_x(-swing)
    local[:, h.R_HIP] = _rot_x(swing)
    local[:, h.L_KNEE] = _rot_x(0.6 * np.clip(np.sin(phase - 1.2), 0, None))
    local[:, h.R_KNEE] = _rot_x(0.6 * np.clip(np.sin(phase - 1.2 + np.pi), 0, None))
    local[:, h.SPINE3] = _rot_y(0.15 * np.sin(phase))
    local[:, 16] = _rot_x(0.5 * np.sin(phase))                 # left shoulder joint
    local[:, 17] = _rot_x(-0.5 * np.sin(phase))
    local[:, h.L_ELBOW] = _rot_x(-0.3 - 0.2 * np.sin(phase))
    local[:, h.R_ELBOW] = _rot_x(-0.3 + 0.2 * np.sin(phase))
    heading = np.stack([np.sin(yaw), np.zeros_like(yaw), np.cos(yaw)], axis=1)
    root = np.asarray(start) + np.cumsum(1.2 / 20.0 * heading, axis=0)
    root[:, 1] = start[1] + 0.93 + 0.02 * np.cos(2 * phase)
    return _fk(offsets, h.PARENTS, local, root)


def _template_clip(local_bvh: np.ndarray, root: np.ndarray) -> np.ndarray:
    """(T, 22, 3) SMPL order: FK of MoMask's template skeleton (local rotations in BVH order)."""
    return _fk(K.TEMPLATE_OFFSETS, K.BVH_PARENTS, local_bvh, root)[:, K.BVH_TO_SMPL]


def _template_walk(frames: int = 80, pitch: float = 0.0, speed: float = 0.8) -> np.ndarray:
    """(T, 22, 3) m, Y-up: the template skeleton walking along +Z with planted stance feet.

    1 stride/s, 60 % stance; the pelvis glides at ``speed`` m/s, 0.84 m high. Each leg is
    solved analytically (rotations about X only, so the hip -> knee -> ankle chain is a planar
    two-link problem in Y-Z): in stance the ankle stays on its footprint, in swing it arcs
    8 cm up to the next one. The foot keeps a fixed pitch (``pitch`` rad, + = toe down) and
    its toe touches y = 0 in stance: flat feet (0) put the ankle ~5 cm up, under the 6 cm
    contact height; 0.3 rad lifts it to ~8.5 cm.
    """
    t = np.arange(frames) / 20.0
    off = K.TEMPLATE_OFFSETS
    local = np.tile(np.eye(3), (frames, 22, 1, 1))
    root = np.stack([np.zeros(frames), np.full(frames, 0.84), speed * t], axis=1)
    duty = 0.6
    for hip, knee, ankle, toe, shift in ((1, 2, 3, 4, 0.0), (5, 6, 7, 8, 0.5)):  # BVH indices
        thigh, shin = off[knee, 1:], off[ankle, 1:]                 # (y, z) parts
        a, b = np.linalg.norm(thigh), np.linalg.norm(shin)
        ankle_y = -(_rot_x(np.array(pitch)) @ off[toe])[1]          # toe on y = 0
        cycle = t + shift
        step, s = np.floor(cycle), cycle - np.floor(cycle)

        def footprint(k: np.ndarray) -> np.ndarray:                 # ankle z of stance k
            return speed * (k - shift + duty / 2) + off[hip, 2] + thigh[1] + shin[1]

        u = np.clip((s - duty) / (1 - duty), 0.0, 1.0)              # swing progress
        z = footprint(step) + (footprint(step + 1) - footprint(step)) * (1 - np.cos(np.pi * u)) / 2
        y = ankle_y + 0.08 * np.sqrt(np.sin(np.pi * u))
        d = np.stack([y, z], axis=1) - (root + off[hip])[:, 1:]
        dist = np.linalg.norm(d, axis=1)
        assert dist.max() < 0.99 * (a + b)                          # reachable
        bend = np.arccos((dist ** 2 - a ** 2 - b ** 2) / (2 * a * b))  # knee forward
        thigh_dir = (np.arctan2(d[:, 1], d[:, 0])
                     - np.arctan2(b * np.sin(bend), a + b * np.cos(bend)))
        hip_rot = thigh_dir - np.arctan2(thigh[1], thigh[0])
        knee_rot = thigh_dir + bend - np.arctan2(shin[1], shin[0]) - hip_rot
        local[:, hip], local[:, knee] = _rot_x(hip_rot), _rot_x(knee_rot)
        local[:, ankle] = _rot_x(pitch - hip_rot - knee_rot)
    return _template_clip(local, root)


def _skate(joints: np.ndarray, feet: tuple[int, ...], per_frame: float = 0.012) -> np.ndarray:
    """``joints`` with the ``feet`` joints (SMPL) sliding along +Z in their contact runs.

    The slide is ``per_frame`` m/frame and zero-mean over each run (of the toe on that side),
    so locking a run to its mean gives back the clean footprint.
    """
    out = joints.copy()
    contact = K.foot_contacts(joints)
    for toe_column, side in ((1, (h.L_ANKLE, h.L_FOOT)), (3, (h.R_ANKLE, h.R_FOOT))):
        edges = np.diff(np.r_[0, contact[:, toe_column].astype(int), 0])
        for start, stop in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
            i = np.arange(stop - start)
            for j in side:
                if j in feet:
                    out[start:stop, j, 2] += per_frame * (i - i.mean())
    return out


def _runs(fixed: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of each run of True."""
    edges = np.diff(np.r_[0, fixed.astype(int), 0])
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def _template_standing(frames: int = 60) -> np.ndarray:
    """(T, 22, 3) m, template skeleton standing with planted feet, waving and bending.

    The toes rest on y = 0 and the feet are pitched toe-down so the ankles stay above the
    6 cm contact height: only the toes lock, in place.
    """
    t = np.arange(frames) / 20.0
    local = np.tile(np.eye(3), (frames, 22, 1, 1))
    local[:, 3] = local[:, 7] = _rot_x(np.full(frames, 0.2))   # feet toe-down
    local[:, 10] = _rot_x(0.3 * np.sin(2 * np.pi * 0.5 * t))   # Spine1 bends
    local[:, 15] = _rot_x(-1.2 - 0.6 * np.sin(2 * np.pi * t))  # LeftArm waves
    local[:, 16] = _rot_x(-0.8 + 0.4 * np.sin(2 * np.pi * t))
    local[:, 19] = _rot_y(0.3 * np.sin(np.pi * t))             # RightArm
    clip = _template_clip(local, np.zeros((frames, 3)))
    return clip - np.array([0.0, clip[0, [h.L_FOOT, h.R_FOOT], 1].min(), 0.0])


@pytest.fixture(scope="module")
def cmu_yup() -> dict[str, np.ndarray]:
    """The CMU test clips as (T, 22, 3) Y-up joints (the file backend gives them Z-up)."""
    if not CMU.is_dir():
        pytest.skip(f"CMU test clips not found: {CMU} is absent (shared/ is not beside the repo)")
    backend = FileBackend(CMU)
    clips = {}
    for name in CMU_NAMES:
        z = backend.generate(f"{name}.bvh", 0).joints
        clips[name] = np.stack([z[..., 1], z[..., 2], z[..., 0]], axis=-1)  # inverse yup_to_zup
        np.testing.assert_allclose(h.yup_to_zup(clips[name]), z)
    return clips


# --- feature layout ---------------------------------------------------------------------------

def test_feature_layout_slices():
    parts = [F.ROOT_ROT_VEL, F.ROOT_LIN_VEL, F.ROOT_Y, F.RIC, F.ROT6D, F.LOCAL_VEL,
             F.FOOT_CONTACT]
    assert [p.stop - p.start for p in parts] == [1, 2, 1, 63, 126, 66, 4]
    assert parts[0].start == 0 and parts[-1].stop == F.FEATURE_DIM == 263
    assert all(a.stop == b.start for a, b in zip(parts, parts[1:]))
    assert F.CONTACT_JOINTS == (h.L_ANKLE, h.L_FOOT, h.R_ANKLE, h.R_FOOT)


def test_features_shape_and_channels():
    joints = _humanml3d_walk()
    feats = F.joints_to_features(joints)
    g = F.canonicalize(joints)
    assert feats.shape == (len(joints) - 1, 263) and feats.dtype == np.float64
    contact = feats[:, F.FOOT_CONTACT]
    assert set(np.unique(contact)) == {0.0, 1.0}
    step_sq = ((g[1:, list(F.CONTACT_JOINTS)] - g[:-1, list(F.CONTACT_JOINTS)]) ** 2).sum(-1)
    np.testing.assert_array_equal(contact, step_sq < F.FEET_THRESHOLD)
    np.testing.assert_allclose(feats[:, F.ROOT_Y][:, 0], g[:-1, 0, 1], atol=1e-12)
    rot = feats[:, F.ROT6D].reshape(-1, 21, 2, 3)                # two matrix columns per joint
    np.testing.assert_allclose(np.linalg.norm(rot, axis=-1), 1.0, atol=1e-9)
    np.testing.assert_allclose((rot[..., 0, :] * rot[..., 1, :]).sum(-1), 0.0, atol=1e-9)
    # RIC: pelvis-relative in XZ, absolute Y
    ric = feats[:, F.RIC].reshape(-1, 21, 3)
    np.testing.assert_allclose(ric[..., 1], g[:-1, 1:, 1], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ric[..., [0, 2]], axis=-1),
                               np.linalg.norm(g[:-1, 1:, [0, 2]] - g[:-1, :1, [0, 2]], axis=-1),
                               atol=1e-12)


def test_root_rotation_velocity_is_minus_half_the_yaw_step():
    turn = 40.0  # deg/s about +Y: 2 deg per frame, 180 deg reached at frame 90
    feats = F.joints_to_features(_humanml3d_walk(frames=160, turn_deg_s=turn))
    # Away from the ends (the heading is smoothed with sigma 20 frames; frame 0 is forced to
    # the identity) the channel is minus half the per-frame heading change, in radians: it is
    # the change of the rotation that turns the body back to +Z.
    half_step = np.radians(turn / 20.0) / 2
    np.testing.assert_allclose(feats[40:80, 0], -half_step, rtol=0.05)
    assert feats[0, 0] != pytest.approx(-half_step, rel=0.05)


def test_turning_past_180_degrees_glitch_and_continuous_yaw():
    # HumanML3D's root quaternions are not continuous in time: where the heading passes
    # 180 deg from frame 0's (here ~frame 89 of a 40 deg/s turn) one yaw step flips sign and
    # recover_from_ric is off from there, as with the original code. continuous_yaw fixes it.
    joints = _humanml3d_walk(frames=140, turn_deg_s=40.0)
    plain = F.joints_to_features(joints)
    fixed = F.joints_to_features(joints, continuous_yaw=True)
    differ = np.flatnonzero(np.abs(plain - fixed).max(axis=1) > 1e-12)
    assert len(differ) == 1 and 80 < differ[0] < 100
    assert plain[differ[0], 0] == pytest.approx(-fixed[differ[0], 0])
    np.testing.assert_array_equal(plain[:, 1:], fixed[:, 1:])        # only that channel
    expected = F.canonicalize(joints)[:-1]
    assert np.abs(F.recover_from_ric(plain) - expected).max() > 0.05
    assert np.abs(F.recover_from_ric(fixed) - expected).max() < 1e-9


def test_canonicalize_floor_origin_and_facing():
    g = F.canonicalize(_humanml3d_walk())
    assert g[..., 1].min() == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(g[0, 0, [0, 2]], 0.0, atol=1e-12)
    across = (g[0, h.R_HIP] - g[0, h.L_HIP]) + (g[0, h.R_SHOULDER] - g[0, h.L_SHOULDER])
    forward = np.cross([0.0, 1.0, 0.0], across)
    assert forward[2] > 0 and abs(forward[0]) < 1e-9 * np.linalg.norm(forward)
    assert g[0, h.L_HIP, 0] > g[0, h.R_HIP, 0]                   # left on +X


def test_facing_minus_z_exactly_is_not_nan():
    # Frame 0 faces exactly -Z: the original's between-vectors quaternion is 0/0 there and
    # every feature comes out NaN; here the body is turned by pi about +Y.
    joints = _humanml3d_walk(yaw0_deg=0.0, turn_deg_s=10.0) * np.array([-1.0, 1.0, -1.0])
    g = F.canonicalize(joints)
    assert np.isfinite(g).all()
    assert g[10, 0, 2] > 0.3 and abs(g[10, 0, 0]) < 0.05              # walks toward +Z
    feats = F.joints_to_features(joints, retarget=True)
    assert np.isfinite(feats).all()
    back = F.recover_from_ric(feats)
    assert np.abs(back - F.canonicalize(joints, retarget=True)[:-1]).max() < 1e-9


# --- round trips ------------------------------------------------------------------------------

def test_round_trip_synthetic_walk_and_turn():
    joints = _humanml3d_walk()
    back = F.recover_from_ric(F.joints_to_features(joints))
    expected = F.canonicalize(joints)[:-1]
    assert back.shape == expected.shape == (len(joints) - 1, 22, 3)
    assert np.abs(back - expected).max() < 1e-5
    # canonicalize is a rigid motion of the input: distances are kept
    d_in = np.linalg.norm(joints[:, 15] - joints[:, 10], axis=-1)
    d_out = np.linalg.norm(F.canonicalize(joints)[:, 15] - F.canonicalize(joints)[:, 10], axis=-1)
    np.testing.assert_allclose(d_in, d_out, atol=1e-12)


def test_round_trip_with_uniform_skeleton():
    joints = _humanml3d_walk() * 1.15                            # a taller subject
    g = F.canonicalize(joints, retarget=True)
    np.testing.assert_allclose(h.bone_lengths(g)[:, 1:], np.tile(h.BONE_LENGTHS[1:], (len(g), 1)),
                               atol=1e-9)
    back = F.recover_from_ric(F.joints_to_features(joints, retarget=True))
    assert np.abs(back - g[:-1]).max() < 1e-5


def test_uniform_skeleton_keeps_directions_and_scales_root():
    joints = _humanml3d_walk() * 0.9
    out = F.uniform_skeleton(joints)
    bones_in = joints[:, 1:] - joints[:, h.PARENTS[1:]]
    bones_out = out[:, 1:] - out[:, h.PARENTS[1:]]
    unit = lambda v: v / np.linalg.norm(v, axis=-1, keepdims=True)  # noqa: E731
    np.testing.assert_allclose(unit(bones_out), unit(bones_in), atol=1e-9)
    np.testing.assert_allclose(out[:, 0], joints[:, 0] / 0.9, atol=1e-9)  # leg ratio 1/0.9


def test_round_trip_cmu(cmu_yup):
    for name, joints in cmu_yup.items():
        back = F.recover_from_ric(F.joints_to_features(joints))
        err = np.abs(back - F.canonicalize(joints)[:-1]).max()
        assert err < 1e-5, (name, err)
        back = F.recover_from_ric(F.joints_to_features(joints, retarget=True))
        err = np.abs(back - F.canonicalize(joints, retarget=True)[:-1]).max()
        assert err < 1e-5, (name, err)


def test_recover_from_ric_batched():
    a = F.joints_to_features(_humanml3d_walk(frames=50))
    b = F.joints_to_features(_humanml3d_walk(frames=50, turn_deg_s=-25.0, yaw0_deg=10.0))
    c = F.joints_to_features(_humanml3d_walk(frames=50, turn_deg_s=0.0, start=(0, 0, 0)))
    single = [F.recover_from_ric(x) for x in (a, b, c)]
    batch = F.recover_from_ric(np.stack([a, b, c]))
    assert batch.shape == (3, 49, 22, 3)
    for got, want in zip(batch, single):
        np.testing.assert_allclose(got, want, atol=1e-12)
    nested = F.recover_from_ric(np.stack([a, b, c, a]).reshape(2, 2, 49, 263))
    np.testing.assert_allclose(nested.reshape(4, 49, 22, 3)[3], single[0], atol=1e-12)
    # float32 features (as a network gives them) work too
    np.testing.assert_allclose(F.recover_from_ric(a.astype(np.float32)), single[0], atol=1e-4)


def test_feature_functions_reject_bad_input():
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        F.joints_to_features(np.zeros((10, 21, 3)))
    with pytest.raises(ValueError, match="at least 2 frames"):
        F.joints_to_features(_humanml3d_walk()[:1])
    bad = _humanml3d_walk()
    bad[3, 4, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        F.joints_to_features(bad)
    with pytest.raises(ValueError, match="features must be"):
        F.recover_from_ric(np.zeros((10, 50)))
    bad = _humanml3d_walk()
    bad[7, h.L_FOOT] = bad[7, h.L_ANKLE]
    with pytest.raises(ValueError, match="left_ankle -> left_foot has zero length at frame 7"):
        F.joints_to_features(bad)
    with pytest.raises(ValueError, match="target_offsets"):
        F.uniform_skeleton(_humanml3d_walk(), np.zeros((21, 3)))


# --- foot IK refit ----------------------------------------------------------------------------

def test_template_constants():
    assert K.BVH_TO_SMPL.tolist() == [0, 1, 5, 9, 2, 6, 10, 3, 7, 11, 4, 8, 12, 14, 18, 13, 15,
                                      19, 16, 20, 17, 21]
    np.testing.assert_array_equal(K.SMPL_TO_BVH[K.BVH_TO_SMPL], np.arange(22))
    # the template's hierarchy is HumanML3D's, reordered
    for b in range(1, 22):
        assert h.PARENTS[K.SMPL_TO_BVH[b]] == K.SMPL_TO_BVH[K.BVH_PARENTS[b]]
    assert len(K.BVH_NAMES) == 22 and K.BVH_NAMES[K.BVH_TO_SMPL[h.L_FOOT]] == "LeftToe"
    legs = np.linalg.norm(K.TEMPLATE_OFFSETS[[2, 3]], axis=-1).sum()
    assert 0.75 < legs < 0.8                                     # thigh + shank, m


def _template_bones() -> np.ndarray:
    """(21,) m, template bone lengths in SMPL order (joints 1..21)."""
    return np.linalg.norm(K.TEMPLATE_OFFSETS, axis=-1)[K.BVH_TO_SMPL][1:]


@pytest.mark.parametrize("foot_ik", [True, False])
def test_refit_has_template_bone_lengths(foot_ik):
    joints = F.canonicalize(_humanml3d_walk())
    out = K.refit_to_template(joints, iterations=20, foot_ik=foot_ik)
    assert out.shape == joints.shape and out.dtype == np.float64
    np.testing.assert_allclose(h.bone_lengths(out)[:, 1:],
                               np.tile(_template_bones(), (len(out), 1)), atol=1e-9)
    np.testing.assert_allclose(out[:, 0], joints[:, 0], atol=1e-12)  # the pelvis is the input's


def test_foot_contacts_thresholds():
    joints = _template_standing()
    contact = K.foot_contacts(joints)
    assert contact.shape == (len(joints), 4) and contact.dtype == bool
    assert contact[:, [1, 3]].all() and not contact[:, [0, 2]].any()  # toes down, ankles up
    lifted = joints + np.array([0.0, 0.035, 0.0])
    assert not K.foot_contacts(lifted).any()
    fast = joints.copy()
    fast[::2, h.L_FOOT, 2] += 0.5                                 # 0.25 m^2 steps > 0.2
    assert not K.foot_contacts(fast)[:-1, 1].any()


def test_lock_feet_pins_contact_runs():
    clean = _template_walk()
    joints = _skate(clean, (h.L_ANKLE, h.L_FOOT, h.R_ANKLE, h.R_FOOT))
    contact = K.foot_contacts(joints)
    assert 0.5 < contact.mean() < 0.8 and (contact == K.foot_contacts(clean)).all()
    locked = K.lock_feet(joints)
    for column, joint in enumerate(K.FOOT_JOINTS_SMPL):
        runs = _runs(contact[:, column])
        assert len(runs) >= 3
        for start, stop in runs:
            seg = locked[start:stop, joint]
            np.testing.assert_allclose(seg, np.broadcast_to(seg[0], seg.shape), atol=1e-12)
            assert np.abs(seg[:, 1]).max() < 1e-12                   # force_on_floor
            np.testing.assert_allclose(seg[0, [0, 2]], clean[start:stop, joint, [0, 2]].mean(0),
                                       atol=1e-12)
    others = [j for j in range(22) if j not in K.FOOT_JOINTS_SMPL]
    np.testing.assert_allclose(locked[:, others], joints[:, others], atol=1e-12)  # floor is 0


def test_lock_feet_blends_the_frames_after_a_run():
    joints = _template_standing()
    joints[30:, h.L_FOOT, 1] += 0.2                                 # left toe up from frame 30
    locked = K.lock_feet(joints)
    planted = joints[:30, h.L_FOOT].mean(0) * [1, 0, 1]
    np.testing.assert_allclose(locked[:30, h.L_FOOT], np.tile(planted, (30, 1)), atol=1e-12)
    for d in range(1, 8):                                           # distance to the run
        w = max(2 * ((d + 1) / 6) ** 3 - 3 * ((d + 1) / 6) ** 2 + 1, 0.0) if d <= 5 else 0.0
        want = (1 - w) * joints[29 + d, h.L_FOOT] + w * planted
        np.testing.assert_allclose(locked[29 + d, h.L_FOOT], want, atol=1e-12)
    # the frame next to the run moves only alpha(2/6) = 74 % of the way (MoMask's weights)
    assert 2 * (2 / 6) ** 3 - 3 * (2 / 6) ** 2 + 1 == pytest.approx(0.7407, abs=1e-4)


def _steps_in_runs(joints: np.ndarray, contact: np.ndarray, column: int) -> np.ndarray:
    """m, per-frame displacement of a foot joint between consecutive contact frames."""
    joint = K.FOOT_JOINTS_SMPL[column]
    inside = contact[1:, column] & contact[:-1, column]
    return np.linalg.norm(np.diff(joints[:, joint], axis=0), axis=-1)[inside]


def test_foot_ik_pins_skating_toes_exactly():
    # Toe-down feet: only the toes are in contact (ankles above 6 cm); skating toes are put
    # back on their footprints, on the floor, and the IK reaches them.
    clean = _template_walk(pitch=0.3)
    joints = _skate(clean, (h.L_FOOT, h.R_FOOT))
    contact = K.foot_contacts(joints)
    assert not contact[:, [0, 2]].any() and contact[:, [1, 3]].mean() > 0.5
    out = K.refit_to_template(joints, iterations=100, foot_ik=True)
    free = K.refit_to_template(joints, iterations=100, foot_ik=False)
    for column in (1, 3):
        joint = K.FOOT_JOINTS_SMPL[column]
        assert _steps_in_runs(free, contact, column).mean() > 0.008   # it skates ~1 cm/frame
        assert _steps_in_runs(out, contact, column).max() < 1e-4
        assert np.abs(out[contact[:, column], joint, 1]).max() < 1e-4
        np.testing.assert_allclose(out[contact[:, column], joint],
                                   clean[contact[:, column], joint], atol=1e-4)


def test_foot_ik_pins_skating_flat_feet():
    # Flat feet: ankles and toes are in contact and skate. MoMask locks both on y = 0, which
    # the template's ankle (5 cm above its toe) cannot reach, so the pin is not exact: the
    # skating drops from 12 mm to ~2 mm per frame and the toes stay within ~1 cm of the floor.
    joints = _skate(_template_walk(), (h.L_ANKLE, h.L_FOOT, h.R_ANKLE, h.R_FOOT))
    contact = K.foot_contacts(joints)
    assert contact.mean() > 0.5
    out = K.refit_to_template(joints, iterations=100, foot_ik=True)
    free = K.refit_to_template(joints, iterations=100, foot_ik=False)
    for column, joint in enumerate(K.FOOT_JOINTS_SMPL):
        before = _steps_in_runs(free, contact, column)
        after = _steps_in_runs(out, contact, column)
        assert before.mean() > 0.01
        assert after.mean() < 0.25 * before.mean() and after.max() < 0.005
    toes = out[:, [h.L_FOOT, h.R_FOOT], 1][contact[:, [1, 3]]]
    assert np.abs(toes).max() < 0.015


def test_refit_is_near_identity_on_a_template_clip():
    joints = _template_standing()
    for foot_ik in (True, False):
        out = K.refit_to_template(joints, iterations=100, foot_ik=foot_ik)
        err = np.linalg.norm(out - joints, axis=-1)
        assert err.mean() < 5e-4 and err.max() < 5e-3, (foot_ik, err.mean(), err.max())
    walk = _template_walk()
    err = np.linalg.norm(K.refit_to_template(walk, foot_ik=False) - walk, axis=-1)
    assert err.mean() < 5e-5 and err.max() < 5e-4
    # With foot_ik and toe-down feet (only toes in contact) the stance frames are kept, but
    # swing frames within 5 frames of a stance are blended toward the footprint (remove_fs).
    walk = _template_walk(pitch=0.3)
    out = K.refit_to_template(walk, foot_ik=True)
    contact = K.foot_contacts(walk)
    for column in (1, 3):
        joint, fixed = K.FOOT_JOINTS_SMPL[column], contact[:, column]
        assert np.linalg.norm(out[fixed, joint] - walk[fixed, joint], axis=-1).max() < 1e-4
        assert np.linalg.norm(out[~fixed, joint] - walk[~fixed, joint], axis=-1).max() > 0.03
    # Flat feet: the locked ankles are put on y = 0, 5 cm below where the template's ankle
    # can be, and the stance feet move by up to ~3 cm.
    flat = _template_walk()
    contact = K.foot_contacts(flat)
    out = K.refit_to_template(flat, foot_ik=True)
    ankles = np.linalg.norm(out[:, [h.L_ANKLE, h.R_ANKLE]] - flat[:, [h.L_ANKLE, h.R_ANKLE]],
                            axis=-1)[contact[:, [0, 2]]]
    assert 0.01 < ankles.max() < 0.05


def test_refit_keeps_the_input_pelvis_when_the_floor_is_off():
    # MoMask copies the pelvis before subtracting the floor estimate from the IK targets.
    joints = _template_standing() + np.array([0.0, 0.02, 0.0])
    out = K.refit_to_template(joints, iterations=30, foot_ik=True)
    np.testing.assert_allclose(out[:, 0], joints[:, 0], atol=1e-12)
    locked = K.lock_feet(joints)
    np.testing.assert_allclose(locked[:, 0, 1], joints[:, 0, 1] - 0.02, atol=1e-9)


def test_refit_input_types_and_no_mutation():
    joints = _template_walk(frames=30)
    copy = joints.copy()
    out64 = K.refit_to_template(joints, iterations=10)
    np.testing.assert_array_equal(joints, copy)
    out32 = K.refit_to_template(joints.astype(np.float32), iterations=10)
    assert out32.dtype == np.float64 and np.abs(out32 - out64).max() < 1e-4
    assert K.refit_to_template(joints[:1], iterations=5, foot_ik=False).shape == (1, 22, 3)
    np.testing.assert_allclose(K.refit_to_template(joints, iterations=0, foot_ik=False)[:, 0],
                               joints[:, 0])


def test_refit_rejects_bad_input():
    joints = _template_walk(frames=20)
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        K.refit_to_template(joints[:, :21])
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        K.refit_to_template(joints.reshape(20, 66))
    bad = joints.copy()
    bad[5, 3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        K.refit_to_template(bad)
    bad[5, 3, 0] = np.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        K.refit_to_template(bad, foot_ik=False)
    with pytest.raises(ValueError, match="at least 2 frames"):
        K.refit_to_template(joints[:1], foot_ik=True)
    with pytest.raises(ValueError, match="iterations"):
        K.refit_to_template(joints, iterations=-1)
    with pytest.raises(ValueError, match="numeric"):
        K.refit_to_template(np.full((4, 22, 3), "a"))


def test_refit_cmu_recovered_joints(cmu_yup):
    # The MoMask path: features -> recover_from_ric -> refit. (On these clips the floor
    # estimate is 0.2-3 cm and flat-foot contacts are common, so the lock only trims skating
    # a little: checked here is the skeleton and the pelvis, agreement is in the report.)
    for name, joints in cmu_yup.items():
        rec = F.recover_from_ric(F.joints_to_features(joints))
        for foot_ik in (True, False):
            out = K.refit_to_template(rec, iterations=30, foot_ik=foot_ik)
            assert np.isfinite(out).all(), name
            np.testing.assert_allclose(h.bone_lengths(out)[:, 1:],
                                       np.tile(_template_bones(), (len(out), 1)), atol=1e-9)
            np.testing.assert_allclose(out[:, 0], rec[:, 0], atol=1e-12)
            err = np.linalg.norm(out - rec, axis=-1).mean()
            assert err < 0.1, (name, foot_ik, err)


def test_refit_speed_196_frames_100_iterations():
    joints = _skate(_template_walk(frames=196), (h.L_ANKLE, h.L_FOOT, h.R_ANKLE, h.R_FOOT))
    start = time.perf_counter()
    out = K.refit_to_template(joints, iterations=100, foot_ik=True)
    elapsed = time.perf_counter() - start
    assert out.shape == (196, 22, 3)
    assert elapsed < 5.0, elapsed


def test_refitting_many_clips_at_once_equals_one_by_one():
    from s3.momask.foot_ik import refit_many_to_template, refit_to_template
    rng = np.random.default_rng(3)
    clips = [_skate(_template_walk(frames), (7, 10, 8, 11)) + rng.normal(0, 0.01, (frames, 22, 3))
             for frames in (30, 12, 45)]
    for foot_ik in (True, False):
        together = refit_many_to_template(clips, iterations=20, foot_ik=foot_ik)
        alone = [refit_to_template(c, iterations=20, foot_ik=foot_ik) for c in clips]
        assert [t.shape for t in together] == [c.shape for c in clips]
        for t, a in zip(together, alone):
            np.testing.assert_allclose(t, a, atol=1e-12)
    assert refit_many_to_template([]) == []
