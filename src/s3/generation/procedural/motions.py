"""Motion primitives: each writes a segment of body channels (see ``body.Pose``) at 20 fps.

Two kinds:

- **Whole-body segments** (locomotion, jumps, postures, balance, kicks, idle) start from the
  body's current ``State`` (where it stands, its heading, where its feet are), return the
  segment's ``Pose`` and which feet are planted each frame, and leave a new ``State``.
- **Upper-body gestures** (wave, clap, punch, ...) return target arm/spine/head angles over a
  number of frames with an envelope; they are layered over whatever the legs do.

Timing uses cosine eases: their peak acceleration (pi^2/2 D/T^2) is the lowest of the smooth
point-to-point profiles, which keeps frame-to-frame velocity changes small at 20 fps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from s3 import humanml3d as hm

from s3.generation.procedural.body import (ANKLE_HEIGHT, HIP_WIDTH, TOE_ANGLE, Pose,
                                                    max_root_height)

TOE_LENGTH = float(hm.BONE_LENGTHS[[hm.L_FOOT, hm.R_FOOT]].max())

FPS = hm.FPS
DEG = np.pi / 180.0
STANCE_HALF_WIDTH = 0.5 * HIP_WIDTH + 0.02
"""m, lateral distance of each ankle from the pelvis line in a normal stance."""


def ease(u: np.ndarray) -> np.ndarray:
    """Cosine ease 0 -> 1 over u in [0, 1] (zero speed at both ends)."""
    u = np.clip(u, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * u)


def frames(seconds: float) -> int:
    return max(2, int(round(seconds * FPS)))


def envelope(n: int, rise: int) -> np.ndarray:
    """(n,) 0 -> 1 over ``rise`` frames, 1, then back to 0 over the last ``rise`` frames."""
    rise = max(1, min(rise, n // 2))
    t = np.arange(n)
    up = ease((t + 1) / rise)
    down = ease((n - t) / rise)
    return np.minimum(up, down)


def dilate(mask: np.ndarray, k: int) -> np.ndarray:
    """``mask`` grown by ``k`` frames on each side (take-off and landing impacts belong to a
    ballistic phase)."""
    out = mask.copy()
    for s in range(1, k + 1):
        out[s:] |= mask[:-s]
        out[:-s] |= mask[s:]
    return out


def _rot2(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class State:
    """Where the body is between segments: pelvis xy (m), heading (rad), ankles (2, 3) m."""

    xy: np.ndarray
    yaw: float
    ankles: np.ndarray

    @staticmethod
    def initial() -> "State":
        ankles = np.array([[0.0, STANCE_HALF_WIDTH, ANKLE_HEIGHT],
                           [0.0, -STANCE_HALF_WIDTH, ANKLE_HEIGHT]])
        return State(np.zeros(2), 0.0, ankles)


@dataclass
class Segment:
    """A whole-body segment: its pose, planted feet (T, 2) bool, and the state after it."""

    pose: Pose
    planted: np.ndarray
    end: State


def _still(state: State, n: int) -> Pose:
    pose = Pose.neutral(n)
    pose.root[:, :2] = state.xy
    pose.yaw[:] = state.yaw
    pose.ankle[:] = state.ankles
    pose.foot_yaw[:] = state.yaw
    return pose


def smooth_above(r: np.ndarray, half: int = 3) -> np.ndarray:
    """A smooth curve never below ``r``: running maximum, then running mean, same window.

    Each output sample averages maxima over windows that all contain it, so it stays >= r.
    """
    n = r.shape[0]
    pad = np.pad(r, half, mode="edge")
    high = np.max(np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1), axis=-1)
    pad = np.pad(high, half, mode="edge")
    return np.mean(np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1), axis=-1)[:n]


def _finish(pose: Pose, planted: np.ndarray, end: State, lower: np.ndarray | None = None
            ) -> Segment:
    """Pelvis height: the desired one, lowered where a foot could not reach its target
    (planted feet must stay put, swing feet must not snap the knee straight), smoothed."""
    desired = pose.root[:, 2] - (lower if lower is not None else 0.0)
    hard = max_root_height(pose, planted, margin=0.99)
    # A swing foot may lower the pelvis by up to 6 cm to keep its knee off full extension
    # (near full extension the knee whips forward at toe-off).
    soft = np.maximum(max_root_height(pose, ~planted, margin=0.95), desired - 0.06)
    # Lower the pelvis only by what reach needs, with that reduction smoothed (never less).
    reduction = desired - np.minimum(desired, np.minimum(hard, soft))
    pose.root[:, 2] = desired - smooth_above(reduction)
    return Segment(pose, planted, end)


def toe_pivot(pitch: np.ndarray) -> np.ndarray:
    """(T,) m ankle rise that keeps the toe on the floor while the foot pitches toe-down."""
    return TOE_LENGTH * (np.sin(TOE_ANGLE + pitch) - np.sin(TOE_ANGLE))


# ----------------------------------------------------------------------------------------
# whole-body segments


def idle(state: State, seconds: float, rng: np.random.Generator) -> Segment:
    """Standing with a slight breathing sway."""
    n = frames(seconds)
    pose = _still(state, n)
    t = np.arange(n) / FPS
    phase = rng.uniform(0, 2 * np.pi)
    pose.spine_pitch += 0.02 * np.sin(2 * np.pi * 0.25 * t + phase) * envelope(n, 10)
    pose.root[:, 1] += 0.008 * np.sin(2 * np.pi * 0.2 * t + phase) * envelope(n, 10)
    return _finish(pose, np.ones((n, 2), bool), state)


@dataclass(frozen=True)
class Gait:
    """Step timing and shape. step_time: s between footfalls; swing_time: s a foot is in the air;
    lift: m swing-foot clearance; bob: m pelvis vertical oscillation; flight: airborne phases."""

    step_time: float
    swing_time: float
    lift: float
    bob: float
    lean: float
    arm_swing: float
    flight: bool = False


GAITS = {
    "walk": Gait(0.58, 0.56, 0.08, 0.015, 3 * DEG, 18 * DEG),
    "stroll": Gait(0.65, 0.6, 0.07, 0.01, 2 * DEG, 12 * DEG),
    "march": Gait(0.65, 0.6, 0.18, 0.01, 0.0, 20 * DEG),
    "jog": Gait(0.38, 0.5, 0.1, 0.035, 8 * DEG, 30 * DEG, flight=True),
    "run": Gait(0.33, 0.48, 0.14, 0.05, 12 * DEG, 40 * DEG, flight=True),
    "skip": Gait(0.45, 0.55, 0.16, 0.06, 5 * DEG, 35 * DEG, flight=True),
}


def locomotion(state: State, rng: np.random.Generator, gait: Gait, *, steps: int,
               step_length: float, direction: float = 0.0, turn: float = 0.0,
               tempo: float = 1.0) -> Segment:
    """``steps`` footfalls; each moves the pelvis ``step_length`` m along ``direction`` (rad
    relative to the heading: 0 forward, pi back, +pi/2 left) while the heading turns by
    ``turn`` rad in total (curves, circles, turning in place when step_length is 0)."""
    steps = max(1, int(steps))
    step_time = gait.step_time / tempo
    swing = min(gait.swing_time / tempo, 1.8 * step_time)
    # Start on the foot that leads toward the motion (left for left-ward sidesteps).
    lead = 0 if (np.sin(direction) > 0.3 or (abs(np.sin(direction)) <= 0.3 and rng.random() < 0.5)) else 1
    if turn > 0.2 and step_length < 0.05:
        lead = 0
    elif turn < -0.2 and step_length < 0.05:
        lead = 1
    n = frames(steps * step_time + swing + 0.25)
    t = np.arange(n) / FPS
    total_time = steps * step_time + 0.5 * swing
    # Pelvis progress s(t) in 0..1 with eased start and end, heading alongside.
    s = ease(np.clip(t / total_time, 0, 1) * 1.0)
    s = 0.5 * s + 0.5 * np.clip(t / total_time, 0, 1)  # mostly constant speed, soft ends
    s = ease(s) * 0.3 + s * 0.7
    yaw = state.yaw + turn * s
    # Integrate the path: the direction of travel turns with the heading.
    heading_travel = yaw + direction
    ds = np.diff(s, prepend=0.0) * steps * step_length
    xy = state.xy + np.cumsum(np.stack([np.cos(heading_travel), np.sin(heading_travel)], -1)
                              * ds[:, None], axis=0)
    pose = _still(state, n)
    pose.root[:, :2] = xy
    pose.yaw[:] = yaw
    ankles = np.repeat(state.ankles[None], n, axis=0)
    foot_yaw = np.repeat(np.array([state.yaw, state.yaw])[None], n, axis=0)
    planted = np.ones((n, 2), bool)
    current = state.ankles.copy()
    current_yaw = np.array([state.yaw, state.yaw])
    for k in range(steps + 1):
        foot = (lead + k) % 2
        t_off = k * step_time
        if k == steps:  # closing step: bring the trailing foot beside the other
            t_off = steps * step_time
        t_land = t_off + swing
        i0, i1 = int(round(t_off * FPS)), min(n - 1, int(round(t_land * FPS)))
        # Land where the pelvis will be, offset to this foot's side of the path.
        i_ref = min(n - 1, int(round((t_land + (0.0 if k == steps else 0.5 * step_time)) * FPS)))
        side = STANCE_HALF_WIDTH if foot == 0 else -STANCE_HALF_WIDTH
        target_xy = xy[i_ref] + _rot2(yaw[i_ref]) @ np.array([0.0, side])
        target = np.array([target_xy[0], target_xy[1], ANKLE_HEIGHT])
        start = current[foot].copy()
        if i1 <= i0:
            continue
        u = (np.arange(i0, i1 + 1) - i0) / (i1 - i0)
        a = ease(u)
        seg = start[None] + (target - start)[None] * a[:, None]
        seg[:, 2] = ANKLE_HEIGHT + gait.lift * np.sin(np.pi * u) ** 2
        ankles[i0:i1 + 1, foot] = seg
        foot_yaw[i0:i1 + 1, foot] = current_yaw[foot] + (yaw[i_ref] - current_yaw[foot]) * a
        planted[i0 + 1:i1, foot] = False
        ankles[i1 + 1:, foot] = target
        foot_yaw[i1 + 1:, foot] = yaw[i_ref]
        current[foot], current_yaw[foot] = target, yaw[i_ref]
    pose.ankle, pose.foot_yaw = ankles, foot_yaw
    # Pelvis sways over the stance foot and bobs twice per stride.
    moving = envelope(n, frames(0.4))
    stance_y = np.where(planted[:, 0] & ~planted[:, 1], 1.0, np.where(planted[:, 1] & ~planted[:, 0], -1.0, 0.0))
    sway = np.convolve(stance_y, np.ones(5) / 5, mode="same") * 0.02 * moving
    pose.root[:, :2] += np.stack([-np.sin(yaw), np.cos(yaw)], -1) * sway[:, None]
    phase = 2 * np.pi * t / step_time
    pose.root[:, 2] += gait.bob * np.cos(phase) * moving - (0.02 if gait.flight else 0.0) * moving
    pose.pitch += gait.lean * moving * np.cos(direction)
    # Arms swing opposite to the legs.
    swing_arm = gait.arm_swing * np.sin(np.pi * t / step_time + (0 if lead == 0 else np.pi)) * moving
    pose.shoulder[:, 0, 0] += swing_arm
    pose.shoulder[:, 1, 0] -= swing_arm
    if gait.flight:
        pose.elbow += 60 * DEG * moving[:, None]
        both_off = ~planted[:, 0] & ~planted[:, 1]
        pose.root[:, 2] += 0.04 * both_off
    pose.ballistic = dilate(~planted.all(axis=1), 2) if gait.flight else np.zeros(n, bool)
    end = State(xy[-1].copy(), float(yaw[-1]), current.copy())
    return _finish(pose, planted, end)


def jump(state: State, rng: np.random.Generator, *, count: int = 1, height: float = 0.2,
         distance: float = 0.0, direction: float = 0.0, spread: float = 0.0,
         arms_up: bool = False, tempo: float = 1.0, one_foot: int | None = None) -> Segment:
    """``count`` jumps of ``height`` m; each travels ``distance`` m along ``direction``.

    ``spread`` m moves the feet apart and back on alternate jumps (jumping jacks, with
    ``arms_up``); ``one_foot`` (0 left, 1 right) hops on that foot with the other lifted.
    """
    g = 9.81
    flight = 2.0 * np.sqrt(2.0 * height / g)
    crouch_t, land_t = 0.4 / tempo, 0.45 / tempo
    per = crouch_t + flight + land_t
    n = frames(count * per + 0.3)
    pose = _still(state, n)
    planted = np.ones((n, 2), bool)
    t = np.arange(n) / FPS
    drop = np.zeros(n)
    lift = np.zeros(n)
    offsets = np.zeros((n, 2))  # pelvis travel (m) in the heading frame
    spread_now = np.zeros(n)
    arm = np.zeros(n)
    travel = np.array([np.cos(direction), np.sin(direction)]) * distance
    for k in range(count):
        t0 = 0.15 + k * per
        c = (t >= t0) & (t < t0 + crouch_t)
        u = (t[c] - t0) / crouch_t
        drop[c] = 0.12 * ease(u)
        f0 = t0 + crouch_t
        f = (t >= f0) & (t < f0 + flight)
        uf = (t[f] - f0)
        lift[f] = (0.5 * g * flight) * uf - 0.5 * g * uf ** 2
        drop[f] = 0.12 * (1 - ease(uf / (0.3 * flight)))
        planted[f] = False
        pu = np.clip((t - f0) / flight, 0, 1)
        l0 = f0 + flight
        lnd = (t >= l0) & (t < l0 + land_t)
        ul = (t[lnd] - l0) / land_t
        drop[lnd] = 0.12 * np.sin(np.pi * ul)
        target = spread if (spread and k % 2 == 0) else 0.0
        prev = 0.0 if k % 2 == 0 else spread
        sp = prev + (target - prev) * ease(pu)
        spread_now = np.where((t >= f0) & (t < f0 + flight), sp, spread_now)
        spread_now = np.where(t >= f0 + flight, target, spread_now)
        if arms_up:  # arms travel over the whole jump, not only the short flight
            a_prev, a_next = prev / max(spread, 1e-6), target / max(spread, 1e-6)
            ua = np.clip((t - t0) / per, 0, 1)
            arm = np.where(t >= t0, a_prev + (a_next - a_prev) * ease(ua), arm)
    for k in range(count):  # travel happens during each flight
        f0 = 0.15 + k * per + crouch_t
        offsets += ease(np.clip((t - f0) / flight, 0, 1))[:, None] * travel
    rot = _rot2(state.yaw)
    world = offsets @ rot.T
    pose.root[:, :2] = state.xy + world
    pose.root[:, 2] += lift
    for side in (0, 1):
        sign = 1.0 if side == 0 else -1.0
        lateral = (rot @ np.array([0.0, 1.0])) * sign
        pose.ankle[:, side, :2] = state.ankles[side, :2] + world + lateral * spread_now[:, None]
        pose.ankle[:, side, 2] = ANKLE_HEIGHT + lift
    if one_foot is not None:
        other = 1 - one_foot
        pose.ankle[:, other, 2] += 0.25
        pose.ankle[:, other, :2] -= (rot @ np.array([0.15, 0.0]))
        planted[:, other] = False
        pose.roll[:] = (0.06 if one_foot == 0 else -0.06) * envelope(n, 6)
        shift = (rot @ np.array([0.0, 1.0])) * (STANCE_HALF_WIDTH * (1 if one_foot == 0 else -1))
        pose.root[:, :2] += shift * envelope(n, 6)[:, None]
    calm = envelope(n, frames(0.3))  # every segment ends in the neutral upper body
    pose.elbow += 30 * DEG * calm[:, None]
    if arms_up:
        pose.shoulder[:, :, 1] = 8 * DEG + arm[:, None] * 150 * DEG
        pose.elbow[:] = 15 * DEG
    else:
        swing = np.where(lift > 0, 1.0, 0.0)
        sw = np.convolve(swing, np.hanning(11) / np.hanning(11).sum(), mode="same")
        pose.shoulder[:, :, 0] += sw[:, None] * 35 * DEG
    pose.pitch += 0.15 * drop / 0.12
    airborne = ~planted.all(axis=1) if one_foot is None else ~planted[:, one_foot]
    pose.ballistic = dilate(airborne, frames(0.3))
    end_ankles = pose.ankle[-1].copy()
    end_ankles[:, 2] = ANKLE_HEIGHT
    end = State(pose.root[-1, :2].copy(), state.yaw, end_ankles)
    # Height: crouch drops; flight lifts (feet follow); clamp for planted feet only.
    return _finish(pose, planted, end, lower=drop)


def posture(state: State, rng: np.random.Generator, kind: str, *, depth: float,
            hold: float, tempo: float = 1.0, side: int = 0, count: int = 1) -> Segment:
    """Lower the body and come back, ``count`` times: squat, crouch, sit, kneel, bend,
    pick_up, lunge (``side`` leads), bounce. ``depth`` m is the pelvis drop."""
    down = 1.0 / tempo
    per = 2 * down + hold
    n = frames(count * per + 0.3)
    pose = _still(state, n)
    t = np.arange(n) / FPS
    level = np.zeros(n)
    for k in range(count):
        t0 = 0.15 + k * per
        u_down = (t - t0) / down
        u_up = (t - t0 - down - hold) / down
        level = np.maximum(level, np.where(t < t0 + down + hold, ease(u_down), 1 - ease(u_up))
                           * ((t >= t0) & (t < t0 + per)))
    planted = np.ones((n, 2), bool)
    rot = _rot2(state.yaw)
    lower = depth * level
    if kind in ("squat", "crouch", "sit"):
        pitch = {"squat": 25, "crouch": 35, "sit": 30}[kind] * DEG
        pose.pitch += pitch * level
        pose.spine_pitch += (10 if kind != "sit" else -5) * DEG * level
        back = {"squat": 0.08, "crouch": 0.05, "sit": 0.18}[kind]
        pose.root[:, :2] -= (rot @ np.array([back, 0.0]))[None] * level[:, None]
        arms = {"squat": 80, "crouch": 30, "sit": 60}[kind] * DEG
        pose.shoulder[:, :, 0] += arms * level[:, None]
    elif kind in ("bend", "pick_up"):
        bend = (75 if kind == "pick_up" else 60) * DEG
        pose.pitch += 0.45 * bend * level
        pose.spine_pitch += 0.55 * bend * level
        pose.head_pitch += 15 * DEG * level
        pose.root[:, :2] -= (rot @ np.array([0.12, 0.0]))[None] * level[:, None]
        pose.shoulder[:, :, 0] += 35 * DEG * level[:, None]
        lower = depth * level
    elif kind == "kneel":
        knee_side = 1 - side
        pose.pitch += 5 * DEG * level
        back = rot @ np.array([-0.45, 0.0])
        pose.ankle[:, knee_side, :2] += back[None] * level[:, None]
        pose.foot_pitch[:, knee_side] += 45 * DEG * level
        pose.ankle[:, knee_side, 2] += toe_pivot(pose.foot_pitch[:, knee_side])
        fwd = rot @ np.array([0.25, 0.0])
        pose.ankle[:, side, :2] += fwd[None] * level[:, None]
        planted[:, knee_side] = level < 0.01
        pose.root[:, :2] -= (rot @ np.array([0.08, 0.0]))[None] * level[:, None]
    elif kind == "lunge":
        fwd = rot @ np.array([0.55, 0.0])
        step = ease(np.clip(level * 1.6, 0, 1))  # step out first, then sink
        sink = ease(np.clip(level * 1.6 - 0.6, 0, 1))
        pose.ankle[:, side, :2] += fwd[None] * step[:, None]
        pose.ankle[:, side, 2] += 0.06 * np.sin(np.pi * step) ** 2
        planted[:, side] = (step <= 1e-3) | (step >= 1 - 1e-3)
        pose.root[:, :2] += (rot @ np.array([0.25, 0.0]))[None] * step[:, None]
        lower = depth * sink
        pose.foot_pitch[:, 1 - side] += 30 * DEG * sink
        pose.ankle[:, 1 - side, 2] += toe_pivot(pose.foot_pitch[:, 1 - side])
    elif kind == "bounce":
        pose.shoulder[:, :, 0] += 15 * DEG * level[:, None]
    return _finish(pose, planted, state, lower=lower)


def balance(state: State, rng: np.random.Generator, *, side: int, hold: float,
            tempo: float = 1.0, knee_up: float = 0.25) -> Segment:
    """Stand on foot ``side`` (0 left, 1 right), the other lifted ``knee_up`` m, then back."""
    shift_t = 0.8 / tempo
    n = frames(2 * shift_t + hold + 0.3)
    pose = _still(state, n)
    t = np.arange(n) / FPS
    u = np.where(t < shift_t + hold, ease(t / shift_t), 1 - ease((t - shift_t - hold) / shift_t))
    lift = np.where(t < shift_t + hold, ease((t - 0.5 * shift_t) / (0.5 * shift_t)),
                    1 - ease((t - shift_t - hold) / (0.5 * shift_t)))
    rot = _rot2(state.yaw)
    sign = 1.0 if side == 0 else -1.0
    pose.root[:, :2] += (rot @ np.array([0.0, sign * STANCE_HALF_WIDTH * 0.9]))[None] * u[:, None]
    other = 1 - side
    pose.ankle[:, other, 2] += knee_up * lift
    pose.ankle[:, other, :2] += (rot @ np.array([0.05, 0.0]))[None] * lift[:, None]
    pose.shoulder[:, :, 1] += 35 * DEG * u[:, None]
    planted = np.ones((n, 2), bool)
    planted[:, other] = lift <= 0.0
    return _finish(pose, planted, state)


def kick(state: State, rng: np.random.Generator, *, side: int, count: int, height: float,
         tempo: float = 1.0) -> Segment:
    """``count`` forward kicks with leg ``side`` reaching ``height`` m ankle height."""
    per = 1.3 / tempo
    n = frames(count * per + 0.6)
    pose = _still(state, n)
    t = np.arange(n) / FPS
    rot = _rot2(state.yaw)
    other = 1 - side
    sign = 1.0 if other == 0 else -1.0
    shift = np.clip(ease(t / 0.3) - ease((t - (n / FPS - 0.35)) / 0.3), 0, 1)
    pose.root[:, :2] += (rot @ np.array([0.0, sign * STANCE_HALF_WIDTH * 0.8]))[None] * shift[:, None]
    lift = np.zeros(n)
    for k in range(count):
        t0 = 0.3 + k * per
        u = (t - t0) / per
        lift = np.maximum(lift, np.where((u >= 0) & (u <= 1), np.sin(np.pi * np.clip(u, 0, 1)) ** 2, 0))
    pose.ankle[:, side, :2] += (rot @ np.array([0.45, 0.0]))[None] * lift[:, None]
    pose.ankle[:, side, 2] += (height - ANKLE_HEIGHT) * lift
    pose.foot_pitch[:, side] -= 40 * DEG * lift
    pose.pitch -= 8 * DEG * lift
    pose.shoulder[:, :, 1] += 25 * DEG * shift[:, None]
    planted = np.ones((n, 2), bool)
    planted[:, side] = lift <= 1e-3
    return _finish(pose, planted, state)


# ----------------------------------------------------------------------------------------
# upper-body gestures: (n,) envelope and absolute targets


@dataclass
class Gesture:
    """Upper-body targets over ``n`` frames; None leaves a channel to the legs' segment.

    shoulder (n, 2, 3), elbow (n, 2), spine (n, 3) pitch/roll/yaw, head (n, 2) pitch/yaw,
    weight (n,) 0..1 blend of the targets over the base pose; arms (2,) bool which arms it uses.
    """

    shoulder: np.ndarray
    elbow: np.ndarray
    spine: np.ndarray
    head: np.ndarray
    weight: np.ndarray
    arms: tuple[bool, bool]


def _span(seconds: float) -> int:
    """Frames of a gesture: at least 2.2 s, so its 0.8-1.0 s envelopes fit."""
    return max(frames(seconds), frames(2.2))


def _gesture(n: int, arms=(True, True), rise: float = 0.8) -> Gesture:
    # 0.8 s in and out: large arm moves (150 deg) stay below ~15 m/s^2 at the wrist.
    g = Gesture(np.zeros((n, 2, 3)), np.zeros((n, 2)), np.zeros((n, 3)), np.zeros((n, 2)),
                envelope(n, frames(rise)), arms)
    g.shoulder[:, :, 1] = 8 * DEG
    g.elbow[:] = 15 * DEG
    return g


def _held(seconds: float, count: int, side: int | None) -> Gesture:
    """A gesture that moves into a held pose and out again, ``count`` times over ``seconds``."""
    n = _span(seconds)
    g = _gesture(n, (side in (None, 0), side in (None, 1)), rise=1.0)
    if count > 1:
        t = np.arange(n) / FPS
        per = n / FPS / count
        g.weight = np.sin(np.pi * ((t % per) / per)) ** 2
    return g


def _sides(side: int | None) -> list[int]:
    return [0, 1] if side is None else [side]


def gesture(kind: str, rng: np.random.Generator, *, side: int | None, count: int, tempo: float,
            amplitude: float, target: str = "") -> Gesture:
    """An upper-body gesture: wave, raise, reach_up, clap, punch, throw, golf, drum, stretch,
    hand_to (``target``: head, face, mouth, ear, chest, hip), arm_circles, flap, shake, pour,
    look_around. ``side`` None means both arms (where the gesture has a side)."""
    a = amplitude
    if kind == "wave":
        n = _span(0.8 / tempo + count * 0.5 / tempo + 0.6)
        g = _gesture(n, (side == 0, side == 1))
        t = np.arange(n) / FPS
        for s in _sides(side):
            # Upper arm out to the side, rotated outward so the bent forearm points up.
            g.shoulder[:, s] = [20 * DEG, (100 + 20 * a) * DEG, 80 * DEG]
            g.elbow[:, s] = 70 * DEG + 25 * DEG * a * np.sin(2 * np.pi * 1.6 * tempo * t)
        return g
    if kind in ("raise", "reach_up", "stretch"):
        hold = {"raise": 0.8, "reach_up": 1.0, "stretch": 1.6}[kind]
        g = _held(count * (1.6 / tempo + hold), count, side)
        for s in _sides(side):
            flex = {"raise": 150, "reach_up": 172, "stretch": 165}[kind] * DEG * min(1.0, 0.85 + 0.15 * a)
            g.shoulder[:, s] = [flex, 12 * DEG, 0.0]
            g.elbow[:, s] = 8 * DEG
        if kind == "stretch":
            g.spine[:, 0] = -8 * DEG
        return g
    if kind == "clap":
        n = _span(0.6 + count * 0.45 / tempo + 0.5)
        g = _gesture(n)
        t = np.arange(n) / FPS
        close = 0.5 + 0.5 * np.cos(2 * np.pi * t * tempo / 0.45)
        for s in (0, 1):
            g.shoulder[:, s] = np.stack([np.full(n, 70 * DEG), -8 * DEG + 35 * DEG * (1 - close),
                                         np.full(n, 0.0)], -1)
            g.elbow[:, s] = 45 * DEG
        return g
    if kind == "punch":
        n = _span(0.5 + count * 0.8 / tempo + 0.5)
        g = _gesture(n)
        t = np.arange(n) / FPS
        first = rng.integers(0, 2) if side is None else side
        for s in (0, 1):
            g.shoulder[:, s] = [60 * DEG, 10 * DEG, 0.0]
            g.elbow[:, s] = 120 * DEG
        for k in range(count):
            s = (first + k) % 2 if side is None else side
            u = (t - 0.5 - k * 0.8 / tempo) / (0.8 / tempo)
            ext = np.where((u >= 0) & (u <= 1), np.sin(np.pi * np.clip(u, 0, 1)) ** 2, 0)
            g.shoulder[:, s, 0] += 30 * DEG * ext * a
            g.shoulder[:, s, 1] -= 15 * DEG * ext
            g.elbow[:, s] -= 110 * DEG * ext * min(a, 1.0)
            g.spine[:, 2] += (-1 if s == 0 else 1) * 15 * DEG * ext
        return g
    if kind == "throw":
        s = side if side is not None else 1
        n = _span(0.6 + count * 2.8 / tempo + 0.4)
        g = _gesture(n, (s == 0, s == 1))
        t = np.arange(n) / FPS
        for k in range(count):
            u = (t - 0.4 - k * 2.8 / tempo) / (2.8 / tempo)
            inside = (u >= 0) & (u <= 1)
            cock = np.where(inside, np.sin(np.pi * np.clip(u / 0.6, 0, 1)) ** 2 * (u < 0.6), 0)
            release = np.where(inside & (u >= 0.5), np.sin(np.pi * np.clip((u - 0.5) / 0.5, 0, 1)) ** 2, 0)
            g.shoulder[:, s, 0] += (-20 * cock + 140 * release) * DEG
            g.shoulder[:, s, 1] += (80 * cock + 20 * release) * DEG
            g.elbow[:, s] += (80 * cock - 5 * release) * DEG
            g.spine[:, 2] += (1 if s == 1 else -1) * (25 * cock - 20 * release) * DEG
        return g
    if kind == "golf":
        n = _span(count * 2.6 / tempo + 0.6)
        g = _gesture(n)
        t = np.arange(n) / FPS
        twist = np.zeros(n)
        for k in range(count):
            u = (t - 0.3 - k * 2.6 / tempo) / (2.6 / tempo)
            inside = (u >= 0) & (u <= 1)
            back = np.sin(np.pi * np.clip(u / 0.5, 0, 1)) * (u < 0.5)
            through = -np.sin(np.pi * np.clip((u - 0.5) / 0.5, 0, 1)) * (u >= 0.5)
            twist += np.where(inside, back + through, 0)
        for s in (0, 1):
            g.shoulder[:, s] = np.stack([35 * DEG + 40 * DEG * np.abs(twist), np.full(n, -15 * DEG),
                                         np.zeros(n)], -1)
            g.elbow[:, s] = 15 * DEG
        g.spine[:, 0] = 25 * DEG
        g.spine[:, 2] = 70 * DEG * twist * a
        g.head[:, 0] = 20 * DEG
        return g
    if kind == "drum":
        n = _span(0.5 + max(count, 4) * 0.35 / tempo + 0.5)
        g = _gesture(n)
        t = np.arange(n) / FPS
        for s in (0, 1):
            g.shoulder[:, s] = [35 * DEG, 15 * DEG, 0.0]
            g.elbow[:, s] = 85 * DEG + 25 * DEG * a * np.sin(2 * np.pi * t * 1.5 * tempo + np.pi * s)
        return g
    if kind == "hand_to":
        presets = {  # flexion, abduction, twist, elbow (deg)
            "head": (150, 45, 0, 130), "face": (75, 5, 0, 140), "mouth": (70, 0, 0, 145),
            "ear": (70, 75, 0, 150), "chest": (45, -15, 0, 125), "hip": (-10, 35, 0, 95),
        }
        fl, ab, tw, el = presets.get(target, presets["face"])
        hold = 1.2
        g = _held(count * (1.4 / tempo + hold), count, side)
        for s in _sides(side):
            g.shoulder[:, s] = [fl * DEG, ab * DEG, tw * DEG]
            g.elbow[:, s] = el * DEG
        return g
    if kind == "arm_circles":
        n = _span(0.8 + max(count, 3) * 1.0 / tempo + 0.6)
        g = _gesture(n, (side in (None, 0), side in (None, 1)))
        t = np.arange(n) / FPS
        w = 2 * np.pi * tempo
        for s in _sides(side):
            g.shoulder[:, s] = np.stack([25 * DEG * a * np.sin(w * t), 90 * DEG + 25 * DEG * a * np.cos(w * t),
                                         np.zeros(n)], -1)
            g.elbow[:, s] = 5 * DEG
        return g
    if kind == "flap":
        n = _span(0.5 + max(count, 3) * 0.9 / tempo + 0.5)
        g = _gesture(n)
        t = np.arange(n) / FPS
        for s in (0, 1):
            g.shoulder[:, s] = np.stack([np.full(n, 5 * DEG), 55 * DEG + 30 * DEG * a * np.sin(2 * np.pi * t * tempo / 0.9),
                                         np.zeros(n)], -1)
            g.elbow[:, s] = 20 * DEG
        return g
    if kind == "shake":
        n = _span(0.5 + max(count, 4) * 0.3 / tempo + 0.5)
        g = _gesture(n, (side in (None, 0), side in (None, 1)))
        t = np.arange(n) / FPS
        for s in _sides(side):
            g.shoulder[:, s] = [40 * DEG, 20 * DEG, 0.0]
            g.elbow[:, s] = 70 * DEG + 12 * DEG * np.sin(2 * np.pi * t * tempo / 0.3)
        return g
    if kind == "pour":
        s = side if side is not None else 1
        n = _span(count * 3.0 / tempo + 0.4)
        g = _gesture(n, (s == 0, s == 1))
        t = np.arange(n) / FPS
        tilt = np.sin(np.pi * np.clip((t % (3.0 / tempo)) / (3.0 / tempo), 0, 1)) ** 2
        g.shoulder[:, s] = np.stack([np.full(n, 60 * DEG), np.full(n, 10 * DEG), 70 * DEG * tilt], -1)
        g.elbow[:, s] = 70 * DEG
        return g
    if kind == "look_around":
        n = _span(max(count, 2) * 1.8 / tempo + 0.6)
        g = _gesture(n, (False, False))
        t = np.arange(n) / FPS
        start = rng.choice([-1.0, 1.0])
        g.head[:, 1] = start * 60 * DEG * a * np.sin(2 * np.pi * t * tempo / 1.8)
        g.spine[:, 2] = start * 20 * DEG * a * np.sin(2 * np.pi * t * tempo / 1.8)
        return g
    raise ValueError(f"unknown gesture {kind!r}")


def apply_gesture(pose: Pose, g: Gesture, start: int) -> None:
    """Blend gesture ``g`` into ``pose`` from frame ``start`` on (cut at the pose's end)."""
    n = min(g.weight.shape[0], pose.root.shape[0] - start)
    if n <= 0:
        return
    w = g.weight[:n]
    sl = slice(start, start + n)
    for s in (0, 1):
        if g.arms[s]:
            pose.shoulder[sl, s] = (1 - w[:, None]) * pose.shoulder[sl, s] + w[:, None] * g.shoulder[:n, s]
            pose.elbow[sl, s] = (1 - w) * pose.elbow[sl, s] + w * g.elbow[:n, s]
    pose.spine_pitch[sl] += w * g.spine[:n, 0]
    pose.spine_roll[sl] += w * g.spine[:n, 1]
    pose.spine_yaw[sl] += w * g.spine[:n, 2]
    pose.head_pitch[sl] += w * g.head[:n, 0]
    pose.head_yaw[sl] += w * g.head[:n, 1]


def smooth_angles(pose: Pose, half: int = 2) -> None:
    """Moving-average the upper-body angle channels (FK keeps bone lengths, feet unaffected)."""
    kernel = np.ones(2 * half + 1) / (2 * half + 1)

    def run(x: np.ndarray) -> np.ndarray:
        flat = x.reshape(x.shape[0], -1)
        pad = np.pad(flat, ((half, half), (0, 0)), mode="edge")
        out = np.stack([np.convolve(pad[:, i], kernel, mode="valid") for i in range(flat.shape[1])], -1)
        return out.reshape(x.shape)

    for name in ("spine_pitch", "spine_roll", "spine_yaw", "head_pitch", "head_yaw", "shoulder", "elbow"):
        setattr(pose, name, run(getattr(pose, name)))


def concat(poses: list[Pose]) -> Pose:
    """One pose from consecutive segments (each starts where the previous ended)."""
    fields = [f for f in Pose.__dataclass_fields__]
    return Pose(**{f: np.concatenate([getattr(p, f) for p in poses], axis=0) for f in fields})
