"""The ``wbc`` controller's foot-contact schedule, derived once from a reference's kinematics.

Per frame and foot the schedule says whether the reference stands on that foot. Real captures
walk on a floor that is not level (07_01 rises about 9 cm over 3.5 m), lift the swing foot only
a few cm and land it fast, so a single ground height and a tight speed threshold see a flight
phase between every two steps of a walk. Here the ground is local (the lowest sole over a window
around the frame), the foot's horizontal speed decides, the slower foot stays in contact when
both are near the ground (a walk has no flight phase; a run or jump, both feet high, keeps its
flight), and phases shorter than a few frames are merged into their neighbours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ContactScheduleConfig:
    """Thresholds of the reference's contact schedule.

    Attributes:
        ground_window: s, the local ground at a frame is the lowest sole point of either foot
            within this many seconds before or after it.
        height: m, a sole within this of the local ground may be in contact.
        speed: m/s, a foot whose horizontal speed is below this may be in contact.
        flight_height: m, when both soles are above this over the local ground the frame is a
            flight phase (no foot in contact); below it the slower foot is in contact.
        min_swing: s, swing phases shorter than this become contact.
        min_contact: s, contact phases shorter than this (between two swings) become swing.
    """

    ground_window: float = 1.0
    height: float = 0.03
    speed: float = 0.5
    flight_height: float = 0.06
    min_swing: float = 0.06
    min_contact: float = 0.04


def local_ground(sole_min: np.ndarray, fps: float, window: float) -> np.ndarray:
    """(T,) m, the lowest of ``sole_min`` (T, 2) m over both feet and ``window`` s around each
    frame."""
    low = sole_min.min(axis=1)
    half = max(int(round(window * fps)), 0)
    if low.size == 0:
        return low
    # The window is cut at the clip's ends: padding with the end values leaves each minimum.
    padded = np.concatenate([np.full(half, low[0]), low, np.full(half, low[-1])])
    return np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1).min(axis=1)


def _merge_short(flags: np.ndarray, value: bool, min_len: int) -> np.ndarray:
    """``flags`` (T,) with interior runs of ``value`` shorter than ``min_len`` frames flipped."""
    out = flags.copy()
    t = flags.size
    if t == 0:
        return out
    # Runs of equal flags: [begin, end) and their value.
    begin = np.flatnonzero(np.concatenate([[True], flags[1:] != flags[:-1]]))
    end = np.concatenate([begin[1:], [t]])
    for k, j in zip(begin, end):
        if flags[k] == value and j - k < min_len and k > 0 and j < t:
            out[k:j] = not value
    return out


def contact_schedule(sole_min: np.ndarray, foot_vel: np.ndarray, fps: float,
                     cfg: ContactScheduleConfig) -> np.ndarray:
    """(T, 2) bool, the reference stands on foot s (0 left, 1 right) at frame k.

    Args:
        sole_min: (T, 2) m, lowest sole-corner height of each foot, world z.
        foot_vel: (T, 2, 3) m/s, foot velocity, world frame.
        fps: frames per second of the reference.
    """
    height = sole_min - local_ground(sole_min, fps, cfg.ground_window)[:, None]
    speed = np.linalg.norm(foot_vel[..., :2], axis=2)
    contact = (height < cfg.height) & (speed < cfg.speed)
    # No flight in a walk: while both soles are near the ground the slower foot stands.
    grounded = height.min(axis=1) < cfg.flight_height
    none = ~contact.any(axis=1) & grounded
    slower = np.argmin(speed + 10.0 * height, axis=1)
    contact[none, slower[none]] = True
    for s in (0, 1):
        c = _merge_short(contact[:, s], False, int(round(cfg.min_swing * fps)))
        contact[:, s] = _merge_short(c, True, int(round(cfg.min_contact * fps)))
    return contact


def next_touchdown(contact: np.ndarray) -> np.ndarray:
    """(T, 2) int, per frame and foot the first frame at or after it where that foot is in
    contact (T when it never lands again)."""
    t = contact.shape[0]
    out = np.full(contact.shape, t, dtype=np.int64)
    for s in range(contact.shape[1]):
        on = np.flatnonzero(contact[:, s])
        # The first contact frame at or after each frame (T past the last one).
        out[:, s] = np.append(on, t)[np.searchsorted(on, np.arange(t))]
    return out


def contact_phases(contact: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Numbered contact phases of each foot.

    Returns:
        phase: (T, 2) int, index of the contact phase foot s is in at frame k (-1 in swing);
        upcoming: (T, 2) int, index of the phase it is in or lands in next (the phase count of
            that foot when it never lands again);
        starts: per foot, (P_s,) int, the first frame of each phase.
    """
    t = contact.shape[0]
    phase = np.full(contact.shape, -1, dtype=np.int64)
    upcoming = np.zeros(contact.shape, dtype=np.int64)
    starts = []
    for s in range(contact.shape[1]):
        c = contact[:, s]
        begin = np.flatnonzero(c & ~np.concatenate([[False], c[:-1]])) if t else np.zeros(0, int)
        starts.append(begin)
        count = np.cumsum(c & ~np.concatenate([[False], c[:-1]])) if t else np.zeros(0, int)
        phase[:, s] = np.where(c, count - 1, -1)
        upcoming[:, s] = np.where(c, count - 1, count)
    return phase, upcoming, starts
