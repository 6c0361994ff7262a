"""Conversions between ``unitree_hg`` messages and the simulated G1's arrays, CRC included."""

from __future__ import annotations

import struct

import numpy as np
from unitree_hg.msg import LowCmd, LowState

from s3 import g1_spec
from s3.unitree_crc import (LOWSTATE_FORMAT, MotorCommand, crc_of_packed, lowcmd_crc)

from s3_bridge_g1.sim_g1 import MotorCommands, RobotState


def lowcmd_motor_list(msg: LowCmd) -> list[MotorCommand]:
    """The 35 motor commands of ``msg`` as plain values (for packing and CRC)."""
    return [MotorCommand(m.mode, m.q, m.dq, m.tau, m.kp, m.kd, m.reserve) for m in msg.motor_cmd]


def lowcmd_expected_crc(msg: LowCmd) -> int:
    """The CRC ``msg.crc`` must carry."""
    return lowcmd_crc(msg.mode_pr, msg.mode_machine, lowcmd_motor_list(msg), list(msg.reserve))


def sign_lowcmd(msg: LowCmd) -> LowCmd:
    """Set ``msg.crc`` to the CRC of its content; returns ``msg``."""
    msg.crc = lowcmd_expected_crc(msg)
    return msg


def lowcmd_to_commands(msg: LowCmd) -> MotorCommands:
    """The 29 body-motor commands of a LowCmd (slots 29..34 are unused on the G1 29-DoF)."""
    body = msg.motor_cmd[: g1_spec.NUM_JOINTS]
    return MotorCommands(
        mode=np.array([m.mode for m in body], dtype=np.uint8),
        q=np.array([m.q for m in body]), dq=np.array([m.dq for m in body]),
        tau=np.array([m.tau for m in body]), kp=np.array([m.kp for m in body]),
        kd=np.array([m.kd for m in body]))


def commands_to_lowcmd(c: MotorCommands, mode_machine: int) -> LowCmd:
    """A signed LowCmd (``mode_pr`` = PR) carrying the 29 body-motor commands."""
    msg = LowCmd()
    msg.mode_pr = g1_spec.MODE_PR
    msg.mode_machine = mode_machine
    for i in range(g1_spec.NUM_JOINTS):
        m = msg.motor_cmd[i]
        m.mode, m.q, m.dq = int(c.mode[i]), float(c.q[i]), float(c.dq[i])
        m.tau, m.kp, m.kd = float(c.tau[i]), float(c.kp[i]), float(c.kd[i])
    return sign_lowcmd(msg)


def state_to_lowstate(s: RobotState, mode_machine: int) -> LowState:
    """A LowState with a valid CRC from the simulated robot's state."""
    msg = LowState()
    msg.mode_pr = g1_spec.MODE_PR
    msg.mode_machine = mode_machine
    msg.tick = s.tick & 0xFFFFFFFF
    imu = msg.imu_state
    imu.quaternion = s.quaternion.astype(np.float32)
    imu.gyroscope = s.gyroscope.astype(np.float32)
    imu.accelerometer = s.accelerometer.astype(np.float32)
    imu.rpy = s.rpy.astype(np.float32)
    for i in range(g1_spec.NUM_JOINTS):
        m = msg.motor_state[i]
        m.mode = 1
        m.q, m.dq, m.ddq, m.tau_est = float(s.q[i]), float(s.dq[i]), float(s.ddq[i]), float(s.tau_est[i])
    msg.crc = lowstate_expected_crc(msg)
    return msg


def lowstate_expected_crc(msg: LowState) -> int:
    """The CRC ``msg.crc`` must carry (over LowState's C-struct packing)."""
    imu = msg.imu_state
    values: list = [*msg.version, msg.mode_pr, msg.mode_machine, msg.tick,
                    *imu.quaternion, *imu.gyroscope, *imu.accelerometer, *imu.rpy, imu.temperature]
    for m in msg.motor_state:
        values += [m.mode, m.q, m.dq, m.ddq, m.tau_est, *m.temperature, m.vol, *m.sensor,
                   m.motorstate, *m.reserve]
    values += [*msg.wireless_remote, *msg.reserve, 0]
    return crc_of_packed(struct.pack(LOWSTATE_FORMAT, *values))


def lowstate_to_arrays(msg: LowState) -> tuple[np.ndarray, np.ndarray]:
    """(q (29,) rad, dq (29,) rad/s) of a LowState's body motors."""
    body = msg.motor_state[: g1_spec.NUM_JOINTS]
    return np.array([m.q for m in body]), np.array([m.dq for m in body])
