"""The G1 bridge without ROS (bridge_core, clip_player) driving the simulated G1 in-process:
the verifier's tracking reproduced, the safety reactions, and every kind of bad input."""

import dataclasses
import sys
from concurrent.futures import Future
from pathlib import Path

import numpy as np
import pytest

from s3 import criteria, g1_spec
from s3.lowlevel import BaseState, LowLevelState, MotorCommands
from s3.outcome import Outcome
from s3.policies.base import Policy, PolicyCommand
from s3.policies.registry import make_policy
from s3.robot_reference import RobotReference, joint_velocities, reference_hash
from s3.safety.inputs import ClipClaim, SelectionChoice
from s3.safety.state_machine import State
from s3.safety.watchdog import WatchdogConfig
from s3.stance_blend import MAX_CLOCK_LAG_SECONDS

from s3_bridge_g1.bridge_core import (BridgeConfig, BridgeCore, clock_refusal, default_clock,
                                      policy_refusal, prepare_inline)
from s3_bridge_g1.clip_player import ClipPlayer, robot_state
from s3_bridge_g1.sim_g1 import SimulatedG1

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "helpers"))
from pausing_policy import PausingPolicy  # noqa: E402

J = {n: i for i, n in enumerate(g1_spec.JOINT_NAMES)}


@pytest.fixture(scope="module")
def g1():
    from s3.g1_model import load_g1
    return load_g1()


def wave(g1, seconds=3.0) -> RobotReference:
    """The right arm raised and waved at 1 Hz, the rest at the stance (50 Hz)."""
    t = np.arange(int(seconds * 50)) / 50.0
    up = np.clip(t / 1.0, 0, 1) * np.clip((seconds - t) / 1.0, 0, 1)
    up = 0.5 - 0.5 * np.cos(np.pi * up)
    q = np.tile(g1_spec.DEFAULT_STANCE, (t.size, 1))
    q[:, J["right_shoulder_pitch_joint"]] -= 1.2 * up
    q[:, J["right_shoulder_roll_joint"]] -= 1.0 * up
    q[:, J["right_elbow_joint"]] += -0.3 * up + 0.45 * up * np.sin(2 * np.pi * t)
    n = t.size
    return RobotReference(joint_pos=q, joint_vel=joint_velocities(q, 50.0),
                          base_pos=np.tile([0.0, 0.0, g1.nominal_pelvis_height], (n, 1)),
                          base_quat=np.tile([1.0, 0, 0, 0], (n, 1)), retargeter="direction")


def base_of(data) -> BaseState:
    return BaseState(data.qpos[0:3].copy(), data.qpos[3:7].copy(), data.qvel[0:3].copy(),
                     data.qvel[3:6].copy(), float(data.time))


def verified(ref, request_id="r1", policy="wbc", index=0):
    h = reference_hash(ref)
    o = Outcome(request_id=request_id, candidate_index=index, retargeter=ref.retargeter,
                gate=criteria.PASS, upright=True, above_export_floor=True, policy=policy,
                reference_hash=h)
    choice = SelectionChoice(request_id, True, index, ref.retargeter, h, "paper", o)
    claim = ClipClaim(request_id, index, ref.retargeter, policy, True, h, criteria.PASS)
    return claim, h, choice


class ManualPreparer:
    """Holds preparation jobs until ``release`` runs them (a worker thread that is slow)."""

    def __init__(self):
        self.jobs: list[tuple[object, Future]] = []

    def __call__(self, job) -> Future:
        future = Future()
        self.jobs.append((job, future))
        return future

    def release(self) -> int:
        jobs, self.jobs = self.jobs, []
        for job, future in jobs:
            try:
                future.set_result(job())
            except Exception as exc:
                future.set_exception(exc)
        return len(jobs)


class Rig:
    """A BridgeCore commanding a SimulatedG1 on a virtual 1 ms wall clock: a command every 2 ms,
    and every ``lowstate_every`` ms one 5 ms physics step (the verifier's 200 Hz) and its
    LowState: 5 keeps the robot's time with the wall, 7 makes it run at 5/7 of real time (a
    loaded sim falling behind). LowState.tick is the sim's plus ``tick_offset`` ms, as a uint32.
    Policy resets are prepared inline (or by ``prepare``) on the second policy instance."""

    def __init__(self, g1, policy="wbc", band=True, policies=None, prepare=prepare_inline,
                 lowstate_every=5, tick_offset=0, **config):
        self.g1 = g1
        self.lowstate_every = lowstate_every
        self.tick_offset = tick_offset
        self.sim = SimulatedG1(g1, band=band)
        cfg = BridgeConfig(**config)
        live, spare = policies or (make_policy(policy, g1=g1), make_policy(policy, g1=g1))
        self.core = BridgeCore(live, g1, cfg, spare_policy=spare,
                               prepare=prepare)
        self.now = 0.0
        self.ms = 0
        self.feed = True
        self.notices = []
        self.commands: list[MotorCommands] = []
        self.heights = []

    def run(self, seconds: float, until=None) -> None:
        for _ in range(int(round(seconds * 1000))):
            self.ms += 1
            self.now = self.ms / 1000.0
            if self.ms % self.lowstate_every == 0:
                self.sim.step(1)
                self.heights.append(float(self.sim.data.qpos[2]))
                if self.feed:
                    self.core.on_lowstate(self.lowstate(), self.now)
                    self.core.on_base_state(base_of(self.sim.data), self.now)
            if self.ms % 2 == 0:
                cmd = self.core.command_tick(self.now)
                assert self.sim.command(cmd) is None  # the sim's own checks accept every command
                self.commands.append(cmd)
            self.notices += self.core.notices
            self.core.notices.clear()
            if until is not None and until():
                return

    def lowstate(self) -> LowLevelState:
        s = self.sim.state()
        return dataclasses.replace(s, tick=(s.tick + self.tick_offset) & 0xFFFFFFFF)

    def policy_ticks(self, seconds: float) -> list[int]:
        """Run ``seconds``; the LowState.tick read at each policy tick meanwhile."""
        ticks, last = [], [self.core.t_policy]

        def log():
            if self.core.t_policy != last[0]:
                last[0] = self.core.t_policy
                ticks.append(self.core.lowstate.tick)
        self.run(seconds, until=log)
        return ticks

    def release_band(self) -> None:
        setter = getattr(self.sim, "set_band", None)
        if setter is not None:
            setter(False)
        else:
            self.sim.band.enabled = False

    def arm(self) -> None:
        self.run(0.05)
        ok, why = self.core.arm(self.now)
        assert ok, why
        # (the blend takes 2 s of the robot's time with the robot clock)
        self.run(3.0 * self.lowstate_every / 5, until=lambda: self.core.state == State.ARMED)
        assert self.core.state == State.ARMED
        self.release_band()
        self.run(0.5)
        assert self.core.state == State.ARMED

    def executions(self):
        self.notices += self.core.notices
        self.core.notices.clear()
        return [(n.request_id, n.status, n.message) for n in self.notices if n.kind == "execution"]

    def offer(self, ref, claim, h, choice, blend_in=3.0, blend_out=2.0):
        return self.core.offer_clip(claim, ref, h, choice, blend_in, blend_out, self.now)

    def start(self, ref, claim, h, choice, **blends) -> None:
        """Offer a clip and run until it streams (it starts at the policy tick after its
        preparation)."""
        assert self.offer(ref, claim, h, choice, **blends).problem == ""
        self.run(0.05, until=lambda: self.core.state == State.STREAMING)
        assert self.core.state == State.STREAMING, self.notices[-3:]


def test_player_reproduces_the_verifier_rollout(g1):
    from s3.rollout import rollout_batch
    ref = wave(g1)
    expected = rollout_batch(g1, make_policy("wbc", g1=g1), [ref])[0]
    sim = SimulatedG1(g1, band=False)
    g1.reset_to_stance(sim.data, pelvis_xy=(0.0, 0.0), yaw=0.0)
    player = ClipPlayer(make_policy("wbc", g1=g1), g1)
    timeline = player.start(ref, (0.0, 0.0), 0.0, 3.0, 2.0)
    q, pos, quat = [], [], []
    while True:
        d = sim.data
        q.append(g1.joint_positions(d))
        pos.append(d.qpos[0:3].copy())
        quat.append(d.qpos[3:7].copy())
        tick = player.tick(robot_state(sim.state(), base_of(d), g1.nominal_pelvis_height))
        c = tick.command
        assert sim.command(MotorCommands(mode=np.ones(29, dtype=np.uint8), q=c.q_target,
                                         dq=c.dq_target, tau=c.tau_ff, kp=c.kp, kd=c.kd)) is None
        sim.step(4)
        if tick.finished:
            break
    r = timeline.reference
    assert r.num_frames == expected.timeline.reference.num_frames
    v = criteria.evaluate(sim_height=np.array(pos)[:, 2], sim_quat=np.array(quat),
                          sim_q=np.array(q), ref_height=r.base_pos[:, 2], ref_quat=r.base_quat,
                          ref_q=r.joint_pos, ref_qdot=r.joint_vel, phase=timeline.phase,
                          fps=r.fps)
    assert v.gate == expected.verdict.gate and v.upright
    assert abs(v.tracking_error - expected.verdict.tracking_error) < 1e-3
    assert np.abs(np.array(q) - expected.achieved_q).max() < 0.02


def test_arm_stream_and_end_standing_with_the_verifier_tracking(g1):
    from s3.rollout import rollout_batch
    ref = wave(g1)
    expected = rollout_batch(g1, make_policy("wbc", g1=g1), [ref])[0].verdict
    rig = Rig(g1)
    states = []
    rig.arm()
    claim, h, choice = verified(ref)
    rig.start(ref, claim, h, choice)
    timeline = rig.core.player.timeline
    q_log = []
    start = rig.ms
    rig.run(12.0, until=lambda: (q_log.append(rig.g1.joint_positions(rig.sim.data))
                                 if (rig.ms - start) % 20 == 0 else None) or
            rig.core.state != State.STREAMING)
    states.append(rig.core.state)
    assert rig.core.state == State.ARMED, rig.notices[-3:]
    assert [e[1] for e in rig.executions()] == ["EXECUTING", "DONE"]
    rig.run(1.0)
    assert rig.core.state == State.ARMED and min(rig.heights) > 0.6  # standing throughout
    # The same tracking as the verifier's rollout of the clip (frames on the 50 Hz timeline).
    r = timeline.reference
    qa = np.array(q_log)[: r.num_frames]
    clip = timeline.clip_frames()[: len(qa)]
    e = float(np.abs(qa[clip] - r.joint_pos[: len(qa)][clip]).mean())
    assert abs(e - expected.tracking_error) < 0.02, (e, expected.tracking_error)


def test_cancel_blends_back_and_reports_cancelled(g1):
    ref = wave(g1)
    rig = Rig(g1)
    rig.arm()
    claim, h, choice = verified(ref)
    rig.start(ref, claim, h, choice)
    rig.run(3.5)  # into the clip
    assert rig.core.player.phase == "clip"
    ok, why = rig.core.cancel("other")
    assert not ok and "not streaming" in why
    ok, why = rig.core.cancel("r1")
    assert ok, why
    assert "already blending back" in rig.core.cancel("r1")[1]
    rig.run(0.05, until=lambda: rig.core.player.cancelled)  # swapped in at a policy tick
    back = rig.core.player.timeline  # the current frame, then the blend to the stance
    assert rig.core.player.cancelled and back.phase[0] == 1 and np.all(back.phase[1:] == 2)
    assert np.allclose(back.reference.joint_pos[-1], g1_spec.DEFAULT_STANCE)
    assert rig.core.player.timeline.reference.duration == pytest.approx(2.0 + 2 / 50, abs=0.03)
    rig.run(2.5, until=lambda: rig.core.state == State.ARMED)
    assert rig.core.state == State.ARMED
    assert [e[1] for e in rig.executions()] == ["EXECUTING", "CANCELLED"]
    assert not rig.core.cancel("r1")[0]


def test_estop_mid_clip_damps_at_the_next_command(g1):
    ref = wave(g1)
    rig = Rig(g1)
    rig.arm()
    rig.start(ref, *verified(ref))
    rig.run(1.0)
    t = rig.core.estop("test")
    assert t.accepted and rig.core.state == State.DAMPING and rig.core.sm.latched
    cmd = rig.core.command_tick(rig.now + 0.002)
    assert np.all(cmd.kp == 0) and np.all(cmd.kd > 0)
    assert rig.executions()[-1][1] == "FAILED" and "estop" in rig.executions()[-1][2]
    assert not rig.core.arm(rig.now)[0]  # latched: arm refused until disarm
    assert rig.core.disarm()[0] and rig.core.state == State.DISARMED
    z = rig.core.command_tick(rig.now + 0.004)
    assert np.all(z.kp == 0) and np.all(z.kd == 0)


def test_stale_lowstate_latches_damping(g1):
    rig = Rig(g1, policy="pd")
    rig.arm()
    rig.feed = False  # the robot goes silent
    rig.run(0.03)
    assert rig.core.state == State.DAMPING
    assert "lowstate_stale" in rig.core.sm.reason
    assert np.all(rig.commands[-1].kp == 0)


def test_repeated_tick_is_refused_then_the_watchdog_latches(g1):
    rig = Rig(g1, policy="pd")
    rig.arm()
    s = dataclasses.replace(rig.sim.state(), tick=rig.sim.state().tick + 1)
    now = rig.now
    assert rig.core.on_lowstate(s, now + 0.001) == ""
    assert "repeats" in rig.core.on_lowstate(s, now + 0.002)
    assert rig.core.state == State.ARMED  # one repeat alone does not latch...
    for k in range(15):
        rig.core.on_lowstate(s, now + 0.003 + 0.002 * k)
        rig.core.command_tick(now + 0.003 + 0.002 * k)
    assert rig.core.state == State.DAMPING  # ...but it never refreshed the watchdog
    assert "LowState is" in rig.core.sm.reason


@pytest.mark.parametrize("bad", ["nan_q", "nan_quat", "zero_quat", "tick_back", "short_q"])
def test_bad_lowstate_latches_damping_and_keeps_serving(g1, bad):
    rig = Rig(g1, policy="pd")
    rig.arm()
    s = rig.sim.state()
    s = dataclasses.replace(s, tick=s.tick + 1)
    if bad == "nan_q":
        s.q[3] = np.nan
    elif bad == "nan_quat":
        s.quaternion[1] = np.nan
    elif bad == "zero_quat":
        s.quaternion[:] = 0.0
    elif bad == "tick_back":
        s.tick -= 1000
    else:
        s.q = s.q[:28]
    assert rig.core.on_lowstate(s, rig.now) != ""
    assert rig.core.state == State.DAMPING and "bad_lowstate" in rig.core.sm.reason
    rig.run(0.1)  # keeps serving damping commands on good states
    assert np.all(rig.commands[-1].kp == 0) and rig.core.lowstates_refused == 1
    assert rig.core.disarm()[0] and rig.core.arm(rig.now)[0]


def test_bad_crc_reported_by_the_node_latches_damping(g1):
    rig = Rig(g1, policy="pd")
    rig.arm()
    rig.core.bad_lowstate("LowState CRC 0x00000001 != 0x12345678")
    assert rig.core.state == State.DAMPING and "CRC" in rig.core.sm.reason


def test_fall_latches_damping(g1):
    rig = Rig(g1, policy="pd")
    rig.arm()
    s = rig.sim.state()
    s = dataclasses.replace(s, tick=s.tick + 1, quaternion=np.array([np.cos(0.6), np.sin(0.6), 0, 0]))
    rig.core.on_lowstate(s, rig.now)
    assert rig.core.state == State.DAMPING and "fell" in rig.core.sm.reason


def _bad_clips(g1):
    ref = wave(g1)
    out = {}
    out["unknown"] = (ref, *verified(ref)[:2], None, "no selection seen")
    claim, h, choice = verified(ref)
    out["forged"] = (ref, dataclasses.replace(claim, reference_hash="f" * 64), "f" * 64, choice,
                     "not the verified reference")
    tampered = dataclasses.replace(ref, joint_pos=ref.joint_pos + 0.01)
    out["tampered"] = (tampered, claim, reference_hash(tampered), choice, "forged or corrupted")
    limits = dataclasses.replace(ref, joint_pos=ref.joint_pos.copy())
    limits.joint_pos[10, J["left_knee_joint"]] = 3.5
    c, hh, ch = verified(limits)
    out["out_of_limits"] = (limits, c, hh, ch, "left_knee_joint is 3.500 rad")
    nan = dataclasses.replace(ref, base_quat=ref.base_quat.copy())
    nan.base_quat[4, 0] = np.nan
    c, hh, ch = verified(nan)
    out["nan"] = (nan, c, hh, ch, "base_quat contains NaN")
    shape = dataclasses.replace(ref, joint_vel=ref.joint_vel[:-1])
    out["shape"] = (shape, *verified(ref), "joint_vel has shape")
    c, hh, ch = verified(ref, policy="sonic")
    out["mismatch"] = (ref, c, hh, ch, "verified with policy 'sonic'")
    c, hh, ch = verified(ref)
    ch.outcome.gate = criteria.REJECT
    out["reject"] = (ref, c, hh, ch, "REJECT")
    return out


@pytest.mark.parametrize("kind", ["unknown", "forged", "tampered", "out_of_limits", "nan",
                                  "shape", "mismatch", "reject"])
def test_bad_clip_refused_reported_and_serving_goes_on(g1, kind):
    rig = Rig(g1, policy="wbc")
    rig.arm()
    clip, claim, h, choice, why = _bad_clips(g1)[kind]
    admission = rig.offer(clip, claim, h, choice)
    assert why in admission.problem
    assert rig.core.state == State.ARMED and rig.core.clips_refused == 1
    failed = rig.executions()[-1]
    assert failed[:2] == ("r1", "FAILED") and why in failed[2]
    good = wave(g1)
    rig.start(good, *verified(good, request_id="r2"))


def test_malformed_message_refused(g1):
    rig = Rig(g1, policy="pd")
    rig.arm()
    ref = wave(g1)
    claim, h, choice = verified(ref, policy="pd")
    a = rig.core.offer_clip(claim, None, "", choice, 3.0, 2.0, rig.now,
                            malformed="joint_positions has 10 values, expected 4350")
    assert "malformed clip: joint_positions has 10 values" in a.problem


def test_second_clip_while_streaming_refused(g1):
    rig = Rig(g1, policy="pd")
    rig.arm()
    ref = wave(g1)
    rig.start(ref, *verified(ref, policy="pd"))
    second = rig.offer(ref, *verified(ref, request_id="r2", policy="pd"))
    assert "already streaming (request 'r1')" in second.problem
    assert rig.core.state == State.STREAMING and rig.core.request_id == "r1"
    rig.run(0.001)
    assert ("r2", "FAILED") in [(r, s) for r, s, _ in rig.executions()]
    assert ("r1", "FAILED") not in [(r, s) for r, s, _ in rig.executions()]


def test_clip_refused_unless_armed(g1):
    rig = Rig(g1, policy="pd")
    rig.run(0.05)
    ref = wave(g1)
    assert "DISARMED, not ARMED" in rig.offer(ref, *verified(ref, policy="pd")).problem


def test_policy_mismatch_allowed_in_sim_is_said_on_every_line(g1):
    rig = Rig(g1, policy="pd", allow_policy_mismatch=True)
    rig.arm()
    ref = wave(g1)
    rig.start(ref, *verified(ref, policy="wbc"))
    rig.run(0.1)
    lines = [n.message for n in rig.notices if n.kind in ("execution", "state")][-2:]
    assert all("POLICY MISMATCH" in line for line in lines)


def test_arm_needs_fresh_lowstate_and_base_state(g1):
    rig = Rig(g1, policy="wbc")
    ok, why = rig.core.arm(0.0)
    assert not ok and "no fresh LowState" in why
    rig.core.on_lowstate(rig.sim.state(), 0.0)
    ok, why = rig.core.arm(0.001)
    assert not ok and "/s3/sim/base_state" in why
    rig.core.on_base_state(base_of(rig.sim.data), 0.001)
    assert rig.core.arm(0.002)[0] and rig.core.state == State.ARMING


class _Raising(Policy):
    name = "raising"

    def __init__(self):
        self.calls = 0

    def reset(self, references):
        pass

    def act(self, state, frame):
        self.calls += 1
        if self.calls > 3:
            raise RuntimeError("model exploded")
        return PolicyCommand(*(np.zeros((1, 29)),) * 5)


class _NaN(_Raising):
    def act(self, state, frame):
        return PolicyCommand(np.full((1, 29), np.nan), *(np.zeros((1, 29)),) * 4)


def _arm_with(g1, policy_class) -> Rig:
    rig = Rig(g1, policies=(policy_class(), policy_class()))
    rig.run(0.05)
    assert rig.core.arm(rig.now)[0]
    rig.run(3.0)
    return rig


def test_policy_error_latches_damping(g1):
    rig = _arm_with(g1, _Raising)
    assert rig.core.state == State.DAMPING and "model exploded" in rig.core.sm.reason
    assert np.all(rig.commands[-1].kp == 0)


def test_non_finite_policy_command_latches_damping(g1):
    rig = _arm_with(g1, _NaN)
    assert rig.core.state == State.DAMPING and "not finite" in rig.core.sm.reason
    assert all(np.isfinite(c.q).all() for c in rig.commands)


def test_policy_needing_the_base_is_refused_on_a_real_robot(g1):
    assert "does not measure" in policy_refusal(make_policy("wbc", g1=g1), "real")
    assert policy_refusal(make_policy("pd"), "real") == ""
    assert "expected one of" in policy_refusal(None, "moon")
    with pytest.raises(ValueError, match="real G1 does not measure"):
        BridgeCore(make_policy("wbc", g1=g1), g1, BridgeConfig(robot="real"),
                   spare_policy=make_policy("wbc", g1=g1))
    pd = make_policy("pd")
    with pytest.raises(ValueError, match="second instance"):
        BridgeCore(pd, g1, spare_policy=pd)


def test_commands_obey_limits_all_along(g1):
    rig = Rig(g1, policy="wbc")
    rig.arm()
    ref = wave(g1)
    rig.start(ref, *verified(ref))
    rig.run(2.0)
    q = np.array([c.q for c in rig.commands])
    assert np.all(q >= g1_spec.JOINT_LOWER) and np.all(q <= g1_spec.JOINT_UPPER)
    steps = np.abs(np.diff(q, axis=0))
    assert np.all(steps <= g1_spec.VELOCITY_LIMIT * 0.002 + 1e-9)


# ---------------------------------------------------------------- preparation off the loop
class _Counting(Policy):
    """A pd-like policy that counts its calls and whose reset can be made to fail."""

    name = "counting"

    def __init__(self, fail_reset_on=None):
        self.acts = 0
        self.references = None
        self.fail_reset_on = fail_reset_on  # reset raises for references this long

    def reset(self, references):
        if self.fail_reset_on is not None and references[0].num_frames >= self.fail_reset_on:
            raise RuntimeError("reference kinematics failed")
        self.references = references

    def act(self, state, frame):
        self.acts += 1
        k = int(min(frame[0], self.references[0].num_frames - 1))
        q = self.references[0].joint_pos[k][None]
        return PolicyCommand(q, np.zeros((1, 29)), g1_spec.KP[None], g1_spec.KD[None],
                             np.zeros((1, 29)))


def _armed_manual(g1, **kw):
    """An armed rig whose preparations wait for ``rig.prep.release()``."""
    prep = ManualPreparer()
    rig = Rig(g1, policies=(_Counting(**kw), _Counting(**kw)), prepare=prep)
    rig.prep = prep
    rig.run(0.05)
    assert rig.core.arm(rig.now)[0]
    rig.run(2.1)
    assert rig.core.state == State.ARMING and len(prep.jobs) == 1  # the standing reset waits
    n = len(rig.commands)
    rig.run(0.5)  # the stance PD goes on meanwhile, every 2 ms
    assert rig.core.state == State.ARMING and len(rig.commands) == n + 250
    assert prep.release() == 1
    rig.run(0.004)
    assert rig.core.state == State.ARMED
    rig.run(0.2)
    return rig


def test_clip_is_prepared_off_the_loop_and_swapped_in_at_a_policy_tick(g1):
    rig = _armed_manual(g1)
    live, spare = rig.core.player.policy, rig.core.spare
    ref = wave(g1)
    assert rig.offer(ref, *verified(ref, policy="counting")).problem == ""
    acts, n = live.acts, len(rig.commands)
    rig.run(0.3)  # preparing: the standing policy goes on commanding at 50 Hz
    assert rig.core.state == State.ARMED and not rig.executions()
    assert len(rig.commands) == n + 150 and live.acts - acts == 15
    second = rig.offer(ref, *verified(ref, request_id="r2", policy="counting"))
    assert "already starting (request 'r1')" in second.problem
    assert ("r1", "FAILED") not in [e[:2] for e in rig.executions()]
    rig.prep.release()
    rig.run(0.03, until=lambda: rig.core.state == State.STREAMING)
    assert rig.core.state == State.STREAMING and rig.core.request_id == "r1"
    assert rig.core.player.policy is spare and rig.core.spare is live  # swapped whole
    assert rig.core.player.frame == 1  # its first tick tracked frame 0 at once
    assert [e[:2] for e in rig.executions() if e[0] == "r1"] == [("r1", "EXECUTING")]
    rig.run(3.0 + ref.duration + 2.0 + 0.1)  # the last frame repeats until standing is ready
    assert rig.core.state == State.STREAMING and rig.core.pending.kind == "finished"
    rig.prep.release()
    rig.run(0.03, until=lambda: rig.core.state == State.ARMED)
    assert rig.core.state == State.ARMED and rig.core.player.timeline is None
    assert [e[1] for e in rig.executions() if e[0] == "r1"] == ["EXECUTING", "DONE"]


def test_cancel_holds_the_frame_until_the_blend_back_is_ready(g1):
    rig = _armed_manual(g1)
    ref = wave(g1)
    assert rig.offer(ref, *verified(ref, policy="counting")).problem == ""
    rig.prep.release()
    rig.run(3.5)  # into the clip
    assert rig.core.state == State.STREAMING and rig.core.player.phase == "clip"
    playing = rig.core.player.timeline
    assert rig.core.cancel("r1")[0]
    k = rig.core.player.frame
    rig.run(0.3)  # longer than the stream watchdog: the held frame keeps the clock alive
    assert rig.core.state == State.STREAMING and rig.core.player.frame == k
    rig.prep.release()
    rig.run(0.03, until=lambda: rig.core.player.cancelled)
    back = rig.core.player.timeline
    assert np.allclose(back.reference.joint_pos[0], playing.reference.joint_pos[k])
    rig.run(2.2)
    rig.prep.release()
    rig.run(0.05, until=lambda: rig.core.state == State.ARMED)
    assert [e[1] for e in rig.executions() if e[0] == "r1"] == ["EXECUTING", "CANCELLED"]


def test_cancel_before_the_clip_started(g1):
    rig = _armed_manual(g1)
    ref = wave(g1)
    rig.offer(ref, *verified(ref, policy="counting"))
    ok, why = rig.core.cancel("r1")
    assert ok and "before it started" in why
    rig.prep.release()
    rig.run(0.1)
    assert rig.core.state == State.ARMED and rig.core.request_id == ""
    assert [e[1] for e in rig.executions() if e[0] == "r1"] == ["CANCELLED"]


def test_estop_while_a_clip_is_prepared_fails_it_and_ignores_the_result(g1):
    rig = _armed_manual(g1)
    ref = wave(g1)
    rig.offer(ref, *verified(ref, policy="counting"))
    rig.core.estop("test")
    assert rig.core.pending is None
    failed = [e for e in rig.executions() if e[0] == "r1"]
    assert failed[-1][1] == "FAILED" and "before it started" in failed[-1][2]
    rig.prep.release()
    rig.run(0.1)
    assert rig.core.state == State.DAMPING and rig.core.request_id == ""


def test_clip_preparation_failure_or_timeout_refuses_the_clip_standing_on(g1):
    rig = _armed_manual(g1, fail_reset_on=100)  # the standing reference (60 frames) resets
    ref = wave(g1)
    rig.offer(ref, *verified(ref, policy="counting"))
    rig.prep.release()
    rig.run(0.05)
    failed = [e for e in rig.executions() if e[0] == "r1"]
    assert failed == [("r1", "FAILED", failed[0][2])] and "reference kinematics" in failed[0][2]
    assert rig.core.state == State.ARMED and rig.core.clips_refused == 1
    rig.offer(ref, *verified(ref, request_id="r2", policy="counting"))
    rig.run(2.1)  # never released
    failed = [e for e in rig.executions() if e[0] == "r2"]
    assert failed and failed[-1][1] == "FAILED" and "took over 2 s" in failed[-1][2]
    assert rig.core.state == State.ARMED and rig.core.clips_refused == 2


def test_standing_policy_that_cannot_be_prepared_latches_damping(g1):
    prep = ManualPreparer()
    rig = Rig(g1, policies=(_Counting(fail_reset_on=1), _Counting(fail_reset_on=1)),
              prepare=prep)
    rig.run(0.05)
    assert rig.core.arm(rig.now)[0]
    rig.run(2.1)
    prep.release()
    rig.run(0.01)
    assert rig.core.state == State.DAMPING and "reference kinematics" in rig.core.sm.reason


# ---------------------------------------------------------------- whose clock paces the policy
def _execute_logging_policy_ticks(rig, ref):
    """Arm, stream ``ref`` to its last frame; per policy tick of the clip: (LowState.tick ms,
    timeline frame tracked, joints, pelvis position, pelvis quaternion) of the state the policy
    read (the sim steps only with a LowState, so it is the sim's state at that tick)."""
    rig.arm()
    claim, h, choice = verified(ref)
    ticks, frames, q, pos, quat = [], [], [], [], []
    last = [rig.core.t_policy]

    def log():
        core = rig.core
        if core.t_policy != last[0]:
            last[0] = core.t_policy
            if core.player.timeline is not None and not core.player.cancelled:
                d = rig.sim.data
                ticks.append(core.lowstate.tick)
                frames.append(core.player.frame - 1)
                q.append(rig.g1.joint_positions(d))
                pos.append(d.qpos[0:3].copy())
                quat.append(d.qpos[3:7].copy())
                return core.player.frame >= core.player.timeline.reference.num_frames
        return False

    assert rig.offer(ref, claim, h, choice).problem == ""
    rig.run(20.0, until=log)
    timeline = rig.core.player.timeline
    assert rig.core.state == State.STREAMING, rig.notices[-3:]
    return timeline, np.array(ticks), np.array(frames), np.array(q), np.array(pos), np.array(quat)


def test_robot_clock_paces_the_clip_by_the_robots_time_as_the_verifier(g1):
    from s3.rollout import rollout_batch
    ref = wave(g1)
    expected = rollout_batch(g1, make_policy("wbc", g1=g1), [ref])[0]
    rig = Rig(g1, clock="robot", lowstate_every=7)  # the robot's clock: 5 ms per 7 ms of wall
    assert rig.core.clock == "robot"
    timeline, ticks, frames, q, pos, quat = _execute_logging_policy_ticks(rig, ref)
    r = timeline.reference
    # One policy tick per 20 ms of robot time, one timeline frame each, none skipped.
    assert np.array_equal(frames, np.arange(r.num_frames))
    assert np.all(np.diff(ticks) == 20), np.unique(np.diff(ticks))
    # ... 28 ms of wall time apart: the watchdogs (wall) did not count the robot's slowness.
    assert rig.core.state == State.STREAMING
    # The robot executed the verifier's rollout.
    v = criteria.evaluate(sim_height=pos[:, 2], sim_quat=quat, sim_q=q,
                          ref_height=r.base_pos[:, 2], ref_quat=r.base_quat, ref_q=r.joint_pos,
                          ref_qdot=r.joint_vel, phase=timeline.phase, fps=r.fps)
    assert v.gate == expected.verdict.gate and v.upright
    assert abs(v.tracking_error - expected.verdict.tracking_error) < 1e-3
    assert len(q) == len(expected.achieved_q)
    dev = np.abs(q - expected.achieved_q).max(axis=1)  # rad, per frame
    # The robot starts from standing under the policy, not from the exact stance at rest the
    # verifier resets to (up to 0.03 rad in the first frames); 1 s into the blend-in the
    # trajectories are the same.
    assert dev.max() < 0.03 and dev[50:].max() < 0.005, (dev.max(), dev[50:].max())


def test_wall_clock_paces_the_clip_by_the_wall_as_before(g1):
    from s3.rollout import rollout_batch
    ref = wave(g1)
    expected = rollout_batch(g1, make_policy("wbc", g1=g1), [ref])[0]
    rig = Rig(g1, clock="wall", lowstate_every=7)
    assert rig.core.clock == "wall"
    timeline, ticks, frames, q, pos, quat = _execute_logging_policy_ticks(rig, ref)
    r = timeline.reference
    assert np.array_equal(frames, np.arange(r.num_frames))
    # One tick per 20 ms of wall time: 14.3 ms of robot time on average.
    step = np.diff(ticks)
    assert set(np.unique(step)) <= {10, 15, 20} and abs(step.mean() - 20 * 5 / 7) < 0.5
    # ...so the clip ran 1.4x too fast for the robot: not what the verifier simulated.
    v = criteria.evaluate(sim_height=pos[:, 2], sim_quat=quat, sim_q=q,
                          ref_height=r.base_pos[:, 2], ref_quat=r.base_quat, ref_q=r.joint_pos,
                          ref_qdot=r.joint_vel, phase=timeline.phase, fps=r.fps)
    assert v.tracking_error > 1.5 * expected.verdict.tracking_error
    assert np.abs(q - expected.achieved_q).max() > 0.05


def test_robot_clock_default_per_robot_and_bad_clock_refused(g1):
    assert default_clock("sim") == "robot" and default_clock("real") == "wall"
    pd = make_policy("pd")
    assert BridgeCore(pd, g1, spare_policy=make_policy("pd")).clock == "robot"
    assert BridgeCore(pd, g1, BridgeConfig(robot="real"),
                      spare_policy=make_policy("pd")).clock == "wall"
    assert "expected one of wall, robot" in clock_refusal("sim-time")
    with pytest.raises(ValueError, match="parameter clock is 'sim-time'"):
        BridgeCore(pd, g1, BridgeConfig(clock="sim-time"), spare_policy=make_policy("pd"))


def test_robot_clock_a_robot_at_a_third_of_real_time_is_not_a_missed_tick(g1):
    # 60 ms of wall time per policy tick, beyond the 40 ms policy watchdog: it waits on the
    # robot's clock, which is not the policy being late.
    rig = Rig(g1, clock="robot", lowstate_every=15)
    rig.arm()
    ref = wave(g1)
    rig.start(ref, *verified(ref))
    ticks = rig.policy_ticks(3.0)
    assert rig.core.state == State.STREAMING, rig.core.sm.reason
    assert len(ticks) == 50 and np.all(np.diff(ticks) == 20)
    rig.feed = False  # the robot goes silent: the wall-clock LowState watchdog latches
    rig.run(0.03)
    assert rig.core.state == State.DAMPING and "lowstate_stale" in rig.core.sm.reason


def test_robot_clock_a_due_tick_that_does_not_run_latches_damping(g1):
    rig = Rig(g1, policy="pd", clock="robot")
    rig.arm()
    now, s = rig.now, rig.lowstate()
    for k in range(1, 26):  # 50 ms of robot and wall time, no command tick (loop starved)
        rig.core.on_lowstate(dataclasses.replace(s, tick=s.tick + 2 * k), now + 0.002 * k)
    rig.core.command_tick(now + 0.05)
    assert rig.core.state == State.DAMPING and "policy_missed_tick" in rig.core.sm.reason


def test_robot_clock_across_the_uint32_tick_wrap_around(g1):
    rig = Rig(g1, clock="robot", tick_offset=(1 << 32) - 2000)
    rig.arm()  # the tick wraps to 0 while arming
    assert rig.core.lowstate.tick < 1000
    ticks = rig.policy_ticks(1.0)
    assert rig.core.state == State.ARMED and len(ticks) == 50
    assert np.all(np.diff(ticks) == 20)


def _play_to_the_end(g1, policy, ref):
    """Ticks a player on ``ref`` (blends 3 s and 2 s) until it says finished; the ticks."""
    sim = SimulatedG1(g1, band=True)
    state = robot_state(sim.state(), base_of(sim.data), g1.nominal_pelvis_height)
    player = ClipPlayer(policy, g1)
    player.start(ref, (0.0, 0.0), 0.0, 3.0, 2.0)
    ticks = []
    while not ticks or not ticks[-1].finished:
        ticks.append(player.tick(state))
        assert len(ticks) < 10_000
    return player, ticks


def test_player_runs_a_lagging_clock_to_the_end_as_the_rollout_did(g1):
    from s3.rollout import rollout_batch
    ref = wave(g1)
    judged_policy = PausingPolicy(40)
    judged = rollout_batch(g1, judged_policy, [ref], stop_after_fall=False)[0]
    policy = PausingPolicy(40)
    player, ticks = _play_to_the_end(g1, policy, ref)
    n = player.timeline.reference.num_frames
    # The frames the verifier gave the policy, past the timeline's end while its clock lagged.
    assert policy.given[0] == judged_policy.given[0] == list(range(n + 40))
    assert len(ticks) == judged.achieved_q.shape[0] == judged.timeline.reference.num_frames
    assert policy.tracked[0][-1] == n - 1
    assert player.reference_lag == judged.reference_lag == pytest.approx(0.8)
    assert not player.lag_bound_hit and player.phase == "blend_out"
    player.tick(robot_state(SimulatedG1(g1).state(), None, g1.nominal_pelvis_height))
    assert policy.given[0][-1] == n + 39  # finished: the last frame repeats


def test_player_stops_a_clock_that_never_catches_up_at_the_bound(g1):
    policy = PausingPolicy(10 ** 6)
    player, ticks = _play_to_the_end(g1, policy, wave(g1))
    n = player.timeline.reference.num_frames
    assert len(ticks) == n + int(round(MAX_CLOCK_LAG_SECONDS * 50)) and player.lag_bound_hit


def test_bridge_streams_until_a_lagging_clock_finished_and_says_so(g1):
    rig = Rig(g1, policies=(PausingPolicy(40), PausingPolicy(40)))   # band on: the clock is tested
    rig.run(0.05)
    assert rig.core.arm(rig.now)[0]
    rig.run(3.0)
    assert rig.core.state == State.ARMED
    ref = wave(g1)
    rig.start(ref, *verified(ref, policy="pausing"))
    live = rig.core.player.policy
    n = rig.core.player.timeline.reference.num_frames
    rig.run((n + 20) / 50.0)
    assert rig.core.state == State.STREAMING  # the nominal end passed; the clock is behind
    rig.run(2.0, until=lambda: rig.core.state != State.STREAMING)
    assert rig.core.state == State.ARMED
    assert live.tracked[0][-1] == n - 1 and max(live.given[0]) == n + 39
    [done] = [e for e in rig.executions() if e[1] == "DONE"]
    assert "reference clock ran 0.80 s behind the timeline; played on past its end" in done[2]
