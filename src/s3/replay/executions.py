"""The executed clips of a recorded log, each with what the verifier predicted and what the
recorded robot did (see ``s3.replay.align`` for how the two are put side by side).

From the log: /s3/execution (the bridge's EXECUTING and terminal statuses), /s3/clip (the
verified clip, without blends), /s3/selection (the outcomes table: the verifier's tracking
error and max tilt of the chosen candidate), /s3/requests (the prompt), /lowcmd (the policy
ticks), /lowstate (joints and IMU) and /s3/bridge/state (whether the robot is the simulated
G1, whose LowState.tick is simulated time).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from s3.errors import S3Error
from s3.g1_model import G1Model, load_g1
from s3.record import bag_reader
from s3.record.bag_reader import RecordedMessage
from s3.replay.align import (STALE_STATE_NS, Alignment, ExecutedMetrics, align_clip,
                             executed_metrics, to_recorder_clock)
from s3.replay.decode import ReplayDecodeError, SchemaDecoder, clip_reference, lowstate_arrays
from s3.replay.lag import LagFit, best_lag, frames_ahead_of_robot, time_lost
from s3.robot_reference import RobotReference
from s3.stance_blend import with_stance_blends

EXECUTING, DONE, FAILED, CANCELLED = 5, 10, 11, 12
TERMINAL = {DONE: "DONE", FAILED: "FAILED", CANCELLED: "CANCELLED"}
TOPICS = ("/s3/execution", "/s3/clip", "/s3/selection", "/s3/requests", "/lowcmd", "/lowstate",
          "/s3/bridge/state")


class ReplayError(S3Error):
    """A log cannot be replayed (unreadable, or missing what a replay needs)."""


@dataclass
class ExecutedClip:
    """One clip the bridge executed. ``sim_*``: the verifier's figures for it (NaN when its
    outcome is not in the log); ``executed``: measured on the recorded LowState (None when no
    LowState covers it, ``problem`` says why)."""

    request_id: str
    prompt: str
    candidate_index: int
    retargeter: str
    policy: str
    state: str
    message: str
    executing_ns: int
    end_ns: int
    sim_tracking_error: float
    sim_max_tilt: float
    sim_gate: int
    phase: np.ndarray
    fps: float = 50.0
    robot: str = ""
    """"sim" or "real" (the bridge's state before the clip), "" when the log does not say."""
    alignment: Alignment | None = None
    executed: ExecutedMetrics | None = None
    stale_frames: int = 0
    problem: str = ""
    times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    robot_times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    frames: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    executed_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 29)))
    executed_quat: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    reference: RobotReference | None = None
    """Timeline frames measured (those with a fresh recorded LowState); times_s,
    robot_times_s and executed.frame_error are per measured frame."""
    state_times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """s, publish time of each measured frame's LowState from the first frame's tick (the
    robot's wall time beside ``robot_times_s``, its own clock, of the same messages)."""
    lag: LagFit | None = None
    """The best-fit lag of the executed joints behind their frames (``s3.replay.lag``), over
    the frames e is measured on."""

    def e_frames(self) -> np.ndarray:
        """(K,) bool, the measured frames e is taken over: the clip's, or all if none ran."""
        clip = self.phase[self.frames] == 1
        return clip if clip.any() else np.ones(self.frames.size, dtype=bool)

    @property
    def lag_s(self) -> float:
        return self.lag.seconds(self.fps) if self.lag else math.nan

    @property
    def e_at_lag(self) -> float:
        return self.lag.error if self.lag else math.nan

    def sim_time_lost_s(self) -> float:
        """s of wall time the robot's clock (LowState.tick) did not advance over the clip's
        measured frames: what a simulated G1 lost falling behind real time (its slips); NaN
        with fewer than 2 frames."""
        keep = self.e_frames()
        if keep.sum() < 2:
            return math.nan
        return time_lost(self.state_times_s[keep], self.robot_times_s[keep])

    def frames_ahead_s(self) -> float:
        """s the clip's frames ran ahead of the robot's clock (frames / fps minus robot time):
        ~0 when each frame got the 20 ms the verifier gave it."""
        keep = self.e_frames()
        if keep.sum() < 2:
            return math.nan
        return frames_ahead_of_robot(self.frames[keep], self.robot_times_s[keep], self.fps)

    def robot_ms_per_frame(self) -> float:
        """ms of the robot's own clock (LowState.tick) per frame, median: 20 when robot and
        bridge kept real time; less when the bridge ticked slower than the robot ran (a
        loaded machine), so the clip ran faster in the robot's time than it was verified."""
        t, k = self.robot_times_s, self.frames
        if t.size < 2:
            return math.nan
        return float(np.median(np.diff(t) / np.diff(k)) * 1e3)

    @property
    def exec_tracking_error(self) -> float:
        return self.executed.tracking_error if self.executed else math.nan

    @property
    def exec_max_tilt(self) -> float:
        return self.executed.max_tilt if self.executed else math.nan


def _by_topic(path: Path) -> dict[str, list[RecordedMessage]]:
    topics: dict[str, list[RecordedMessage]] = defaultdict(list)
    try:
        for m in bag_reader.iter_messages(path):
            if m.topic in TOPICS:
                topics[m.topic].append(m)
    except (OSError, bag_reader.BagReadError) as exc:
        raise ReplayError(f"cannot read the log {path}: {exc}") from None
    for msgs in topics.values():
        msgs.sort(key=lambda m: (m.publish_time_ns, m.log_time_ns))
    return topics


def _ns(messages: list[RecordedMessage], which: str) -> np.ndarray:
    return np.array([m.publish_time_ns if which == "publish" else m.log_time_ns
                     for m in messages], dtype=np.int64)


def _chosen_outcome(selection: Any, clip: Any) -> Any | None:
    """The verifier's outcome of the clip in its request's outcomes table."""
    if selection is None:
        return None
    matches = [o for o in selection.outcomes if o.candidate_index == clip.candidate_index
               and o.retargeter == clip.retargeter and not o.error]
    exact = [o for o in matches if o.reference_hash == clip.reference_hash
             and (not clip.policy or o.policy == clip.policy)]
    return (exact or matches or [None])[0]


def read_executions(path: Path, g1: G1Model | None = None) -> list[ExecutedClip]:
    """Every clip the log shows executing (an EXECUTING status on /s3/execution), in order.

    ``g1``: the model the bridge's timeline (stance blends) is rebuilt on; None loads the
    default one when a clip needs it. Only the timeline's joints and phases are used, which the
    model's pelvis heights leave unchanged."""
    path = Path(path)
    topics = _by_topic(path)
    decoder = SchemaDecoder.for_log(path)
    # Everything on the recorder's clock (see s3.replay.align): the bridge's (/lowcmd and
    # /s3/execution, one process) by its LowCmd delays, the robot's by its LowState delays.
    lowcmd = topics["/lowcmd"]
    lowstate = topics["/lowstate"]
    lowcmd_ns = to_recorder_clock(_ns(lowcmd, "publish"), _ns(lowcmd, "log"))
    lowstate_ns = to_recorder_clock(_ns(lowstate, "publish"), _ns(lowstate, "log"))
    bridge_shift = int((lowcmd_ns - _ns(lowcmd, "publish"))[0]) if lowcmd else 0
    statuses = [(m.publish_time_ns + bridge_shift, decoder.decode(m))
                for m in topics["/s3/execution"]]
    selections = {s.request_id: s for s in (decoder.decode(m) for m in topics["/s3/selection"])}
    prompts = {r.request_id: r.text for r in (decoder.decode(m) for m in topics["/s3/requests"])}
    clips = [(m.log_time_ns, m) for m in topics["/s3/clip"]]  # selector: received before use
    robots = [(m.publish_time_ns + bridge_shift, decoder.decode(m).robot)
              for m in topics["/s3/bridge/state"]]
    lowcmd_payloads = [m.data for m in lowcmd]
    log_end = max([m.log_time_ns for msgs in topics.values() for m in msgs[-1:]], default=0)

    decoded_clips = [(t, decoder.decode(m)) for t, m in clips]
    executed: list[ExecutedClip] = []
    for t_exec, status in statuses:
        if status.state != EXECUTING:
            continue
        rid = status.request_id
        end = next(((t, s) for t, s in statuses if t > t_exec and s.request_id == rid
                    and s.state in TERMINAL), None)
        selection = selections.get(rid)
        item = ExecutedClip(
            request_id=rid,
            prompt=(selection.prompt if selection is not None and selection.prompt
                    else prompts.get(rid, "")),
            candidate_index=-1, retargeter="", policy="",
            state=TERMINAL[end[1].state] if end else "no end recorded",
            message=end[1].message if end else "", executing_ns=t_exec,
            end_ns=end[0] if end else log_end, sim_tracking_error=math.nan,
            sim_max_tilt=math.nan, sim_gate=-1, phase=np.zeros(0, dtype=np.int64),
            robot=next((r for t, r in reversed(robots) if t <= t_exec),
                       robots[0][1] if robots else ""))
        executed.append(item)
        clip = _streamed_clip(decoded_clips, rid, t_exec, selection)
        if clip is None:
            item.problem = "its clip (/s3/clip) is not in the log"
            continue
        item.candidate_index, item.retargeter = int(clip.candidate_index), clip.retargeter
        item.policy = clip.policy
        outcome = _chosen_outcome(selection, clip)
        if outcome is not None:
            item.sim_tracking_error = float(outcome.tracking_error)
            item.sim_max_tilt = float(outcome.max_tilt)
            item.sim_gate = int(outcome.gate)
        try:
            reference = clip_reference(clip)
        except ReplayDecodeError as exc:
            item.problem = str(exc)
            continue
        g1 = g1 or load_g1()
        timeline = with_stance_blends(reference, g1, float(clip.blend_in_duration),
                                      float(clip.blend_out_duration))
        item.phase, item.fps = timeline.phase, reference.fps
        item.reference = timeline.reference
        _measure(item, timeline.reference.joint_pos, reference.fps, lowcmd_ns, lowcmd,
                 lowcmd_payloads, lowstate, lowstate_ns, decoder)
    return executed


def _streamed_clip(clips: list[tuple[int, Any]], rid: str, t_exec: int,
                   selection: Any) -> Any | None:
    """The last decoded clip of ``rid`` received before it started executing, preferring the
    one the selection chose (a forged or repeated clip may be in the log too; the bridge
    refused it)."""
    mine = [c for t, c in clips if t <= t_exec and c.request_id == rid]
    if selection is not None and selection.chosen_reference_hash:
        mine = [c for c in mine if c.reference_hash == selection.chosen_reference_hash] or mine
    return mine[-1] if mine else None


def _non_q_fields(decoder: SchemaDecoder, message: RecordedMessage) -> list[tuple]:
    """What a LowCmd commands besides position targets: (mode, dq, tau, kp, kd) per motor."""
    return [(m.mode, m.dq, m.tau, m.kp, m.kd) for m in decoder.decode(message).motor_cmd]


def _cached_non_q(decoder: SchemaDecoder,
                  lowcmd: list[RecordedMessage]) -> Callable[[int], list[tuple]]:
    """``_non_q_fields`` of LowCmd i, each decoded once (tick detection asks of most twice)."""
    cache: dict[int, list[tuple]] = {}

    def fields(i: int) -> list[tuple]:
        if i not in cache:
            cache[i] = _non_q_fields(decoder, lowcmd[i])
        return cache[i]
    return fields


def _measure(item: ExecutedClip, q_ref: np.ndarray, fps: float, lowcmd_ns: np.ndarray,
             lowcmd: list[RecordedMessage], lowcmd_payloads: list[bytes],
             lowstate: list[RecordedMessage],
             lowstate_ns: np.ndarray, decoder: SchemaDecoder) -> None:
    fields = _cached_non_q(decoder, lowcmd)

    def new_command(i: int, j: int) -> bool:
        return fields(i) != fields(j)

    alignment = align_clip(item.executing_ns, item.end_ns, q_ref.shape[0], fps, lowcmd_ns,
                           lowcmd_payloads, lowstate_ns, new_command)
    item.alignment = alignment
    index = alignment.state_index
    age = alignment.tick_ns - np.where(index >= 0, lowstate_ns[np.maximum(index, 0)], 0)
    # A frame counts only with a fresh recorded state. An older one means the log lost the
    # robot's (a recorder dropping best-effort LowState, a log started mid-clip) or the robot
    # was silent that long (under the bridge's watchdog: 20 ms on the G1, 150 ms in the
    # graph tests); either way there is no measurement of that frame, so it is left out.
    fresh = (index >= 0) & (age <= STALE_STATE_NS)
    item.stale_frames = int((~fresh).sum())
    if not fresh.any():
        item.problem = "no fresh LowState recorded while it executed"
        return
    frames = np.flatnonzero(fresh)
    if item.stale_frames:
        item.problem = (f"{item.stale_frames} of {index.size} frames have no LowState in the "
                        f"log within {STALE_STATE_NS / 1e6:.0f} ms: measured without them")
    states = [decoder.decode(lowstate[i]) for i in index[frames]]
    q, quat = lowstate_arrays(states)
    item.executed_q, item.executed_quat = q, quat
    item.executed = executed_metrics(q, quat, q_ref[frames], item.phase[frames])
    item.frames = frames
    item.times_s = (alignment.tick_ns[frames] - alignment.tick_ns[0]) / 1e9
    robot_ms = np.array([s.tick for s in states], dtype=np.float64)
    item.robot_times_s = (robot_ms - robot_ms[0]) / 1e3
    item.state_times_s = (lowstate_ns[index[frames]] - alignment.tick_ns[0]) / 1e9
    item.lag = best_lag(q, q_ref, frames, item.e_frames())
