"""The G1 bridge without ROS: safety state machine, watchdog, limits, clip admission and the
clip player, driven by a caller that passes monotonic times (the node, a test, a benchmark).

The caller feeds robot state (``on_lowstate``, ``on_base_state``, ``bad_lowstate``), operator
requests (``arm``, ``disarm``, ``estop``, ``cancel``) and clips (``offer_clip``), and calls
``command_tick`` every command period (2 ms) for the clamped motor command to send. The policy
runs inside ``command_tick`` whenever its 50 Hz tick is due; its command is held in between.
What happened for the outside world (state changes, execution statuses, log lines) is queued in
``notices`` for the caller to publish.

Never slow on the command loop: a policy reset (a clip start, a cancel's blend back, the
standing reference after arming or after a clip) takes 10-100 ms, five to fifty command
periods. The core hands those resets to ``prepare`` (``prepare_inline`` runs them at once, for
tests and benchmarks on a virtual clock; the node passes a worker thread's ``submit``) on a
second policy instance, the spare, while the live player keeps commanding; the prepared player
is swapped in whole at a policy tick (the old one's policy becomes the spare). A preparation
that fails or takes longer than ``prepare_timeout`` refuses the clip (robot unaffected), or
latches damping where the robot waits on it (arming, cancel, clip end).

Whose clock paces the policy (``BridgeConfig.clock``): "wall" ticks every 20 ms of the
caller's monotonic clock; "robot" ticks on the first LowState whose ``tick`` (ms of the robot's
own time) reached the previous tick's due time + 20 ms, so frame k is tracked at the robot's
t0 + 20 k ms exactly as the verifier's rollout simulates it, however fast the robot's clock
runs against the wall (a simulated G1 under load falls behind real time; pacing it by the wall
played the clip up to 1.5x too fast for the robot). The arming blend follows the same clock.
The watchdogs stay on the wall clock (a silent robot still latches damping); with "robot", wall
time spent waiting for the robot's clock to reach a due tick does not count as a late tick.
"""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from s3 import criteria, g1_spec, motor_health
from s3.g1_model import G1Model
from s3.lowlevel import BaseState, LowLevelState, MotorCommands
from s3.policies.base import Policy
from s3.robot_reference import RobotReference, heading
from s3.safety.inputs import (Admission, ClipClaim, SelectionChoice, admit_clip, clip_problem,
                              lowstate_problem)
from s3.safety.limits import (CommandError, CommandLimits, clamp_commands, cosine_blend,
                              damping_commands, stance_commands, zero_torque_commands)
from s3.safety.state_machine import Event, SafetyStateMachine, State, Transition
from s3.safety.watchdog import WatchdogConfig, check_watchdog
from s3.stance_blend import BLEND_OUT_SECONDS, MAX_CLOCK_LAG_SECONDS

from s3_bridge_g1.clip_player import (ClipPlayer, blend_back_timeline, prepared_player,
                                      robot_state)

POLICY_PERIOD = g1_spec.CONTROL_DT
POLICY_PERIOD_MS = int(round(POLICY_PERIOD * 1000))  # of robot time (LowState.tick is ms)
ROBOTS = ("sim", "real")
CLOCKS = ("wall", "robot")
TICK_MODULUS = 1 << 32  # LowState.tick is a uint32


def default_clock(robot: str) -> str:
    """The policy clock for ``robot`` when none is configured. "robot" for the simulated G1,
    whose LowState.tick counts ms of simulated time (sim_g1). "wall" for the real G1: the unit
    of its LowState.tick is not documented (Unitree's unitree_hg LowState.msg gives none, nor
    does /work/shared/research/g1.md), and a real robot's clock runs with the wall anyway."""
    return "robot" if robot == "sim" else "wall"

Preparer = Callable[[Callable[[], ClipPlayer]], "Future[ClipPlayer]"]
"""Runs a preparation job somewhere and returns its future (``ThreadPoolExecutor.submit``)."""


def prepare_inline(job: Callable[[], ClipPlayer]) -> "Future[ClipPlayer]":
    """Run ``job`` now, in the caller's thread (virtual clocks: tests, benchmarks)."""
    future: Future[ClipPlayer] = Future()
    try:
        future.set_result(job())
    except Exception as exc:  # delivered like a worker's exception
        future.set_exception(exc)
    return future


@dataclass
class BridgeConfig:
    """robot: "sim" or "real". arm_duration: s of the blend from the measured pose to the
    default stance. base_state_timeout: s, the sim's base state may be this old at a policy
    tick of a policy that reads it. allow_policy_mismatch: execute clips verified with another
    policy (sim only). prepare_timeout: s a policy reset off the command loop may take.
    clock: what paces the 50 Hz policy ticks and the arming blend, "wall" or "robot"
    (LowState.tick, see the module doc); None: ``default_clock(robot)``."""

    robot: str = "sim"
    clock: str | None = None
    arm_duration: float = 2.0
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    base_state_timeout: float = 0.1
    allow_policy_mismatch: bool = False
    prepare_timeout: float = 2.0
    limits: CommandLimits = field(default_factory=CommandLimits)


@dataclass
class Notice:
    """Something to publish. kind "state" (``transition``), "execution" (``request_id``,
    ``status`` one of EXECUTING, DONE, FAILED, CANCELLED, ``message``), "log" (``level``
    info/warning/error, ``message``), "armed" (ARMED at the stance: the sim may drop its band)."""

    kind: str
    message: str = ""
    transition: Transition | None = None
    request_id: str = ""
    status: str = ""
    level: str = "info"


@dataclass
class Pending:
    """A player being prepared off the command loop. kind "clip" (an admitted clip: ``claim``,
    ``note``, ``blend_out``), "cancel" (the blend back), "armed" (standing, at the end of the
    arming blend), "finished" (standing, after a clip's last frame). ``since``: s, submitted."""

    kind: str
    future: "Future[ClipPlayer]"
    since: float
    claim: ClipClaim | None = None
    note: str = ""
    blend_out: float = BLEND_OUT_SECONDS


def clock_refusal(clock: str | None) -> str:
    """Why ``clock`` cannot pace the policy ('' if it can; None and '' mean the default)."""
    if clock in (None, "") or clock in CLOCKS:
        return ""
    return f"parameter clock is {clock!r}, expected one of {', '.join(CLOCKS)}"


def policy_refusal(policy: Policy | None, robot: str) -> str:
    """Why this policy cannot run against this robot ('' if it can)."""
    if robot not in ROBOTS:
        return f"parameter robot is {robot!r}, expected one of {', '.join(ROBOTS)}"
    if policy is not None and policy.uses_base_state and robot == "real":
        return (f"policy {policy.name!r} needs the floating-base position and velocity, which a "
                "real G1 does not measure (its LowState has the IMU and joints only); it runs "
                "against the simulated G1 only: use robot:=sim, or a policy that needs only "
                "IMU and joints (sonic)")
    return ""


class BridgeCore:
    """``policy`` and ``spare_policy``: two instances of the same policy (policies keep
    per-robot state, so a reset off the loop needs its own); ``policy`` is the live one first.
    ``prepare``: where policy resets run (see the module doc)."""

    def __init__(self, policy: Policy, g1: G1Model,
                 config: BridgeConfig | None = None, *, spare_policy: Policy,
                 prepare: Preparer = prepare_inline) -> None:
        self.config = config or BridgeConfig()
        refusal = policy_refusal(policy, self.config.robot) or clock_refusal(self.config.clock)
        if refusal:
            raise ValueError(refusal)
        self.clock = self.config.clock or default_clock(self.config.robot)
        if spare_policy is policy or type(spare_policy) is not type(policy):
            raise ValueError("spare_policy must be a second instance of the bridge's policy")
        self.policy = policy  # name and needs; the live instance is self.player.policy
        self.spare = spare_policy
        self.prepare = prepare
        self.pending: Pending | None = None
        self.t_tick = 0.0  # s, the last command tick
        self.sm = SafetyStateMachine()
        self.g1 = g1
        self.player = ClipPlayer(policy, g1)
        self.standing_height = g1.nominal_pelvis_height
        self.notices: list[Notice] = []
        self.lowstate: LowLevelState | None = None
        self.base: BaseState | None = None
        self.t_lowstate: float | None = None
        self.t_base: float | None = None
        self.t_policy: float | None = None
        self.t_frame: float | None = None
        self.next_policy = 0.0  # s, wall clock: when the next policy tick is due
        # Robot clock: ms of robot time, unwrapped from LowState.tick (None: no LowState yet),
        # when the next policy tick is due, and the wall time it became due (None: not yet).
        self.robot_ms: int | None = None
        self.next_policy_ms = 0
        self.t_due: float | None = None
        self.arm_ms = 0
        self.policy_command: MotorCommands | None = None
        self.last_q: np.ndarray | None = None
        self.arm_from: np.ndarray | None = None
        self.t_arm = 0.0
        self.request_id = ""
        self.clip_note = ""
        self.blend_out = BLEND_OUT_SECONDS
        self.commands_sent = 0
        self.clips_refused = 0
        self.lowstates_refused = 0
        self.commands_clamped = 0

    # ---------------------------------------------------------------- helpers
    @property
    def state(self) -> State:
        return self.sm.state

    @property
    def robot_clock(self) -> bool:
        return self.clock == "robot"

    def lowstate_age(self, now: float) -> float:
        return -1.0 if self.t_lowstate is None else now - self.t_lowstate

    def motor_health(self) -> tuple[float, float]:
        """(hottest motor [deg C], supply voltage [V]) of the last LowState, NaN each where it
        does not report them (``s3.motor_health``) or none came yet."""
        if self.lowstate is None:
            return float("nan"), float("nan")
        return (motor_health.max_motor_temperature(self.lowstate.motor_temperature),
                motor_health.supply_voltage(self.lowstate.motor_voltage))

    def _log(self, level: str, message: str) -> None:
        self.notices.append(Notice("log", self._with_note(message), level=level))

    def _with_note(self, message: str) -> str:
        return f"{message} [{self.clip_note}]" if self.clip_note and self.request_id else message

    def _execution(self, status: str, message: str, request_id: str | None = None) -> None:
        rid = self.request_id if request_id is None else request_id
        self.notices.append(Notice("execution", self._with_note(message), request_id=rid,
                                   status=status))

    def _handle(self, event: Event, detail: str = "") -> Transition:
        was_streaming = self.sm.state == State.STREAMING
        t = self.sm.handle(event, detail)
        if t.accepted:
            self.notices.append(Notice("state", self._with_note(t.reason), transition=t))
            if was_streaming and t.after not in (State.STREAMING, State.ARMED):
                self._execution("FAILED", f"clip stopped: {t.reason}")
                self._end_clip()
            if t.after in (State.DISARMED, State.DAMPING):
                self.policy_command = None
                self._drop_pending(f"clip stopped before it started: {t.reason}")
        return t

    def _end_clip(self) -> None:
        self.request_id = ""
        self.clip_note = ""

    # ---------------------------------------------------------------- preparation
    def _submit(self, kind: str, setup: Callable[[ClipPlayer], object], now: float,
                **details) -> None:
        """Prepare a new player on the spare policy; it replaces any pending one (the worker
        runs jobs in order, so the newest is the last to touch the spare)."""
        self._drop_pending("superseded")
        policy, g1 = self.spare, self.g1
        future = self.prepare(lambda: prepared_player(policy, g1, setup))
        self.pending = Pending(kind, future, now, **details)

    def _drop_pending(self, why: str) -> None:
        """Forget the pending preparation (its result is ignored); an admitted clip that never
        started ends FAILED."""
        p, self.pending = self.pending, None
        if p is not None and p.kind == "clip":
            self._execution("FAILED", why, request_id=p.claim.request_id)

    def _ready(self, kind: str, now: float) -> ClipPlayer | None:
        """The prepared player if the pending ``kind`` is done (no longer pending; the caller
        hands over to it with ``_use``), else None. A failed or overdue preparation is
        dropped: a clip is refused (the robot stands on), anything the robot waits on (arming,
        cancel, clip end) latches damping."""
        p = self.pending
        if p is None or p.kind != kind:
            return None
        if not p.future.done():
            if now - p.since <= self.config.prepare_timeout:
                return None
            why = (f"preparing the {kind} took over {self.config.prepare_timeout:g} s "
                   f"(policy {self.policy.name!r} reset)")
        elif p.future.exception() is None:
            self.pending = None
            return p.future.result()
        else:
            exc = p.future.exception()
            why = (f"preparing the {kind} failed: policy {self.policy.name!r} reset raised "
                   f"{exc.__class__.__name__}: {exc}")
        self.pending = None
        if kind == "clip":
            self.clips_refused += 1
            self.notices.append(Notice("log", f"clip refused: {why}", level="warning"))
            self._execution("FAILED", f"clip refused: {why}", request_id=p.claim.request_id)
        else:
            self._handle(Event.POLICY_FAILED, why)
        return None

    def _pose(self) -> tuple[np.ndarray, float]:
        """(pelvis xy m, heading rad) of the robot: xy from the sim's base state when the policy
        reads it (else the origin: the clip keeps its own xy), heading from the IMU."""
        yaw = heading(self.lowstate.quaternion) if self.lowstate is not None else 0.0
        if self.policy.uses_base_state and self.base is not None:
            return np.asarray(self.base.position[:2], dtype=np.float64), yaw
        return np.zeros(2), yaw

    def _use(self, player: ClipPlayer) -> None:
        """Hand over to a prepared player; the replaced player's policy becomes the spare."""
        self.spare, self.player = self.player.policy, player

    # ---------------------------------------------------------------- robot state
    def on_lowstate(self, s: LowLevelState, now: float) -> str:
        """Take a LowState; '' if used, else why it was refused. A refused state never
        refreshes the watchdog; a malformed one latches damping while the robot is powered (a
        repeated tick alone does not: the LowState watchdog latches if no fresh one follows)."""
        problem = lowstate_problem(s, None if self.lowstate is None else self.lowstate.tick)
        if problem:
            self.lowstates_refused += 1
            if "repeats" not in problem:
                self.bad_lowstate(problem)
            return problem
        previous = self.lowstate
        self.lowstate = s
        self.t_lowstate = now
        if previous is None:
            self.robot_ms = int(s.tick)
        else:  # forward only (checked above), across the uint32 wrap-around too
            self.robot_ms += (int(s.tick) - int(previous.tick)) % TICK_MODULUS
        if self.t_due is None and self.robot_ms >= self.next_policy_ms:
            self.t_due = now
        if self.sm.powered:
            tilt = float(criteria.tilt(np.asarray(s.quaternion)[None])[0])
            if tilt > criteria.FALL_TILT:
                self._handle(Event.FELL, f"pelvis tilted {np.degrees(tilt):.0f} deg "
                             f"(limit {np.degrees(criteria.FALL_TILT):.0f})")
        return ""

    def bad_lowstate(self, problem: str) -> None:
        """A LowState that could not be used (bad CRC, NaN, ...): latch damping if powered."""
        if self.sm.powered:
            self._handle(Event.BAD_LOWSTATE, problem)

    def on_base_state(self, b: BaseState, now: float) -> str:
        arrays = (b.position, b.quaternion, b.linear_velocity, b.angular_velocity)
        if not all(np.isfinite(a).all() for a in arrays):
            if self.policy.uses_base_state:
                self.bad_lowstate("sim base state contains NaN or inf")
            return "sim base state contains NaN or inf"
        self.base = b
        self.t_base = now
        return ""

    # ---------------------------------------------------------------- operator
    def arm(self, now: float) -> tuple[bool, str]:
        """Start the blend to the default stance; the policy takes over when it is reached."""
        if self.sm.state == State.DISARMED:
            age = self.lowstate_age(now)
            if self.lowstate is None or age > self.config.watchdog.lowstate_timeout:
                why = "none received" if self.lowstate is None else f"{age * 1e3:.0f} ms old"
                return False, f"cannot arm: no fresh LowState ({why}); is the robot running?"
            if self.policy.uses_base_state and (
                    self.t_base is None or now - self.t_base > self.config.base_state_timeout):
                return False, (f"cannot arm: policy {self.policy.name!r} needs the sim's base "
                               "state (/s3/sim/base_state) and none is fresh")
        t = self._handle(Event.ARM, "blending from the measured pose to the default stance")
        if not t.accepted:
            return False, t.reason
        self.arm_from = self.lowstate.q.copy()
        self.t_arm = now
        self.arm_ms = self.robot_ms
        self.last_q = None
        return True, t.reason

    def disarm(self) -> tuple[bool, str]:
        t = self._handle(Event.DISARM, "operator")
        return t.accepted, t.reason

    def estop(self, why: str = "e-stop") -> Transition:
        return self._handle(Event.ESTOP, why)

    def cancel(self, request_id: str) -> tuple[bool, str]:
        """Blend the streaming clip of ``request_id`` back to the stance from its current frame."""
        if self.sm.state == State.STREAMING and request_id and request_id != self.request_id:
            return False, f"request {request_id!r} is not streaming (streaming {self.request_id!r})"
        p = self.pending
        if p is not None and p.kind == "clip" and request_id in ("", p.claim.request_id):
            self.pending = None  # admitted, not started: the robot never left the stance
            rid = p.claim.request_id
            self._execution("CANCELLED", "cancelled before the clip started; standing",
                            request_id=rid)
            return True, f"request {rid!r} cancelled before it started"
        if self.player.cancelled or (p is not None and p.kind == "cancel"):
            return False, f"request {self.request_id!r} is already blending back"
        if p is not None and p.kind == "finished":
            return False, f"request {self.request_id!r} already ended; it is standing"
        t = self._handle(Event.CLIP_CANCELLED, f"request {request_id!r} blends back to the stance")
        if not t.accepted:
            return False, t.reason
        # The clip holds its current frame until the blend back from there is prepared.
        k, timeline, g1 = self.player.freeze(), self.player.timeline, self.g1
        blend_out = self.blend_out
        self._submit("cancel", lambda player: player.play(
            blend_back_timeline(timeline, k, g1, blend_out), cancelled=True), self.t_tick)
        return True, t.reason

    # ---------------------------------------------------------------- clips
    def offer_clip(self, claim: ClipClaim, clip: RobotReference | None, content_hash: str,
                   choice: SelectionChoice | None, blend_in: float, blend_out: float,
                   now: float, malformed: str = "") -> Admission:
        """Admit a streamed clip (prepared off the loop, it starts at the policy tick after its
        preparation: EXECUTING then) or refuse it: FAILED on the execution topic with the
        reason, counted; the robot keeps what it was doing."""
        admission = self._admission(claim, clip, content_hash, choice, blend_in, blend_out,
                                    malformed)
        if admission.problem:
            self.clips_refused += 1
            why = f"clip refused: {admission.problem}"
            self.notices.append(Notice("log", why, level="warning"))
            live = {self.request_id} if self.sm.state == State.STREAMING else set()
            if self._clip_pending():
                live.add(self.pending.claim.request_id)
            if claim.request_id not in live:
                # (a duplicate of the live clip must not fail the request that plays)
                self.notices.append(Notice("execution", why, request_id=claim.request_id,
                                           status="FAILED"))
            return admission
        xy, yaw = self._pose()
        self._submit("clip", lambda player: player.start(clip, xy, yaw, blend_in, blend_out), now,
                     claim=claim, note=admission.note, blend_out=blend_out)
        return admission

    def _clip_pending(self) -> bool:
        return self.pending is not None and self.pending.kind == "clip"

    def _admission(self, claim, clip, content_hash, choice, blend_in, blend_out,
                   malformed) -> Admission:
        if self.sm.state == State.STREAMING:
            return Admission(f"a clip is already streaming (request {self.request_id!r})")
        if self._clip_pending():
            return Admission(f"a clip is already starting (request "
                             f"{self.pending.claim.request_id!r})")
        if self.sm.state != State.ARMED:
            return Admission(f"the bridge is {self.sm.state.name}, not ARMED at the stance")
        if malformed or clip is None:
            return Admission(f"malformed clip: {malformed or 'no arrays'}")
        problem = clip_problem(clip, blend_in, blend_out)
        if problem:
            return Admission(problem)
        return admit_clip(claim, content_hash, choice, self.policy.name,
                          self.config.allow_policy_mismatch and self.config.robot == "sim")

    # ---------------------------------------------------------------- the 2 ms tick
    def command_tick(self, now: float) -> MotorCommands:
        """The clamped command to send now (runs the watchdog and a due policy tick)."""
        self.t_tick = now
        waited = self._waited_for_robot(now)
        fault = check_watchdog(now, self.sm.state, self.t_lowstate,
                               None if self.t_policy is None else self.t_policy + waited,
                               None if self.t_frame is None else self.t_frame + waited,
                               self.config.watchdog)
        if fault is not None:
            self._handle(fault.event, fault.detail)
        state = self.sm.state
        q_meas = None if self.lowstate is None else self.lowstate.q
        if state == State.ARMING:
            q, done = cosine_blend(self.arm_from, g1_spec.DEFAULT_STANCE, self._since_arm(now),
                                   self.config.arm_duration)
            command = stance_commands(q)  # held at the stance until the policy is prepared
            if done:
                self._arming_done(now)
        elif state in (State.ARMED, State.STREAMING):
            if self._policy_due(now) or self.policy_command is None:
                self._policy_tick(now)
            command = self.policy_command
        else:
            command = None
        holding = command is not None  # a PD command: its target is step-limited
        if not holding:  # DISARMED, DAMPING, or a policy tick that just faulted
            command = (damping_commands(q_meas) if self.sm.state == State.DAMPING
                       else zero_torque_commands(q_meas))
        previous = self.last_q if holding else None
        try:
            clamped = clamp_commands(command, previous, self.config.limits)
        except CommandError as exc:
            self._handle(Event.POLICY_FAILED, str(exc))
            clamped = clamp_commands(damping_commands(q_meas), None, self.config.limits)
        self.commands_clamped += int(clamped.num_clamped > 0)
        self.last_q = clamped.commands.q if holding and self.sm.powered else None
        self.commands_sent += 1
        return clamped.commands

    def _policy_due(self, now: float) -> bool:
        if self.robot_clock:
            return self.robot_ms is not None and self.robot_ms >= self.next_policy_ms
        return now >= self.next_policy

    def _since_arm(self, now: float) -> float:
        """s of the arming blend so far, on the policy's clock."""
        if self.robot_clock:
            return (self.robot_ms - self.arm_ms) / 1000.0
        return now - self.t_arm

    def _waited_for_robot(self, now: float) -> float:
        """s of wall time since the last policy tick spent waiting for a robot clock slower
        than the wall to reach the next tick (0 with the wall clock): the policy and stream
        watchdogs do not count it as lateness, only the time after the tick became due."""
        if not self.robot_clock or self.t_policy is None:
            return 0.0
        due_at = now if self.t_due is None else self.t_due
        return max(0.0, due_at - (self.t_policy + POLICY_PERIOD))

    def _schedule_next_policy_tick(self, now: float) -> None:
        """The next tick is due one period after this one was due (no catching up after a
        delay), on the policy's clock."""
        self.next_policy = max(self.next_policy + POLICY_PERIOD, now + 0.5 * POLICY_PERIOD)
        if self.robot_ms is not None:
            self.next_policy_ms = max(self.next_policy_ms + POLICY_PERIOD_MS,
                                      self.robot_ms + POLICY_PERIOD_MS // 2)
        self.t_due = None

    def _arming_done(self, now: float) -> None:
        """The blend reached the stance: prepare the standing policy, then hand over to it."""
        if self.pending is None:
            xy, yaw = self._pose()
            self._submit("armed", lambda player: player.stand(xy, yaw), now)
            return
        player = self._ready("armed", now)
        if player is None:
            return
        err = float(np.abs(self.lowstate.q - g1_spec.DEFAULT_STANCE).mean())
        t = self._handle(Event.STANCE_REACHED, f"at the default stance (mean joint error "
                         f"{err:.3f} rad); the policy {self.policy.name!r} holds it")
        if not t.accepted:
            return
        self._use(player)
        self.policy_command = None
        self.next_policy = now
        self.next_policy_ms = self.robot_ms
        self.t_due = now
        self.t_policy = now
        self.notices.append(Notice("armed", t.reason))

    def _swap_at_policy_tick(self, now: float) -> None:
        """Hand a prepared clip, blend back or standing player over before this tick runs."""
        kind = None if self.pending is None else self.pending.kind
        if kind == "clip":
            p = self.pending
            player = self._ready("clip", now)
            if player is None:
                return
            self._use(player)
            self.request_id = p.claim.request_id
            self.clip_note = p.note
            self.blend_out = p.blend_out
            self._handle(Event.CLIP_ACCEPTED, f"request {p.claim.request_id!r} candidate "
                         f"{p.claim.candidate_index} ({p.claim.retargeter})")
            self.t_frame = now
            self._execution("EXECUTING", f"executing candidate {p.claim.candidate_index} "
                            f"({p.claim.retargeter}), "
                            f"{player.timeline.reference.duration:.1f} s with blends")
        elif kind == "cancel":
            player = self._ready("cancel", now)
            if player is not None:
                self._use(player)
        elif kind == "finished":
            player = self._ready("finished", now)
            if player is not None:
                self._clip_finished(player)

    def _policy_tick(self, now: float) -> None:
        if self.policy.uses_base_state and (
                self.t_base is None or now - self.t_base > self.config.base_state_timeout):
            age = "none" if self.t_base is None else f"{(now - self.t_base) * 1e3:.0f} ms old"
            self._handle(Event.LOWSTATE_STALE, f"sim base state is stale ({age})")
            return
        self._swap_at_policy_tick(now)
        if not self.sm.powered:  # the hand-over failed and latched damping
            return
        try:
            tick = self.player.tick(robot_state(self.lowstate, self.base, self.standing_height))
        except Exception as exc:  # a policy bug must damp the robot, never crash the loop
            self._handle(Event.POLICY_FAILED, f"policy {self.policy.name!r} raised "
                         f"{exc.__class__.__name__}: {exc}")
            return
        c = tick.command
        self.policy_command = MotorCommands(mode=np.ones(g1_spec.NUM_JOINTS, dtype=np.uint8),
                                            q=c.q_target, dq=c.dq_target, tau=c.tau_ff, kp=c.kp,
                                            kd=c.kd)
        self.t_policy = now
        self._schedule_next_policy_tick(now)
        if tick.frame >= 0:
            self.t_frame = now
        if tick.finished and self.pending is None and self.sm.state == State.STREAMING:
            # The last frame (the stance) repeats until the standing policy is prepared.
            xy, yaw = self._pose()
            self._submit("finished", lambda player: player.stand(xy, yaw), now)

    def _clip_finished(self, standing: ClipPlayer) -> None:
        cancelled = self.player.cancelled
        rid = self.request_id
        t = self._handle(Event.CLIP_FINISHED, f"request {rid!r} "
                         f"{'cancelled and blended back' if cancelled else 'done'}; standing")
        if not t.accepted:
            return
        if cancelled:
            self._execution("CANCELLED", "cancelled: blended back to the stance, standing")
        else:
            self._execution("DONE", "clip executed; standing at the default stance"
                            + _lag_note(self.player))
        self._end_clip()
        self._use(standing)


def _lag_note(player: ClipPlayer) -> str:
    """What a DONE message says about a policy clock that lagged the timeline ("" if none)."""
    if player.lag <= 0:
        return ""
    cut = (f", cut at the {MAX_CLOCK_LAG_SECONDS:.0f} s bound before its clock reached the end"
           if player.lag_bound_hit else "")
    return (f" (the policy's reference clock ran {player.reference_lag:.2f} s behind the "
            f"timeline; played on past its end{cut})")
