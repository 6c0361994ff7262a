"""The clip as the robot executes it: a cosine blend in from the standing pose, the clip, and a
cosine blend back. The verifier simulates exactly this and the bridge streams exactly this.

The blends interpolate joints, horizontal pelvis position and pelvis orientation between the
default stance and the clip's first (last) frame. The pelvis height is not interpolated: joints
blended linearly change the legs' vertical reach non-linearly, and a linear height sank the soles
up to 4.8 cm into the floor on real captures (CMU 111_10, 16_27): the whole-body controller saw
no stance foot at frame 0 and the robot dropped to its knees. Instead, per blend frame,
the pelvis height is the one that puts the lowest sole point (forward kinematics of the G1's
foot collision geometry) at the clearance interpolated between the two ends' clearances: zero
at the stance (it stands on the floor), the clip's own at its end. So the blends are continuous
with the clip and never put a sole deeper than the clip's first or last frame does.

A policy whose reference clock lags the timeline (it paused, see
``s3.policies.base.Policy.reference_lag``) is given frames past the timeline's end until its
clock has reached the end, for at most ``MAX_CLOCK_LAG_SECONDS``; those frames repeat the final
stance (:func:`held_to`), so the verifier judges and the bridge executes the same frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from s3 import g1_spec
from s3.g1_model import G1Model
from s3.robot_reference import RobotReference, joint_velocities

BLEND_IN_SECONDS = 3.0
BLEND_OUT_SECONDS = 2.0
PHASES = ("blend_in", "clip", "blend_out")
MAX_CLOCK_LAG_SECONDS = 5.0
"""s, the longest a policy's reference clock may lag the timeline at its end: the rollout and the
bridge keep running (on the final stance) until the clock has reached the end, at most this
long beyond it. Above the 3.3 s ``wbc`` lags on the benchmark suite's 0.5 m/s walk."""


@dataclass
class ExecutedTimeline:
    """A reference with its stance blends; ``phase`` (T,) int indexes ``PHASES``."""

    reference: RobotReference
    phase: np.ndarray

    def clip_frames(self) -> np.ndarray:
        """(T,) bool, frames of the clip itself."""
        return self.phase == 1


def sole_clearance(g1: G1Model, joint_pos: np.ndarray, base_pos: np.ndarray,
                   base_quat: np.ndarray, data: mujoco.MjData | None = None) -> np.ndarray:
    """(T,) m, height above the floor of the lowest sole point (both feet's collision geoms;
    negative: below the floor) of the poses joint_pos (T, 29) rad, base_pos (T, 3) m,
    base_quat (T, 4) w, x, y, z. ``data``: scratch ``MjData`` of ``g1.model`` to reuse (making
    one costs more than a blend's forward kinematics)."""
    model = g1.model
    data = mujoco.MjData(model) if data is None else data
    geoms = [g for side in g1.foot_geom_ids for g in side]
    t = joint_pos.shape[0]
    if not _capsules_over_level_floor(g1, geoms):
        fromto = np.zeros(6)
        out = np.zeros(t)
        for k in range(t):
            _pose(g1, data, joint_pos[k], base_pos[k], base_quat[k])
            out[k] = min(mujoco.mj_geomDistance(model, data, g, g1.floor_geom_id, 10.0, fromto)
                         for g in geoms)
        return out
    # Capsules over the plane z = 0: a capsule's lowest point is its lower end cap, centre
    # height -+ half-length times its axis' z, less the radius (what mj_geomDistance gives).
    centre_z = np.zeros((t, len(geoms)))
    axis_z = np.zeros((t, len(geoms)))
    for k in range(t):
        _pose(g1, data, joint_pos[k], base_pos[k], base_quat[k])
        centre_z[k] = data.geom_xpos[geoms, 2]
        axis_z[k] = data.geom_xmat[geoms, 8]
    radius, half = model.geom_size[geoms, 0], model.geom_size[geoms, 1]
    ends = np.minimum(centre_z + half * axis_z, centre_z - half * axis_z)
    return (ends - radius).min(axis=1)


def _pose(g1: G1Model, data: mujoco.MjData, joint_pos: np.ndarray, base_pos: np.ndarray,
          base_quat: np.ndarray) -> None:
    """``data``'s body and geom poses at one pose (forward kinematics only)."""
    data.qpos[0:3] = base_pos
    data.qpos[3:7] = base_quat
    data.qpos[g1.qpos_adr] = joint_pos
    mujoco.mj_kinematics(g1.model, data)


def _capsules_over_level_floor(g1: G1Model, geoms: list[int]) -> bool:
    """Whether every geom of ``geoms`` is a capsule and the floor the plane z = 0."""
    return (all(g1.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE for g in geoms)
            and g1.floor_is_plane_z0())


def _yaw_quat(quat_wxyz: np.ndarray) -> np.ndarray:
    yaw = Rotation.from_quat(quat_wxyz, scalar_first=True).as_euler("ZYX")[0]
    return Rotation.from_euler("Z", yaw).as_quat(scalar_first=True)


def _cosine(n: int) -> np.ndarray:
    """(n,) weights 0 -> 1, cosine profile, excluding both end points."""
    u = np.arange(1, n + 1) / (n + 1)
    return 0.5 - 0.5 * np.cos(np.pi * u)


def _blend(g1: G1Model, q0: np.ndarray, q1: np.ndarray, p0: np.ndarray, p1: np.ndarray,
           r0: np.ndarray, r1: np.ndarray, n: int, data: mujoco.MjData
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n frames strictly between pose 0 and pose 1 (joints (29,) rad, pelvis (3,) m and (4,)
    wxyz): joints and horizontal pelvis linear, orientation slerped, all on the cosine profile;
    pelvis height such that the lowest sole point is at the clearance interpolated between the
    two poses' (``data``: scratch for the forward kinematics). Returns (n, 29), (n, 3), (n, 4)."""
    w = _cosine(n)[:, None]
    slerp = Slerp([0.0, 1.0], Rotation.from_quat(np.stack([r0, r1]), scalar_first=True))
    q = q0 + (q1 - q0) * w
    p = p0 + (p1 - p0) * w
    r = slerp(w[:, 0]).as_quat(scalar_first=True)
    ends = sole_clearance(g1, np.stack([q0, q1]), np.stack([p0, p1]), np.stack([r0, r1]), data)
    wanted = ends[0] + (ends[1] - ends[0]) * w[:, 0]
    p[:, 2] += wanted - sole_clearance(g1, q, p, r, data)  # clearance moves 1:1 with pelvis height
    return q, p, r


def with_stance_blends(ref: RobotReference, g1: G1Model,
                       blend_in: float = BLEND_IN_SECONDS, blend_out: float = BLEND_OUT_SECONDS
                       ) -> ExecutedTimeline:
    """``ref`` preceded by a blend from the default stance (standing on the floor at the clip's
    first base position, ``g1.nominal_pelvis_height`` m, heading of its first frame) and
    followed by a blend back to the default stance under its last frame; blend soles as the
    module docstring says."""
    fps = ref.fps
    n_in, n_out = int(round(blend_in * fps)), int(round(blend_out * fps))
    parts_q, parts_p, parts_r, phases = [], [], [], []
    height = g1.nominal_pelvis_height
    stance = np.asarray(g1_spec.DEFAULT_STANCE, dtype=float)
    stand_start = np.array([ref.base_pos[0, 0], ref.base_pos[0, 1], height])
    stand_end = np.array([ref.base_pos[-1, 0], ref.base_pos[-1, 1], height])
    yaw0, yaw1 = _yaw_quat(ref.base_quat[0]), _yaw_quat(ref.base_quat[-1])
    data = mujoco.MjData(g1.model)
    if n_in:
        q, p, r = _blend(g1, stance, ref.joint_pos[0], stand_start, ref.base_pos[0], yaw0,
                         ref.base_quat[0], n_in, data)
        parts_q += [stance[None], q]
        parts_p += [stand_start[None], p]
        parts_r += [yaw0[None], r]
        phases.append(np.zeros(n_in + 1, dtype=np.int64))
    parts_q.append(ref.joint_pos)
    parts_p.append(ref.base_pos)
    parts_r.append(ref.base_quat)
    phases.append(np.ones(ref.num_frames, dtype=np.int64))
    if n_out:
        q, p, r = _blend(g1, ref.joint_pos[-1], stance, ref.base_pos[-1], stand_end,
                         ref.base_quat[-1], yaw1, n_out, data)
        parts_q += [q, stance[None]]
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


def held_to(timeline: ExecutedTimeline, num_frames: int) -> ExecutedTimeline:
    """``timeline`` lengthened to ``num_frames`` by repeating its last frame at rest (phase
    blend_out): what a policy whose reference clock lags is given past the end. A timeline
    already that long is returned as it is."""
    ref = timeline.reference
    extra = num_frames - ref.num_frames
    if extra <= 0:
        return timeline

    def hold(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a, np.repeat(a[-1:], extra, axis=0)])

    joint_vel = np.concatenate([ref.joint_vel, np.zeros((extra, ref.joint_vel.shape[1]))])
    held = RobotReference(joint_pos=hold(ref.joint_pos), joint_vel=joint_vel,
                          base_pos=hold(ref.base_pos), base_quat=hold(ref.base_quat), fps=ref.fps,
                          retargeter=ref.retargeter, note=ref.note)
    phase = np.concatenate([timeline.phase, np.full(extra, 2, dtype=np.int64)])
    return ExecutedTimeline(held, phase)
