"""A reference that starts crouched and tilted: the case where a linear stance blend sank the
soles into the floor."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from s3 import g1_spec
from s3.g1_model import G1Model
from s3.robot_reference import RobotReference, joint_velocities
from s3.stance_blend import sole_clearance

J = {n: i for i, n in enumerate(g1_spec.JOINT_NAMES)}
FPS = 50.0


def crouched_and_tilted(g1: G1Model, frames: int = 25, hip: float = -2.0, knee: float = 2.2,
                        pitch_deg: float = 40.0) -> RobotReference:
    """A crouch (hips flexed ``-hip`` rad, knees bent ``knee`` rad; deep by default), the pelvis
    pitched ``pitch_deg`` forward and rolled 5 deg, held still for ``frames`` 50 Hz frames, its
    lowest sole point on the floor."""
    q = np.array(g1_spec.DEFAULT_STANCE, dtype=float)
    for side in ("left", "right"):
        q[J[f"{side}_hip_pitch_joint"]] = hip
        q[J[f"{side}_knee_joint"]] = knee
        q[J[f"{side}_ankle_pitch_joint"]] = -0.3
    quat = Rotation.from_euler("xyz", [np.radians(5.0), np.radians(pitch_deg), 0.0]).as_quat(
        scalar_first=True)
    pos = np.array([0.3, -0.2, 0.6])
    pos[2] -= sole_clearance(g1, q[None], pos[None], quat[None])[0]
    qs = np.tile(q, (frames, 1))
    return RobotReference(joint_pos=qs, joint_vel=joint_velocities(qs, FPS),
                          base_pos=np.tile(pos, (frames, 1)), base_quat=np.tile(quat, (frames, 1)))
