"""HumanML3D's 263-d motion feature vector, from joints and back (research/momask.md 2.3).

Both directions follow the dataset's own pipeline (HumanML3D ``process_file`` and
``recover_from_ric``, also in momask-codes ``utils/motion_process.py``), re-implemented in
float64 numpy. The originals run through torch in float32: they agree to its rounding (joints
~1e-6 m, rotation channels ~3e-5), and to 1e-13 when made to run in float64.

Frame: HumanML3D is **Y-up**, metres, 20 fps; after the normalisation of ``canonicalize`` the
subject faces **+Z** at frame 0 with its left on **+X**.

Feature layout for J = 22 joints (one row per frame pair: T joint frames give T - 1 rows):

=================  =====================================================================
``ROOT_ROT_VEL``   [0] rad/frame, arcsin(q_y) of the per-frame change q of the root rotation
                   (the yaw turning the body to face +Z; q = (cos a, 0, sin a, 0) rotates by
                   2a about +Y): **minus half** the heading's increment about +Y
``ROOT_LIN_VEL``   [1:3] m/frame, root XZ displacement to the next frame, in the next
                   frame's facing frame
``ROOT_Y``         [3] m, pelvis height
``RIC``            [4:67] m, joints 1..21: XZ relative to the pelvis, absolute Y, rotated so
                   the body faces +Z
``ROT6D``          [67:193] joints 1..21: first two columns of each joint's rotation matrix
                   (from the skeleton's inverse kinematics, see ``_skeleton_ik``)
``LOCAL_VEL``      [193:259] m/frame, all 22 joints' displacement to the next frame, rotated
                   by the *current* frame's root rotation
``FOOT_CONTACT``   [259:263] 0/1: L_ankle, L_foot, R_ankle, R_foot; 1 where the squared
                   displacement to the next frame is below ``FEET_THRESHOLD``
=================  =====================================================================

Quirks of the original kept on purpose, so features match the data MoMask was trained on:

* The skeleton IK (``_skeleton_ik``) reads its facing joints in a swapped order
  (``Skeleton.inverse_kinematics_np`` unpacks r_hip, l_hip as l_hip, r_hip): its "across"
  vector is (left hip - right hip) + (right shoulder - left shoulder), the hip part with the
  opposite sign to ``canonicalize``'s. The shoulders dominate, so the heading is still right,
  only noisier.
* That heading is Gaussian-smoothed over time (sigma 20 frames) and frame 0's root rotation is
  forced to the identity, so the root rotation is not exactly the body's facing.
* Root velocity is rotated by the *next* frame's root rotation, local velocities by the
  *current* one.
* The root rotation is the shortest-arc quaternion of each frame on its own (w >= 0), not
  made continuous in time: where the heading passes 180 degrees from frame 0's, the yaw step
  of that frame comes out with the wrong sign, and ``recover_from_ric`` drifts from there
  (HumanML3D's own features of such clips have the same glitch). ``continuous_yaw=True``
  makes the root quaternions continuous first, for an exact round trip of any clip.

Not kept: torch's ``cross`` without ``dim`` picks the first axis of size 3, which breaks the
original on 3-frame clips; and its between-vectors quaternion is 0/0 for opposite vectors, so
a body facing exactly -Z (at frame 0, or at any frame in the retarget's IK) makes every
feature NaN. Both work here (``quat_between`` turns by pi about +Y).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from s3.quaternion import quat_between, quat_conj, quat_mul, quat_rotate, quat_to_matrix

from s3.humanml3d import (BONE_LENGTHS, JOINT_NAMES, L_ANKLE, L_FOOT, L_HIP, L_SHOULDER,
                          NUM_JOINTS, PARENTS, R_ANKLE, R_FOOT, R_HIP, R_KNEE, R_SHOULDER)

FEATURE_DIM = 263
ROOT_ROT_VEL = slice(0, 1)
ROOT_LIN_VEL = slice(1, 3)
ROOT_Y = slice(3, 4)
RIC = slice(4, 4 + (NUM_JOINTS - 1) * 3)
ROT6D = slice(RIC.stop, RIC.stop + (NUM_JOINTS - 1) * 6)
LOCAL_VEL = slice(ROT6D.stop, ROT6D.stop + NUM_JOINTS * 3)
FOOT_CONTACT = slice(LOCAL_VEL.stop, LOCAL_VEL.stop + 4)
assert FOOT_CONTACT.stop == FEATURE_DIM

CONTACT_JOINTS = (L_ANKLE, L_FOOT, R_ANKLE, R_FOOT)
"""Joints of the four contact channels, in channel order (HumanML3D's fid_l then fid_r)."""

FEET_THRESHOLD = 0.002
"""m^2 per frame, squared foot displacement below which a frame is in contact (feet_thre)."""

FORWARD_SMOOTH_SIGMA = 20.0
"""frames, Gaussian sigma applied to the IK heading (``smooth_forward=True``)."""

RAW_OFFSETS = np.array([
    [0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0], [0, 1, 0], [0, -1, 0],
    [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 1],
    [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0]], dtype=float)
"""(22, 3) unit rest direction of each bone, Y-up (t2m_raw_offsets, utils/paramUtil.py).

The IK measures every joint rotation from these directions; arms hang down, head and toes
point forward (+Z).
"""

TARGET_OFFSETS = BONE_LENGTHS[:, None] * RAW_OFFSETS
"""(22, 3) m, the skeleton every HumanML3D clip is retargeted to (``uniform_skeleton``).

The original takes it from clip 000021; all clips share these bone lengths (research 2.1),
so ``BONE_LENGTHS`` along ``RAW_OFFSETS`` rebuilds it without the data set.
"""

# Face joints as process_file uses them: right hip, left hip, right shoulder, left shoulder.
_FACE_JOINTS = (R_HIP, L_HIP, R_SHOULDER, L_SHOULDER)
# Bones whose leg length sets uniform_skeleton's scale (l_idx1, l_idx2 of motion_process.py).
_SCALE_BONES = (R_KNEE, R_ANKLE)
# The IK restarts each kinematic chain from the root rotation (t2m_kinematic_chain starts at 0
# or at spine3): these are the first bones of a chain, whose rotation is relative to the root.
_CHAIN_FIRST = (1, 2, 3, 13, 14)


# --- features -> joints ------------------------------------------------------------------------

def recover_root(features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Root rotation and position integrated from the root channels of ``features``.

    Args:
        features: (..., T, D) with D >= 4 (the root channels of the 263-d vector).
    Returns:
        (rot (..., T, 4) yaw quaternions turning the world so the body faces +Z,
         pos (..., T, 3) m, Y-up pelvis positions; frame 0 at XZ = 0).

    Frame t's yaw is the sum of the yaw steps of frames < t; its XZ the sum of their
    velocities, each turned back into the world by the rotation of the frame it ends at.
    """
    f = np.asarray(features, dtype=np.float64)
    ang = np.zeros(f.shape[:-1])
    ang[..., 1:] = f[..., :-1, 0]
    ang = np.cumsum(ang, axis=-1)
    rot = np.zeros(f.shape[:-1] + (4,))
    rot[..., 0] = np.cos(ang)
    rot[..., 2] = np.sin(ang)
    step = np.zeros(f.shape[:-1] + (3,))
    step[..., 1:, 0] = f[..., :-1, 1]
    step[..., 1:, 2] = f[..., :-1, 2]
    pos = np.cumsum(quat_rotate(quat_conj(rot), step), axis=-2)
    pos[..., 1] = f[..., 3]
    return rot, pos


def recover_from_ric(features: np.ndarray, joints_num: int = NUM_JOINTS) -> np.ndarray:
    """Joint positions from HumanML3D features, through the rotation-invariant channels.

    Args:
        features: (..., T, D) feature rows, D >= 4 + (joints_num - 1) * 3 (263 for 22 joints).
        joints_num: number of joints (22 for HumanML3D).
    Returns:
        (..., T, joints_num, 3) m, Y-up: the pelvis from ``recover_root``, the other joints
        from ``RIC`` turned back by the root rotation and moved by the pelvis XZ.
    """
    f = np.asarray(features, dtype=np.float64)
    need = 4 + (joints_num - 1) * 3
    if f.ndim < 2 or f.shape[-1] < need:
        raise ValueError(f"features must be (..., T, >= {need}) for {joints_num} joints, "
                         f"got shape {f.shape}")
    rot, pos = recover_root(f)
    ric = f[..., 4:need].reshape(f.shape[:-1] + (joints_num - 1, 3))
    joints = quat_rotate(quat_conj(rot)[..., None, :], ric)
    joints[..., 0] += pos[..., None, 0]
    joints[..., 2] += pos[..., None, 2]
    return np.concatenate([pos[..., None, :], joints], axis=-2)


# --- joints -> features ------------------------------------------------------------------------

def _check_joints(joints: np.ndarray, min_frames: int) -> np.ndarray:
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"joints must be (T, {NUM_JOINTS}, 3), got shape {j.shape}")
    if j.shape[0] < min_frames:
        raise ValueError(f"need at least {min_frames} frames, got {j.shape[0]}")
    if not np.isfinite(j).all():
        raise ValueError("joint positions contain NaN or inf")
    return j


def _check_bones(joints: np.ndarray) -> None:
    """Raise ValueError if a bone has zero length: the IK needs every bone's direction."""
    lengths = np.linalg.norm(joints[:, 1:] - joints[:, PARENTS[1:]], axis=-1)
    if (lengths <= 1e-9).any():
        t, b = np.argwhere(lengths <= 1e-9)[0]
        raise ValueError(f"bone {JOINT_NAMES[PARENTS[b + 1]]} -> {JOINT_NAMES[b + 1]} has zero "
                         f"length at frame {t}")


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.sqrt((v ** 2).sum(-1, keepdims=True))


def _heading_rotation(across: np.ndarray) -> np.ndarray:
    """(..., 4) yaw turning the forward of a body whose right is ``across`` (..., 3) to +Z."""
    forward = _unit(np.cross(np.array([0.0, 1.0, 0.0]), _unit(across)))
    return quat_between(forward, np.broadcast_to([0.0, 0.0, 1.0], forward.shape))


def _skeleton_ik(joints: np.ndarray, smooth_forward: bool) -> np.ndarray:
    """(T, 22, 4) local joint rotations of HumanML3D's skeleton IK (``inverse_kinematics_np``).

    Args:
        joints: (T, 22, 3) m, Y-up.
        smooth_forward: Gaussian-smooth the heading over time (sigma ``FORWARD_SMOOTH_SIGMA``).
    Returns:
        quaternions: [:, 0] the root yaw turning the body's heading to +Z (identity at frame 0);
        [:, j] the swing turning ``RAW_OFFSETS[j]`` onto bone j's direction, relative to the
        swing of the previous bone of its chain (or to the root yaw for a chain's first bone).
        No twist: only bone directions are measured.
    """
    # The swapped unpacking of the original (see the module doc): hips enter with - sign.
    across = (joints[:, L_HIP] - joints[:, R_HIP]) + (joints[:, R_SHOULDER] - joints[:, L_SHOULDER])
    forward = np.cross(np.array([0.0, 1.0, 0.0]), _unit(across))
    if smooth_forward:
        forward = gaussian_filter1d(forward, FORWARD_SMOOTH_SIGMA, axis=0, mode="nearest")
    forward = _unit(forward)
    root = quat_between(forward, np.broadcast_to([0.0, 0.0, 1.0], forward.shape))
    root[0] = (1.0, 0.0, 0.0, 0.0)

    bones = _unit(joints[:, 1:] - joints[:, PARENTS[1:]])
    swing = np.concatenate([root[:, None], quat_between(RAW_OFFSETS[None, 1:], bones)], axis=1)
    before = np.array([0 if j in _CHAIN_FIRST else PARENTS[j] for j in range(NUM_JOINTS)])
    quats = quat_mul(quat_conj(swing[:, before]), swing)
    quats[:, 0] = root
    return quats


def uniform_skeleton(joints: np.ndarray, target_offsets: np.ndarray = TARGET_OFFSETS) -> np.ndarray:
    """Retarget a clip onto another skeleton's bone lengths (HumanML3D ``uniform_skeleton``).

    Args:
        joints: (T, 22, 3) m, Y-up.
        target_offsets: (22, 3) m, the target skeleton's offsets along ``RAW_OFFSETS``.
    Returns:
        (T, 22, 3) m: every bone keeps its direction and takes the target length (FK of the
        IK swings); the pelvis trajectory (all of x, y, z) is scaled by the ratio of the
        target's to the source's right lower leg (knee + ankle bones, at frame 0).
    """
    j = _check_joints(joints, 1)
    tgt = np.asarray(target_offsets, dtype=np.float64)
    if tgt.shape != (NUM_JOINTS, 3):
        raise ValueError(f"target_offsets must be ({NUM_JOINTS}, 3), got shape {tgt.shape}")
    _check_bones(j)
    lengths = np.concatenate([[0.0], np.linalg.norm(j[0, 1:] - j[0, PARENTS[1:]], axis=-1)])
    src = RAW_OFFSETS * lengths[:, None]
    src_leg = sum(np.abs(src[b]).max() for b in _SCALE_BONES)
    tgt_leg = sum(np.abs(tgt[b]).max() for b in _SCALE_BONES)
    bones = _unit(j[:, 1:] - j[:, PARENTS[1:]])
    swing = quat_between(RAW_OFFSETS[None, 1:], bones)  # global rotation of each bone under FK
    out = np.empty_like(j)
    out[:, 0] = j[:, 0] * (tgt_leg / src_leg)
    for k in range(1, NUM_JOINTS):  # PARENTS[k] < k: parents are placed first
        out[:, k] = out[:, PARENTS[k]] + quat_rotate(swing[:, k - 1], tgt[k])
    return out


def canonicalize(joints: np.ndarray, retarget: bool = False,
                 target_offsets: np.ndarray = TARGET_OFFSETS) -> np.ndarray:
    """``process_file``'s normalisation: the joints its features describe.

    Args:
        joints: (T, 22, 3) m, Y-up, any position and heading.
        retarget: first put the clip on ``target_offsets``' bone lengths (``uniform_skeleton``).
    Returns:
        (T, 22, 3) m, Y-up: lowest joint of the whole clip on y = 0, frame-0 pelvis at XZ = 0,
        frame 0 facing +Z (heading from hips and shoulders, left +X).
    """
    j = _check_joints(joints, 1)
    if retarget:
        j = uniform_skeleton(j, target_offsets)
    j = j.copy()
    j[..., 1] -= j[..., 1].min()
    j -= j[0, 0] * np.array([1.0, 0.0, 1.0])
    r_hip, l_hip, r_sdr, l_sdr = _FACE_JOINTS
    across = (j[0, r_hip] - j[0, l_hip]) + (j[0, r_sdr] - j[0, l_sdr])
    return quat_rotate(_heading_rotation(across), j)


def joints_to_features(joints: np.ndarray, feet_threshold: float = FEET_THRESHOLD,
                       retarget: bool = False, target_offsets: np.ndarray = TARGET_OFFSETS,
                       continuous_yaw: bool = False) -> np.ndarray:
    """HumanML3D's 263-d features of a clip (``process_file``).

    Args:
        joints: (T, 22, 3) m, Y-up, T >= 2, any position and heading; normalised first with
            ``canonicalize`` (floor, origin, facing +Z).
        feet_threshold: m^2 per frame, squared foot displacement counted as contact.
        retarget: put the clip on ``target_offsets`` first, as HumanML3D does for every clip
            (off by default: MoMask's own output already has that skeleton).
        continuous_yaw: fix the original's yaw-step glitch past 180 degrees of turning (see
            the module doc); off by default, to match HumanML3D's data.
    Returns:
        (T - 1, 263) features, layout in the module doc; ``recover_from_ric`` of them gives
        back ``canonicalize(joints)[:-1]`` (for clips turning past 180 degrees only with
        ``continuous_yaw``).
    """
    g = canonicalize(_check_joints(joints, 2), retarget, target_offsets)
    _check_bones(g)
    n = g.shape[0]

    step = g[1:] - g[:-1]                                             # (T-1, 22, 3)
    contact = ((step[:, list(CONTACT_JOINTS)] ** 2).sum(-1) < feet_threshold).astype(float)

    quats = _skeleton_ik(g, smooth_forward=True)
    rot6d = quat_to_matrix(quats)[..., :, :2].swapaxes(-1, -2).reshape(n, NUM_JOINTS, 6)
    r_rot = quats[:, 0]
    if continuous_yaw:  # pick q or -q (the same rotation) to stay near the previous frame's
        flip = np.cumsum((r_rot[1:] * r_rot[:-1]).sum(-1) < 0) % 2 == 1
        r_rot = r_rot.copy()
        r_rot[1:][flip] *= -1.0
    root_vel = quat_rotate(r_rot[1:], step[:, 0])
    yaw_step = quat_mul(r_rot[1:], quat_conj(r_rot[:-1]))

    local = g.copy()
    local[..., [0, 2]] -= g[:, :1, [0, 2]]
    ric = quat_rotate(r_rot[:, None], local)
    local_vel = quat_rotate(r_rot[:-1, None], step)

    return np.concatenate([
        np.arcsin(yaw_step[:, 2:3]), root_vel[:, [0, 2]], ric[:-1, 0, 1:2],
        ric[:-1, 1:].reshape(n - 1, -1), rot6d[:-1, 1:].reshape(n - 1, -1),
        local_vel.reshape(n - 1, -1), contact], axis=-1)
