"""``holosoma_loco``: Amazon FAR's trained G1 velocity-command locomotion policy.

The network (``loco/g1_29dof/*_g1_29dof.onnx``) maps the 100-d observation
(``s3.policies.holosoma_obs.LOCO_LAYOUT``) to 29 actions; PD targets are
default + 0.25 action at 50 Hz with the file's kp/kd. Its command is a forward and sideways
speed (m/s, in the heading frame: x forward, y left, horizontal) and a yaw rate (rad/s), each
within the file's ``command_ranges`` ([-1, 1]). A gait phase per foot (1 s period, left and
right half a period apart) is part of the observation; a robot not asked to move holds both
phases at pi and stands.

As a verifier/bridge policy the command comes from the reference's base motion
(:func:`reference_commands`: pelvis velocity over a 0.5 s window, rotated into the reference's
heading frame, and the heading's rate); the joint angles of the reference are not tracked. For
direct driving, :meth:`HolosomaLocoPolicy.set_command` fixes the command for every robot.
It reads only the IMU (orientation, gyro) and the joints: ``uses_base_state`` is False.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from s3 import g1_spec
from s3.robot_reference import ROBOT_FPS, RobotReference

from s3.policies.base import Policy, PolicyCommand, PolicyError, RobotState
from s3.policies.holosoma_obs import LOCO_LAYOUT, gait_phase_step, projected_gravity
from s3.policies.holosoma_onnx import (ACTION_CLIP, DEFAULT_ANGLES, LOCO_ACTION_SCALE, LOCO_FILES,
                                       OBS_CLIP, load_holosoma_file)

GAIT_PERIOD = 1.0
"""s, the policies' gait cycle (the wheel's task ``gait_period``)."""
MOVING_THRESHOLD = 0.01
"""m/s and rad/s: below this command norm the policy stands (the wheel's threshold)."""
COMMAND_DEADBAND = 0.05
"""m/s and rad/s: reference-derived speeds below this are taken as zero, so a reference that
stands (or sways) does not make the robot step in place."""
COMMAND_WINDOW_SECONDS = 0.5
"""s: reference base velocities are differences over this window (averages out step sway)."""


def reference_commands(ref: RobotReference, window: float = COMMAND_WINDOW_SECONDS
                       ) -> np.ndarray:
    """(T, 3) commands (vx m/s, vy m/s, yaw rate rad/s) of a reference's pelvis motion, in its
    heading frame (x forward, y left), centred differences over ``window`` s."""
    t = ref.num_frames
    h = max(int(round(window * ref.fps / 2.0)), 1)
    lo, hi = np.clip(np.arange(t) - h, 0, t - 1), np.clip(np.arange(t) + h, 0, t - 1)
    dt = np.maximum(hi - lo, 1) / ref.fps
    fwd = Rotation.from_quat(ref.base_quat, scalar_first=True).apply([1.0, 0.0, 0.0])
    yaw = np.unwrap(np.arctan2(fwd[:, 1], fwd[:, 0]))
    v_world = (ref.base_pos[hi, :2] - ref.base_pos[lo, :2]) / dt[:, None]
    c, s = np.cos(yaw), np.sin(yaw)
    vx = c * v_world[:, 0] + s * v_world[:, 1]
    vy = -s * v_world[:, 0] + c * v_world[:, 1]
    out = np.stack([vx, vy, (yaw[hi] - yaw[lo]) / dt], axis=1)
    out[np.abs(out) < COMMAND_DEADBAND] = 0.0
    return out


def velocity_reference(vx: float, vy: float, yaw_rate: float, seconds: float,
                       pelvis_height: float, fps: float = ROBOT_FPS) -> RobotReference:
    """The reference a constant command stands for: the pelvis moving at (vx, vy) m/s in its
    heading frame and turning at ``yaw_rate`` rad/s from the origin facing +X, at
    ``pelvis_height`` m, the joints at the default stance."""
    n = int(round(seconds * fps))
    yaw = yaw_rate * np.arange(n) / fps
    c, s = np.cos(yaw), np.sin(yaw)
    vel = np.stack([c * vx - s * vy, s * vx + c * vy], axis=1)
    xy = np.concatenate([np.zeros((1, 2)), np.cumsum(vel[:-1], axis=0) / fps])
    pos = np.column_stack([xy, np.full(n, pelvis_height)])
    quat = np.column_stack([np.cos(yaw / 2.0), np.zeros(n), np.zeros(n), np.sin(yaw / 2.0)])
    q = np.tile(g1_spec.DEFAULT_STANCE, (n, 1))
    return RobotReference(joint_pos=q, joint_vel=np.zeros_like(q), base_pos=pos, base_quat=quat,
                          fps=fps, retargeter="velocity-command",
                          note=f"vx {vx:g} m/s, vy {vy:g} m/s, yaw rate {yaw_rate:g} rad/s")


class HolosomaLocoPolicy(Policy):
    """The trained locomotion policy, commanded by the reference's base motion or directly."""

    uses_base_state = False

    def __init__(self, variant: str = "fastsac", threads: int = 1):
        if variant not in LOCO_FILES:
            raise PolicyError(f"unknown holosoma locomotion policy {variant!r}; "
                              f"known: {sorted(LOCO_FILES)}")
        self.name = "holosoma_loco" if variant == "fastsac" else f"holosoma_loco_{variant}"
        self.file = load_holosoma_file(LOCO_FILES[variant], ("actor_obs",), threads)
        ranges = self.file.metadata.get("command_ranges") or {}
        self.command_low = np.array([ranges.get(k, [-1.0, 1.0])[0]
                                     for k in ("lin_vel_x", "lin_vel_y", "ang_vel_yaw")])
        self.command_high = np.array([ranges.get(k, [-1.0, 1.0])[1]
                                      for k in ("lin_vel_x", "lin_vel_y", "ang_vel_yaw")])
        self.fixed_command: np.ndarray | None = None
        self.commands: list[np.ndarray] = []
        self.last_action = np.zeros((0, 29))
        self.phase = np.zeros((0, 2))
        self.standing = np.zeros(0, dtype=bool)

    def set_command(self, vx: float, vy: float, yaw_rate: float) -> None:
        """Drive every robot with this command (m/s, m/s, rad/s, heading frame) instead of the
        reference's base motion, from the next tick on."""
        self.fixed_command = np.array([vx, vy, yaw_rate], dtype=float)

    def clear_command(self) -> None:
        """Back to commands derived from the references."""
        self.fixed_command = None

    def reset(self, references: list[RobotReference]) -> None:
        self.commands = [reference_commands(r) for r in references]
        b = len(references)
        self.last_action = np.zeros((b, 29))  # file order
        self.phase = np.tile([0.0, np.pi], (b, 1))  # the wheel's start: left 0, right pi
        self.standing = np.zeros(b, dtype=bool)

    def command_at(self, frame: np.ndarray) -> np.ndarray:
        """(B, 3) commands of this tick, clipped to the file's command ranges."""
        if self.fixed_command is not None:
            cmd = np.tile(self.fixed_command, (len(frame), 1))
        else:
            cmd = np.stack([c[min(int(k), c.shape[0] - 1)] for c, k in zip(self.commands, frame)])
        return np.clip(cmd, self.command_low, self.command_high)

    def observation(self, state: RobotState, command: np.ndarray) -> np.ndarray:
        """(B, 100) float32 observation for this tick's phase and ``command`` (B, 3)."""
        f = self.file.to_file
        return LOCO_LAYOUT.assemble({
            "base_ang_vel": state.gyro,
            "projected_gravity": projected_gravity(state.base_quat),
            "command_lin_vel": command[:, :2],
            "command_ang_vel": command[:, 2:3],
            "dof_pos": (state.q - DEFAULT_ANGLES)[:, f],
            "dof_vel": state.dq[:, f],
            "actions": self.last_action,
            "sin_phase": np.sin(self.phase),
            "cos_phase": np.cos(self.phase),
        }, OBS_CLIP)

    def act(self, state: RobotState, frame: np.ndarray) -> PolicyCommand:
        command = self.command_at(frame)
        moving = (np.linalg.norm(command[:, :2], axis=1) >= MOVING_THRESHOLD) | (
            np.abs(command[:, 2]) >= MOVING_THRESHOLD)
        # The wheel advances the phase before it builds the observation.
        self.phase, self.standing = gait_phase_step(self.phase, self.standing, moving,
                                                    1.0 / ROBOT_FPS, GAIT_PERIOD)
        obs = self.observation(state, command)
        b = obs.shape[0]
        actions = np.concatenate([self.file.session.run(None, {"actor_obs": obs[i:i + 1]})[0]
                                  for i in range(b)])
        self.last_action = np.clip(actions.astype(float), -ACTION_CLIP, ACTION_CLIP)
        q_target = DEFAULT_ANGLES + LOCO_ACTION_SCALE * self.last_action[:, self.file.to_mujoco]
        return PolicyCommand(q_target=q_target, dq_target=np.zeros((b, 29)),
                             kp=np.tile(self.file.kp, (b, 1)), kd=np.tile(self.file.kd, (b, 1)),
                             tau_ff=np.zeros((b, g1_spec.NUM_JOINTS)))
