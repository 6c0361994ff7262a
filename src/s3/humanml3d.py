"""HumanML3D's 22-joint skeleton and the generator output contract every backend follows.

Contract (``MotionClip``): ``joints`` (T, 22, 3) in metres, SMPL joint order (``JOINT_NAMES``),
**Z-up**, the subject facing **+X** at frame 0 (so its left is +Y), the pelvis of frame 0 at
x = y = 0, grounded (the lowest foot point of frame 0 on z = 0), 20 fps, no scaling.

HumanML3D itself is Y-up facing +Z with the subject's left on +X (research/momask.md 2.2):
``yup_to_zup`` maps (x, y, z) -> (z, x, y), a proper rotation (forward, left, up).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FPS = 20.0
NUM_JOINTS = 22

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
)
PARENTS = np.array([-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19])
"""(22,) parent joint index of each joint (-1 for the pelvis)."""

BONE_LENGTHS = np.array([
    0.0, 0.1031, 0.1099, 0.1316, 0.3936, 0.3902, 0.1432, 0.4324, 0.4256, 0.0574, 0.1434,
    0.1494, 0.2194, 0.1375, 0.1434, 0.1030, 0.1316, 0.1230, 0.2568, 0.2631, 0.2660, 0.2699])
"""(22,) m, length of the bone from each joint's parent to it (HumanML3D's skeleton)."""

KINEMATIC_CHAIN = ((0, 2, 5, 8, 11), (0, 1, 4, 7, 10), (0, 3, 6, 9, 12, 15),
                   (9, 14, 17, 19, 21), (9, 13, 16, 18, 20))

PELVIS, L_HIP, R_HIP = 0, 1, 2
L_KNEE, R_KNEE, L_ANKLE, R_ANKLE, L_FOOT, R_FOOT = 4, 5, 7, 8, 10, 11
SPINE3, NECK, HEAD = 9, 12, 15
L_SHOULDER, R_SHOULDER, L_ELBOW, R_ELBOW, L_WRIST, R_WRIST = 16, 17, 18, 19, 20, 21
FOOT_JOINTS = (L_ANKLE, R_ANKLE, L_FOOT, R_FOOT)
"""Joints whose lowest one defines the ground (HumanML3D's fid_l + fid_r)."""


@dataclass
class MotionClip:
    """A generated human motion in the output contract (see the module doc).

    Attributes:
        joints: (T, 22, 3) m, Z-up, facing +X at frame 0, grounded.
        fps: frames per second (20).
        generator: backend name.  seed: sampling seed.
        note: what the backend wants a user to know (e.g. an unknown word's stand-in).
        ballistic: (T,) bool, frames where both feet are off the ground (jumps, flight).
    """

    joints: np.ndarray
    fps: float = FPS
    generator: str = ""
    seed: int = 0
    note: str = ""
    ballistic: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    @property
    def duration(self) -> float:
        return self.num_frames / self.fps


def yup_to_zup(joints_yup: np.ndarray) -> np.ndarray:
    """(..., 3) HumanML3D Y-up (left +X, forward +Z) -> Z-up (forward +X, left +Y)."""
    j = np.asarray(joints_yup)
    return np.stack([j[..., 2], j[..., 0], j[..., 1]], axis=-1)


def zup_to_yup(joints_zup: np.ndarray) -> np.ndarray:
    """(..., 3) Z-up (forward +X, left +Y) -> HumanML3D Y-up (left +X, forward +Z); inverse of
    ``yup_to_zup``."""
    j = np.asarray(joints_zup)
    return np.stack([j[..., 1], j[..., 2], j[..., 0]], axis=-1)


def facing_yaw(joints: np.ndarray) -> float:
    """rad, heading about +Z of one Z-up frame (22, 3), from hips and shoulders.

    The body's left is the mean of (left - right) hip and shoulder vectors; forward is
    left rotated by -90 degrees about +Z.
    """
    across = (joints[L_HIP] - joints[R_HIP]) + (joints[L_SHOULDER] - joints[R_SHOULDER])
    return float(np.arctan2(-across[0], across[1]))


def normalize(joints: np.ndarray) -> np.ndarray:
    """(T, 22, 3) Z-up joints -> the contract: frame-0 pelvis at the origin, facing +X, grounded.

    Only a rotation about +Z and a translation: bone lengths and motion are unchanged.
    """
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"joints must be (T, {NUM_JOINTS}, 3), got {j.shape}")
    yaw = facing_yaw(j[0])
    c, s = np.cos(-yaw), np.sin(-yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    out = (j - np.array([j[0, PELVIS, 0], j[0, PELVIS, 1], 0.0])) @ rot.T
    out[..., 2] -= out[0, list(FOOT_JOINTS), 2].min()
    return out


FLIGHT_HEIGHT_M = 0.05
"""m, a foot whose lowest joint is this far above the floor is off the ground."""


def both_feet_off_ground(joints: np.ndarray, floor: np.ndarray | float = 0.0,
                         height: float = FLIGHT_HEIGHT_M) -> np.ndarray:
    """(T,) bool: each foot's lowest joint (ankle or toe) more than ``height`` m above
    ``floor`` (m, scalar or (T,)) in Z-up ``joints`` (T, 22, 3): ``MotionClip.ballistic``."""
    left = np.minimum(joints[:, L_ANKLE, 2], joints[:, L_FOOT, 2])
    right = np.minimum(joints[:, R_ANKLE, 2], joints[:, R_FOOT, 2])
    return (left > floor + height) & (right > floor + height)


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """(T, 22) m, per-frame distance of each joint to its parent (0 for the pelvis)."""
    j = np.asarray(joints)
    lengths = np.linalg.norm(j[:, 1:] - j[:, PARENTS[1:]], axis=-1)
    return np.concatenate([np.zeros((j.shape[0], 1)), lengths], axis=1)


def validate(joints: np.ndarray, min_frames: int = 2) -> None:
    """Raise ValueError naming the problem if ``joints`` cannot be a human motion clip."""
    j = np.asarray(joints)
    if j.ndim != 3 or j.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"expected joints of shape (T, {NUM_JOINTS}, 3), got {j.shape}")
    if j.shape[0] < min_frames:
        raise ValueError(f"a clip needs at least {min_frames} frames, got {j.shape[0]}")
    if not np.isfinite(j).all():
        raise ValueError("joint positions contain NaN or inf")
    femur = np.median(bone_lengths(j)[:, [L_KNEE, R_KNEE]])
    if not 0.2 < femur < 0.7:
        raise ValueError(f"thigh length {femur:.3f} is far from human size (0.2..0.7 m): "
                         "are the units metres?")
