"""Motion-quality measures shared by the generator tests (the issue's thresholds)."""

from __future__ import annotations

import numpy as np

from s3 import humanml3d as hm

STANCE_HEIGHT = 0.03   # m above the lowest foot point of the clip
STANCE_SPEED = 0.15    # m/s; slower foot joints count as in stance


def bone_drift(joints: np.ndarray) -> float:
    """m, largest change of any bone length over the clip."""
    lengths = hm.bone_lengths(joints)
    return float(np.abs(lengths - lengths[0]).max())


def max_stance_slide(joints: np.ndarray, fps: float = hm.FPS) -> float:
    """m, largest horizontal travel of a foot joint within one stance phase.

    A stance phase is a run of frames where the joint is near the floor and slow.
    """
    worst = 0.0
    floor = joints[:, list(hm.FOOT_JOINTS), 2].min()
    for j in (hm.L_ANKLE, hm.R_ANKLE, hm.L_FOOT, hm.R_FOOT):
        p = joints[:, j]
        speed = np.r_[np.linalg.norm(np.diff(p[:, :2], axis=0), axis=-1) * fps, np.inf]
        low = p[:, 2] - floor < STANCE_HEIGHT + (0.061 if j in (hm.L_ANKLE, hm.R_ANKLE) else 0.0)
        stance = low & (speed < STANCE_SPEED)
        start = None
        for t in range(len(p) + 1):
            if t < len(p) and stance[t]:
                start = t if start is None else start
            elif start is not None:
                seg = p[start:t, :2]
                worst = max(worst, float(np.linalg.norm(seg - seg[0], axis=-1).max()))
                start = None
    return worst


def max_frame_jump(joints: np.ndarray, ballistic: np.ndarray | None = None) -> float:
    """m, how far any joint of any frame lies off the midpoint of its two neighbour frames,
    |x[t] - (x[t-1] + x[t+1]) / 2|, outside ballistic frames.

    A "frame-to-frame jump" is a frame out of line with its neighbours. For scale: real CMU
    walking (07_01, resampled to 20 fps) scores 5.4 cm at the toes, a wave 1.4 cm.
    """
    off = 0.5 * np.linalg.norm(joints[2:] - 2 * joints[1:-1] + joints[:-2], axis=-1).max(axis=1)
    if ballistic is not None and ballistic.size == joints.shape[0]:
        keep = ~(ballistic[:-2] | ballistic[1:-1] | ballistic[2:])
        off = off[keep]
    return float(off.max()) if off.size else 0.0


def max_joint_speed(joints: np.ndarray, fps: float = hm.FPS) -> float:
    """m/s, fastest joint."""
    return float(np.linalg.norm(np.diff(joints, axis=0), axis=-1).max() * fps)
