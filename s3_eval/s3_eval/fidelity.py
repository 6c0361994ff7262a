"""The executed motion's fidelity to the generated one: the semantic arm's fallback distance
when the text-motion evaluator's files are absent.

The generator's joints say what the prompt asked for; the rollout, projected back to the same
22 joints, is what the robot did. Their distance after aligning the root is content-blind to
the text but not to the motion: among equally safe candidates it prefers the one that did what
was generated rather than, say, standing still.
"""

from __future__ import annotations

import numpy as np

from s3 import humanml3d as hm


def root_aligned(joints: np.ndarray) -> np.ndarray:
    """(T, 22, 3) m with each frame's pelvis (joint 0) moved to the origin."""
    j = np.asarray(joints, dtype=np.float64)
    return j - j[:, :1, :]


def skeleton_size(joints: np.ndarray) -> float:
    """m, mean bone length of (T, 22, 3) joints over frames and bones."""
    return float(hm.bone_lengths(joints)[:, 1:].mean())


def resample(joints: np.ndarray, fps: float, times: np.ndarray) -> np.ndarray:
    """(len(times), J, 3): ``joints`` (T, J, 3) at ``fps`` linearly interpolated at ``times``
    s (clamped to the clip's span)."""
    j = np.asarray(joints, dtype=np.float64)
    t = np.arange(j.shape[0]) / fps
    flat = j.reshape(j.shape[0], -1)
    out = np.stack([np.interp(times, t, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape(len(times), *j.shape[1:])


def executed_distance(joints_generated: np.ndarray, generated_fps: float,
                      joints_executed: np.ndarray, executed_fps: float,
                      clip_start: float = 0.0) -> float:
    """m, mean per-joint position error between the executed and the generated motion after
    aligning the root (every frame's pelvis at the origin, world axes kept: a robot facing
    elsewhere than the generated motion is farther) and the size (the executed joints scaled by
    the ratio of the two skeletons' mean bone lengths over the compared frames: the G1 is about 0.78 of a HumanML3D
    subject, and its projected bones are rigid, so the factor is the robot's, not the pose's).

    joints_generated: (T, 22, 3) m Z-up at ``generated_fps``; joints_executed: (T', 22, 3) m,
    the same joints of the rollout at ``executed_fps``, whose frame at ``clip_start`` s is the
    generated clip's first (a stance blend before it is skipped). Compared at the generated
    frames the rollout covers (a rollout that stopped early: those it reached). NaN when it
    covers none. ValueError for arrays of another shape or a non-positive rate.
    """
    gen = np.asarray(joints_generated, dtype=np.float64)
    exe = np.asarray(joints_executed, dtype=np.float64)
    for name, a in (("joints_generated", gen), ("joints_executed", exe)):
        if a.ndim != 3 or a.shape[1:] != (22, 3):
            raise ValueError(f"{name} has shape {a.shape}, expected (T, 22, 3)")
    if generated_fps <= 0 or executed_fps <= 0:
        raise ValueError(f"frame rates must be positive, got {generated_fps} and {executed_fps}")
    times = clip_start + np.arange(gen.shape[0]) / generated_fps
    covered = times <= (exe.shape[0] - 1) / executed_fps + 1e-9
    if exe.shape[0] == 0 or not covered.any():
        return float("nan")
    executed = resample(exe, executed_fps, times[covered])
    generated = gen[covered]
    scale = skeleton_size(generated) / skeleton_size(executed)
    return float(np.linalg.norm(scale * root_aligned(executed) - root_aligned(generated),
                                axis=2).mean())
