"""MoMask's joint post-process: foot locking and a refit onto its BVH template skeleton.

MoMask (momask-codes ``visualization/joints2bvh.py``, ``Joint2BVHConvertor.convert``) does not
ship the raw ``recover_from_ric`` joints: it fits the rotations of a fixed 22-joint BVH
skeleton (``TEMPLATE_OFFSETS``) to them and returns that skeleton's forward kinematics
(research/momask.md 1.8). With ``foot_ik`` the targets first go through ``remove_fs``: foot
contacts are detected from speed and height, the floor is estimated and subtracted, each
contact run is pinned to its mean position on the floor and the frames around it are blended
in. ``refit_to_template`` re-implements that pipeline (float64 numpy, frames vectorised):

* ``foot_contacts``: contact per foot joint and frame (``FootLockConfig`` thresholds).
* ``lock_feet``: floor shift, locking and blending: the IK targets.
* ``refit_to_template``: the IK (``BasicInverseKinematics``) and the FK of the result.

All joints are (T, 22, 3) m, **Y-up**, SMPL/HumanML3D joint order (``s3.humanml3d``), as
``s3.humanml3d_features.recover_from_ric`` gives them. Internally the template skeleton is in
its BVH joint order (``SMPL_TO_BVH``).

Quirks of the original kept on purpose (the output must match MoMask's):

* The pelvis position is copied from the input *before* the floor is subtracted from the IK
  targets, and the IK never moves it: with a non-zero floor estimate the pelvis keeps its
  height while the limbs reach for the lowered targets.
* Contact needs height below 6 cm (ankle) / 3 cm (toe) measured *before* the floor shift,
  and a squared displacement below 0.05 / 0.2 m^2 per frame, which nearly always holds.
* A locked ankle is put at height 0 like the toes (``force_on_floor``), although the ankle
  joint sits ~5 cm above the sole on the template.
* Blending weights use alpha((d + 1) / 6) for a distance d, so the frame next to a locked run
  only moves 74 % of the way to it.
* The IK rotates joints in index order, each from the current pose, turning a joint so its
  children's directions point at their targets (the average rotation in log space for the
  pelvis and spine2, which have three children); twist is never touched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from s3.humanml3d import L_ANKLE, L_FOOT, NUM_JOINTS, R_ANKLE, R_FOOT
from s3.quaternion import quat_conj, quat_mul, quat_rotate

SMPL_TO_BVH = np.array([0, 1, 4, 7, 10, 2, 5, 8, 11, 3, 6, 9, 12, 15, 13, 16, 18, 20, 14, 17,
                        19, 21])
"""(22,) SMPL joint index of each template (BVH) joint: ``joints[:, SMPL_TO_BVH]`` (re_order)."""
BVH_TO_SMPL = np.argsort(SMPL_TO_BVH)
"""(22,) BVH joint index of each SMPL joint: the inverse permutation (re_order_inv)."""

BVH_NAMES: tuple[str, ...] = (
    "Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToe", "RightUpLeg", "RightLeg", "RightFoot",
    "RightToe", "Spine", "Spine1", "Spine2", "Neck", "Head", "LeftShoulder", "LeftArm",
    "LeftForeArm", "LeftHand", "RightShoulder", "RightArm", "RightForeArm", "RightHand")
BVH_PARENTS = np.array([-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 12, 11, 14, 15, 16, 11, 18, 19,
                        20])
"""(22,) parent of each template joint, BVH order (-1 for Hips)."""

TEMPLATE_OFFSETS = np.array([
    [-0.001795, -0.223333, 0.028219],   # Hips (unused: the pelvis follows the input)
    [0.069520, -0.091406, -0.006815],   # LeftUpLeg
    [0.034277, -0.375199, -0.004496],   # LeftLeg
    [-0.013596, -0.397961, -0.043693],  # LeftFoot
    [0.026358, -0.055791, 0.119288],    # LeftToe
    [-0.067670, -0.090522, -0.004320],  # RightUpLeg
    [-0.038290, -0.382569, -0.008850],  # RightLeg
    [0.015774, -0.398415, -0.042312],   # RightFoot
    [-0.025372, -0.048144, 0.123348],   # RightToe
    [-0.002533, 0.108963, -0.026696],   # Spine
    [0.005487, 0.135180, 0.001092],     # Spine1
    [0.001457, 0.052922, 0.025425],     # Spine2
    [-0.002778, 0.213870, -0.042857],   # Neck
    [0.005152, 0.064970, 0.051349],     # Head
    [0.078845, 0.121749, -0.034090],    # LeftShoulder
    [0.090977, 0.030469, -0.008868],    # LeftArm
    [0.259612, -0.012772, -0.027456],   # LeftForeArm
    [0.249234, 0.008986, -0.001171],    # LeftHand
    [-0.081759, 0.118833, -0.038615],   # RightShoulder
    [-0.096012, 0.032551, -0.009143],   # RightArm
    [-0.253742, -0.013329, -0.021401],  # RightForeArm
    [-0.255298, 0.007772, -0.005559],   # RightHand
])
"""(22, 3) m, Y-up, facing +Z, BVH order: joint offsets of momask-codes
``visualization/data/template.bvh``, the only part of that file MoMask uses (its rest pose has
identity rotations; the motion is ignored)."""

FOOT_JOINTS_SMPL = (L_ANKLE, L_FOOT, R_ANKLE, R_FOOT)
"""The joints ``remove_fs`` locks, in its order (BVH 3, 4, 7, 8), SMPL indices."""

_CHILDREN = [np.flatnonzero(BVH_PARENTS == j) for j in range(NUM_JOINTS)]


@dataclass(frozen=True)
class FootLockConfig:
    """Thresholds of ``remove_fs`` (momask-codes visualization/remove_fs.py, as called by
    ``Joint2BVHConvertor.convert``).

    Attributes:
        step_sq: m^2 per frame, (ankle, toe): contact needs a squared displacement to the next
            frame below this.
        height: m, (ankle, toe): contact needs a height (before the floor shift) below this.
        floor_quantiles: the floor is the mean of the per-frame lowest foot height between
            these fractions of its sorted values.
        max_floor: m, a floor estimate above this is taken as 0 (e.g. swimming).
        interp_length: frames on each side of a locked run that are blended toward it.
        force_on_floor: locked positions get height 0.
    """

    step_sq: tuple[float, float] = (0.05, 0.2)
    height: tuple[float, float] = (0.06, 0.03)
    floor_quantiles: tuple[float, float] = (0.25, 0.5)
    max_floor: float = 0.5
    interp_length: int = 5
    force_on_floor: bool = True


DEFAULT_FOOT_LOCK = FootLockConfig()


def _check(joints: np.ndarray, min_frames: int) -> np.ndarray:
    j = np.asarray(joints)
    if j.ndim != 3 or j.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"joints must be (T, {NUM_JOINTS}, 3), got shape {j.shape}")
    if j.shape[0] < min_frames:
        raise ValueError(f"need at least {min_frames} frames, got {j.shape[0]}")
    if not np.issubdtype(j.dtype, np.number):
        raise ValueError(f"joints must be numeric, got dtype {j.dtype}")
    j = j.astype(np.float64)
    if not np.isfinite(j).all():
        raise ValueError("joint positions contain NaN or inf")
    return j


def foot_contacts(joints: np.ndarray, config: FootLockConfig = DEFAULT_FOOT_LOCK) -> np.ndarray:
    """(T, 4) bool contact of L_ankle, L_foot, R_ankle, R_foot (``FOOT_JOINTS_SMPL``).

    Args:
        joints: (T, 22, 3) m, Y-up, T >= 2.
    Frame t < T - 1 is in contact when the joint moves less than ``step_sq`` (squared) to frame
    t + 1 and is lower than ``height``; the last frame copies the one before.
    """
    j = _check(joints, 2)
    feet = j[:, list(FOOT_JOINTS_SMPL)]                               # (T, 4, 3)
    step_sq = np.tile(config.step_sq, 2)
    height = np.tile(config.height, 2)
    moving = ((feet[1:] - feet[:-1]) ** 2).sum(-1)
    contact = (moving < step_sq) & (feet[:-1, :, 1] < height)
    return np.concatenate([contact, contact[-1:]], axis=0)


def _floor_height(joints: np.ndarray, config: FootLockConfig) -> float:
    """m, floor estimate: mean of a quantile band of the per-frame lowest foot joint."""
    lowest = np.sort(joints[:, list(FOOT_JOINTS_SMPL), 1].min(axis=1))
    n = len(lowest)
    lo, hi = (int(q * n) for q in config.floor_quantiles)
    # An empty band (only with custom quantiles; the original would give NaN) uses the lowest.
    floor = float(np.mean(lowest[lo:hi])) if hi > lo else float(lowest[0])
    return 0.0 if floor > config.max_floor else floor


def _alpha(t: np.ndarray) -> np.ndarray:
    """Smooth 1 -> 0 blend weight for t in [0, 1] (remove_fs ``alpha``)."""
    return 2.0 * t ** 3 - 3.0 * t ** 2 + 1.0


def lock_feet(joints: np.ndarray, config: FootLockConfig = DEFAULT_FOOT_LOCK) -> np.ndarray:
    """MoMask's foot-skate removal on joint positions (``remove_fs``): the IK targets.

    Args:
        joints: (T, 22, 3) m, Y-up, SMPL order, T >= 2.
    Returns:
        (T, 22, 3) m: every joint shifted down by the floor estimate; each foot joint's
        contact runs (``foot_contacts``, measured before the shift) replaced by the run's mean
        position (at height 0 with ``force_on_floor``); its free frames within
        ``interp_length`` of a run blended toward the nearest locked frame on each side.
    """
    j = _check(joints, 2)
    contact = foot_contacts(j, config)
    out = j.copy()
    out[..., 1] -= _floor_height(j, config)
    n, reach = len(out), config.interp_length
    frames = np.arange(n)
    for column, joint in enumerate(FOOT_JOINTS_SMPL):
        fixed = contact[:, column]
        p = out[:, joint]                                             # a view: edits land in out
        edges = np.diff(np.concatenate([[0], fixed.astype(np.int8), [0]]))
        for start, stop in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
            mean = p[start:stop].mean(axis=0)
            if config.force_on_floor:
                mean[1] = 0.0
            p[start:stop] = mean
        # Nearest locked frame before / after each frame (-1 / n where none).
        before = np.maximum.accumulate(np.where(fixed, frames, -1))
        before = np.concatenate([[-1], before[:-1]])
        after = np.minimum.accumulate(np.where(fixed, frames, n)[::-1])[::-1]
        after = np.concatenate([after[1:], [n]])
        free = ~fixed
        has_l = free & (before >= 0) & (frames - before <= reach)
        has_r = free & (after < n) & (after - frames <= reach)
        l, r = np.clip(before, 0, n - 1), np.clip(after, 0, n - 1)
        # Each side: lerp from the frame's own position toward the locked one with weight
        # alpha((distance + 1) / (reach + 1)); with both sides, the two are lerped by the
        # position between them.
        w_l = _alpha((frames - l + 1) / (reach + 1))[:, None]
        w_r = _alpha((r - frames + 1) / (reach + 1))[:, None]
        toward_l = (1.0 - w_l) * p + w_l * p[l]
        toward_r = (1.0 - w_r) * p + w_r * p[r]
        w_lr = _alpha((frames - l + 1) / np.maximum(r - l + 1, 1))[:, None]
        both = (1.0 - w_lr) * toward_r + w_lr * toward_l
        blended = np.where((has_l & has_r)[:, None], both,
                           np.where(has_l[:, None], toward_l, toward_r))
        use = has_l | has_r
        p[use] = blended[use]
    return out


def _log(q: np.ndarray) -> np.ndarray:
    """(..., 3) half-angle axis vectors of quaternions (..., 4), the w >= 0 cover."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    return v * (np.arctan2(s, q[..., 0]) / (s + 1e-10))[..., None]


def _exp(v: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions of half-angle axis vectors (..., 3); inverse of ``_log``."""
    t = np.linalg.norm(v, axis=-1)
    t = np.where(t == 0, 0.001, t)
    q = np.concatenate([np.cos(t)[..., None], v * (np.sin(t) / t)[..., None]], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _forward_kinematics(rot: np.ndarray, root: np.ndarray) -> np.ndarray:
    """(T, 22, 3) m, BVH order: template joints for local rotations (T, 22, 4), pelvis (T, 3)."""
    glob = np.empty_like(rot)
    pos = np.empty(rot.shape[:-1] + (3,))
    glob[:, 0], pos[:, 0] = rot[:, 0], root
    for j in range(1, NUM_JOINTS):
        p = BVH_PARENTS[j]
        pos[:, j] = pos[:, p] + quat_rotate(glob[:, p], TEMPLATE_OFFSETS[j])
        glob[:, j] = quat_mul(glob[:, p], rot[:, j])
    return pos


def _solve_rotations(targets: np.ndarray, root: np.ndarray, iterations: int) -> np.ndarray:
    """(T, 22, 4) local template rotations fitted to ``targets`` (``BasicInverseKinematics``).

    Args:
        targets: (T, 22, 3) m, BVH order.  root: (T, 3) m, the pelvis, held fixed.
    Each iteration visits the joints in index order. A joint with children is turned, in the
    current pose, by the rotation taking each child's direction to that child's target
    direction (about their cross product); with several children the rotations are averaged
    in log space. Parents precede children, so the global rotations and positions needed at
    joint j are kept up to date incrementally instead of by a full FK per joint.
    """
    n = targets.shape[0]
    rot = np.zeros((n, NUM_JOINTS, 4))
    rot[..., 0] = 1.0
    glob = rot.copy()
    pos = np.empty((n, NUM_JOINTS, 3))
    for _ in range(iterations):
        for j in range(NUM_JOINTS):
            p = BVH_PARENTS[j]
            if p < 0:
                pos[:, j], glob[:, j] = root, rot[:, j]
            else:
                pos[:, j] = pos[:, p] + quat_rotate(glob[:, p], TEMPLATE_OFFSETS[j])
                glob[:, j] = quat_mul(glob[:, p], rot[:, j])
            kids = _CHILDREN[j]
            if len(kids) == 0:
                continue
            here = pos[:, j, None]                                    # (T, 1, 3)
            now = quat_rotate(glob[:, j, None], TEMPLATE_OFFSETS[kids])      # child - joint, (T, C, 3)
            want = targets[:, kids] - here
            now = now / (np.linalg.norm(now, axis=-1, keepdims=True) + 1e-10)
            want = want / (np.linalg.norm(want, axis=-1, keepdims=True) + 1e-10)
            angle = np.arccos(np.clip((now * want).sum(-1), -1.0, 1.0))
            axis = quat_rotate(quat_conj(glob[:, j, None]), np.cross(now, want))  # into the joint's frame
            axis = axis / (np.linalg.norm(axis, axis=-1, keepdims=True) + 1e-10)
            turn = np.concatenate([np.cos(angle / 2)[..., None],
                                   axis * np.sin(angle / 2)[..., None]], axis=-1)
            turn = turn[:, 0] if len(kids) == 1 else _exp(_log(turn).mean(axis=1))
            rot[:, j] = quat_mul(rot[:, j], turn)
            glob[:, j] = rot[:, j] if p < 0 else quat_mul(glob[:, p], rot[:, j])
    return rot


def refit_to_template(joints: np.ndarray, iterations: int = 100, foot_ik: bool = True,
                      config: FootLockConfig = DEFAULT_FOOT_LOCK) -> np.ndarray:
    """MoMask's final joints: ``Joint2BVHConvertor.convert(joints, None, iterations, foot_ik)[1]``.

    Args:
        joints: (T, 22, 3) m, Y-up, SMPL order (``recover_from_ric`` output); T >= 2 with
            ``foot_ik``, T >= 1 without.
        iterations: IK sweeps over the skeleton (MoMask's gen_t2m.py uses 100).
        foot_ik: lock the feet first (``lock_feet``); otherwise only the template refit.
        config: ``lock_feet`` thresholds.
    Returns:
        (T, 22, 3) float64 m, Y-up, SMPL order: FK of the template skeleton, so bone lengths
        are the template's in every frame; the pelvis is the input's (not floor-shifted).
    """
    j = _check(joints, 2 if foot_ik else 1)
    if isinstance(iterations, bool) or int(iterations) != iterations or iterations < 0:
        raise ValueError(f"iterations must be a non-negative integer, got {iterations!r}")
    root = j[:, 0].copy()  # taken before the floor shift, as convert() does
    targets = lock_feet(j, config) if foot_ik else j
    bvh_targets = targets[:, SMPL_TO_BVH]
    rot = _solve_rotations(bvh_targets, root, int(iterations))
    return _forward_kinematics(rot, root)[:, BVH_TO_SMPL]


def refit_many_to_template(clips: list[np.ndarray], iterations: int = 100, foot_ik: bool = True,
                           config: FootLockConfig = DEFAULT_FOOT_LOCK) -> list[np.ndarray]:
    """``refit_to_template`` of each clip, with one IK solve for all of them.

    The IK is independent per frame, so the frames of all clips are stacked and solved
    together (the foot locking stays per clip); this removes the per-joint Python overhead
    that dominates for short clips and gives the same joints as clip-by-clip refits.
    """
    if isinstance(iterations, bool) or int(iterations) != iterations or iterations < 0:
        raise ValueError(f"iterations must be a non-negative integer, got {iterations!r}")
    if not clips:
        return []
    checked = [_check(c, 2 if foot_ik else 1) for c in clips]
    roots = [c[:, 0].copy() for c in checked]          # before the floor shift, as convert()
    targets = [lock_feet(c, config) if foot_ik else c for c in checked]
    root = np.concatenate(roots)
    rot = _solve_rotations(np.concatenate(targets)[:, SMPL_TO_BVH], root, int(iterations))
    fitted = _forward_kinematics(rot, root)[:, BVH_TO_SMPL]
    return np.split(fitted, np.cumsum([len(c) for c in checked])[:-1])
