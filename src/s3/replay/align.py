"""Aligning a recorded robot-state stream to the timeline an executed clip streamed, and the
executed figures measured on it exactly as ``s3.criteria`` measures the verifier's rollout.

Alignment rule. The verifier logs, at policy tick k, the robot state *before* the policy acts on
timeline frame k (``s3.rollout``), and ``criteria.evaluate`` compares that state with
frame k. The executed counterpart of that state is the last LowState published before the
bridge's policy tick that tracked frame k. The ticks are found in the recorded /lowcmd stream:

- The bridge holds each policy command for the 2 ms command periods up to the next 50 Hz tick,
  so a LowCmd whose CDR payload differs from the one before starts a tick. A change closer than
  ``MIN_TICK_GAP_NS`` to the last tick may instead be the step limit finishing a large target
  change over a few command periods: it starts a tick only if more than the position targets
  changed (torque, speed, gains: the step limit leaves those alone). Ticks start at least 10 ms
  apart, but a loaded bridge publishes them as little as 1 to 3 ms apart (a slow policy call,
  then a quick one), so the time gap alone does not decide.
- Nor does it decide later than ``MIN_TICK_GAP_NS``: a loaded recorder keeps as few as a third
  of the 500 Hz LowCmds (best effort), so the recorded continuation of a step-limited target
  change often comes 5 to 10 ms after its tick, and counting it as a tick put every later frame
  earlier (a demo log: 150 "ticks" in 2.7 s of robot time where the LowCmds hold 130 torque
  changes, and the bridge, paced by the robot's clock, ticks every 20 ms of it; the robot then
  looked 0.36 s late, executed e 0.073 rad against 0.024 with the ticks counted right). So when
  the policy's commands differ in more than their position targets at most ticks (``wbc``: its
  feed-forward torques change every tick; ``varies_beyond_targets``), only such a change starts
  a tick, whatever the gap. A policy holding everything else fixed (tau = 0, constant gains)
  keeps the gap rule, which a recorder losing LowCmds can still fool.
- Frame 0 is tracked by the tick in which the clip started: the bridge sends that tick's LowCmd
  and then publishes EXECUTING (``s3_bridge_g1.bridge_node.on_command_tick``), so frame 0 is the
  last tick at or before the EXECUTING status's publish time (plus one command period of slack,
  for a recording that lost that one LowCmd and holds only its repeat). Frame k is the k-th tick
  after it, up to the timeline's length and the clip's terminal status.
- Times are publish times (the sender's DDS source timestamp), not the recorder's receive times,
  which a loaded recorder delays by up to tens of milliseconds. The bridge and the robot may
  keep different clocks (a real G1 stamps rt/lowstate with its own), so each sender's publish
  times are moved onto the recorder's clock by that sender's smallest receive delay
  (``to_recorder_clock``): the clock offset plus the smallest transport latency, well under a
  command period on one host.

A frame whose last recorded LowState is older than ``STALE_STATE_NS`` has no measurement and
is left out of the figures (``s3.replay.executions`` counts and reports them).

A log without /lowcmd falls back to a 50 Hz grid from the EXECUTING time; that drifts wherever
the bridge's ticks slipped, which the tick-based rule does not.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from s3 import criteria

COMMAND_PERIOD_NS = 2_000_000
"""ns, the bridge's LowCmd period (500 Hz)."""
MIN_TICK_GAP_NS = 5_000_000
"""ns: a payload change this soon after a tick starts a tick only if more than the position
targets changed (else it is the step limit's continuation; see the module doc)."""
STALE_STATE_NS = 50_000_000
"""ns: a frame whose last LowState is older than this had no fresh robot state."""


@dataclass(frozen=True)
class Alignment:
    """Which recorded instants stand for the timeline's frames.

    tick_ns: (K,) ns publish times of the policy ticks of frames 0..K-1 (K <= num_frames).
    state_index: (K,) index into the LowState stream of each frame's state (-1: none before).
    rule: "lowcmd ticks" (with " (changes beyond the targets)" where only those started a
        tick, see ``policy_ticks``'s strict) or "50 Hz grid from EXECUTING" (no LowCmd).
    """

    tick_ns: np.ndarray
    state_index: np.ndarray
    num_frames: int
    rule: str

    @property
    def frames_found(self) -> int:
        return int(self.tick_ns.size)

    def tick_intervals_ms(self) -> np.ndarray:
        return np.diff(self.tick_ns) / 1e6


def policy_ticks(times_ns: np.ndarray, payloads: list[bytes],
                 new_command: Callable[[int, int], bool] | None = None,
                 min_gap_ns: int = MIN_TICK_GAP_NS, strict: bool = False) -> np.ndarray:
    """(M,) indices of the LowCmds that start a policy tick, of a stream sorted by time: a
    payload differing from its predecessor's, at least ``min_gap_ns`` after the last tick, or
    sooner when ``new_command(previous, i)`` says more than the position targets changed (the
    step limit changes only those; a policy's new command changes its torques too).
    ``strict``: only a change ``new_command`` confirms starts a tick after the first, however
    late (for a policy whose every command changes more than its targets)."""
    if strict and new_command is None:
        raise ValueError("strict tick detection needs new_command")
    ticks: list[int] = []
    last = None
    for i, data in enumerate(payloads):
        if i > 0 and data == payloads[i - 1]:
            continue
        if last is not None and (strict or times_ns[i] - times_ns[last] < min_gap_ns) and (
                new_command is None or not new_command(i - 1, i)):
            continue
        ticks.append(i)
        last = i
    return np.asarray(ticks, dtype=np.int64)


def varies_beyond_targets(times_ns: np.ndarray, payloads: list[bytes],
                          new_command: Callable[[int, int], bool], fps: float) -> bool:
    """Whether a LowCmd stream sorted by time changes more than its position targets at least
    at half the policy ticks its span holds at ``fps`` (``new_command`` as in ``policy_ticks``,
    asked of consecutive recorded payloads that differ): then the policy's commands do at every
    tick, and a change of the targets alone is the step limit's continuation."""
    if len(payloads) < 2:
        return False
    changes = sum(1 for i in range(1, len(payloads))
                  if payloads[i] != payloads[i - 1] and new_command(i - 1, i))
    ticks_spanned = (int(times_ns[-1]) - int(times_ns[0])) / 1e9 * fps
    return changes >= max(1.0, 0.5 * ticks_spanned)


def to_recorder_clock(publish_ns: np.ndarray, log_ns: np.ndarray) -> np.ndarray:
    """(N,) ns, one sender's publish times shifted onto the recorder's clock by their smallest
    receive delay (``log - publish``; a constant shift, so intervals stay as sent)."""
    if publish_ns.size == 0:
        return publish_ns
    return publish_ns + int(np.min(log_ns - publish_ns))


def latest_before(times_ns: np.ndarray, at_ns: np.ndarray) -> np.ndarray:
    """(K,) index of the last element of sorted ``times_ns`` at or before each ``at_ns``; -1
    where none is."""
    return np.searchsorted(times_ns, at_ns, side="right") - 1


def align_clip(executing_ns: int, end_ns: int, num_frames: int, fps: float,
               lowcmd_ns: np.ndarray, lowcmd_payloads: list[bytes],
               lowstate_ns: np.ndarray,
               new_command: Callable[[int, int], bool] | None = None) -> Alignment:
    """The alignment of a clip that started (EXECUTING) at ``executing_ns`` and ended (its
    terminal status, or the log's end) at ``end_ns``, its timeline ``num_frames`` long at
    ``fps``, against sorted LowCmd and LowState publish times (see the module doc).
    ``new_command(i, j)``: whether LowCmds i and j (stream indices) differ in more than their
    position targets (see ``policy_ticks``)."""
    window = (lowcmd_ns >= executing_ns - int(1e9)) & (lowcmd_ns <= end_ns)
    idx = np.flatnonzero(window)
    ticks_ns = np.zeros(0, dtype=np.int64)
    strict = False
    if idx.size:
        local_new = None if new_command is None else (
            lambda a, b: new_command(int(idx[a]), int(idx[b])))
        local_ns, local_payloads = lowcmd_ns[idx], [lowcmd_payloads[i] for i in idx]
        strict = local_new is not None and varies_beyond_targets(local_ns, local_payloads,
                                                                  local_new, fps)
        local = policy_ticks(local_ns, local_payloads, local_new, strict=strict)
        ticks_ns = lowcmd_ns[idx][local]
    start = np.flatnonzero(ticks_ns <= executing_ns + COMMAND_PERIOD_NS)
    if start.size:
        tick_ns = ticks_ns[start[-1]:start[-1] + num_frames]
        rule = "lowcmd ticks" + (" (changes beyond the targets)" if strict else "")
    else:
        period = int(round(1e9 / fps))
        tick_ns = executing_ns + period * np.arange(num_frames, dtype=np.int64)
        tick_ns = tick_ns[tick_ns <= end_ns]
        rule = "50 Hz grid from EXECUTING"
    return Alignment(tick_ns=tick_ns, state_index=latest_before(lowstate_ns, tick_ns),
                     num_frames=num_frames, rule=rule)


@dataclass(frozen=True)
class ExecutedMetrics:
    """What the robot did, measured like ``criteria.evaluate`` measures a rollout.

    tracking_error: rad, mean |q - q_ref| over the 29 joints and the clip frames (phase 1)
        that ran; over every frame that ran if none of the clip did (as criteria does).
    max_tilt: rad, largest tilt of the pelvis up-axis from vertical over every frame that ran
        (blends included, as criteria does), from the IMU quaternion.
    frame_error: (K,) rad, mean |q - q_ref| over the joints per frame (the plot over time).
    """

    tracking_error: float
    max_tilt: float
    frame_error: np.ndarray
    tilt: np.ndarray


def executed_metrics(q: np.ndarray, quat_wxyz: np.ndarray, q_ref: np.ndarray,
                     phase: np.ndarray) -> ExecutedMetrics:
    """``q`` (K, 29) rad and ``quat_wxyz`` (K, 4) of K frames against the timeline's ``q_ref``
    (T, 29) rad and ``phase`` (T,) of the same frames first, K <= T (the first K: a clip cut
    short; a caller leaving frames out passes the timeline's rows of the frames it keeps)."""
    k = q.shape[0]
    if k == 0:
        raise ValueError("no executed frame to measure")
    if k > q_ref.shape[0]:
        raise ValueError(f"{k} executed frames but the timeline has {q_ref.shape[0]}")
    joint_err = np.abs(q - q_ref[:k])
    clip = phase[:k] == 1
    e = float(joint_err[clip].mean()) if clip.any() else float(joint_err.mean())
    tilts = criteria.tilt(quat_wxyz)
    return ExecutedMetrics(tracking_error=e, max_tilt=float(tilts.max()),
                           frame_error=joint_err.mean(axis=1), tilt=tilts)
