"""Forward kinematics of a G1 reference back to HumanML3D's 22 joints, and time resampling.

``robot_to_humanml3d`` puts a :class:`~s3.robot_reference.RobotReference` (50 Hz) through
MuJoCo's kinematics and reads one point per HumanML3D joint, so that a retargeted motion can be
compared with its source (keypoint distance, the verifier's motion-matching checks) in the
source's own format: (T, 22, 3) m, world frame, Z-up, at 20 fps by default.

Each HumanML3D joint is a fixed point on one robot body; the table of bodies and offsets,
and the forward kinematics, live in :mod:`s3.g1_joints22` (the evaluator projects executed
rollouts with the same map).

The resampling helpers (:func:`resample_times`, :func:`interpolate_linear`,
:func:`interpolate_cubic`, :func:`interpolate_quaternions`) are shared with the retargeters: a
clip of ``n`` frames at ``fps_in`` becomes ``floor(n * fps_out / fps_in + 0.5)`` frames at
``fps_out``, covering the same duration to half a frame (samples past the last input frame
repeat it).
"""

from __future__ import annotations

import numpy as np

from s3 import humanml3d as hm
from s3.g1_joints22 import KEYPOINT_BODIES, keypoint_bodies, keypoints_from_qpos
from s3.g1_model import G1Model
from s3.robot_reference import RobotReference

__all__ = ["KEYPOINT_BODIES", "keypoint_bodies", "keypoints_from_qpos", "qpos_from_reference",
           "robot_to_humanml3d", "resample_times", "interpolate_linear", "interpolate_cubic",
           "continuous_quaternions", "interpolate_quaternions"]


def qpos_from_reference(g1: G1Model, joint_pos: np.ndarray, base_pos: np.ndarray,
                        base_quat: np.ndarray) -> np.ndarray:
    """(T, nq) MuJoCo configurations of (T, 29) rad joints, (T, 3) m base, (T, 4) wxyz base."""
    t = joint_pos.shape[0]
    q = np.tile(g1.model.qpos0, (t, 1))
    q[:, 0:3] = base_pos
    q[:, 3:7] = base_quat / np.linalg.norm(base_quat, axis=1, keepdims=True)
    q[:, g1.qpos_adr] = joint_pos
    return q


def robot_to_humanml3d(g1: G1Model, ref: RobotReference, fps: float = hm.FPS) -> np.ndarray:
    """(T_out, 22, 3) m, Z-up world: the HumanML3D keypoints of ``ref`` resampled to ``fps``.

    ``T_out = floor(ref.num_frames * fps / ref.fps + 0.5)`` (the same duration, to half a
    frame). Joints and base position are interpolated linearly, the base quaternion by
    normalised lerp, then each frame goes through ``mj_kinematics`` and the body points of
    :data:`KEYPOINT_BODIES`.
    """
    times = resample_times(ref.num_frames, ref.fps, fps)
    joint_pos = interpolate_linear(ref.joint_pos, ref.fps, times)
    base_pos = interpolate_linear(ref.base_pos, ref.fps, times)
    base_quat = interpolate_quaternions(ref.base_quat, ref.fps, times)
    return keypoints_from_qpos(g1, qpos_from_reference(g1, joint_pos, base_pos, base_quat))


# --- resampling ------------------------------------------------------------------------------

def resample_times(num_frames: int, fps_in: float, fps_out: float) -> np.ndarray:
    """(floor(num_frames * fps_out / fps_in + 0.5),) s: sample times at ``fps_out`` from 0."""
    count = max(1, int(np.floor(num_frames * fps_out / fps_in + 0.5)))
    return np.arange(count) / fps_out


def _brackets(num_frames: int, fps_in: float, times: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """(index of the frame at or before each time, fraction towards the next), clamped."""
    at = np.clip(np.asarray(times) * fps_in, 0.0, num_frames - 1.0)
    i0 = np.minimum(np.floor(at + 1e-9).astype(np.int64), max(num_frames - 2, 0))
    return i0, np.clip(at - i0, 0.0, 1.0)


def interpolate_linear(values: np.ndarray, fps_in: float, times: np.ndarray) -> np.ndarray:
    """(len(times), ...) values of (T, ...) samples at ``fps_in``, linear in time."""
    v = np.asarray(values, dtype=np.float64)
    if v.shape[0] == 1:
        return np.repeat(v, len(times), axis=0)
    i0, u = _brackets(v.shape[0], fps_in, times)
    u = u.reshape((-1,) + (1,) * (v.ndim - 1))
    return v[i0] * (1.0 - u) + v[i0 + 1] * u


def interpolate_cubic(values: np.ndarray, fps_in: float, times: np.ndarray) -> np.ndarray:
    """(len(times), ...) values of (T, ...) samples at ``fps_in``, Catmull-Rom (C1) in time.

    Tangents are central differences (one-sided at the ends), so it passes through every
    sample; it may overshoot a sample by a little where the motion turns (clip where bounded).
    """
    v = np.asarray(values, dtype=np.float64)
    if v.shape[0] < 3:
        return interpolate_linear(v, fps_in, times)
    i0, u = _brackets(v.shape[0], fps_in, times)
    tangent = np.gradient(v, axis=0)  # per input frame
    u = u.reshape((-1,) + (1,) * (v.ndim - 1))
    u2, u3 = u * u, u * u * u
    h00, h10 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u
    h01, h11 = -2 * u3 + 3 * u2, u3 - u2
    return h00 * v[i0] + h10 * tangent[i0] + h01 * v[i0 + 1] + h11 * tangent[i0 + 1]


def continuous_quaternions(quats: np.ndarray) -> np.ndarray:
    """(T, 4) unit quaternions with signs flipped so consecutive ones have a positive dot."""
    q = np.asarray(quats, dtype=np.float64).copy()
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for t in range(1, q.shape[0]):
        if np.dot(q[t], q[t - 1]) < 0.0:
            q[t] = -q[t]
    return q


def interpolate_quaternions(quats: np.ndarray, fps_in: float, times: np.ndarray) -> np.ndarray:
    """(len(times), 4) unit wxyz quaternions: normalised lerp of sign-aligned (T, 4) samples."""
    q = interpolate_linear(continuous_quaternions(quats), fps_in, times)
    return q / np.linalg.norm(q, axis=1, keepdims=True)
