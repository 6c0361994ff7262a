"""The ``wbc`` controller's footstep adjustment and swing-foot path (world frame, xy in m).

Each swing lands on the reference's foothold for that step moved by the DCM error predicted at
touchdown: with the CoP kept on the stance sole, the DCM at the reference's touchdown time is
xi_td = p + (xi - p) exp(omega T); the foot goes to ref_foothold + gain (xi_td - xi_ref(td)).
A gain of 1 keeps the DCM where the reference has it relative to the new foot; a little above 1
also removes the error over the next step (in the LIPM the error after a step of duration T is
scaled by gain - (gain - 1) exp(omega T)). The reference's timing is kept: the robot steps when
the reference steps, never waits. Where the correction saturates (a walk that lags far behind
its reference) the foothold is still moved behind and outside the predicted DCM
(``capturable``): a foot planted ahead of the DCM turns it back and the robot falls over it.

The swing path runs horizontally from where the foot actually lifted off straight to the planned
foothold (arriving at the scheduled touchdown), and vertically either at the reference's swing
height or along a bump of that height which is back on the floor before the scheduled touchdown
and then reaches below it (``swing_height``), so that a foot that tracks with a lag still lands
on time.
"""

from __future__ import annotations

import math

import numpy as np


def smoothstep(u: float) -> float:
    """0 -> 1 with zero slope at both ends, for ``u`` in [0, 1] (clipped)."""
    u = min(max(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


def step_correction(xi_td: np.ndarray, xi_ref_td: np.ndarray, gain: float, max_shift: float) -> np.ndarray:
    """(2,) m, how far to move the reference's foothold: ``gain`` times the predicted DCM error
    at touchdown, each axis within +-``max_shift`` m."""
    return np.minimum(np.maximum(gain * (xi_td - xi_ref_td), -max_shift), max_shift)


def swing_path(lift: np.ndarray, foothold: np.ndarray, progress: float, duration: float,
               arrive: float) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal swing-foot position (2,) m and velocity (2,) m/s at swing ``progress`` (0 at
    lift-off, 1 at the scheduled touchdown; the swing lasts ``duration`` s): a smooth path from
    ``lift`` to ``foothold`` that arrives at the fraction ``arrive`` of the swing (the foot is
    over its foothold before it comes down)."""
    u = min(max(progress / max(arrive, 1e-6), 0.0), 1.0)
    s = u * u * (3.0 - 2.0 * u)
    rate = 6.0 * u * (1.0 - u) / max(arrive * duration, 1e-6)
    return lift + s * (foothold - lift), rate * (foothold - lift)


def swing_height(progress: float, duration: float, peak: float, land: float,
                 depth: float) -> tuple[float, float]:
    """Swing-sole height (m above the floor) and its rate (m/s) at swing ``progress`` (0 at
    lift-off, 1 at the scheduled touchdown; the swing lasts ``duration`` s): a bump of height
    ``peak`` m with zero slope at both ends that is back on the floor at the fraction ``land`` of
    the swing, then ``depth`` m below it by the scheduled touchdown, so that the lagging foot
    still touches down on time."""
    u = progress / max(land, 1e-6)
    if u < 1.0:
        u = max(u, 0.0)
        z = 16.0 * peak * u * u * (1.0 - u) ** 2
        rate = 32.0 * peak * u * (1.0 - u) * (1.0 - 2.0 * u) / max(land * duration, 1e-6)
        return z, rate
    w = min((progress - land) / max(1.0 - land, 1e-6), 1.0)
    return -depth * smoothstep(w), -6.0 * depth * w * (1.0 - w) / max((1.0 - land) * duration, 1e-6)


def capturable(foothold: np.ndarray, xi_td: np.ndarray, forward: np.ndarray, lateral: np.ndarray,
               side: float, lead: float, lead_lateral: float) -> np.ndarray:
    """(2,) m, ``foothold`` moved back along ``forward`` and outwards along ``lateral`` (unit xy;
    ``lateral`` towards the left, ``side`` +1 for the left foot, -1 for the right) where needed,
    so that the DCM predicted at touchdown ``xi_td`` (2,) m is at least ``lead`` m ahead of it and
    at least ``lead_lateral`` m inside it: a foot planted ahead of the DCM (or inside it) turns the
    DCM back (or outwards) and the robot falls over that foot."""
    out = foothold.copy()
    ahead = float((out - xi_td) @ forward) + lead
    out -= max(ahead, 0.0) * forward
    outside = float((xi_td - out) @ lateral) * side + lead_lateral
    out += max(outside, 0.0) * side * lateral
    return out


def keep_clear(target: np.ndarray, stance: np.ndarray, lateral: np.ndarray, side: float,
               min_width: float, max_reach: float) -> np.ndarray:
    """(2,) m, swing target ``target`` kept at least ``min_width`` m beside the stance foot
    ``stance`` along ``lateral`` (unit, towards the left; ``side`` +1 for the left swing foot, -1
    for the right) and within ``max_reach`` m of it."""
    out = target.copy()
    width = (out - stance) @ lateral * side
    if width < min_width:
        out += (min_width - width) * side * lateral
    gap = out - stance
    dist = math.hypot(gap[0], gap[1])
    if dist > max_reach:
        out = stance + gap * (max_reach / dist)
    return out


def widened_footholds(footholds: list[np.ndarray], starts: list[np.ndarray], phase: np.ndarray,
                      lateral: np.ndarray, min_width: float) -> list[np.ndarray]:
    """The reference's footholds with each landing foot moved sideways, where needed, to at
    least ``min_width`` m beside the other foot's foothold it lands next to (a reference that
    walks on a line or crosses its legs, which the G1's feet cannot do).

    Args:
        footholds: per foot (P_s, 2) m, xy sole centre of each contact phase (0 left, 1 right).
        starts: per foot (P_s,) int, first frame of each phase.
        phase: (T, 2) int, the phase each foot is in per frame (-1 in swing).
        lateral: (T, 2) unit xy, the reference's left direction per frame.
    """
    out = [f.copy() for f in footholds]
    landings = sorted((int(t0), s, j) for s in (0, 1) for j, t0 in enumerate(starts[s]))
    for t0, s, j in landings:
        jo = int(phase[t0, 1 - s])
        if jo < 0:
            continue
        side = 1.0 if s == 0 else -1.0
        width = (out[s][j] - out[1 - s][jo]) @ lateral[t0] * side
        if width < min_width:
            out[s][j] = out[s][j] + (min_width - width) * side * lateral[t0]
    return out
