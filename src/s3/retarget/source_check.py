"""Validation of a source clip before any retargeting solver sees it (both retargeters use it).

A retargeter builds body frames from the source's joints (pelvis from the hips and pelvis ->
spine1, chest from the shoulders and spine1 -> neck, feet from ankle -> toe) and divides by bone
lengths. A skeleton on which any of those is degenerate would give NaN frames (an SVD that
does not converge) or a silently wrong robot pose, so it is refused here, naming the joints
and the first frame. A malformed clip (shape, frame count, human size by
``s3.humanml3d.validate``, frame rate) raises RetargetError; a degenerate skeleton raises
:class:`DegenerateSkeleton` (a RetargetError):

- a NaN or inf coordinate;
- every bone at least ``MIN_BONE_LENGTH`` long in every frame (zero-length bones and joints that
  coincide with their parent), and never shorter than ``MIN_BONE_FRACTION`` of its own median
  over the clip (a limb that collapses in some frames);
- the joint pairs that span a frame's axes (hips, shoulders, pelvis -> spine1, spine1 -> neck)
  at least ``MIN_BONE_LENGTH`` apart;
- each frame's two axes (hips left vs pelvis up, shoulders left vs chest up) at least
  ``MIN_FRAME_ANGLE`` from parallel.
"""

from __future__ import annotations

import numpy as np

from s3 import humanml3d as hm
from s3.humanml3d import MotionClip

from s3.retarget.base import RetargetError

MIN_BONE_LENGTH = 0.01
"""m, shortest bone accepted (HumanML3D's shortest, spine2 -> spine3, is 0.057 m)."""

MIN_BONE_FRACTION = 0.25
"""Shortest a bone may become relative to its own median length over the clip."""

MIN_FRAME_ANGLE = np.radians(30.0)
"""rad, smallest angle between the two axes that define the pelvis or chest frame (about 90
degrees in any human pose)."""

_SPINE1 = hm.JOINT_NAMES.index("spine1")
FRAME_AXES = (
    ("pelvis", (hm.R_HIP, hm.L_HIP), (hm.PELVIS, _SPINE1)),
    ("chest", (hm.R_SHOULDER, hm.L_SHOULDER), (_SPINE1, hm.NECK)),
)
"""(frame, (from, to) joints of its left axis, (from, to) joints of its up axis)."""


class DegenerateSkeleton(RetargetError):
    """A source skeleton whose bones or body frames are degenerate (see the module doc)."""


def checked_source(clip: MotionClip) -> np.ndarray:
    """(T, 22, 3) float64 m joints of ``clip`` once they pass every check of the module doc.

    Raises RetargetError for a malformed clip (shape, size, rate) and DegenerateSkeleton for
    a degenerate one, each naming the problem.
    """
    try:
        joints = np.asarray(clip.joints, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise RetargetError(f"cannot retarget: joints are not numeric ({exc})") from exc
    if not np.isfinite(clip.fps) or clip.fps <= 0.0:  # it divides times in both retargeters
        raise RetargetError(f"cannot retarget: frame rate {clip.fps} is not positive")
    if joints.ndim == 3 and joints.shape[1:] == (hm.NUM_JOINTS, 3) and not np.isfinite(joints).all():
        raise DegenerateSkeleton(f"cannot retarget: {_first_non_finite(joints)}")
    try:
        hm.validate(joints)  # shape, frame count, human size (a clip in cm is not degenerate)
    except ValueError as exc:
        raise RetargetError(f"cannot retarget: {exc}") from exc
    problem = skeleton_problem(joints)
    if problem:
        raise DegenerateSkeleton(f"cannot retarget: degenerate skeleton: {problem}")
    return joints


def skeleton_problem(joints: np.ndarray) -> str:
    """'' if finite (T, 22, 3) m ``joints`` are a usable skeleton, else what is degenerate."""
    names = hm.JOINT_NAMES
    bones = hm.bone_lengths(joints)[:, 1:]  # (T, 21): bone from PARENTS[k] to joint k
    children = np.arange(1, hm.NUM_JOINTS)
    short = bones < MIN_BONE_LENGTH
    if short.any():
        t, k = _first(short)
        return (f"the bone {names[hm.PARENTS[children[k]]]} -> {names[children[k]]} is "
                f"{bones[t, k] * 1000:.1f} mm long at frame {t} (at least "
                f"{MIN_BONE_LENGTH * 1000:.0f} mm; do the joints coincide?)")
    collapsed = bones < MIN_BONE_FRACTION * np.median(bones, axis=0)
    if collapsed.any():
        t, k = _first(collapsed)
        return (f"the bone {names[hm.PARENTS[children[k]]]} -> {names[children[k]]} collapses "
                f"to {bones[t, k] * 1000:.1f} mm at frame {t}, under "
                f"{MIN_BONE_FRACTION:.0%} of its median {np.median(bones[:, k]) * 1000:.0f} mm")
    for frame, (l0, l1), (u0, u1) in FRAME_AXES:
        left = joints[:, l1] - joints[:, l0]
        up = joints[:, u1] - joints[:, u0]
        for axis, (a, b), vector in (("left", (l0, l1), left), ("up", (u0, u1), up)):
            length = np.linalg.norm(vector, axis=-1)
            if (length < MIN_BONE_LENGTH).any():
                t = int(np.argmax(length < MIN_BONE_LENGTH))
                return (f"{names[a]} and {names[b]} are {length[t] * 1000:.1f} mm apart at "
                        f"frame {t}, so the {frame} frame has no {axis} axis")
        width = np.linalg.norm(left, axis=-1)
        sin = np.linalg.norm(np.cross(left, up), axis=-1) / (width * np.linalg.norm(up, axis=-1))
        flat = sin < np.sin(MIN_FRAME_ANGLE)
        if flat.any():
            t = int(np.argmax(flat))
            return (f"the {frame} frame is degenerate at frame {t}: {names[l0]} -> {names[l1]} "
                    f"is {np.degrees(np.arcsin(min(sin[t], 1.0))):.0f} deg from parallel to "
                    f"{names[u0]} -> {names[u1]} (at least "
                    f"{np.degrees(MIN_FRAME_ANGLE):.0f} deg)")
    return ""


def _first(mask: np.ndarray) -> tuple[int, int]:
    """(frame, column) of the first True of a (T, K) mask, frames first."""
    t, k = np.argwhere(mask)[0]
    return int(t), int(k)


def _first_non_finite(joints: np.ndarray) -> str:
    t, j, _ = np.argwhere(~np.isfinite(joints))[0]
    return (f"joint positions contain NaN or inf (first: {hm.JOINT_NAMES[int(j)]} at frame "
            f"{int(t)})")
