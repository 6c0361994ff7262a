"""The G1 constants: orders, gains and limits agree with the research tables."""

import numpy as np

from s3 import g1_spec


def test_joint_order_maps_invert_each_other():
    ident = np.arange(g1_spec.NUM_JOINTS)
    assert np.array_equal(g1_spec.ISAACLAB_TO_MUJOCO[g1_spec.MUJOCO_TO_ISAACLAB], ident)
    assert np.array_equal(g1_spec.MUJOCO_TO_ISAACLAB[g1_spec.ISAACLAB_TO_MUJOCO], ident)
    q = np.random.default_rng(0).normal(size=(5, g1_spec.NUM_JOINTS))
    assert np.array_equal(g1_spec.to_mujoco(g1_spec.to_isaaclab(q)), q)


def test_isaaclab_order_is_breadth_first():
    names = [g1_spec.JOINT_NAMES[i] for i in g1_spec.MUJOCO_TO_ISAACLAB]
    assert names[:3] == ["left_hip_pitch_joint", "right_hip_pitch_joint", "waist_yaw_joint"]
    assert names[-2:] == ["left_wrist_yaw_joint", "right_wrist_yaw_joint"]


def test_sizes_and_limits_are_consistent():
    for arr in (g1_spec.JOINT_LOWER, g1_spec.JOINT_UPPER, g1_spec.ARMATURE, g1_spec.KP,
                g1_spec.KD, g1_spec.EFFORT_LIMIT, g1_spec.ACTION_SCALE, g1_spec.DEFAULT_STANCE):
        assert arr.shape == (g1_spec.NUM_JOINTS,)
    assert len(g1_spec.JOINT_NAMES) == len(g1_spec.UNITREE_MOTOR_NAMES) == 29
    assert np.all(g1_spec.JOINT_LOWER < g1_spec.DEFAULT_STANCE)
    assert np.all(g1_spec.DEFAULT_STANCE < g1_spec.JOINT_UPPER)


def test_gains_match_sonic_table():
    # research/sonic.md section 4.2, MuJoCo order
    i = {n: k for k, n in enumerate(g1_spec.JOINT_NAMES)}
    expect = {"left_hip_pitch_joint": (99.0984, 6.3088, 0.350661, 88),
              "left_hip_yaw_joint": (40.1792, 2.5579, 0.547546, 88),
              "left_knee_joint": (99.0984, 6.3088, 0.350661, 139),
              "left_ankle_pitch_joint": (28.5012, 1.8144, 0.438577, 50),
              "waist_roll_joint": (28.5012, 1.8144, 0.438577, 50),
              "right_shoulder_roll_joint": (14.2506, 0.9072, 0.438577, 25),
              "right_wrist_yaw_joint": (16.7783, 1.0681, 0.074501, 5)}
    for name, (kp, kd, scale, effort) in expect.items():
        j = i[name]
        assert abs(g1_spec.KP[j] - kp) < 1e-3
        assert abs(g1_spec.KD[j] - kd) < 1e-3
        assert abs(g1_spec.ACTION_SCALE[j] - scale) < 1e-5
        assert g1_spec.EFFORT_LIMIT[j] == effort
