"""Plays clips through a deployment policy on the verifier's timeline (pure, no rclpy).

The verifier's rollout (s3.rollout) executes ``with_stance_blends(clip, g1, blend_in,
blend_out)`` at 50 Hz: policy tick k is given timeline frame k, and a policy whose reference
clock lags (``Policy.reference_lag``) is given frames past the timeline's end until its clock
has reached the end, for at most ``s3.stance_blend.MAX_CLOCK_LAG_SECONDS``. The player does
the same against live robot state, with the clip re-anchored (``s3.robot_reference.anchored``)
to where the robot stands and faces when it starts, so clips chain. Between clips the policy
tracks a standing reference (the default stance where the robot stands). A cancel replaces
the rest of the timeline by a cosine blend from the current frame back to the stance.

Resetting a policy on a timeline is slow (wbc precomputes the reference's kinematics: ~10 ms
for the standing reference, ~50-100 ms for a clip on this machine), so the bridge prepares
the next player (:func:`prepared_player`, with a second policy instance) off its command loop
and swaps the whole player in at a policy tick. Meanwhile the live player keeps commanding:
``freeze`` holds its current frame (a cancel being prepared), and once finished it repeats
its last frame (the stance a clip ends in) until the swap.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from s3 import g1_spec
from s3.g1_model import G1Model
from s3.lowlevel import BaseState, LowLevelState
from s3.policies.base import Policy, PolicyCommand, RobotState
from s3.robot_reference import ROBOT_FPS, RobotReference, anchored
from s3.stance_blend import MAX_CLOCK_LAG_SECONDS, PHASES, ExecutedTimeline, with_stance_blends

STANDING_FRAMES = 60
"""Frames of the standing reference (longer than SONIC's 45-frame look-ahead)."""


def robot_state(s: LowLevelState, base: BaseState | None, standing_height: float) -> RobotState:
    """The policy's (B = 1) input: joints and IMU from LowState; pelvis position and linear
    velocity from the sim's base state when given (else a standing pelvis at rest at the
    origin, for policies that do not read them), and its angular velocity when given (the
    verifier's rollout reads the free joint's, which the IMU gyro approximates)."""
    if base is not None:
        pos, vel, gyro = base.position, base.linear_velocity, base.angular_velocity
    else:
        pos, vel, gyro = np.array([0.0, 0.0, standing_height]), np.zeros(3), s.gyroscope
    return RobotState(q=np.asarray(s.q, dtype=np.float64)[None],
                      dq=np.asarray(s.dq, dtype=np.float64)[None],
                      base_pos=np.asarray(pos, dtype=np.float64)[None],
                      base_quat=np.asarray(s.quaternion, dtype=np.float64)[None],
                      base_lin_vel=np.asarray(vel, dtype=np.float64)[None],
                      gyro=np.asarray(gyro, dtype=np.float64)[None])


def standing_reference(pelvis_xy: tuple[float, float] | np.ndarray, yaw: float,
                       height: float) -> RobotReference:
    """The default stance held still at ``pelvis_xy`` m, heading ``yaw`` rad, ``height`` m."""
    n = STANDING_FRAMES
    pos = np.tile([float(pelvis_xy[0]), float(pelvis_xy[1]), height], (n, 1))
    quat = np.tile([np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0)], (n, 1))
    return RobotReference(joint_pos=np.tile(g1_spec.DEFAULT_STANCE, (n, 1)),
                          joint_vel=np.zeros((n, 29)), base_pos=pos, base_quat=quat,
                          fps=ROBOT_FPS, retargeter="stance")


def clip_timeline(clip: RobotReference, pelvis_xy: tuple[float, float] | np.ndarray, yaw: float,
                  g1: G1Model, blend_in: float, blend_out: float) -> ExecutedTimeline:
    """``clip`` anchored at the robot's pose with its stance blends (the verifier's timeline)."""
    return with_stance_blends(anchored(clip, pelvis_xy, yaw), g1, blend_in, blend_out)


def blend_back_timeline(timeline: ExecutedTimeline, frame: int, g1: G1Model,
                        blend_out: float) -> ExecutedTimeline:
    """Frame ``frame`` of ``timeline``, then a blend from it to the stance over ``blend_out`` s
    (what a cancel plays)."""
    ref = timeline.reference
    k = min(max(int(frame), 0), ref.num_frames - 1)
    here = RobotReference(joint_pos=ref.joint_pos[k:k + 1], joint_vel=ref.joint_vel[k:k + 1],
                          base_pos=ref.base_pos[k:k + 1], base_quat=ref.base_quat[k:k + 1],
                          fps=ref.fps, retargeter=ref.retargeter, note=ref.note)
    return with_stance_blends(here, g1, 0.0, blend_out)


@dataclass
class Tick:
    """One policy tick: the command (29,) each, the timeline frame it was given (-1 standing;
    past the timeline's last frame while the policy's reference clock lags), and whether the
    policy's clock has now tracked the timeline's last frame (or lagged the longest allowed)."""

    command: PolicyCommand
    frame: int
    finished: bool


class ClipPlayer:
    """Feeds ``policy`` the standing reference or a clip's timeline, one frame per tick."""

    def __init__(self, policy: Policy, g1: G1Model) -> None:
        self.policy = policy
        self.g1 = g1
        self.standing_height = g1.nominal_pelvis_height
        self.timeline: ExecutedTimeline | None = None
        self.frame = 0
        self.lag = 0          # frames the policy's reference clock is behind ``frame``
        self.finished = False
        self.lag_bound_hit = False
        self.cancelled = False
        self.frozen = False

    @property
    def playing(self) -> bool:
        return self.timeline is not None

    @property
    def phase(self) -> str:
        """'standing', or the timeline phase of the next frame (blend_in, clip, blend_out)."""
        if self.timeline is None:
            return "standing"
        k = min(self.frame, self.timeline.reference.num_frames - 1)
        return PHASES[int(self.timeline.phase[k])]

    @property
    def reference_lag(self) -> float:
        """s, how far the policy's reference clock is behind the timeline's (as the rollout's
        ``reference_lag``)."""
        return self.lag / (self.timeline.reference.fps if self.timeline is not None else ROBOT_FPS)

    def stand(self, pelvis_xy: tuple[float, float] | np.ndarray, yaw: float) -> None:
        """Track the default stance where the robot is (resets the policy)."""
        self.timeline = None
        self._restart(cancelled=False)
        self.policy.reset([standing_reference(pelvis_xy, yaw, self.standing_height)])

    def play(self, timeline: ExecutedTimeline, cancelled: bool = False) -> ExecutedTimeline:
        """Play ``timeline`` from its first frame (resets the policy)."""
        self.timeline = timeline
        self._restart(cancelled)
        self.policy.reset([timeline.reference])
        return timeline

    def start(self, clip: RobotReference, pelvis_xy: tuple[float, float] | np.ndarray,
              yaw: float, blend_in: float, blend_out: float) -> ExecutedTimeline:
        """Play ``clip`` with its stance blends, anchored at the robot's pose (resets the policy)."""
        return self.play(clip_timeline(clip, pelvis_xy, yaw, self.g1, blend_in, blend_out))

    def cancel(self, blend_out: float) -> None:
        """Blend from the current frame back to the stance over ``blend_out`` s, starting now
        (resets the policy)."""
        if self.timeline is None:
            return
        self.play(blend_back_timeline(self.timeline, self.tracked_frame(), self.g1, blend_out),
                  cancelled=True)

    def tracked_frame(self) -> int:
        """The timeline frame the policy's next tick tracks (its clock: ``frame`` - lag)."""
        n = self.timeline.reference.num_frames if self.timeline is not None else 1
        return min(max(self.frame - self.lag, 0), n - 1)

    def freeze(self) -> int:
        """Hold the current frame from now on; returns the timeline frame the policy tracks
        (where a cancel blends back from)."""
        self.frozen = True
        return self.tracked_frame()

    def tick(self, state: RobotState) -> Tick:
        """One 50 Hz policy tick on ``state`` (B = 1). ``finished`` once the policy's clock has
        tracked the last frame (as the rollout ends); then (or frozen) the frame repeats."""
        if self.timeline is None:
            command = self.policy.act(state, np.zeros(1, dtype=np.int64))
            return Tick(_row(command), -1, False)
        n = self.timeline.reference.num_frames
        k = self.frame - 1 if self.finished else self.frame  # finished: the last one repeats
        command = self.policy.act(state, np.full(1, k, dtype=np.int64))
        self.lag = int(self.policy.reference_lag(1)[0])
        if not self.frozen and not self.finished:
            self.frame += 1
            bound = n + int(round(MAX_CLOCK_LAG_SECONDS * self.timeline.reference.fps))
            # The rollout's end test, for the tick that would come next.
            if self.frame - self.lag >= n or self.frame >= bound:
                self.finished = True
                self.lag_bound_hit = self.frame - self.lag < n
        return Tick(_row(command), k, self.finished)

    def _restart(self, cancelled: bool) -> None:
        self.frame = 0
        self.lag = 0
        self.finished = False
        self.lag_bound_hit = False
        self.cancelled = cancelled
        self.frozen = False


def prepared_player(policy: Policy, g1: G1Model,
                    setup: Callable[[ClipPlayer], object]) -> ClipPlayer:
    """A new player on ``policy`` (not the live one), after ``setup(player)`` (``stand``,
    ``play`` or ``start``: the slow policy reset). Runs on the bridge's preparation thread."""
    player = ClipPlayer(policy, g1)
    setup(player)
    return player


def _row(c: PolicyCommand) -> PolicyCommand:
    return PolicyCommand(q_target=np.asarray(c.q_target[0], dtype=np.float64),
                         dq_target=np.asarray(c.dq_target[0], dtype=np.float64),
                         kp=np.asarray(c.kp[0], dtype=np.float64),
                         kd=np.asarray(c.kd[0], dtype=np.float64),
                         tau_ff=np.asarray(c.tau_ff[0], dtype=np.float64))
