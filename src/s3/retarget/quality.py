"""Retargeting quality measures: limb-direction error, foot heights, joint jumps."""

from __future__ import annotations

import mujoco
import numpy as np

from s3.g1_model import G1Model
from s3.robot_reference import RobotReference

from s3.retarget.direction_matching import SEGMENTS


def robot_configurations(ref: RobotReference, fps: float | None = None) -> np.ndarray:
    """(T', 36) qpos of a reference, resampled to ``fps`` (default: the reference's own rate)."""
    q = np.concatenate([ref.base_pos, ref.base_quat, ref.joint_pos], axis=1)
    if fps is None or fps == ref.fps:
        return q
    t_ref = np.arange(ref.num_frames) / ref.fps
    t_out = np.arange(int(np.floor(t_ref[-1] * fps + 1e-9)) + 1) / fps
    out = np.stack([np.interp(t_out, t_ref, q[:, k]) for k in range(q.shape[1])], axis=1)
    out[:, 3:7] /= np.linalg.norm(out[:, 3:7], axis=1, keepdims=True)
    return out


def limb_direction_errors(g1: G1Model, ref: RobotReference, joints: np.ndarray,
                          source_fps: float) -> np.ndarray:
    """(T_src, 8) rad, angle between each source limb segment and the robot's, at source frames."""
    model = g1.model
    data = mujoco.MjData(model)
    qs = robot_configurations(ref, source_fps)
    n = min(qs.shape[0], joints.shape[0])
    ids = [(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, a),
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, e)) for a, e, _, _ in SEGMENTS]
    out = np.zeros((n, len(SEGMENTS)))
    for t in range(n):
        data.qpos[:] = qs[t]
        mujoco.mj_kinematics(model, data)
        for k, ((a, e), (_, _, parent, child)) in enumerate(zip(ids, SEGMENTS)):
            r = data.xpos[e] - data.xpos[a]
            s = joints[t, child] - joints[t, parent]
            cos = np.dot(r, s) / (np.linalg.norm(r) * np.linalg.norm(s))
            out[t, k] = np.arccos(np.clip(cos, -1.0, 1.0))
    return out
