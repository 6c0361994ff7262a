"""A kinematic human body on HumanML3D's skeleton: pose channels in, (T, 22, 3) joints out.

The upper body is forward kinematics of joint angles; the legs are solved by analytic two-bone
IK to ankle targets, so planted feet stay exactly where they were put. Bone lengths are those of
``s3.humanml3d.BONE_LENGTHS`` and constant by construction.

Frames: world Z-up; the body frame has x forward, y left, z up. Angles in rad.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from s3 import humanml3d as h

L = h.BONE_LENGTHS


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


# Rest directions (body frame) of each bone, scaled to HumanML3D's lengths.
OFFSETS = {
    h.L_HIP: L[h.L_HIP] * _unit([-0.01, 0.62, -0.78]),
    h.R_HIP: L[h.R_HIP] * _unit([-0.01, -0.62, -0.78]),
    3: L[3] * _unit([-0.05, 0.0, 1.0]),
    6: L[6] * _unit([0.04, 0.0, 1.0]),
    h.SPINE3: L[h.SPINE3] * _unit([0.0, 0.0, 1.0]),
    h.NECK: L[h.NECK] * _unit([0.05, 0.0, 1.0]),
    13: L[13] * _unit([-0.05, 0.55, 0.83]),
    14: L[14] * _unit([-0.05, -0.55, 0.83]),
    h.HEAD: L[h.HEAD] * _unit([0.25, 0.0, 1.0]),
    h.L_SHOULDER: L[h.L_SHOULDER] * _unit([0.0, 1.0, -0.15]),
    h.R_SHOULDER: L[h.R_SHOULDER] * _unit([0.0, -1.0, -0.15]),
}
TOE_ANGLE = np.radians(24.0)
"""Downward angle of the ankle-to-toe bone when the foot is flat."""
ANKLE_HEIGHT = float(max(L[h.L_FOOT], L[h.R_FOOT]) * np.sin(TOE_ANGLE))
"""m, ankle height above the floor when the foot is flat (toe joint on z = 0)."""
LEG_REACH = np.array([L[h.L_KNEE] + L[h.L_ANKLE], L[h.R_KNEE] + L[h.R_ANKLE]])
"""(2,) m, hip-to-ankle length with the knee straight (left, right)."""
HIP_WIDTH = float(OFFSETS[h.L_HIP][1] - OFFSETS[h.R_HIP][1])


def rot_x(a: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotations about x by angles ``a`` (T,)."""
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot_y(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def rot_z(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _apply(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate (3,) or (T, 3) vectors by (T, 3, 3) rotations."""
    return np.einsum("tij,tj->ti", r, np.broadcast_to(v, (r.shape[0], 3)))


@dataclass
class Pose:
    """Per-frame body channels, every array (T,) rad or (T, k) as noted.

    Attributes:
        root: (T, 3) m, pelvis position in the world.  yaw: heading about +Z.
        pitch: pelvis lean forward (+).  roll: pelvis lean to the left (+).
        spine_pitch, spine_roll, spine_yaw: bend of the whole spine, spread over its 3 joints.
        head_pitch (nod down +), head_yaw (look left +).
        shoulder: (T, 2, 3) per side (left, right): flexion (arm forward/up +), abduction
            (arm out to the side +), twist (about the upper arm).
        elbow: (T, 2) flexion (0 straight).
        ankle: (T, 2, 3) m, ankle targets in the world (left, right).
        foot_yaw: (T, 2) heading of each foot.  foot_pitch: (T, 2) toe down (+).
    """

    root: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray
    spine_pitch: np.ndarray
    spine_roll: np.ndarray
    spine_yaw: np.ndarray
    head_pitch: np.ndarray
    head_yaw: np.ndarray
    shoulder: np.ndarray
    elbow: np.ndarray
    ankle: np.ndarray
    foot_yaw: np.ndarray
    foot_pitch: np.ndarray
    ballistic: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    @staticmethod
    def neutral(t: int) -> "Pose":
        """``t`` frames standing still at the origin facing +X, arms relaxed."""
        z = np.zeros(t)
        root = np.zeros((t, 3))
        ankle = np.zeros((t, 2, 3))
        ankle[:, 0, 1], ankle[:, 1, 1] = 0.5 * HIP_WIDTH + 0.02, -0.5 * HIP_WIDTH - 0.02
        ankle[:, :, 2] = ANKLE_HEIGHT
        shoulder = np.zeros((t, 2, 3))
        shoulder[:, :, 1] = np.radians(8.0)
        elbow = np.full((t, 2), np.radians(15.0))
        pose = Pose(root, z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(),
                    z.copy(), shoulder, elbow, ankle, np.zeros((t, 2)), np.zeros((t, 2)),
                    np.zeros(t, dtype=bool))
        pose.root[:, 2] = standing_root_height()
        return pose


def standing_root_height(knee_bend: float = 0.01) -> float:
    """m, pelvis height of the neutral stance (feet flat, knees almost straight)."""
    hip_drop = -OFFSETS[h.L_HIP][2]
    return float(hip_drop + LEG_REACH.min() * (1.0 - knee_bend) + ANKLE_HEIGHT)


def _leg_ik(hip: np.ndarray, ankle: np.ndarray, pole: np.ndarray, l1: float, l2: float
            ) -> tuple[np.ndarray, np.ndarray]:
    """Two-bone IK: (knee, ankle) (T, 3) reaching ``ankle`` from ``hip``, knee toward ``pole``.

    An out-of-reach target is pulled toward the hip to 99.9 % of the leg length.
    """
    d_vec = ankle - hip
    d = np.linalg.norm(d_vec, axis=-1, keepdims=True)
    d_c = np.clip(d, abs(l1 - l2) + 1e-3, 0.999 * (l1 + l2))
    u = d_vec / np.maximum(d, 1e-9)
    ankle_ok = hip + u * d_c
    n = pole - np.sum(pole * u, axis=-1, keepdims=True) * u
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-9)
    cos_a = (l1 ** 2 + d_c ** 2 - l2 ** 2) / (2.0 * l1 * d_c)
    sin_a = np.sqrt(np.clip(1.0 - cos_a ** 2, 0.0, 1.0))
    knee = hip + l1 * (cos_a * u + sin_a * n)
    return knee, ankle_ok


def hip_positions(pose: Pose) -> np.ndarray:
    """(T, 2, 3) m, world positions of the left and right hip joints."""
    r_root = rot_z(pose.yaw) @ rot_y(pose.pitch) @ rot_x(pose.roll)
    return np.stack([pose.root + _apply(r_root, OFFSETS[h.L_HIP]),
                     pose.root + _apply(r_root, OFFSETS[h.R_HIP])], axis=1)


def forward_kinematics(pose: Pose) -> np.ndarray:
    """(T, 22, 3) m, HumanML3D joints of ``pose`` (world Z-up)."""
    t = pose.root.shape[0]
    j = np.zeros((t, h.NUM_JOINTS, 3))
    r_root = rot_z(pose.yaw) @ rot_y(pose.pitch) @ rot_x(pose.roll)
    j[:, h.PELVIS] = pose.root
    # Spine: each of the three joints takes a third of the bend.
    r_seg = rot_z(pose.spine_yaw / 3) @ rot_y(pose.spine_pitch / 3) @ rot_x(pose.spine_roll / 3)
    r = r_root
    prev = pose.root
    for idx in (3, 6, h.SPINE3):
        r = r @ r_seg
        prev = prev + _apply(r, OFFSETS[idx])
        j[:, idx] = prev
    r_chest = r
    r_neck = r_chest @ rot_z(pose.head_yaw / 2) @ rot_y(pose.head_pitch / 2)
    j[:, h.NECK] = j[:, h.SPINE3] + _apply(r_neck, OFFSETS[h.NECK])
    r_head = r_neck @ rot_z(pose.head_yaw / 2) @ rot_y(pose.head_pitch / 2)
    j[:, h.HEAD] = j[:, h.NECK] + _apply(r_head, OFFSETS[h.HEAD])
    # Arms: collar and shoulder fixed to the chest, then shoulder angles and elbow flexion.
    for side, (collar, shoulder, elbow, wrist, sign) in enumerate(
            ((13, h.L_SHOULDER, h.L_ELBOW, h.L_WRIST, 1.0),
             (14, h.R_SHOULDER, h.R_ELBOW, h.R_WRIST, -1.0))):
        j[:, collar] = j[:, h.SPINE3] + _apply(r_chest, OFFSETS[collar])
        j[:, shoulder] = j[:, collar] + _apply(r_chest, OFFSETS[shoulder])
        flex, abd, twist = pose.shoulder[:, side, 0], pose.shoulder[:, side, 1], pose.shoulder[:, side, 2]
        r_arm = r_chest @ rot_x(sign * abd) @ rot_y(-flex) @ rot_z(sign * twist)
        j[:, elbow] = j[:, shoulder] + _apply(r_arm, np.array([0.0, 0.0, -L[elbow]]))
        r_fore = r_arm @ rot_y(-pose.elbow[:, side])
        j[:, wrist] = j[:, elbow] + _apply(r_fore, np.array([0.0, 0.0, -L[wrist]]))
    # Legs: IK to the ankle targets, knees toward the foot's heading.
    hips = hip_positions(pose)
    for side, (hip, knee, ankle, toe) in enumerate(
            ((h.L_HIP, h.L_KNEE, h.L_ANKLE, h.L_FOOT), (h.R_HIP, h.R_KNEE, h.R_ANKLE, h.R_FOOT))):
        j[:, hip] = hips[:, side]
        heading = pose.foot_yaw[:, side]
        # Knees point between where the pelvis and the foot face (hip rotation shares the turn).
        half = 0.5 * np.angle(np.exp(1j * (heading - pose.yaw)))
        pole_yaw = pose.yaw + half
        pole = np.stack([np.cos(pole_yaw), np.sin(pole_yaw), np.zeros(t)], -1)
        j[:, knee], j[:, ankle] = _leg_ik(hips[:, side], pose.ankle[:, side], pole,
                                          L[knee], L[ankle])
        r_foot = rot_z(heading) @ rot_y(TOE_ANGLE + pose.foot_pitch[:, side])
        j[:, toe] = j[:, ankle] + _apply(r_foot, np.array([L[toe], 0.0, 0.0]))
    return j


def max_root_height(pose: Pose, planted: np.ndarray, margin: float = 0.99) -> np.ndarray:
    """(T,) m, highest pelvis z at which every planted ankle (``planted`` (T, 2) bool) is reachable.

    Keeps planted feet exactly on their targets: a pelvis planned too high would pull them.
    """
    t = pose.root.shape[0]
    r_root = rot_z(pose.yaw) @ rot_y(pose.pitch) @ rot_x(pose.roll)
    limit = np.full(t, np.inf)
    for side, hip in enumerate((h.L_HIP, h.R_HIP)):
        off = _apply(r_root, OFFSETS[hip])
        horiz = pose.root[:, :2] + off[:, :2] - pose.ankle[:, side, :2]
        reach = LEG_REACH[side] * margin
        dz = np.sqrt(np.clip(reach ** 2 - np.sum(horiz ** 2, axis=-1), 0.0, None))
        zmax = pose.ankle[:, side, 2] + dz - off[:, 2]
        limit = np.where(planted[:, side], np.minimum(limit, zmax), limit)
    return limit
