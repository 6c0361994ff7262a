"""The interface every tracking policy implements: batched, 50 Hz, through the explicit PD.

A rollout runs B references in lockstep. Each 50 Hz tick it hands the policy the robots' states
and the reference timelines with the current frame index, and gets PD targets, gains and
feed-forward torques back; the physics applies them (``s3.pd_control``) at 200 Hz until the
next tick. A policy with a private reference clock says how far it lags (``reference_lag``).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from s3.errors import S3Error
from s3.robot_reference import RobotReference


class PolicyError(S3Error):
    """A policy that cannot be loaded or run (missing file, wrong model I/O)."""


@dataclass
class RobotState:
    """States of B simulated robots at one tick, MuJoCo joint order.

    q, dq: (B, 29) rad, rad/s.  base_pos: (B, 3) m world.  base_quat: (B, 4) w, x, y, z world.
    base_lin_vel: (B, 3) m/s world.  gyro: (B, 3) rad/s pelvis angular velocity, pelvis frame
    (what the pelvis IMU measures).
    """

    q: np.ndarray
    dq: np.ndarray
    base_pos: np.ndarray
    base_quat: np.ndarray
    base_lin_vel: np.ndarray
    gyro: np.ndarray


@dataclass
class PolicyCommand:
    """What a policy asks the motors for, (B, 29) each, MuJoCo order.

    q_target rad, dq_target rad/s, kp N m/rad, kd N m s/rad, tau_ff N m.
    """

    q_target: np.ndarray
    dq_target: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    tau_ff: np.ndarray


class Policy(abc.ABC):
    """A tracking controller. ``name`` appears in every outcome it produces."""

    name: str = ""
    uses_base_state: bool = False
    """True when ``act`` reads base_pos / base_lin_vel: a real robot does not measure them (its
    LowState has the IMU and joints only), so the bridge runs such a policy in simulation only."""

    @abc.abstractmethod
    def reset(self, references: list[RobotReference]) -> None:
        """Start tracking ``references`` (one per robot, 50 Hz, blends included)."""

    @abc.abstractmethod
    def act(self, state: RobotState, frame: np.ndarray) -> PolicyCommand:
        """Commands for this tick; ``frame`` (B,) int is each robot's current reference frame."""

    def reference_lag(self, robots: int) -> np.ndarray:
        """(robots,) int, frames each robot's reference clock is behind the frames ``act`` is
        given: its next tick tracks reference frame ``frame - lag``. A policy that pauses its
        clock (``wbc`` while a lift-off is held back) has a positive lag; the rollout and the
        bridge then go on giving it frames past the timeline's end (the final stance) until its
        clock has reached the end (``s3.stance_blend.MAX_CLOCK_LAG_SECONDS`` at most). Zeros
        here: a policy that tracks the frame it is given."""
        return np.zeros(robots, dtype=np.int64)
