"""The G1 bridge's tick times on this machine: the 50 Hz policy tick (wbc, B = 1, against the
20 ms policy budget) and the 2 ms command tick (clamp + LowCmd build and CRC, against the 2 ms
command period), plus a LowState's conversion and CRC check and a clip's start (policy reset).

In-process, no DDS: a BridgeCore drives the simulated G1 (physics not timed) on a virtual
clock through arming, standing and a 5 s waving clip.

Then the LowCmd stream across a clip start in real time (wall clock, one loop thread sending a
command every 2 ms, the sim's 5 ms physics steps and a LowState after each): the worst
gap between consecutive LowCmds from 0.1 s before the clip arrives to 1.5 s after, with the
clip's decoding, hashing and policy reset done on the loop thread (before: what the bridge did
until it prepared clips off the executor) and on a preparation thread (now; with Python's
default 5 ms GIL switch interval and the node's 1 ms). Run: ./s3 bench bridge_tick
"""

from __future__ import annotations

import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from s3 import criteria, g1_spec
from s3.g1_model import load_g1
from s3.lowlevel import BaseState
from s3.outcome import Outcome
from s3.policies.registry import make_policy
from s3.robot_reference import RobotReference, joint_velocities, reference_hash
from s3.safety.inputs import ClipClaim, SelectionChoice
from s3_bridge_g1.bridge_core import BridgeConfig, BridgeCore, prepare_inline
from s3_bridge_g1.sim_g1 import SimulatedG1
from s3_ros.convert import (clip_stream_from_message, clip_stream_to_message, commands_to_lowcmd,
                            lowstate_expected_crc, lowstate_to_state, state_to_lowstate)


def wave(g1, seconds=5.0) -> RobotReference:
    t = np.arange(int(seconds * 50)) / 50.0
    up = 0.5 - 0.5 * np.cos(np.pi * np.clip(t, 0, 1) * np.clip(seconds - t, 0, 1))
    q = np.tile(g1_spec.DEFAULT_STANCE, (t.size, 1))
    j = g1_spec.JOINT_NAMES.index
    q[:, j("right_shoulder_pitch_joint")] -= 1.2 * up
    q[:, j("right_elbow_joint")] += 0.45 * up * np.sin(2 * np.pi * t)
    n = t.size
    return RobotReference(q, joint_velocities(q, 50.0),
                          np.tile([0.0, 0.0, g1.nominal_pelvis_height], (n, 1)),
                          np.tile([1.0, 0, 0, 0], (n, 1)), retargeter="bench")


def stats(name: str, seconds: list[float], budget_ms: float) -> None:
    ms = np.asarray(seconds) * 1e3
    print(f"{name:34s} n={ms.size:6d}  median {np.median(ms):7.3f} ms  p99 "
          f"{np.percentile(ms, 99):7.3f} ms  max {ms.max():7.3f} ms  (budget {budget_ms:g} ms)")


def main() -> None:
    g1 = load_g1()
    sim = SimulatedG1(g1, band=True)
    core = BridgeCore(make_policy("wbc", g1=g1), g1,
                      spare_policy=make_policy("wbc", g1=g1))
    policy_ticks, command_ticks, lowcmd_build, lowstate_in = [], [], [], []
    now, ms = 0.0, 0

    def run(seconds: float) -> None:
        nonlocal now, ms
        for _ in range(int(round(seconds * 1000))):
            ms += 1
            now = ms / 1000.0
            if ms % 5 == 0:
                sim.step(1)
                d = sim.data
                msg = state_to_lowstate(sim.state(), 5)
                t0 = time.perf_counter()
                ok = msg.crc == lowstate_expected_crc(msg)
                core.on_lowstate(lowstate_to_state(msg), now)
                lowstate_in.append(time.perf_counter() - t0)
                assert ok
                core.on_base_state(BaseState(d.qpos[0:3].copy(), d.qpos[3:7].copy(),
                                             d.qvel[0:3].copy(), d.qvel[3:6].copy(), d.time), now)
            if ms % 2 == 0:
                due = core.state.name in ("ARMED", "STREAMING") and now >= core.next_policy
                t0 = time.perf_counter()
                cmd = core.command_tick(now)
                t1 = time.perf_counter()
                commands_to_lowcmd(cmd, 5)
                t2 = time.perf_counter()
                (policy_ticks if due else command_ticks).append(t1 - t0)
                lowcmd_build.append(t2 - t1)
                sim.command(cmd)
            core.notices.clear()

    run(0.05)
    core.arm(now)
    run(2.2)
    sim.band.enabled = False
    run(1.0)
    ref = wave(g1)
    h = reference_hash(ref)
    o = Outcome(request_id="b", candidate_index=0, retargeter="bench", gate=criteria.PASS,
                upright=True, above_export_floor=True, policy="wbc", reference_hash=h)
    t0 = time.perf_counter()
    core.offer_clip(ClipClaim("b", 0, "bench", "wbc", True, h, 0), ref, h,
                    SelectionChoice("b", True, 0, "bench", h, "", o), 3.0, 2.0, now)
    start = time.perf_counter() - t0
    run(3.0 + ref.duration + 2.0 + 0.5)
    print(f"bridge ticks, policy wbc, {ref.duration:.0f} s clip + blends, final state "
          f"{core.state.name}, pelvis {sim.data.qpos[2]:.2f} m")
    stats("policy tick (50 Hz, wbc)", policy_ticks, 20.0)
    stats("command tick (500 Hz, no policy)", command_ticks, 2.0)
    stats("LowCmd build + CRC (per command)", lowcmd_build, 2.0)
    stats("LowState CRC check + convert", lowstate_in, 2.0)
    print(f"clip start (admission, hash, anchor, blends, policy reset): {start * 1e3:.1f} ms "
          "(inline here; the node prepares it off the executor)")
    print(f"LowCmd stream across a clip start, real time (20 ms LowState watchdog), "
          f"{REPEATS} runs each:")
    for label, mode, switch in (("no clip (the loop's own jitter)", "none", 0.005),
                                ("prepared on the loop thread (before)", "inline", 0.005),
                                ("prepared on a thread, GIL switch 5 ms", "thread", 0.005),
                                ("prepared on a thread, GIL switch 1 ms (node)", "thread", 0.001)):
        runs = [realtime_clip_start(g1, mode, switch) for _ in range(REPEATS)]
        worst = [max(g) * 1e3 for g, _ in runs]
        ms = np.concatenate([g for g, _ in runs]) * 1e3
        states = sorted({st for _, st in runs})
        print(f"  {label:46s} worst gap per run {' '.join(f'{w:5.1f}' for w in worst)} ms  "
              f"p99 {np.percentile(ms, 99):5.2f} ms  gaps > 4 ms: {int((ms > 4.0).sum()):3d}  "
              f"state after: {'; '.join(states)}")


REPEATS = 3


def realtime_clip_start(g1, mode: str, switch_interval: float) -> tuple[np.ndarray, str]:
    """(gaps s between consecutive LowCmds from 0.1 s before a clip arrives to 1.5 s after,
    the bridge's state at the end). The clip arrives as a ClipStream message, as in the node;
    ``mode`` "inline" decodes and prepares it on the loop thread, "thread" on a worker,
    "none" sends no clip."""
    threaded = mode == "thread"
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(switch_interval)
    worker = ThreadPoolExecutor(max_workers=1) if threaded else None
    sim = SimulatedG1(g1, band=True)
    core = BridgeCore(make_policy("wbc", g1=g1), g1,
                      BridgeConfig(arm_duration=0.5), spare_policy=make_policy("wbc", g1=g1),
                      prepare=worker.submit if threaded else prepare_inline)
    ref = wave(g1)
    outcome = Outcome(request_id="rt", candidate_index=0, retargeter="bench", gate=criteria.PASS,
                      upright=True, above_export_floor=True, policy="wbc")
    msg = clip_stream_to_message(ref, outcome, 3.0, 2.0)
    h = reference_hash(clip_stream_from_message(msg))
    outcome.reference_hash = msg.reference_hash = h
    choice = SelectionChoice("rt", True, 0, "bench", h, "", outcome)

    def decode():
        clip = clip_stream_from_message(msg)
        return clip, reference_hash(clip)

    def offer(clip, content_hash, now):
        core.offer_clip(ClipClaim("rt", 0, "bench", "wbc", True, h, 0), clip, content_hash,
                        choice, 3.0, 2.0, now)

    sends: list[float] = []
    t0 = time.monotonic()
    t_offer = None
    decoding = None
    k = steps = 0
    try:
        while True:
            deadline = t0 + 0.002 * k
            k += 1
            wait = deadline - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            now = time.monotonic()
            if steps * 0.005 < now - t0:  # the sim's 200 Hz physics keeps up with the clock
                while steps * 0.005 < now - t0:
                    sim.step(1)
                    steps += 1
                d = sim.data
                core.on_lowstate(sim.state(), now)
                core.on_base_state(BaseState(d.qpos[0:3].copy(), d.qpos[3:7].copy(),
                                             d.qvel[0:3].copy(), d.qvel[3:6].copy(), d.time), now)
            cmd = core.command_tick(now)
            commands_to_lowcmd(cmd, 5)
            sends.append(time.monotonic())
            sim.command(cmd)
            core.notices.clear()
            if k == 25:
                core.arm(now)
            if t_offer is None and core.state.name == "ARMED" and now - t0 > 1.5:
                t_offer = now  # the clip message arrives (a callback on the loop thread)
                if mode == "none":
                    pass
                elif threaded:
                    decoding = worker.submit(decode)
                else:
                    offer(*decode(), now)
            if decoding is not None and decoding.done():
                offer(*decoding.result(), now)
                decoding = None
            if t_offer is not None and now - t_offer > 1.5:
                break
            if now - t0 > 10.0:
                raise RuntimeError(f"the bridge never armed ({core.state.name}: {core.sm.reason})")
    finally:
        if worker is not None:
            worker.shutdown()
        sys.setswitchinterval(old_switch)
    times = np.asarray(sends)
    window = times[times >= t_offer - 0.1]
    return np.diff(window), core.state.name


if __name__ == "__main__":
    main()
