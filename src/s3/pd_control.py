"""The explicit joint PD law every S3 policy actuates through, once per physics step.

``tau = clip(tau_ff + kp (q_target - q) + kd (dq_target - dq), -effort, +effort)``, the law of
Unitree's motor drivers and of SONIC's sim2sim (research/sonic.md, section 4.3).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from s3 import g1_spec
from s3.g1_model import G1Model


@dataclass
class PDCommand:
    """One joint-space command, all (29,) in MuJoCo order.

    Attributes:
        q_target: rad.  dq_target: rad/s.  tau_ff: N m feed-forward.
        kp: N m/rad.  kd: N m s/rad (defaults: SONIC's gains).
    """

    q_target: np.ndarray
    dq_target: np.ndarray = field(default_factory=lambda: np.zeros(g1_spec.NUM_JOINTS))
    tau_ff: np.ndarray = field(default_factory=lambda: np.zeros(g1_spec.NUM_JOINTS))
    kp: np.ndarray = field(default_factory=lambda: g1_spec.KP.copy())
    kd: np.ndarray = field(default_factory=lambda: g1_spec.KD.copy())


def pd_torque(cmd: PDCommand, q: np.ndarray, dq: np.ndarray,
              effort_limit: np.ndarray = g1_spec.EFFORT_LIMIT) -> np.ndarray:
    """(29,) N m joint torques of the PD law for joint state ``q`` (rad), ``dq`` (rad/s)."""
    tau = cmd.tau_ff + cmd.kp * (cmd.q_target - q) + cmd.kd * (cmd.dq_target - dq)
    return np.clip(tau, -effort_limit, effort_limit)


def step_under_pd(model: mujoco.MjModel, data: mujoco.MjData, cmd: PDCommand, steps: int,
                  q: np.ndarray, dq: np.ndarray, ctrl: np.ndarray,
                  effort_limit: np.ndarray = g1_spec.EFFORT_LIMIT) -> None:
    """Advance ``data`` by ``steps`` physics steps holding ``cmd``: before each, the PD law at
    the current joint state, bit for bit ``pd_torque``, written into the actuators.

    ``q``, ``dq``, ``ctrl``: (29,) views into ``data.qpos``, ``data.qvel`` and ``data.ctrl``
    (basic slices, so each step reads the state ``mj_step`` left; MjData's attributes make a new
    array at every access, which at 200 Hz is a large part of this loop's cost).
    """
    if not all(np.may_share_memory(v, a) for v, a in ((q, data.qpos), (dq, data.qvel),
                                                    (ctrl, data.ctrl))):
        raise ValueError("q, dq and ctrl must be views into data.qpos, data.qvel, data.ctrl")
    ff, kp, q_t, kd, dq_t = cmd.tau_ff, cmd.kp, cmd.q_target, cmd.kd, cmd.dq_target
    low = -effort_limit
    for _ in range(steps):
        # pd_torque's expression in its order; clip as maximum then minimum (same values).
        tau = ff + kp * (q_t - q) + kd * (dq_t - dq)
        np.minimum(np.maximum(tau, low, out=tau), effort_limit, out=ctrl)
        mujoco.mj_step(model, data)


def apply_pd(g1: G1Model, data: mujoco.MjData, cmd: PDCommand) -> np.ndarray:
    """Write the PD torques for ``data``'s current state into ``data.ctrl``; returns them."""
    tau = pd_torque(cmd, data.qpos[g1.qpos_adr], data.qvel[g1.dof_adr])
    data.ctrl[g1.actuator_ids] = tau
    return tau
