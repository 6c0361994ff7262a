"""A simulated G1 that obeys Unitree low-level commands: the physics behind the sim_g1 node.

Pure Python (no rclpy): it takes the fields of a LowCmd as arrays and returns those of a LowState,
so the node stays a thin message converter and tests drive it directly. Each physics step
applies the motor drivers' PD law (:mod:`s3.pd_control`) with the latest accepted command's
q, dq, tau, kp, kd, like unitree_mujoco and SONIC's sim2sim do. A motor whose ``mode`` is 0 gets
no torque. Until a command arrives the robot holds nothing (all gains zero), so without the band
it falls, as the real robot would with its motors released.

Commands are checked before they are applied (:func:`s3.lowlevel.refuse_motor_commands`): a
refused one leaves the last accepted command in force. If the physics still diverges (a
non-finite or absurd state, or MuJoCo's own bad-state warning, after which MuJoCo would reset
the robot to its initial pose), the step is undone: the last good pose is restored at rest,
the motors are released (zero torque) and the divergence is counted and described, never
silently reset and never teleported.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from s3 import g1_spec
from s3.elastic_band import ElasticBand
from s3.g1_model import G1Model
from s3.lowlevel import BaseState, LowLevelState, MotorCommands, Refusal, refuse_motor_commands
from s3.pd_control import PDCommand, pd_torque
from s3.quaternion import quat_to_rpy

DIVERGED_SPEED = 1000.0
"""rad/s or m/s: any generalized velocity above this is a diverging simulation (the G1's joint
speed limits are at most 37 rad/s, g1_spec.VELOCITY_LIMIT); MuJoCo itself only objects at 1e10."""

_BAD_STATE_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                       mujoco.mjtWarning.mjWARN_BADQACC)


@dataclass(frozen=True)
class Divergence:
    """One divergence the simulation survived: when (s of sim time) and what was wrong."""

    time: float
    reason: str


class SimulatedG1:
    """MuJoCo G1 stepped at the model's physics rate under the last accepted motor commands."""

    def __init__(self, g1: G1Model, band: bool = True):
        self.g1 = g1
        self.data = g1.make_data()
        self.commands = MotorCommands()
        self.band = ElasticBand(g1.pelvis_id,
                                anchor=np.array([0.0, 0.0, g1.nominal_pelvis_height]),
                                enabled=band)
        self.divergences: list[Divergence] = []
        self._gyro = self._sensor_adr("imu_ang_vel", 3)
        self._acc = self._sensor_adr("imu_lin_acc", 3)
        self._gyro_rotation = self._imu_rotation_in_pelvis("imu_ang_vel")
        self._good_qpos = self.data.qpos.copy()
        self._good_time = float(self.data.time)

    def _sensor_adr(self, name: str, dim: int) -> slice | None:
        sid = mujoco.mj_name2id(self.g1.model, mujoco.mjtObj.mjOBJ_SENSOR, name)
        if sid < 0 or self.g1.model.sensor_dim[sid] != dim:
            return None
        adr = int(self.g1.model.sensor_adr[sid])
        return slice(adr, adr + dim)

    def _imu_rotation_in_pelvis(self, sensor: str) -> np.ndarray | None:
        """(3, 3) rotation of the gyro's site in the pelvis frame, None if not on the pelvis.

        MuJoCo evaluates sensors before it integrates, so after ``mj_step`` the gyro reading is
        one step older than qpos/qvel; a gyro on the pelvis reads the free joint's angular
        velocity (pelvis frame) rotated into its site frame, which is current.
        """
        model = self.g1.model
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, sensor)
        if sid < 0 or model.sensor_objtype[sid] != mujoco.mjtObj.mjOBJ_SITE:
            return None
        site = int(model.sensor_objid[sid])
        if model.site_bodyid[site] != self.g1.pelvis_id:
            return None
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.site_quat[site])
        return rot.reshape(3, 3)

    @property
    def dt(self) -> float:
        """s, one physics step."""
        return self.g1.dt

    def command(self, commands: MotorCommands, mode_pr: int = g1_spec.MODE_PR) -> Refusal | None:
        """Accept new motor commands (applied from the next physics step on), or refuse them.

        Returns None when accepted; otherwise the :class:`~s3.lowlevel.Refusal` naming what is
        wrong, and the previous command stays in force.
        """
        refusal = refuse_motor_commands(commands, mode_pr)
        if refusal is None:
            self.commands = commands
        return refusal

    def set_band(self, enabled: bool) -> None:
        """Engage (at the pelvis's current x, y and heading, at standing height) or release the
        elastic band; engaging lifts a fallen robot back to standing height like a gantry."""
        if enabled and not self.band.enabled:
            x, y = self.data.qpos[0:2]
            self.band.anchor = np.array([x, y, self.g1.nominal_pelvis_height])
            self.band.hold_yaw(float(quat_to_rpy(self.data.qpos[3:7])[2]))
        self.band.enabled = bool(enabled)
        if not enabled:
            self.data.xfrc_applied[self.g1.pelvis_id] = 0.0

    def reset_to_stance(self) -> None:
        """Stand the robot up where it is: default stance at rest, soles on the floor, at the
        pelvis's x, y and heading, band engaged, motors released. Time (the tick) keeps
        running, so a listener sees a jump of pose, never of time: an operator's reset of a
        simulated session, not something a robot does."""
        x, y = self.data.qpos[0:2]
        yaw = float(quat_to_rpy(self.data.qpos[3:7])[2])
        now = float(self.data.time)
        self.g1.reset_to_stance(self.data, pelvis_xy=(float(x), float(y)), yaw=yaw)
        self.data.time = now
        self.commands = MotorCommands()
        self.band.enabled = False
        self.set_band(True)
        self._good_qpos[:] = self.data.qpos
        self._good_time = now

    def step(self, n: int = 1) -> int:
        """Advance ``n`` physics steps with the PD law of the current commands; returns how
        many divergences were survived on the way (see :attr:`divergences`)."""
        g1, data, model = self.g1, self.data, self.g1.model
        survived = 0
        for _ in range(n):
            c = self.commands  # read once per step: another thread may replace it
            cmd = PDCommand(q_target=c.q, dq_target=c.dq, tau_ff=c.tau, kp=c.kp, kd=c.kd)
            tau = pd_torque(cmd, data.qpos[g1.qpos_adr], data.qvel[g1.dof_adr])
            data.ctrl[g1.actuator_ids] = np.where(c.mode == 1, tau, 0.0)
            self.band.apply(model, data)
            warnings_before = [data.warning[w].number for w in _BAD_STATE_WARNINGS]
            mujoco.mj_step(model, data)
            reason = self._divergence(warnings_before)
            if reason is None:
                self._good_qpos[:] = data.qpos
                self._good_time = float(data.time)
            else:
                self._survive(reason)
                survived += 1
        return survived

    def _divergence(self, warnings_before: list[int]) -> str | None:
        data = self.data
        for w, before in zip(_BAD_STATE_WARNINGS, warnings_before):
            if data.warning[w].number != before:
                return (f"MuJoCo {mujoco.mjtWarning(w).name} (bad state, MuJoCo reset the "
                        "robot) after the step")
        if not (np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()):
            return "non-finite joint or base state after the step"
        speed = float(np.abs(data.qvel).max())
        if speed > DIVERGED_SPEED:
            return f"a generalized velocity of {speed:.3g} (> {DIVERGED_SPEED:g}) after the step"
        return None

    def _survive(self, reason: str) -> None:
        """Undo a diverged step: last good pose, at rest, motors released, time still moving."""
        g1, data = self.g1, self.data
        time = self._good_time + self.dt
        self.divergences.append(Divergence(time=time, reason=reason))
        data.qpos[:] = self._good_qpos
        data.qvel[:] = 0.0
        data.qacc_warmstart[:] = 0.0
        data.ctrl[:] = 0.0
        data.time = time
        self.commands = MotorCommands()
        mujoco.mj_forward(g1.model, data)
        self._good_time = time

    def state(self) -> LowLevelState:
        """The robot's state as LowState reports it: joints, orientation and gyro at the current
        time; the accelerometer (MuJoCo's sensor) over the last step. Motor temperature and
        voltage are not modelled: NaN here, zero on the wire (``s3.motor_health``: not
        reported)."""
        g1, data = self.g1, self.data
        quat = data.qpos[3:7].copy()
        if self._gyro_rotation is not None:
            gyro = self._gyro_rotation.T @ data.qvel[3:6]
        elif self._gyro is not None:
            gyro = data.sensordata[self._gyro].copy()
        else:
            gyro = _body_angular_velocity(g1, data)
        acc = (data.sensordata[self._acc].copy() if self._acc is not None
               else np.array([0.0, 0.0, 9.81]))
        return LowLevelState(
            q=g1.joint_positions(data), dq=g1.joint_velocities(data),
            ddq=data.qacc[g1.dof_adr].copy(), tau_est=data.ctrl[g1.actuator_ids].copy(),
            quaternion=quat, gyroscope=gyro, accelerometer=acc, rpy=quat_to_rpy(quat),
            tick=self.tick, pelvis_position=data.qpos[0:3].copy())

    @property
    def tick(self) -> int:
        """ms of simulated time, what LowState.tick counts."""
        return int(round(self.data.time * 1000.0))

    def base_state(self) -> BaseState:
        """The pelvis's pose and velocity (MuJoCo's free joint: linear velocity in the world
        frame, angular velocity in the body frame), what ``/s3/sim/base_state`` carries."""
        data = self.data
        return BaseState(position=data.qpos[0:3].copy(), quaternion=data.qpos[3:7].copy(),
                         linear_velocity=data.qvel[0:3].copy(),
                         angular_velocity=data.qvel[3:6].copy(), time=float(data.time))


def _body_angular_velocity(g1: G1Model, data: mujoco.MjData) -> np.ndarray:
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(g1.model, data, mujoco.mjtObj.mjOBJ_BODY, g1.pelvis_id, vel, 1)
    return vel[:3]
