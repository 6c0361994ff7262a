"""The Unitree G1 (29 DoF) in numbers: joint orders, limits, actuator parameters, stance.

This module is the single place for every per-joint constant of the robot. All arrays are in
**MuJoCo order**, which is also the Unitree LowCmd/LowState motor index order (joint ``i`` of
the MJCF drives ``motor_cmd[i]``). Sources, per column:

- joint names, ranges: the mjlab G1 MJCF (``g1_29dof_rev_1_0``), identical to unitree_mujoco
  and Unitree's ``g1_29dof_rev_1_0`` within 1e-4 rad (research/g1.md, section 1a).
- armature, kp, kd, action scale, default pose: SONIC's deployment (``policy_parameters.hpp``),
  which uses kp = armature * (2 pi 10 Hz)^2 and kd = 2 * 2 * armature * (2 pi 10 Hz); ankle and
  waist roll/pitch are driven by two 5020 motors through a linkage, hence twice the 5020 armature
  (research/sonic.md, section 4). mjlab's ``g1_constants.py`` has the same four motor
  armatures but puts hip pitch on the 7520-14 (0.0102, not SONIC's 7520-22 0.0251), and so do
  the holosoma policies' gains (``s3.policies.holosoma_onnx``); S3 keeps SONIC's.
- effort limits: SONIC's sim2sim torque clip, which equals the MJCF ``actuatorfrcrange`` of SONIC's
  model (88 Nm on hip pitch and roll). Where they differ: Unitree's rev_1_0 URDF allows 139 Nm on
  hip roll and SONIC's training used 139 on hip pitch/roll; we take the lower sim2sim value because
  the verifier must not accept motions that only succeed with torque the deployed sim denies.
  The action scale still uses the training efforts (0.25 * effort / kp), as the policy was trained.
"""

from __future__ import annotations

import numpy as np

NUM_JOINTS = 29
"""Actuated body joints of the G1 29-DoF (the 6 extra LowCmd slots, 29..34, are unused)."""
NUM_MOTOR_SLOTS = 35
"""Length of ``LowCmd.motor_cmd`` / ``LowState.motor_state`` (Unitree's fixed array size)."""

JOINT_NAMES: tuple[str, ...] = (
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "left_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
    "right_wrist_roll_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
)
"""MJCF hinge names in MuJoCo order == Unitree motor index order."""

UNITREE_MOTOR_NAMES: tuple[str, ...] = (
    "L_LEG_HIP_PITCH", "L_LEG_HIP_ROLL", "L_LEG_HIP_YAW", "L_LEG_KNEE",
    "L_LEG_ANKLE_PITCH", "L_LEG_ANKLE_ROLL",
    "R_LEG_HIP_PITCH", "R_LEG_HIP_ROLL", "R_LEG_HIP_YAW", "R_LEG_KNEE",
    "R_LEG_ANKLE_PITCH", "R_LEG_ANKLE_ROLL",
    "WAIST_YAW", "WAIST_ROLL", "WAIST_PITCH",
    "L_SHOULDER_PITCH", "L_SHOULDER_ROLL", "L_SHOULDER_YAW", "L_ELBOW",
    "L_WRIST_ROLL", "L_WRIST_PITCH", "L_WRIST_YAW",
    "R_SHOULDER_PITCH", "R_SHOULDER_ROLL", "R_SHOULDER_YAW", "R_ELBOW",
    "R_WRIST_ROLL", "R_WRIST_PITCH", "R_WRIST_YAW",
)
"""Unitree SDK motor names (``mode_pr = PR`` naming), index i == MuJoCo joint i."""

# IsaacLab order is breadth-first over the kinematic tree (SONIC's policy I/O order).
# Entry j of ISAACLAB_TO_MUJOCO is the IsaacLab index of MuJoCo joint j:
#   mj_array = il_array[ISAACLAB_TO_MUJOCO]
ISAACLAB_TO_MUJOCO = np.array(
    [0, 3, 6, 9, 13, 17, 1, 4, 7, 10, 14, 18, 2, 5, 8, 11, 15, 19, 21, 23, 25, 27,
     12, 16, 20, 22, 24, 26, 28], dtype=np.int64)
# Entry i of MUJOCO_TO_ISAACLAB is the MuJoCo index of IsaacLab joint i:
#   il_array = mj_array[MUJOCO_TO_ISAACLAB]
MUJOCO_TO_ISAACLAB = np.array(
    [0, 6, 12, 1, 7, 13, 2, 8, 14, 3, 9, 15, 22, 4, 10, 16, 23, 5, 11, 17, 24, 18, 25,
     19, 26, 20, 27, 21, 28], dtype=np.int64)

JOINT_LOWER = np.array(
    [-2.5307, -0.5236, -2.7576, -0.087267, -0.87267, -0.2618,
     -2.5307, -2.9671, -2.7576, -0.087267, -0.87267, -0.2618,
     -2.618, -0.52, -0.52,
     -3.0892, -1.5882, -2.618, -1.0472, -1.97222, -1.61443, -1.61443,
     -3.0892, -2.2515, -2.618, -1.0472, -1.97222, -1.61443, -1.61443])
"""(29,) rad, lower joint limits, MuJoCo order."""
JOINT_UPPER = np.array(
    [2.8798, 2.9671, 2.7576, 2.8798, 0.5236, 0.2618,
     2.8798, 0.5236, 2.7576, 2.8798, 0.5236, 0.2618,
     2.618, 0.52, 0.52,
     2.6704, 2.2515, 2.618, 2.0944, 1.97222, 1.61443, 1.61443,
     2.6704, 1.5882, 2.618, 2.0944, 1.97222, 1.61443, 1.61443])
"""(29,) rad, upper joint limits, MuJoCo order."""

# Motor armatures (kg m^2) of SONIC's policy_parameters.hpp (mjlab's values, SONIC's assignment).
_A5020 = 0.003609725
_A7520_14 = 0.010177520
_A7520_22 = 0.025101925
_A4010 = 0.00425
_A2X5020 = 2.0 * _A5020

_LEG = [_A7520_22, _A7520_22, _A7520_14, _A7520_22, _A2X5020, _A2X5020]
ARMATURE = np.array(_LEG + _LEG + [_A7520_14, _A2X5020, _A2X5020]
                    + [_A5020] * 5 + [_A4010] * 2 + [_A5020] * 5 + [_A4010] * 2)
"""(29,) kg m^2, reflected rotor inertia per joint, MuJoCo order (SONIC/mjlab)."""

_OMEGA = 2.0 * np.pi * 10.0  # 10 Hz natural frequency of SONIC's gain design
_ZETA = 2.0                  # damping ratio of SONIC's gain design
KP = ARMATURE * _OMEGA ** 2
"""(29,) N m/rad, PD stiffness of SONIC's deployment, MuJoCo order."""
KD = 2.0 * _ZETA * ARMATURE * _OMEGA
"""(29,) N m s/rad, PD damping of SONIC's deployment, MuJoCo order."""

_TRAIN_EFFORT_LEG = [139.0, 139.0, 88.0, 139.0, 50.0, 50.0]
TRAINING_EFFORT = np.array(_TRAIN_EFFORT_LEG + _TRAIN_EFFORT_LEG + [88.0, 50.0, 50.0]
                           + [25.0] * 5 + [5.0] * 2 + [25.0] * 5 + [5.0] * 2)
"""(29,) N m, effort limits SONIC was trained with (IsaacLab ``effort_limit_sim``)."""
# The action scale of ankles and waist roll/pitch is 0.25 * 25 / kp(5020) in SONIC, i.e. it
# uses one 5020's effort and stiffness; 0.25 * 50 / (2 kp5020) is the same number.
ACTION_SCALE = 0.25 * TRAINING_EFFORT / KP
"""(29,) rad per unit action: q_target = DEFAULT_STANCE + action * ACTION_SCALE."""

_SIM_EFFORT_LEG = [88.0, 88.0, 88.0, 139.0, 50.0, 50.0]
EFFORT_LIMIT = np.array(_SIM_EFFORT_LEG + _SIM_EFFORT_LEG + [88.0, 50.0, 50.0]
                        + [25.0] * 5 + [5.0] * 2 + [25.0] * 5 + [5.0] * 2)
"""(29,) N m, torque clip applied to the explicit PD (SONIC's sim2sim, see module doc)."""

VELOCITY_LIMIT = np.array([20.0, 20.0, 32.0, 20.0, 37.0, 37.0] * 2 + [32.0, 37.0, 37.0]
                          + [37.0] * 5 + [22.0] * 2 + [37.0] * 5 + [22.0] * 2)
"""(29,) rad/s, joint speed limits of SONIC's training (``velocity_limit_sim``)."""

DEFAULT_STANCE = np.array(
    [-0.312, 0.0, 0.0, 0.669, -0.363, 0.0,
     -0.312, 0.0, 0.0, 0.669, -0.363, 0.0,
     0.0, 0.0, 0.0,
     0.2, 0.2, 0.0, 0.6, 0.0, 0.0, 0.0,
     0.2, -0.2, 0.0, 0.6, 0.0, 0.0, 0.0])
"""(29,) rad, SONIC's default standing pose (deploy ``default_angles`` == training init)."""

SONIC_INIT_PELVIS_HEIGHT = 0.76
"""m, pelvis height SONIC's training initialises the default stance at."""

PHYSICS_DT = 0.005
"""s, physics step (200 Hz), as in SONIC's training and sim2sim."""
CONTROL_DT = 0.02
"""s, policy step (50 Hz); four physics steps per control step."""

PELVIS_BODY = "pelvis"
TORSO_BODY = "torso_link"
FOOT_BODIES = ("left_ankle_roll_link", "right_ankle_roll_link")
"""(left, right) bodies whose collision geoms are the soles."""
HAND_BODIES = ("left_wrist_yaw_link", "right_wrist_yaw_link")
"""(left, right) last bodies of the arm chains (present in the mjlab and SONIC models)."""
FREE_JOINT = "floating_base_joint"

MODE_MACHINE_G1_29DOF_REV_1_0 = 5
"""``LowState.mode_machine`` reported by a G1 29-DoF rev 1.0 (Unitree's README table)."""
MODE_PR = 0
"""``mode_pr`` series (pitch/roll) control of ankles and waist; firmware resolves the linkage."""


def to_isaaclab(q_mujoco: np.ndarray) -> np.ndarray:
    """Reorder ``(..., 29)`` MuJoCo-order values to IsaacLab order."""
    return np.asarray(q_mujoco)[..., MUJOCO_TO_ISAACLAB]


def to_mujoco(q_isaaclab: np.ndarray) -> np.ndarray:
    """Reorder ``(..., 29)`` IsaacLab-order values to MuJoCo (== Unitree motor) order."""
    return np.asarray(q_isaaclab)[..., ISAACLAB_TO_MUJOCO]
