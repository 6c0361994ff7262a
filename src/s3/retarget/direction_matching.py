"""Direction-matching retargeting (the S3 paper's method): human limb directions, robot limb lengths.

The source has joint positions only, so limb *directions* are retargeted:

1. A canonical body frame from hips and shoulders gives the heading; the pelvis frame's pitch and
   roll (damped) complete the floating-base orientation. The base translation is the source
   pelvis scaled by the ratio of robot to human leg length.
2. For each limb segment (thigh, shank, upper arm, forearm, both sides) the target of the
   segment's end body is the anchor body's *current* position plus the robot's own segment
   length along the source's unit direction: a robot-sized skeleton with human directions.
   The torso and the feet get orientation targets from the source trunk and feet.
3. mink solves for the 29 joints (base frozen by a constraint) by damped least squares, with a
   posture task toward the G1's default stance that pulls hard on a limb only while the source
   limb hangs or stands (so that a standing human starts at the robot's stand while motions
   are followed; see ``stance_posture_costs``), warm-started from the previous frame (which, with the
   damping, regularises toward it), inside the joint limits. Targets are refreshed
   from the new anchor positions on each of a few iterations per frame.
4. The base height is then corrected so that feet in stance touch the floor (and no foot is
   below it), and the result is resampled from 20 to 50 Hz.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.spatial.transform import Rotation, Slerp

from s3 import g1_spec
from s3 import humanml3d as hm
from s3.g1_model import G1Model
from s3.humanml3d import MotionClip
from s3.robot_reference import ROBOT_FPS, RobotReference, joint_velocities

from s3.retarget.base import Retargeter
from s3.retarget.contact import ground_base_height, stance_mask
from s3.retarget.source_check import checked_source

# (anchor robot body, end robot body, source parent joint, source child joint)
SEGMENTS = (
    ("left_hip_roll_link", "left_knee_link", hm.L_HIP, hm.L_KNEE),
    ("left_knee_link", "left_ankle_pitch_link", hm.L_KNEE, hm.L_ANKLE),
    ("right_hip_roll_link", "right_knee_link", hm.R_HIP, hm.R_KNEE),
    ("right_knee_link", "right_ankle_pitch_link", hm.R_KNEE, hm.R_ANKLE),
    ("left_shoulder_roll_link", "left_elbow_link", hm.L_SHOULDER, hm.L_ELBOW),
    ("left_elbow_link", "left_wrist_roll_link", hm.L_ELBOW, hm.L_WRIST),
    ("right_shoulder_roll_link", "right_elbow_link", hm.R_SHOULDER, hm.R_ELBOW),
    ("right_elbow_link", "right_wrist_roll_link", hm.R_ELBOW, hm.R_WRIST),
)
FEET = (("left_ankle_roll_link", hm.L_ANKLE, hm.L_FOOT), ("right_ankle_roll_link", hm.R_ANKLE, hm.R_FOOT))


@dataclass(frozen=True)
class DirectionMatchingConfig:
    """Weights and settings (costs are mink task costs; larger pulls harder).

    Attributes:
        limb_cost: position cost of each segment end.
        contact_cost: cost of holding a stance foot's ankle at its flat-on-the-floor height.
        torso_cost: orientation cost of the torso (5, not 2: with the stance pull on the arms
            a weaker torso task leans the trunk about 7 deg forward of an upright source).
        foot_cost: orientation cost of each foot.  posture_cost: pull toward the default stance.
        stance_cost, stance_spread: extra pull of a limb's joints toward the default stance
            while the source limb hangs (see :func:`stance_posture_costs`); the wrists, which
            the source does not observe, get it always.
        damping: Levenberg-Marquardt damping of each step (toward the previous frame).
        iterations: IK steps per source frame (targets refreshed each step).
        max_step: rad a joint may move in one IK step.
        tilt_damping: fraction of the source pelvis pitch/roll given to the base.
    """

    limb_cost: float = 10.0
    contact_cost: float = 2.0
    torso_cost: float = 5.0
    foot_cost: float = 1.0
    posture_cost: float = 0.05
    damping: float = 1e-2
    iterations: int = 3
    first_frame_iterations: int = 25
    max_step: float = 0.1
    tilt_damping: float = 0.5
    stance_cost: float = 1.0
    stance_spread: float = 0.5


def _frame(forward: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(3, 3) rotation with columns x forward, y left, z up, from rough forward and up."""
    z = up / np.linalg.norm(up)
    x = forward - np.dot(forward, z) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def source_frames(joints: np.ndarray, tilt_damping: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-frame (pelvis, torso, feet) rotations of the source, (T, 3, 3), (T, 3, 3), (T, 2, 3, 3).

    The pelvis rotation is the heading with the pelvis pitch and roll scaled by ``tilt_damping``.
    """
    t = joints.shape[0]
    pelvis = np.zeros((t, 3, 3))
    torso = np.zeros((t, 3, 3))
    feet = np.zeros((t, 2, 3, 3))
    for i in range(t):
        j = joints[i]
        left = (j[hm.L_HIP] - j[hm.R_HIP]) + (j[hm.L_SHOULDER] - j[hm.R_SHOULDER])
        heading = np.arctan2(-left[0], left[1])
        hips_left = j[hm.L_HIP] - j[hm.R_HIP]
        pelvis_up = j[3] - j[hm.PELVIS]
        full = _frame(np.cross(hips_left, pelvis_up), pelvis_up)
        rot = Rotation.from_matrix(full)
        yaw, pitch, roll = rot.as_euler("ZYX")
        pelvis[i] = Rotation.from_euler("ZYX", [heading, tilt_damping * pitch,
                                               tilt_damping * roll]).as_matrix()
        chest_left = j[hm.L_SHOULDER] - j[hm.R_SHOULDER]
        chest_up = j[hm.NECK] - j[3]
        torso[i] = _frame(np.cross(chest_left, chest_up), chest_up)
        for side, (_, ankle, toe) in enumerate(FEET):
            toe_dir = j[toe] - j[ankle]
            yaw_foot = np.arctan2(toe_dir[1], toe_dir[0])
            # A flat human foot points its toe joint ~24 deg down from the ankle; more is toe-down.
            pitch_foot = np.arctan2(-toe_dir[2], np.linalg.norm(toe_dir[:2])) - np.radians(24.0)
            feet[i, side] = Rotation.from_euler("ZY", [yaw_foot, pitch_foot]).as_matrix()
    return pelvis, torso, feet


def leg_length(joints: np.ndarray) -> float:
    """m, median hip-to-ankle length (thigh + shank) of a source clip, both legs."""
    bones = hm.bone_lengths(joints)
    return float(np.median(bones[:, [hm.L_KNEE, hm.R_KNEE]] + bones[:, [hm.L_ANKLE, hm.R_ANKLE]]))


class DirectionMatchingRetargeter(Retargeter):
    """The paper's direction-matching IK on the G1 (see the module doc)."""

    name = "direction"

    def __init__(self, g1: G1Model, config: DirectionMatchingConfig | None = None):
        self.g1 = g1
        self.config = config or DirectionMatchingConfig()
        model = g1.model
        self.configuration = mink.Configuration(model)
        c = self.config
        self.limb_tasks = [mink.FrameTask(end, "body", position_cost=c.limb_cost, orientation_cost=0.0)
                           for _, end, _, _ in SEGMENTS]
        self.torso_task = mink.FrameTask("torso_link", "body", position_cost=0.0,
                                         orientation_cost=c.torso_cost)
        self.foot_tasks = [mink.FrameTask(body, "body", position_cost=0.0, orientation_cost=c.foot_cost)
                           for body, _, _ in FEET]
        # Feet the source stands on are pulled to the floor, the base height being free then.
        self.contact_tasks = [mink.FrameTask(body, "body", position_cost=0.0, orientation_cost=0.0)
                              for body, _, _ in FEET]
        self.posture = mink.PostureTask(model, cost=c.posture_cost)
        q_default = np.zeros(model.nq)
        q_default[3] = 1.0
        q_default[g1.qpos_adr] = g1_spec.DEFAULT_STANCE
        self.q_default = q_default
        self.posture.set_target(q_default)
        self.tasks = [*self.limb_tasks, self.torso_task, *self.foot_tasks, *self.contact_tasks,
                      self.posture]
        # Per IK step (dt = 1) a joint may move at most max_step rad: with `iterations` steps per
        # 20 fps frame this bounds a 50 Hz frame-to-frame change below 0.2 rad and stops the
        # arm-twist flips that directions alone leave free when an arm is straight.
        step = c.max_step
        self.limits = [mink.ConfigurationLimit(model),
                       mink.VelocityLimit(model, {n: step for n in g1_spec.JOINT_NAMES})]
        self.freeze_base = [mink.DofFreezingTask(model, dof_indices=list(range(6)))]
        self.freeze_base_but_height = [mink.DofFreezingTask(model, dof_indices=[0, 1, 3, 4, 5])]
        data0 = g1.make_data()
        self.foot_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body) for body, _, _ in FEET]
        self.ankle_floor_height = np.array([data0.xpos[mujoco.mj_name2id(
            model, mujoco.mjtObj.mjOBJ_BODY, body)][2] for body, _, _ in FEET])
        self.anchor_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, a) for a, _, _, _ in SEGMENTS]
        self.end_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, e) for _, e, _, _ in SEGMENTS]
        data = g1.make_data()
        self.lengths = np.array([np.linalg.norm(data.xpos[e] - data.xpos[a])
                                 for a, e in zip(self.anchor_ids, self.end_ids)])
        self.robot_leg = float(np.mean(self.lengths[[0, 2]] + self.lengths[[1, 3]]))

    def retarget(self, clip: MotionClip) -> RobotReference:
        joints = checked_source(clip)
        q20 = self.solve(joints)
        return finish_reference(self.g1, q20, joints, clip.fps, self.name)

    def solve(self, joints: np.ndarray) -> np.ndarray:
        """(T, nq) robot configurations at the source rate (base height not yet grounded)."""
        c = self.config
        cfg = self.configuration
        scale = self.robot_leg / leg_length(joints)
        pelvis_rot, torso_rot, feet_rot = source_frames(joints, c.tilt_damping)
        dirs = np.stack([joints[:, child] - joints[:, parent] for _, _, parent, child in SEGMENTS], 1)
        dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
        posture_costs = stance_posture_costs(self.g1, dirs, c)
        base = joints[:, hm.PELVIS] * scale
        base[:, 2] = joints[:, hm.PELVIS, 2] * scale
        stance = stance_mask(joints, hm.FPS)
        out = np.zeros((joints.shape[0], self.g1.model.nq))
        q = self.q_default.copy()
        height_offset = 0.0  # base height correction found by the contact tasks, carried on
        for t in range(joints.shape[0]):
            q[0:3] = base[t]
            q[2] += height_offset
            q[3:7] = Rotation.from_matrix(pelvis_rot[t]).as_quat(scalar_first=True)
            cfg.update(q)
            identity_pos = np.zeros(3)
            self.torso_task.set_target(mink.SE3.from_rotation_and_translation(
                mink.SO3.from_matrix(torso_rot[t]), identity_pos))
            for side, task in enumerate(self.foot_tasks):
                task.set_target(mink.SE3.from_rotation_and_translation(
                    mink.SO3.from_matrix(feet_rot[t, side]), identity_pos))
            for side, task in enumerate(self.contact_tasks):
                task.set_position_cost(c.contact_cost if stance[t, side] else 0.0)
            freeze = self.freeze_base_but_height if stance[t].any() else self.freeze_base
            self.posture.set_cost(posture_costs[t])
            # The first frame starts from the default stance: converge it without the step bound.
            first = t == 0
            for _ in range(c.first_frame_iterations if first else c.iterations):
                xpos = cfg.data.xpos
                for k, task in enumerate(self.limb_tasks):
                    target = xpos[self.anchor_ids[k]] + self.lengths[k] * dirs[t, k]
                    task.set_target(mink.SE3.from_translation(target))
                # FrameTask costs act in the body's frame, so the contact target is the ankle's
                # own position with only its height changed (an isotropic cost then acts on z).
                for side, task in enumerate(self.contact_tasks):
                    ankle = xpos[self.foot_ids[side]].copy()
                    ankle[2] = self.ankle_floor_height[side]
                    task.set_target(mink.SE3.from_translation(ankle))
                v = mink.solve_ik(cfg, self.tasks, 1.0, "daqp", damping=c.damping,
                                  limits=self.limits[:1] if first else self.limits,
                                  constraints=freeze)
                cfg.integrate_inplace(v, 1.0)
            q = cfg.q.copy()
            height_offset = q[2] - base[t, 2]
            out[t] = q
        return out


LIMB_SEGMENTS = ((0, 1), (2, 3), (4, 5), (6, 7))
"""Indices into SEGMENTS of each limb: left leg, right leg, left arm, right arm."""
LIMB_JOINTS = tuple(
    tuple(i for i, n in enumerate(g1_spec.JOINT_NAMES) if n.startswith(side) and n.split("_")[1] in parts)
    for side, parts in (("left_", ("hip", "knee", "ankle")), ("right_", ("hip", "knee", "ankle")),
                        ("left_", ("shoulder", "elbow", "wrist")), ("right_", ("shoulder", "elbow", "wrist"))))
"""Indices into g1_spec.JOINT_NAMES of each limb's joints, in LIMB_SEGMENTS order."""
WRIST_JOINTS = tuple(i for i, n in enumerate(g1_spec.JOINT_NAMES) if "wrist" in n)


def stance_posture_costs(g1: G1Model, dirs: np.ndarray, config: DirectionMatchingConfig
                         ) -> np.ndarray:
    """(T, nv) mink posture costs per source frame, from (T, 8) unit source segment directions.

    A standing human is not the G1's stand: knees about 10-25 deg and elbows 15-25 deg bent
    against the stand's 38 and 45 deg, arms closer to the body. Matched directions alone put
    such a clip's first frame about 0.9 rad (L2) from the stance the controller starts from.
    So each limb's joints get ``posture_cost + stance_cost * exp(-0.5 * (a / stance_spread)
    ** 2)``, ``a`` the larger angle of the limb's two source segments from pointing straight
    down: a hanging arm or a standing leg is drawn to the G1's stand (a posture difference,
    not motion), while a limb the source raises, swings or folds away keeps the small
    ``posture_cost`` and follows the source's directions. The wrists, which the source does not
    observe, get the full pull always; the waist follows the torso task.
    """
    c = config
    away = np.arccos(np.clip(-dirs[..., 2], -1.0, 1.0))  # (T, 8) rad from pointing down
    per = np.full((dirs.shape[0], g1_spec.NUM_JOINTS), c.posture_cost)
    for segments, joints in zip(LIMB_SEGMENTS, LIMB_JOINTS):
        angle = away[:, list(segments)].max(axis=1)
        per[:, list(joints)] += c.stance_cost * np.exp(-0.5 * (angle / c.stance_spread) ** 2)[:, None]
    per[:, list(WRIST_JOINTS)] = c.posture_cost + c.stance_cost
    cost = np.zeros((dirs.shape[0], g1.model.nv))
    cost[:, g1.dof_adr] = per
    return cost


def finish_reference(g1: G1Model, q_src: np.ndarray, joints: np.ndarray, fps: float,
                     name: str) -> RobotReference:
    """Resample source-rate configurations (T, nq) to 50 Hz, clip to the joint limits, then
    ground the base on the stance feet (at 50 Hz, so interpolation cannot sink a foot)."""
    t_src = np.arange(q_src.shape[0]) / fps
    n_out = max(2, int(round((q_src.shape[0] - 1) / fps * ROBOT_FPS)) + 1)
    t_out = np.minimum(np.arange(n_out) / ROBOT_FPS, t_src[-1])
    joint_pos = PchipInterpolator(t_src, q_src[:, 7:], axis=0)(t_out)
    joint_pos = np.clip(joint_pos, g1_spec.JOINT_LOWER, g1_spec.JOINT_UPPER)
    base_pos = PchipInterpolator(t_src, q_src[:, 0:3], axis=0)(t_out)
    rots = Rotation.from_quat(q_src[:, 3:7], scalar_first=True)
    base_quat = Slerp(t_src, rots)(t_out).as_quat(scalar_first=True)
    nearest = np.minimum(np.round(t_out * fps).astype(int), q_src.shape[0] - 1)
    stance = stance_mask(joints, fps)[nearest]
    q_out = np.concatenate([base_pos, base_quat, joint_pos], axis=1)
    base_pos[:, 2] += ground_base_height(g1, q_out, stance)
    ref = RobotReference(joint_pos=joint_pos, joint_vel=joint_velocities(joint_pos, ROBOT_FPS),
                         base_pos=base_pos, base_quat=base_quat, fps=ROBOT_FPS, retargeter=name)
    ref.validate()
    return ref
