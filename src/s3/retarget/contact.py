"""Foot contact: which source feet are in stance, and the base height that puts them on the floor.

The direction-matching IK also pulls stance ankles gently to the floor (a low-cost task), which
evens out feet that matched leg directions would put at different heights. It cannot fully
when the source pelvis is carried by something else: in CMU 111_10 (sitting on a chair) the
damped pelvis roll leaves one robot foot up to 9 cm above the floor while seated.
"""

from __future__ import annotations

import mujoco
import numpy as np

from s3 import humanml3d as hm
from s3.g1_model import G1Model

STANCE_CLEARANCE = 0.05  # m above the floor a source foot may be and still bear weight
STANCE_SPEED = 0.35      # m/s, horizontal foot speed below which it bears weight
ANKLE_REST_HEIGHT = 0.06  # m, ankle joint height of a flat human foot (HumanML3D skeleton)


def stance_mask(joints: np.ndarray, fps: float, flat: bool = False,
                clearance: float = STANCE_CLEARANCE) -> np.ndarray:
    """(T, 2) bool, left/right source foot on the floor and (nearly) still.

    ``flat``: both ankle and toe must be down (a foot rolling onto its toes does not count).
    """
    t = joints.shape[0]
    out = np.zeros((t, 2), dtype=bool)
    for side, (ankle, toe) in enumerate(((hm.L_ANKLE, hm.L_FOOT), (hm.R_ANKLE, hm.R_FOOT))):
        combine = np.maximum if flat else np.minimum
        height = combine(joints[:, toe, 2], joints[:, ankle, 2] - ANKLE_REST_HEIGHT)
        p = joints[:, toe, :2]
        speed = np.linalg.norm(np.gradient(p, axis=0), axis=-1) * fps if t > 1 else np.zeros(t)
        out[:, side] = (height < clearance) & (speed < STANCE_SPEED)
    return out


def sole_heights(g1: G1Model, qs: np.ndarray) -> np.ndarray:
    """(T, 2) m, lowest point of each robot foot above the floor for configurations (T, nq)."""
    model = g1.model
    data = mujoco.MjData(model)
    fromto = np.zeros(6)
    out = np.zeros((qs.shape[0], 2))
    for i, q in enumerate(qs):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        for side in (0, 1):
            out[i, side] = min(mujoco.mj_geomDistance(model, data, g, g1.floor_geom_id, 1.0, fromto)
                               for g in g1.foot_geom_ids[side])
    return out


def ground_base_height(g1: G1Model, qs: np.ndarray, stance: np.ndarray) -> np.ndarray:
    """(T,) m to add to the base height so stance feet touch the floor and no foot sinks more
    than 8 mm below it.

    Frames without a stance foot (flight) interpolate between their neighbours.
    """
    soles = sole_heights(g1, qs)
    t = qs.shape[0]
    frames = np.arange(t)
    has = stance.any(axis=1)
    lowest_stance = np.where(stance, soles, np.inf).min(axis=1)
    highest_stance = np.where(stance, soles, -np.inf).max(axis=1)
    # With two stance feet at different heights, sink the lower one by up to 6 mm (inside the
    # 1 cm tolerance) to split the difference.
    split = np.where(has, np.minimum(0.006, 0.5 * (highest_stance - lowest_stance)), 0.0)
    if has.any():
        shift = np.interp(frames, frames[has], -(lowest_stance + split)[has])
    else:
        shift = np.full(t, -soles.min())
    if t >= 5:
        shift = np.convolve(np.pad(shift, 2, mode="edge"), np.ones(5) / 5, mode="valid")
    return np.maximum(shift, -0.008 - soles.min(axis=1))
