"""Position matching (GMR-style) retargeting: human keypoints scaled to the G1, then mink IK.

The idea is GMR's (research/g1.md 3.3): scale the human's keypoints to the robot's size, then
solve, frame by frame, a weighted inverse-kinematics problem whose tasks pull robot bodies to
those points and orientations. The implementation and the scaling rules are S3's own.

Scaling (all from the clip itself, nothing assumed about the subject):

- Floor: captured floors are not level, so the floor height is fitted as a line in time
  through the lowest foot joint of the frames where a foot stands, and subtracted from every z.
- Standing height ``H = 0.985 (hip drop + femur + tibia + flat ankle height)`` of the human,
  from median bone lengths, the hips' drop below the pelvis in the pelvis frame, and the ankle
  height of flat-footed frames; 0.985 is the knee bend of a relaxed stance (HumanML3D subjects
  stand at 98-99 % of their straight-leg pelvis height).
  ``s_root = g1.nominal_pelvis_height / H`` (about 0.78-0.81): a standing human maps to the
  G1's default stance, which stands with bent knees at 0.757 m.
- Pelvis trajectory: ``s_root * pelvis`` (x, y and z), so strides and jumps scale with height.
- Ankles (and the feet through them): relative to the pelvis, also ``s_root``, so a planted
  human foot stays planted; then ground alignment ``z += ankle_height_robot - s_root *
  flat_ankle_height_human`` (a flat human foot puts the G1's sole on z = 0) and a lateral shift
  along the pelvis's left axis of ``hip_half_width_robot - s_root * hip_half_width_human``
  (the G1's hips are relatively wider: its feet keep the human's distance from the hips).
- Every other keypoint: per bone, ``target[j] = target[parent] + (L_robot[j] / L_human[j]) *
  (p[j] - p[parent])`` along HumanML3D's tree, with ``L_robot`` the bone length between the
  robot points of :mod:`s3.retarget.robot_to_human` at the zero pose. The target skeleton has
  the G1's proportions and the human's bone directions (CMU and SMPL skeletons differ a lot in
  spine and collar lengths; this absorbs it).

Orientation targets (rotation matrices, columns forward, left, up; up is exact, left is only
made orthogonal to it, so uneven captured hips or shoulders do not roll the frame):

- pelvis: up = pelvis->spine1, tilted forward by ``PELVIS_PITCH_OFFSET`` (captured skeletons put
  spine1 a little behind the pelvis); left = left hip - right hip.
- torso: up = spine1->shoulder midpoint (the most consistent upright axis across SMPL-like and
  CMU skeletons; spine3->neck leans back 10-20 degrees on CMU); left = left - right shoulder.
- feet: from ankle->toe, heading of its horizontal part (blended to the pelvis heading as the
  foot points down, e.g. toe-off, and kept within ``FOOT_MAX_TURN`` of it), pitch minus the
  clip's own flat-foot pitch (a flat human foot gives a level G1 foot), no roll.

IK (mink, solver daqp, ``limits=[ConfigurationLimit]`` so joint limits are never exceeded):

=========================  =============  ================  ===================================
body                       position cost  orientation cost  target
=========================  =============  ================  ===================================
pelvis                     30             10                scaled pelvis, pelvis triad
torso_link                 0              8                 torso triad
l/r_knee_link              4              0                 knee keypoint
l/r_ankle_roll_link        40             10                ground-aligned ankle, foot frame
l/r_shoulder_roll_link     3              0                 shoulder keypoint
l/r_elbow_link             4              0                 elbow keypoint
l/r_wrist_yaw_link         6              0                 wrist keypoint
posture (29 joints)        0.3 (wrists 1.0, waist roll 0.6) toward ``g1_spec.DEFAULT_STANCE``
=========================  =============  ================  ===================================

Costs weigh metres and radians (mink squares them). Frames are solved at the source rate
(20 fps), each warm-started from the previous solution with the base shifted by the pelvis
target's step, iterating steps of ``solve_ik`` (dt = 1, so a step is a full damped Gauss-Newton
step; damping 1.0, which keeps the solution on its branch through the shoulder singularity)
until the weighted task error drops by less than 2 % (at most 4 per frame); the first frame
starts from the default stance and iterates to convergence (damping 0.05, at most 60). The
result is resampled to 50 Hz (joints and base position Catmull-Rom, clipped to the joint
limits; base quaternion normalised lerp), feet are lifted out of the floor where the sole
capsules dip below z = 0 (the base rises by a smoothed lift that is nowhere smaller than
needed), and joint velocities are central differences (``s3.robot_reference``).

Cost: about 0.1 s CPU per 5 s clip (2-3 ``solve_ik`` per frame, ~0.25 ms each, three quarters
of it mink's per-task error and Jacobian assembly in Python; daqp itself ~15 %).
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from s3 import g1_spec
from s3 import humanml3d as hm
from s3.g1_model import G1Model, load_g1
from s3.humanml3d import MotionClip
from s3.robot_reference import ROBOT_FPS, RobotReference, joint_velocities
from s3.retarget.base import Retargeter, RetargetError
from s3.retarget.source_check import checked_source
from s3.retarget.robot_to_human import (
    interpolate_cubic,
    interpolate_quaternions,
    keypoints_from_qpos,
    qpos_from_reference,
    resample_times,
)

_SPINE1 = hm.JOINT_NAMES.index("spine1")

PELVIS_PITCH_OFFSET = 0.04
"""rad, forward tilt added to the pelvis frame measured from pelvis->spine1: captured skeletons
put spine1 0.7-3 degrees behind the pelvis's vertical in a neutral stance (procedural 2.7,
CMU standing frames 0.7-3.2), which would otherwise tilt the G1's pelvis back."""

FOOT_MAX_TURN = 0.8
"""rad, largest heading of a foot target relative to the pelvis (toes turned in or out)."""

STANCE_KNEE_FACTOR = 0.985
"""Relaxed standing pelvis height / straight-leg pelvis height of a human (see module doc)."""


@dataclass(frozen=True)
class PositionMatchingConfig:
    """Weights and solver settings of :class:`PositionMatchingRetargeter` (see module doc).

    Costs: position per metre, orientation per radian (mink FrameTask costs).
    """

    pelvis_cost: tuple[float, float] = (30.0, 10.0)
    torso_cost: tuple[float, float] = (0.0, 8.0)
    knee_cost: float = 4.0
    foot_cost: tuple[float, float] = (40.0, 10.0)
    shoulder_cost: float = 3.0
    elbow_cost: float = 4.0
    wrist_cost: float = 6.0
    posture_cost: float = 0.3
    posture_wrist_cost: float = 1.0
    posture_waist_roll_cost: float = 0.6
    damping: float = 1.0
    """Levenberg-Marquardt damping of a step (per rad^2 of joint motion, against the squared
    costs): it keeps a frame's solution near the previous one, so that an arm passing the
    shoulder's singularity (straight and horizontal) does not flip to another branch."""
    first_frame_damping: float = 0.05
    max_iterations: int = 4
    first_frame_iterations: int = 60
    min_improvement: float = 0.02
    """Stop iterating a frame once the weighted error drops by less than this fraction."""
    first_frame_improvement: float = 1e-4
    """The same for the first frame, which starts from the default stance, not a solution."""
    solver: str = "daqp"


@dataclass
class ScaledTargets:
    """The human clip scaled to the G1 (world frame, Z-up, levelled floor at z = 0).

    Attributes:
        keypoints: (T, 22, 3) m, HumanML3D joints in robot proportions (ankles ground-aligned).
        pelvis_rot, torso_rot: (T, 3, 3) rotation matrices (columns forward, left, up).
        foot_rot: (T, 2, 3, 3) left, right foot frames.
        scale: s_root, robot / human standing pelvis height.
        human_height: m, the human's estimated standing pelvis height.
    """

    keypoints: np.ndarray
    pelvis_rot: np.ndarray
    torso_rot: np.ndarray
    foot_rot: np.ndarray
    scale: float
    human_height: float


class PositionMatchingRetargeter(Retargeter):
    """GMR-style keypoint and orientation matching with mink (see the module doc).

    Loads the G1 once (or takes ``g1``) and reuses one mink Configuration and its Task objects
    for every clip; not thread-safe.
    """

    name = "position"

    def __init__(self, g1: G1Model | None = None,
                 config: PositionMatchingConfig | None = None) -> None:
        self.g1 = g1 if g1 is not None else load_g1()
        self.config = config or PositionMatchingConfig()
        model = self.g1.model
        self._stance_qpos = model.qpos0.copy()
        self._stance_qpos[2] = self.g1.nominal_pelvis_height
        self._stance_qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
        self._stance_qpos[self.g1.qpos_adr] = g1_spec.DEFAULT_STANCE
        # Robot proportions: bone lengths between the keypoint bodies at the zero pose (straight
        # limbs), and heights/widths of the default stance.
        zero = model.qpos0.copy()
        zero[3:7] = (1.0, 0.0, 0.0, 0.0)
        kp_zero = keypoints_from_qpos(self.g1, zero[None])[0]
        self.robot_bones = np.linalg.norm(kp_zero[1:] - kp_zero[hm.PARENTS[1:]], axis=1)
        self.robot_bones = np.concatenate([[0.0], self.robot_bones])
        kp_stance = keypoints_from_qpos(self.g1, self._stance_qpos[None])[0]
        self.robot_ankle_height = float(kp_stance[[hm.L_ANKLE, hm.R_ANKLE], 2].mean())
        self.robot_hip_half_width = 0.5 * float(np.linalg.norm(
            kp_stance[hm.L_HIP] - kp_stance[hm.R_HIP]))
        self._build_tasks()
        self._foot_lowest = _SoleHeight(self.g1)

    # --- set-up ---------------------------------------------------------------------------

    def _build_tasks(self) -> None:
        c = self.config
        model = self.g1.model
        self.configuration = mink.Configuration(model, self._stance_qpos.copy())

        def frame(body: str, cost: tuple[float, float]) -> mink.FrameTask:
            return mink.FrameTask(body, "body", position_cost=cost[0], orientation_cost=cost[1])

        # The torso task has no position cost: its target translation (spine1) is ignored.
        self.pelvis_task = frame("pelvis", c.pelvis_cost)
        self.torso_task = frame("torso_link", c.torso_cost)
        self.foot_tasks = (frame("left_ankle_roll_link", c.foot_cost),
                           frame("right_ankle_roll_link", c.foot_cost))
        self.point_tasks: list[tuple[mink.FrameTask, int]] = []
        for body, joint, cost in (
                ("left_knee_link", hm.L_KNEE, c.knee_cost),
                ("right_knee_link", hm.R_KNEE, c.knee_cost),
                ("left_shoulder_roll_link", hm.L_SHOULDER, c.shoulder_cost),
                ("right_shoulder_roll_link", hm.R_SHOULDER, c.shoulder_cost),
                ("left_elbow_link", hm.L_ELBOW, c.elbow_cost),
                ("right_elbow_link", hm.R_ELBOW, c.elbow_cost),
                ("left_wrist_yaw_link", hm.L_WRIST, c.wrist_cost),
                ("right_wrist_yaw_link", hm.R_WRIST, c.wrist_cost)):
            if cost > 0.0:
                self.point_tasks.append((frame(body, (cost, 0.0)), joint))
        posture_cost = np.full(model.nv, c.posture_cost)
        for i, name in enumerate(g1_spec.JOINT_NAMES):
            if "wrist" in name:
                posture_cost[self.g1.dof_adr[i]] = c.posture_wrist_cost
            elif name == "waist_roll_joint":
                posture_cost[self.g1.dof_adr[i]] = c.posture_waist_roll_cost
        self.posture_task = mink.PostureTask(model, cost=posture_cost)
        self.posture_task.set_target(self._stance_qpos)
        self.tasks: list[mink.tasks.BaseTask] = [
            self.pelvis_task, self.torso_task, *self.foot_tasks,
            *(t for t, _ in self.point_tasks), self.posture_task]
        self.limits = [mink.ConfigurationLimit(model)]
        # Bodies and weights of the cheap convergence measure (positions and orientations).
        def body_id(name: str) -> int:
            return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name))
        self._err_pos_ids = np.array(
            [body_id("pelvis"), body_id("left_ankle_roll_link"), body_id("right_ankle_roll_link")]
            + [body_id(t.frame_name) for t, _ in self.point_tasks])
        self._err_pos_w = np.array([c.pelvis_cost[0], c.foot_cost[0], c.foot_cost[0]]
                                   + [t.cost[0] for t, _ in self.point_tasks])
        self._err_rot_ids = np.array([body_id("pelvis"), body_id("torso_link"),
                                      body_id("left_ankle_roll_link"),
                                      body_id("right_ankle_roll_link")])
        self._err_rot_w = np.array([c.pelvis_cost[1], c.torso_cost[1],
                                    c.foot_cost[1], c.foot_cost[1]])

    # --- public ---------------------------------------------------------------------------

    def retarget(self, clip: MotionClip) -> RobotReference:
        """The 50 Hz G1 reference of ``clip``; RetargetError names a bad input."""
        joints = checked_source(clip)
        targets = self.scaled_targets(joints, clip.fps, clip.ballistic)
        qpos20 = self.solve(targets)
        return self._to_reference(qpos20, clip.fps, targets)

    def scaled_targets(self, joints: np.ndarray, fps: float = hm.FPS,
                       ballistic: np.ndarray | None = None) -> ScaledTargets:
        """Scale (T, 22, 3) m Z-up human joints to the G1 (see the module doc)."""
        j = np.array(joints, dtype=np.float64)
        j[..., 2] -= _floor_height(j, fps, ballistic)[:, None]
        bones = np.median(hm.bone_lengths(j), axis=0)
        pelvis_rot = _triad(j[:, hm.L_HIP] - j[:, hm.R_HIP], j[:, _SPINE1] - j[:, hm.PELVIS])
        pelvis_rot = pelvis_rot @ _rot_y(PELVIS_PITCH_OFFSET)
        shoulders = 0.5 * (j[:, hm.L_SHOULDER] + j[:, hm.R_SHOULDER])
        torso_rot = _triad(j[:, hm.L_SHOULDER] - j[:, hm.R_SHOULDER], shoulders - j[:, _SPINE1])
        # Human measures.
        up = pelvis_rot[:, :, 2]
        hip_drop = -np.einsum("tsi,ti->ts", j[:, [hm.L_HIP, hm.R_HIP]] - j[:, None, hm.PELVIS], up)
        ankle_flat, flat_pitch = _flat_foot(j)
        femur = 0.5 * (bones[hm.L_KNEE] + bones[hm.R_KNEE])
        tibia = 0.5 * (bones[hm.L_ANKLE] + bones[hm.R_ANKLE])
        height = STANCE_KNEE_FACTOR * (float(np.median(hip_drop)) + femur + tibia + ankle_flat)
        scale = self.g1.nominal_pelvis_height / height
        hip_half = 0.5 * float(np.median(np.linalg.norm(j[:, hm.L_HIP] - j[:, hm.R_HIP], axis=1)))
        # Per-bone chain in robot proportions.
        ratio = np.divide(self.robot_bones, bones, out=np.ones(hm.NUM_JOINTS), where=bones > 1e-6)
        kp = np.empty_like(j)
        kp[:, hm.PELVIS] = scale * j[:, hm.PELVIS]
        feet = (hm.L_ANKLE, hm.R_ANKLE, hm.L_FOOT, hm.R_FOOT)  # placed below
        for k in range(1, hm.NUM_JOINTS):  # parents come before their children
            if k not in feet:
                p = hm.PARENTS[k]
                kp[:, k] = kp[:, p] + ratio[k] * (j[:, k] - j[:, p])
        # Ankles: uniform scale about the pelvis, ground aligned, hips' width.
        left = pelvis_rot[:, :, 1].copy()
        left[:, 2] = 0.0
        left /= np.maximum(np.linalg.norm(left, axis=1, keepdims=True), 1e-9)
        widen = self.robot_hip_half_width - scale * hip_half
        lift = self.robot_ankle_height - scale * ankle_flat
        for ankle, toe, side in ((hm.L_ANKLE, hm.L_FOOT, 1.0), (hm.R_ANKLE, hm.R_FOOT, -1.0)):
            kp[:, ankle] = kp[:, hm.PELVIS] + scale * (j[:, ankle] - j[:, hm.PELVIS])
            kp[:, ankle] += side * widen * left
            kp[:, ankle, 2] += lift
            kp[:, toe] = kp[:, ankle] + ratio[toe] * (j[:, toe] - j[:, ankle])
        foot_rot = np.stack([
            _foot_frame(j[:, hm.L_FOOT] - j[:, hm.L_ANKLE], flat_pitch[0], pelvis_rot),
            _foot_frame(j[:, hm.R_FOOT] - j[:, hm.R_ANKLE], flat_pitch[1], pelvis_rot)], axis=1)
        return ScaledTargets(kp, pelvis_rot, torso_rot, foot_rot, scale, height)

    def solve(self, targets: ScaledTargets) -> np.ndarray:
        """(T, nq) MuJoCo configurations (at the source rate) tracking ``targets`` by IK."""
        c = self.config
        cfg = self.configuration
        kp = targets.keypoints
        n = kp.shape[0]
        pelvis_q = _quat_from_matrix(targets.pelvis_rot)
        torso_q = _quat_from_matrix(targets.torso_rot)
        foot_q = _quat_from_matrix(targets.foot_rot)
        eye_q = np.array([1.0, 0.0, 0.0, 0.0])
        out = np.empty((n, self.g1.model.nq))
        q = self._stance_qpos.copy()
        q[0:3] = kp[0, hm.PELVIS]
        q[3:7] = _yaw_quat(targets.pelvis_rot[0])
        for t in range(n):
            if t > 0:
                q = out[t - 1].copy()
                q[0:3] += kp[t, hm.PELVIS] - kp[t - 1, hm.PELVIS]
            cfg.update(q)
            self.pelvis_task.set_target(_se3(pelvis_q[t], kp[t, hm.PELVIS]))
            self.torso_task.set_target(_se3(torso_q[t], kp[t, _SPINE1]))
            for side, ankle in enumerate((hm.L_ANKLE, hm.R_ANKLE)):
                self.foot_tasks[side].set_target(_se3(foot_q[t, side], kp[t, ankle]))
            for task, joint in self.point_tasks:
                task.set_target(_se3(eye_q, kp[t, joint]))
            pos_targets = np.concatenate([kp[t, [hm.PELVIS, hm.L_ANKLE, hm.R_ANKLE]],
                                          kp[t, [j for _, j in self.point_tasks]]])
            rot_targets = np.stack([targets.pelvis_rot[t], targets.torso_rot[t],
                                    targets.foot_rot[t, 0], targets.foot_rot[t, 1]])
            error = self._error(pos_targets, rot_targets)
            first = t == 0
            tolerance = c.first_frame_improvement if first else c.min_improvement
            for _ in range(c.first_frame_iterations if first else c.max_iterations):
                try:
                    v = mink.solve_ik(cfg, self.tasks, 1.0, c.solver,
                                      c.first_frame_damping if first else c.damping,
                                      limits=self.limits)
                except mink.NoSolutionFound as exc:
                    raise RetargetError(f"IK failed at frame {t}: {exc}") from exc
                cfg.integrate_inplace(v, 1.0)
                new_error = self._error(pos_targets, rot_targets)
                done = new_error > error * (1.0 - tolerance)
                error = new_error
                if done:
                    break
            out[t] = cfg.data.qpos
        return out

    # --- internals ------------------------------------------------------------------------

    def _error(self, pos_targets: np.ndarray, rot_targets: np.ndarray) -> float:
        """Weighted squared task error at the configuration (positions m, angles rad)."""
        data = self.configuration.data
        dp = data.xpos[self._err_pos_ids] - pos_targets
        r = data.xmat[self._err_rot_ids].reshape(-1, 3, 3)
        cos = 0.5 * (np.einsum("kij,kij->k", r, rot_targets) - 1.0)
        angle = np.arccos(np.clip(cos, -1.0, 1.0))
        return float((self._err_pos_w ** 2 * (dp * dp).sum(axis=1)).sum()
                     + (self._err_rot_w ** 2 * angle * angle).sum())

    def _to_reference(self, qpos: np.ndarray, fps: float, targets: ScaledTargets
                      ) -> RobotReference:
        times = resample_times(qpos.shape[0], fps, ROBOT_FPS)
        adr = self.g1.qpos_adr
        joint_pos = interpolate_cubic(qpos[:, adr], fps, times)
        joint_pos = np.clip(joint_pos, g1_spec.JOINT_LOWER, g1_spec.JOINT_UPPER)
        base_pos = interpolate_cubic(qpos[:, 0:3], fps, times)
        base_quat = interpolate_quaternions(qpos[:, 3:7], fps, times)
        full = qpos_from_reference(self.g1, joint_pos, base_pos, base_quat)
        lowest = self._foot_lowest(full)
        base_pos[:, 2] += _cover(np.maximum(-lowest, 0.0), half=3)
        ref = RobotReference(
            joint_pos=joint_pos, joint_vel=joint_velocities(joint_pos, ROBOT_FPS),
            base_pos=base_pos, base_quat=base_quat, fps=ROBOT_FPS, retargeter=self.name,
            note=(f"position matching: scale {targets.scale:.3f} (human standing pelvis "
                  f"height {targets.human_height:.3f} m)"))
        ref.validate()
        return ref


class _SoleHeight:
    """Lowest point (m) of the feet's collision geoms per configuration: spheres, capsules and
    boxes analytically (exact against a horizontal floor), others by ``mj_geomDistance``."""

    def __init__(self, g1: G1Model) -> None:
        self.g1 = g1
        model = g1.model
        self.geoms = np.array([g for side in g1.foot_geom_ids for g in side], dtype=np.int64)
        types = model.geom_type[self.geoms]
        size = model.geom_size[self.geoms]
        # lowest z = centre z - |R[2, :]| @ reach - radius, per geom type.
        self.reach = np.zeros((len(self.geoms), 3))
        self.radius = np.zeros(len(self.geoms))
        self.other = np.zeros(len(self.geoms), dtype=bool)
        for k, typ in enumerate(types):
            if typ == mujoco.mjtGeom.mjGEOM_SPHERE:
                self.radius[k] = size[k, 0]
            elif typ == mujoco.mjtGeom.mjGEOM_CAPSULE:
                self.reach[k, 2] = size[k, 1]
                self.radius[k] = size[k, 0]
            elif typ == mujoco.mjtGeom.mjGEOM_BOX:
                self.reach[k] = size[k]
            else:
                self.other[k] = True
        self.data = mujoco.MjData(model)

    def __call__(self, qpos: np.ndarray) -> np.ndarray:
        """(T,) m lowest foot z for (T, nq) configurations."""
        m, d = self.g1.model, self.data
        n = qpos.shape[0]
        z = np.empty((n, len(self.geoms)))
        row = np.empty((n, len(self.geoms), 3))
        exact = np.full((n, len(self.geoms)), np.inf)
        fromto = np.zeros(6)
        for t in range(n):
            d.qpos[:] = qpos[t]
            mujoco.mj_kinematics(m, d)
            z[t] = d.geom_xpos[self.geoms, 2]
            row[t] = d.geom_xmat[self.geoms, 6:9]
            for k in np.flatnonzero(self.other):
                exact[t, k] = mujoco.mj_geomDistance(m, d, int(self.geoms[k]),
                                                     self.g1.floor_geom_id, 10.0, fromto)
        low = z - np.einsum("tkj,kj->tk", np.abs(row), self.reach) - self.radius
        low[:, self.other] = exact[:, self.other]
        return low.min(axis=1)


# --- helpers ---------------------------------------------------------------------------------

def root_aligned_distance(robot: np.ndarray, targets: np.ndarray) -> float:
    """m, mean distance between (T, 22, 3) keypoint sets after subtracting each one's pelvis.

    Typically ``robot_to_humanml3d(g1, ref)`` against ``ScaledTargets.keypoints`` (the source
    clip in robot proportions); the shorter of the two sets the frame count.
    """
    n = min(robot.shape[0], targets.shape[0])
    a = robot[:n] - robot[:n, hm.PELVIS:hm.PELVIS + 1]
    b = targets[:n] - targets[:n, hm.PELVIS:hm.PELVIS + 1]
    return float(np.linalg.norm(a - b, axis=-1).mean())


def _triad(left: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotations with columns (forward, left, up) from (T, 3) up and rough left.

    Up is exact (a spine bone, on the body's midline); left is only made orthogonal to it, so
    the few millimetres by which captured hips or shoulders are uneven do not roll the frame.
    """
    z = up / np.maximum(np.linalg.norm(up, axis=-1, keepdims=True), 1e-9)
    y = left - np.sum(left * z, axis=-1, keepdims=True) * z
    y /= np.maximum(np.linalg.norm(y, axis=-1, keepdims=True), 1e-9)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def _floor_height(j: np.ndarray, fps: float, ballistic: np.ndarray | None) -> np.ndarray:
    """(T,) m floor height under the subject: a line in time through standing-foot minima."""
    low = j[:, list(hm.FOOT_JOINTS), 2].min(axis=1)
    n = low.shape[0]
    half = max(1, int(round(0.75 * fps)))
    running = np.array([low[max(0, t - half):t + half + 1].min() for t in range(n)])
    stand = low <= running + 0.02
    if ballistic is not None and len(ballistic) == n:
        stand &= ~np.asarray(ballistic, dtype=bool)
    t = np.arange(n) / fps
    if stand.sum() >= 4 and np.ptp(t[stand]) >= 1.0:
        slope, offset = np.polyfit(t[stand], low[stand], 1)
        return offset + slope * t
    return np.full(n, float(np.median(low[stand])) if stand.any() else float(low.min()))


def _flat_foot(j: np.ndarray) -> tuple[float, tuple[float, float]]:
    """(m ankle height of a flat foot, (left, right) rad ankle->toe pitch of a flat foot)."""
    heights, pitches = [], []
    for ankle, toe in ((hm.L_ANKLE, hm.L_FOOT), (hm.R_ANKLE, hm.R_FOOT)):
        z = j[:, ankle, 2]
        flat = z <= np.percentile(z, 10) + 0.015
        heights.append(z[flat])
        pitches.append(float(np.median(_pitch(j[flat, toe] - j[flat, ankle]))))
    return float(np.median(np.concatenate(heights))), (pitches[0], pitches[1])


def _pitch(v: np.ndarray) -> np.ndarray:
    """(T,) rad, downward pitch of (T, 3) vectors (positive: pointing below horizontal)."""
    return np.arctan2(-v[:, 2], np.linalg.norm(v[:, :2], axis=1))


def _foot_frame(v: np.ndarray, flat_pitch: float, pelvis_rot: np.ndarray) -> np.ndarray:
    """(T, 3, 3) foot frames from (T, 3) ankle->toe: heading, pitch minus the flat pitch."""
    # The toe's heading is meaningless when the foot points down (toe-off, kicks): blend to the
    # pelvis heading as the ankle->toe vector steepens, and keep the foot within a plausible
    # turn of the pelvis.
    fraction = np.linalg.norm(v[:, :2], axis=1) / np.maximum(np.linalg.norm(v, axis=1), 1e-9)
    weight = np.clip((fraction - 0.3) / 0.4, 0.0, 1.0)
    pelvis_yaw = np.arctan2(pelvis_rot[:, 1, 0], pelvis_rot[:, 0, 0])
    turn = np.angle(np.exp(1j * (np.arctan2(v[:, 1], v[:, 0]) - pelvis_yaw)))
    heading = pelvis_yaw + weight * np.clip(turn, -FOOT_MAX_TURN, FOOT_MAX_TURN)
    pitch = _pitch(v) - flat_pitch
    cy, sy, cp, sp = np.cos(heading), np.sin(heading), np.cos(pitch), np.sin(pitch)
    z = np.zeros_like(cy)
    rz = np.stack([np.stack([cy, -sy, z], -1), np.stack([sy, cy, z], -1),
                   np.stack([z, z, z + 1], -1)], -2)
    ry = np.stack([np.stack([cp, z, sp], -1), np.stack([z, z + 1, z], -1),
                   np.stack([-sp, z, cp], -1)], -2)
    return rz @ ry


def _quat_from_matrix(r: np.ndarray) -> np.ndarray:
    """(..., 4) unit wxyz quaternions of (..., 3, 3) rotation matrices (mju_mat2Quat)."""
    m = r.reshape(-1, 3, 3)
    out = np.empty((m.shape[0], 4))
    for i, a in enumerate(m):
        q = np.empty(4)
        mujoco.mju_mat2Quat(q, a.reshape(9))
        out[i] = q
    return out.reshape(r.shape[:-2] + (4,))


def _rot_y(angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` rad about +Y (positive turns +Z towards +X)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _yaw_quat(r: np.ndarray) -> np.ndarray:
    """(4,) wxyz rotation about +Z with the heading of rotation ``r``'s forward axis."""
    yaw = np.arctan2(r[1, 0], r[0, 0])
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def _se3(quat: np.ndarray, pos: np.ndarray) -> mink.SE3:
    return mink.SE3(wxyz_xyz=np.concatenate([quat, pos]))


def _cover(lift: np.ndarray, half: int) -> np.ndarray:
    """(T,) smooth curve >= ``lift`` everywhere: moving average of the moving maximum."""
    n = lift.shape[0]
    if not lift.any():
        return lift
    pad = np.pad(lift, half, mode="edge")
    peak = np.array([pad[t:t + 2 * half + 1].max() for t in range(n)])
    pad = np.pad(peak, half, mode="edge")
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    return np.convolve(pad, kernel, mode="valid")
