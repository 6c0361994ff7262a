"""s3.replay.lag on synthetic signals (a reference and a delayed copy of it: the lag is found and
e at it is ~0), the simulated time a robot clock lost, and the tick detection that keeps a
recorder's lost LowCmds from shifting the frames (s3.replay.align, strict)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from s3.replay import align, lag
from s3.replay.executions import ExecutedClip
from s3.replay.report import CLIP_COLUMNS, clip_cells


def _reference(frames: int = 300, joints: int = 29) -> np.ndarray:
    """(T, J) rad, smooth and different per joint, fast enough that a lag costs e."""
    t = np.arange(frames)[:, None] / 50.0
    return 0.5 * np.sin(2 * np.pi * (0.4 + 0.05 * np.arange(joints)) * t + np.arange(joints))


def _delayed(q_ref: np.ndarray, ticks: int) -> np.ndarray:
    """The reference executed ``ticks`` late: frame k shows q_ref[k - ticks] (the first held)."""
    return q_ref[np.maximum(np.arange(q_ref.shape[0]) - ticks, 0)]


@pytest.mark.parametrize("ticks", [0, 3, 17, -4])
def test_a_delayed_copy_has_its_delay_as_the_best_lag_and_no_error_there(ticks):
    q_ref = _reference()
    q = _delayed(q_ref, ticks) if ticks >= 0 else q_ref[np.minimum(
        np.arange(q_ref.shape[0]) - ticks, q_ref.shape[0] - 1)]
    frames = np.arange(q_ref.shape[0])
    measured = (frames >= 50) & (frames < 250)  # the clip frames, away from the ends
    fit = lag.best_lag(q, q_ref, frames, measured)
    assert fit.ticks == ticks
    assert fit.error < 1e-12
    assert fit.seconds(50.0) == pytest.approx(ticks / 50.0)
    if ticks:
        assert fit.error_at_zero > 0.05  # at zero lag the delay reads as tracking error
    else:
        assert fit.error_at_zero == fit.error


def test_the_lag_is_found_under_noise_and_on_measured_frames_with_gaps():
    rng = np.random.default_rng(0)
    q_ref = _reference()
    q = _delayed(q_ref, 9) + rng.normal(0.0, 0.01, q_ref.shape)
    frames = np.arange(q_ref.shape[0])
    keep = rng.random(frames.size) > 0.3  # frames without a fresh LowState left out
    measured = (frames[keep] >= 40) & (frames[keep] < 260)
    fit = lag.best_lag(q[keep], q_ref, frames[keep], measured)
    assert fit.ticks == 9
    assert fit.error == pytest.approx(0.01 * math.sqrt(2 / math.pi), rel=0.1)  # E|noise|
    assert fit.error_at_zero > 5 * fit.error


def test_frame_error_at_a_lag_is_zero_where_the_copy_is_exact_and_nan_outside():
    q_ref = _reference(100)
    q = _delayed(q_ref, 5)
    err = lag.frame_error_at(q, q_ref, np.arange(100), 5)
    assert np.all(np.isnan(err[:5])) and np.allclose(err[5:], 0.0)
    assert np.all(lag.frame_error_at(q, q_ref, np.arange(100), 0)[10:] > 0)


def test_best_lag_refuses_mismatched_or_empty_input():
    q_ref = _reference(50)
    frames = np.arange(50)
    with pytest.raises(ValueError, match="no measured frame"):
        lag.best_lag(q_ref, q_ref, frames, np.zeros(50, dtype=bool))
    with pytest.raises(ValueError, match="one per row"):
        lag.best_lag(q_ref, q_ref, frames[:10], np.ones(50, dtype=bool))
    with pytest.raises(ValueError, match=r"\(K, J\)"):
        lag.best_lag(q_ref[:, :5], q_ref, frames, np.ones(50, dtype=bool))


def test_time_lost_is_wall_minus_robot_elapsed_and_frames_ahead_is_frames_minus_robot():
    wall = np.arange(0.0, 6.0, 0.02)
    robot = wall.copy()
    robot[150:] -= 0.4  # a 0.4 s slip in the middle: the robot's clock stood while the wall ran
    assert lag.time_lost(wall, robot) == pytest.approx(0.4)
    assert lag.time_lost(wall, wall) == pytest.approx(0.0)
    assert math.isnan(lag.time_lost(wall[:1], robot[:1]))
    frames = np.arange(wall.size)
    assert lag.frames_ahead_of_robot(frames, robot, 50.0) == pytest.approx(0.4)
    assert lag.frames_ahead_of_robot(frames, wall, 50.0) == pytest.approx(0.0)
    with pytest.raises(ValueError, match="must be"):
        lag.time_lost(wall, robot[:-1])


def test_the_report_table_carries_the_lag_and_the_sim_time_lost():
    q_ref = _reference(200)
    frames = np.arange(200)
    phase = np.where((frames >= 40) & (frames < 160), 1, 0)
    wall = frames / 50.0
    robot = wall - np.where(frames >= 100, 0.4, 0.0)
    c = ExecutedClip(request_id="r1", prompt="waves", candidate_index=0, retargeter="d",
                     policy="wbc", state="DONE", message="", executing_ns=0, end_ns=1,
                     sim_tracking_error=0.016, sim_max_tilt=0.1, sim_gate=0, phase=phase,
                     robot="sim", frames=frames, times_s=wall, state_times_s=wall,
                     robot_times_s=robot,
                     executed_q=_delayed(q_ref, 20))
    c.lag = lag.best_lag(c.executed_q, q_ref, frames, c.e_frames())
    row = dict(zip(CLIP_COLUMNS, clip_cells(c)))
    assert row["best lag (s)"] == "0.40" and row["e at best lag (rad)"] == "0.000"
    assert row["sim time lost (s)"] == "0.40"
    c.robot = "real"  # a real G1's tick unit is undocumented: no simulated time to lose
    assert dict(zip(CLIP_COLUMNS, clip_cells(c)))["sim time lost (s)"] == "-"


def _command(tick: int, continuation: int = 0) -> bytes:
    return f"targets {tick}.{continuation} torques {tick}".encode()


def test_a_lost_lowcmd_does_not_turn_a_step_limit_continuation_into_a_tick():
    """A policy whose torques change every tick (wbc), recorded by a recorder keeping a third of
    the LowCmds: a continuation of tick 1's targets recorded 6 ms after it (past the 5 ms gap)
    counted as a tick and moved every later frame one tick earlier."""
    ms = 1_000_000
    times = np.array([0, 6, 20, 26, 32, 40, 46, 60, 66]) * ms
    payloads = [_command(0), _command(0, 1), _command(1), _command(1, 1), _command(1, 2),
                _command(2), _command(2), _command(3), _command(3, 1)]
    torques = [p.split(b" torques ")[1] for p in payloads]
    new_command = lambda i, j: torques[i] != torques[j]  # noqa: E731
    gap_only = align.policy_ticks(times, payloads, new_command)
    assert list(times[gap_only] // ms) == [0, 6, 20, 26, 32, 40, 60, 66]  # the old rule
    assert align.varies_beyond_targets(times, payloads, new_command, fps=50.0)
    strict = align.policy_ticks(times, payloads, new_command, strict=True)
    assert list(times[strict] // ms) == [0, 20, 40, 60]
    a = align.align_clip(1 * ms, 70 * ms, num_frames=4, fps=50.0, lowcmd_ns=times,
                         lowcmd_payloads=payloads, lowstate_ns=np.arange(0, 70, 2) * ms,
                         new_command=new_command)
    assert list(a.tick_ns // ms) == [0, 20, 40, 60] and "beyond the targets" in a.rule


def test_a_policy_holding_torques_fixed_keeps_the_gap_rule():
    ms = 1_000_000
    times = np.array([0, 2, 20, 22, 40]) * ms
    payloads = [b"a", b"a", b"b", b"b", b"c"]
    never = lambda i, j: False  # noqa: E731  (tau = 0, constant gains: only targets change)
    assert not align.varies_beyond_targets(times, payloads, never, fps=50.0)
    assert list(times[align.policy_ticks(times, payloads, never)] // ms) == [0, 20, 40]
    with pytest.raises(ValueError, match="needs new_command"):
        align.policy_ticks(times, payloads, strict=True)
