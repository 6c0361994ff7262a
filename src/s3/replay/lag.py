"""How far an executed clip ran behind (or ahead of) the frames it was paired with, and how much
simulated time a simulated robot lost meanwhile.

A robot that tracks well but late shows a large e at zero lag that peaks where the reference
moves fast. Comparing the state of frame k with reference frame k - s for a range of shifts s
(policy ticks) separates the two: the shift minimising e is the lag, and e at that shift is the
tracking error without it. Both are reported beside e at zero lag, which stays the figure
comparable with the verifier's (it judges frame k against frame k, ``s3.criteria``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_LAG_TICKS = 50
"""Largest shift searched either way, policy ticks (1 s at 50 Hz)."""
MIN_PAIRS = 10
"""Fewest measured frames a shift must pair with the reference to be considered."""


@dataclass(frozen=True)
class LagFit:
    """The best-fit lag of an executed clip.

    ticks: policy ticks the robot ran behind the frames it was paired with (negative: ahead).
    error: rad, mean |q - q_ref| at that lag (over the same frames e is measured on).
    error_at_zero: rad, the same at zero lag.
    """

    ticks: int
    error: float
    error_at_zero: float

    def seconds(self, fps: float) -> float:
        return self.ticks / fps


def shifted_error(q: np.ndarray, q_ref: np.ndarray, frames: np.ndarray, measured: np.ndarray,
                  shift: int) -> tuple[float, int]:
    """(rad mean |q[i] - q_ref[frames[i] - shift]| over the joints and the ``measured`` rows
    whose shifted frame is in the reference, how many rows that is).

    q: (K, 29) rad executed joints of timeline frames ``frames`` (K,); q_ref: (T, 29) rad the
    timeline; measured: (K,) bool, the rows e is measured on (the clip frames)."""
    src = frames - shift
    ok = measured & (src >= 0) & (src < q_ref.shape[0])
    n = int(ok.sum())
    if n == 0:
        return float("nan"), 0
    return float(np.abs(q[ok] - q_ref[src[ok]]).mean()), n


def best_lag(q: np.ndarray, q_ref: np.ndarray, frames: np.ndarray, measured: np.ndarray,
             max_ticks: int = MAX_LAG_TICKS) -> LagFit:
    """The shift in [-max_ticks, max_ticks] policy ticks minimising ``shifted_error`` (ties: the
    smallest |shift|), among shifts pairing at least ``MIN_PAIRS`` rows (fewer measured rows:
    all that there are)."""
    q, q_ref = np.asarray(q, dtype=np.float64), np.asarray(q_ref, dtype=np.float64)
    frames, measured = np.asarray(frames, dtype=np.int64), np.asarray(measured, dtype=bool)
    if q.ndim != 2 or q_ref.ndim != 2 or q.shape[1] != q_ref.shape[1]:
        raise ValueError(f"q {q.shape} and q_ref {q_ref.shape} must be (K, J) and (T, J)")
    if frames.shape != (q.shape[0],) or measured.shape != (q.shape[0],):
        raise ValueError(f"frames {frames.shape} and measured {measured.shape} must be "
                         f"({q.shape[0]},), one per row of q")
    if not measured.any():
        raise ValueError("no measured frame to fit a lag on")
    need = min(MIN_PAIRS, int(measured.sum()))
    zero, _ = shifted_error(q, q_ref, frames, measured, 0)
    best = (np.inf, 0)
    for shift in sorted(range(-max_ticks, max_ticks + 1), key=abs):
        e, n = shifted_error(q, q_ref, frames, measured, shift)
        if n >= need and e < best[0]:
            best = (e, shift)
    if not np.isfinite(best[0]):
        return LagFit(ticks=0, error=zero, error_at_zero=zero)
    return LagFit(ticks=best[1], error=best[0], error_at_zero=zero)


def time_lost(wall_s: np.ndarray, robot_s: np.ndarray) -> float:
    """s of wall time the robot's clock did not advance between the first and the last sample:
    wall elapsed minus robot elapsed (``wall_s``, ``robot_s``: (K,) s of the same samples).
    A simulated robot that fell behind real time under load lost this much; ~0 otherwise."""
    wall_s, robot_s = np.asarray(wall_s, dtype=np.float64), np.asarray(robot_s, dtype=np.float64)
    if wall_s.shape != robot_s.shape or wall_s.ndim != 1:
        raise ValueError(f"wall {wall_s.shape} and robot {robot_s.shape} times must be (K,)")
    if wall_s.size < 2:
        return float("nan")
    return float((wall_s[-1] - wall_s[0]) - (robot_s[-1] - robot_s[0]))


def frames_ahead_of_robot(frames: np.ndarray, robot_s: np.ndarray, fps: float) -> float:
    """s the frames played ran ahead of the robot's clock between the first and the last sample:
    frames elapsed / fps minus robot elapsed (> 0: more frames than the robot's time allows at
    ``fps``, so each frame got less robot time than the verifier gave it)."""
    frames, robot_s = np.asarray(frames, dtype=np.float64), np.asarray(robot_s, dtype=np.float64)
    if frames.shape != robot_s.shape or frames.ndim != 1:
        raise ValueError(f"frames {frames.shape} and robot {robot_s.shape} times must be (K,)")
    if frames.size < 2:
        return float("nan")
    return float((frames[-1] - frames[0]) / fps - (robot_s[-1] - robot_s[0]))


def frame_error_at(q: np.ndarray, q_ref: np.ndarray, frames: np.ndarray,
                   shift: int) -> np.ndarray:
    """(K,) rad mean |q[i] - q_ref[frames[i] - shift]| over the joints per row, NaN where the
    shifted frame is outside the reference (the plot over time at a lag)."""
    src = np.asarray(frames, dtype=np.int64) - shift
    ok = (src >= 0) & (src < q_ref.shape[0])
    out = np.full(src.shape, np.nan)
    out[ok] = np.abs(q[ok] - q_ref[src[ok]]).mean(axis=1)
    return out
