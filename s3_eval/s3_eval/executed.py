"""A cached sample's three motions as HumanML3D clips: what was generated, the reference the
robot was asked to follow, and what it did, each (T, 22, 3) m Z-up at 20 fps.

The cache holds the reference and the rollout as executed, stance blends included
(``s3.stance_blend.with_stance_blends`` with its default durations: the clip's first frame is
timeline frame ``round(BLEND_IN_SECONDS * fps) + 1``, and it lasts as many frames as the
generated clip resampled to ``fps`` by the retargeters' rule). Only the clip part is compared
with the text or the generated motion: the blends are the same standing for every candidate.
"""

from __future__ import annotations

import math

import numpy as np

from s3 import humanml3d as hm
from s3.stance_blend import BLEND_IN_SECONDS
from s3_eval.table import CachedSample


def clip_frames(num_generated: int, fps: float) -> slice:
    """The clip's frames in a timeline at ``fps`` of a generated clip of ``num_generated``
    frames at 20 fps."""
    start = int(round(BLEND_IN_SECONDS * fps)) + 1
    count = max(1, int(math.floor(num_generated * fps / hm.FPS + 0.5)))
    return slice(start, start + count)


def projection_available() -> str:
    """'' when the G1 -> 22-joint projection (``s3.g1_joints22``) is importable, else why not."""
    try:
        import s3.g1_joints22  # noqa: F401
    except ImportError as exc:
        return f"the G1 -> 22-joint projection s3.g1_joints22 cannot be imported ({exc})"
    return ""


def g1_clip_joints(g1, sample: CachedSample, which: str) -> np.ndarray | None:
    """The clip part of ``sample``'s ``which`` ('reference' or 'rollout') trajectory projected
    to (T, 22, 3) m at 20 fps (a rollout that fell: the frames it ran); None when it has no
    clip frame."""
    from s3.g1_joints22 import qpos_to_joints22
    qpos = {"reference": sample.qpos_reference, "rollout": sample.qpos_rollout}[which]
    span = clip_frames(sample.joints_generated.shape[0], sample.fps)
    part = np.asarray(qpos)[span]
    if part.shape[0] < 2 or sample.joints_generated.shape[0] == 0:
        return None
    return qpos_to_joints22(g1, part, sample.fps)
