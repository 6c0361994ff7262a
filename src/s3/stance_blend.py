"""The clip as the robot executes it: a cosine blend in from the standing pose, the clip, and a
cosine blend back. The verifier simulates exactly this and the bridge streams exactly this.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from s3 import g1_spec
from s3.robot_reference import RobotReference, joint_velocities

BLEND_IN_SECONDS = 3.0
BLEND_OUT_SECONDS = 2.0
PHASES = ("blend_in", "clip", "blend_out")


@dataclass
class ExecutedTimeline:
    """A reference with its stance blends; ``phase`` (T,) int indexes ``PHASES``."""

    reference: RobotReference
    phase: np.ndarray

    def clip_frames(self) -> np.ndarray:
        """(T,) bool, frames of the clip itself."""
        return self.phase == 1


def _yaw_quat(quat_wxyz: np.ndarray) -> np.ndarray:
    yaw = Rotation.from_quat(quat_wxyz, scalar_first=True).as_euler("ZYX")[0]
    return Rotation.from_euler("Z", yaw).as_quat(scalar_first=True)


def _cosine(n: int) -> np.ndarray:
    """(n,) weights 0 -> 1, cosine profile, excluding both end points."""
    u = np.arange(1, n + 1) / (n + 1)
    return 0.5 - 0.5 * np.cos(np.pi * u)


def with_stance_blends(ref: RobotReference, standing_height: float,
                       blend_in: float = BLEND_IN_SECONDS, blend_out: float = BLEND_OUT_SECONDS
                       ) -> ExecutedTimeline:
    """``ref`` preceded by a blend from the default stance (standing at the clip's first base
    position, ``standing_height`` m, heading of its first frame) and followed by a blend back to
    the default stance under its last frame."""
    fps = ref.fps
    n_in, n_out = int(round(blend_in * fps)), int(round(blend_out * fps))
    parts_q, parts_p, parts_r, phases = [], [], [], []

    def blend(q0, q1, p0, p1, r0, r1, n):
        w = _cosine(n)[:, None]
        slerp = Slerp([0.0, 1.0], Rotation.from_quat(np.stack([r0, r1]), scalar_first=True))
        return (q0 + (q1 - q0) * w, p0 + (p1 - p0) * w,
                slerp(w[:, 0]).as_quat(scalar_first=True))

    stand_start = np.array([ref.base_pos[0, 0], ref.base_pos[0, 1], standing_height])
    stand_end = np.array([ref.base_pos[-1, 0], ref.base_pos[-1, 1], standing_height])
    yaw0, yaw1 = _yaw_quat(ref.base_quat[0]), _yaw_quat(ref.base_quat[-1])
    if n_in:
        q, p, r = blend(g1_spec.DEFAULT_STANCE, ref.joint_pos[0], stand_start, ref.base_pos[0],
                        yaw0, ref.base_quat[0], n_in)
        parts_q += [g1_spec.DEFAULT_STANCE[None], q]
        parts_p += [stand_start[None], p]
        parts_r += [yaw0[None], r]
        phases.append(np.zeros(n_in + 1, dtype=np.int64))
    parts_q.append(ref.joint_pos)
    parts_p.append(ref.base_pos)
    parts_r.append(ref.base_quat)
    phases.append(np.ones(ref.num_frames, dtype=np.int64))
    if n_out:
        q, p, r = blend(ref.joint_pos[-1], g1_spec.DEFAULT_STANCE, ref.base_pos[-1], stand_end,
                        ref.base_quat[-1], yaw1, n_out)
        parts_q += [q, g1_spec.DEFAULT_STANCE[None]]
        parts_p += [p, stand_end[None]]
        parts_r += [r, yaw1[None]]
        phases.append(np.full(n_out + 1, 2, dtype=np.int64))
    joint_pos = np.concatenate(parts_q)
    quats = np.concatenate(parts_r)
    # Keep consecutive quaternions in one hemisphere so differences stay small.
    for i in range(1, quats.shape[0]):
        if np.dot(quats[i], quats[i - 1]) < 0:
            quats[i] = -quats[i]
    full = RobotReference(joint_pos=joint_pos, joint_vel=joint_velocities(joint_pos, fps),
                          base_pos=np.concatenate(parts_p), base_quat=quats, fps=fps,
                          retargeter=ref.retargeter, note=ref.note)
    return ExecutedTimeline(full, np.concatenate(phases))
