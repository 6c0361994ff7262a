"""The S3 paper's rollout criteria and hardware gate, and a stricter criterion that also
judges where the robot went; thresholds in one place.

Inputs are plain trajectories at the control rate (50 Hz): the simulated pelvis position and
orientation and joint angles, and the same of the reference, plus the phase of every frame
(blend in, clip, blend out; see ``s3.stance_blend``). Simulated frame k is compared with
timeline frame k: a controller that lets its own reference clock fall behind is judged on the
clock the operator sees.

The paper's criteria (``tracked``, ``gate``) are exactly the paper's: they never look at the
horizontal pelvis position, so a robot that stands still while its reference walks away is
"tracked". The strict criterion (``tracked_strict``, ``gate_strict``) adds base tracking: the
horizontal pelvis stays within ``STRICT_BASE_ERROR`` of the reference's and the heading within
``STRICT_HEADING_ERROR``; a rollout that is not strictly tracked is REJECT under it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from s3 import g1_spec

# Fallen
FALL_PELVIS_HEIGHT = 0.25        # m: pelvis below this
FALL_TILT = np.radians(60.0)     # rad: up-axis tilt above this
FALL_DROP = 0.30                 # m below the reference pelvis ...
FALL_DROP_SECONDS = 0.5          # ... for longer than this
# Tracked
TRACK_DROP = 0.30                # m: never this far below the reference pelvis
TRACK_ORIENTATION = np.radians(45.0)  # rad: pelvis orientation error bound
TRACK_JOINT_ERROR = 0.3          # rad: mean joint error bound
# Gate
GATE_START_DEVIATION = 0.6       # rad: first reference frame vs the standing pose
GATE_JOINT_RATE = 8.0            # rad/s
EXPORT_FLOOR = 0.5               # m: the simulated pelvis stays above this for export
# Strict criterion (S3's, not the paper's): base tracking
STRICT_BASE_ERROR = 0.30         # m: horizontal pelvis error bound, every frame that ran
STRICT_HEADING_ERROR = np.radians(30.0)  # rad: heading (yaw) error bound, every frame
TRAVEL_MIN_ASKED = 0.50          # m: below this the travel ratio is undefined (NaN): a clip that
                                 # asks less is not locomotion (a squat shifts the pelvis 0.2 m)
TRAVEL_SMOOTHING_SECONDS = 1.0   # s: paths are averaged over this window first (a gait cycle:
                                 # the pelvis's step-to-step sway is not travel)

PASS, CAUTION, REJECT = 0, 1, 2
GATE_NAMES = ("PASS", "CAUTION", "REJECT")


@dataclass
class Verdict:
    """The criteria evaluated on one rollout (see the module constants for thresholds).

    tracking_error: rad, mean |q_sim - q_ref| over the 29 joints and the clip frames. The paper
        writes an L1 norm over joints averaged over time, but its reported values (0.13 to 0.18
        rad) are those of the per-joint mean, so the mean it is. A rollout that fell before the
        clip began is measured over the frames that ran (its gate is REJECT anyway).
    start_deviation: rad, L2 norm over the 29 joints of the reference's first clip frame minus
        the default stance. The paper does not name the norm; L2 is the usual distance between
        poses and is what makes its map's average first-frame deviation (0.69 rad) plausible.
    max_joint_rate: rad/s, of the reference's clip. The gate uses the reference's rate: it is a
        property of the motion known before execution and is not inflated by simulation noise.
        ``max_joint_rate_rollout`` is the simulated one, reported beside it.
    base_error_mean, base_error_max: m, horizontal distance between the simulated and the
        reference pelvis, mean over the clip frames and max over every frame that ran.
    heading_error_max: rad, largest heading (yaw) difference over every frame that ran.
    travel_asked, travel_achieved: m, horizontal pelvis path length over the clip, of the
        reference and of the rollout (averaged over ``TRAVEL_SMOOTHING_SECONDS``).
    tracked_strict, gate_strict: the strict criterion (module doc); NaN base fields (no base
        positions given) fail it.
    """

    fallen: bool
    fallen_reason: str
    time_of_fall: float
    failed_part: str
    upright: bool
    tracked: bool
    tracking_error: float
    min_pelvis_height: float
    max_tilt: float
    max_joint_rate: float
    max_joint_rate_rollout: float
    start_deviation: float
    above_export_floor: bool
    gate: int
    base_error_mean: float = float("nan")
    base_error_max: float = float("nan")
    heading_error_max: float = float("nan")
    travel_asked: float = float("nan")
    travel_achieved: float = float("nan")
    tracked_strict: bool = False
    gate_strict: int = REJECT

    @property
    def gate_name(self) -> str:
        return GATE_NAMES[self.gate]

    @property
    def travel_ratio(self) -> float:
        """Travel achieved over travel asked (NaN when less than ``TRAVEL_MIN_ASKED`` was asked)."""
        return travel_ratio(self.travel_asked, self.travel_achieved)


def travel_ratio(asked: float, achieved: float) -> float:
    """``achieved / asked``, NaN when ``asked`` is below ``TRAVEL_MIN_ASKED`` m or unknown."""
    if not np.isfinite(asked) or asked < TRAVEL_MIN_ASKED:
        return float("nan")
    return float(achieved / asked)


def tilt(quat_wxyz: np.ndarray) -> np.ndarray:
    """(T,) rad, angle of the body up-axis from the world vertical."""
    up = Rotation.from_quat(quat_wxyz, scalar_first=True).apply([0.0, 0.0, 1.0])
    return np.arccos(np.clip(up[:, 2], -1.0, 1.0))


def orientation_error(quat_a: np.ndarray, quat_b: np.ndarray) -> np.ndarray:
    """(T,) rad, rotation angle between two (T, 4) wxyz orientation sequences."""
    ra = Rotation.from_quat(quat_a, scalar_first=True)
    rb = Rotation.from_quat(quat_b, scalar_first=True)
    return (ra.inv() * rb).magnitude()


def heading(quat_wxyz: np.ndarray) -> np.ndarray:
    """(T,) rad, yaw of the body x-axis projected on the floor (world z up)."""
    fwd = Rotation.from_quat(quat_wxyz, scalar_first=True).apply([1.0, 0.0, 0.0])
    return np.arctan2(fwd[:, 1], fwd[:, 0])


def heading_error(quat_a: np.ndarray, quat_b: np.ndarray) -> np.ndarray:
    """(T,) rad in [0, pi], the difference of the headings of two wxyz sequences."""
    d = heading(quat_a) - heading(quat_b)
    return np.abs(np.arctan2(np.sin(d), np.cos(d)))


def path_length(xy: np.ndarray, fps: float) -> float:
    """m, length of the horizontal path (T, 2) after a moving average over
    ``TRAVEL_SMOOTHING_SECONDS`` (a path shorter than the window: its end-to-end distance)."""
    xy = np.asarray(xy, dtype=np.float64)
    w = max(int(round(TRAVEL_SMOOTHING_SECONDS * fps)), 1)
    if xy.shape[0] < 2:
        return 0.0
    if xy.shape[0] <= w:
        return float(np.linalg.norm(xy[-1] - xy[0]))
    kernel = np.ones(w) / w
    smooth = np.stack([np.convolve(xy[:, j], kernel, mode="valid") for j in range(2)], axis=1)
    return float(np.linalg.norm(np.diff(smooth, axis=0), axis=1).sum())


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """(length, end index exclusive) of the longest run of True."""
    best, best_end, run = 0, 0, 0
    for i, m in enumerate(mask):
        run = run + 1 if m else 0
        if run > best:
            best, best_end = run, i + 1
    return best, best_end


def evaluate(sim_height: np.ndarray, sim_quat: np.ndarray, sim_q: np.ndarray,
             ref_height: np.ndarray, ref_quat: np.ndarray, ref_q: np.ndarray,
             ref_qdot: np.ndarray, phase: np.ndarray, fps: float,
             sim_qdot: np.ndarray | None = None, sim_xy: np.ndarray | None = None,
             ref_xy: np.ndarray | None = None) -> Verdict:
    """The verdict of a rollout. Arrays are per control frame, (T,), (T, 4) wxyz, (T, 29) rad,
    (T, 29) rad/s; ``phase`` (T,) 0 blend in, 1 clip, 2 blend out; ``sim_xy``, ``ref_xy``
    (T, 2) m, horizontal pelvis positions in the world frame (without them the base-tracking
    fields are NaN and the strict criterion fails). A rollout that stopped early (after a fall)
    passes shorter sim arrays; the reference arrays are cut to match."""
    n = sim_height.shape[0]
    # Properties of the reference itself use all of it, even when the rollout stopped early.
    full_clip = phase == 1
    first_clip = int(np.flatnonzero(full_clip)[0]) if full_clip.any() else 0
    start_dev = float(np.linalg.norm(ref_q[first_clip] - g1_spec.DEFAULT_STANCE))
    rate = float(np.abs(ref_qdot[full_clip]).max()) if full_clip.any() else float(np.abs(ref_qdot).max())
    ref_height, ref_quat, ref_q, phase = ref_height[:n], ref_quat[:n], ref_q[:n], phase[:n]
    clip = phase == 1
    tilts = tilt(sim_quat)
    drop = ref_height - sim_height
    reasons, fall_index = [], n
    below = np.flatnonzero(sim_height < FALL_PELVIS_HEIGHT)
    if below.size:
        reasons.append(f"pelvis below {FALL_PELVIS_HEIGHT:.2f} m")
        fall_index = min(fall_index, int(below[0]))
    tilted = np.flatnonzero(tilts > FALL_TILT)
    if tilted.size:
        reasons.append(f"tilt above {np.degrees(FALL_TILT):.0f} deg")
        fall_index = min(fall_index, int(tilted[0]))
    run, end = _longest_run(drop > FALL_DROP)
    if run / fps > FALL_DROP_SECONDS:
        reasons.append(f"more than {FALL_DROP:.2f} m below the reference pelvis for "
                       f"{run / fps:.2f} s")
        fall_index = min(fall_index, end - run + int(np.ceil(FALL_DROP_SECONDS * fps)))
    fallen = bool(reasons)
    joint_err = np.abs(sim_q - ref_q[:, : sim_q.shape[1]])
    e = float(joint_err[clip].mean()) if clip.any() else float(joint_err.mean())
    orient = orientation_error(sim_quat, ref_quat)
    tracked = bool(drop.max() <= TRACK_DROP and orient.max() <= TRACK_ORIENTATION
                   and e < TRACK_JOINT_ERROR and not fallen)
    rate_sim = float(np.abs(sim_qdot[clip[: sim_qdot.shape[0]]]).max()) if (
        sim_qdot is not None and clip[: sim_qdot.shape[0]].any()) else 0.0
    failed_part = ""
    if fallen:
        failed_part = ("blend_in", "clip", "blend_out")[int(phase[min(fall_index, n - 1)])]
    elif not tracked:
        bad = (drop > TRACK_DROP) | (orient > TRACK_ORIENTATION)
        idx = int(np.flatnonzero(bad)[0]) if bad.any() else min(first_clip, n - 1)
        failed_part = ("blend_in", "clip", "blend_out")[int(phase[idx])]
    gate = REJECT if fallen else (
        CAUTION if start_dev > GATE_START_DEVIATION or rate > GATE_JOINT_RATE else PASS)
    base = _base_tracking(sim_xy, ref_xy, sim_quat, ref_quat, full_clip, clip, fps, n)
    tracked_strict = bool(tracked and base["base_error_max"] <= STRICT_BASE_ERROR
                          and base["heading_error_max"] <= STRICT_HEADING_ERROR)
    return Verdict(
        fallen=fallen, fallen_reason="; ".join(reasons),
        time_of_fall=fall_index / fps if fallen else -1.0, failed_part=failed_part,
        upright=not fallen, tracked=tracked, tracking_error=e,
        min_pelvis_height=float(sim_height.min()), max_tilt=float(tilts.max()),
        max_joint_rate=rate, max_joint_rate_rollout=rate_sim, start_deviation=start_dev,
        above_export_floor=bool(sim_height.min() >= EXPORT_FLOOR), gate=gate,
        tracked_strict=tracked_strict, gate_strict=gate if tracked_strict else REJECT, **base)


def _base_tracking(sim_xy: np.ndarray | None, ref_xy: np.ndarray | None, sim_quat: np.ndarray,
                   ref_quat: np.ndarray, full_clip: np.ndarray, clip: np.ndarray, fps: float,
                   n: int) -> dict[str, float]:
    """Base-tracking fields of the verdict. Errors over the ``n`` frames that ran (mean over the
    clip frames among them); travel asked over the whole clip of the reference, achieved over
    the clip frames that ran."""
    nan = float("nan")
    if sim_xy is None or ref_xy is None:
        return dict(base_error_mean=nan, base_error_max=nan, heading_error_max=nan,
                    travel_asked=nan, travel_achieved=nan)
    err = np.linalg.norm(np.asarray(sim_xy)[:n] - np.asarray(ref_xy)[:n], axis=1)
    frames = clip if clip.any() else np.ones(n, dtype=bool)
    ran_clip = np.flatnonzero(clip)
    return dict(
        base_error_mean=float(err[frames].mean()), base_error_max=float(err.max()),
        heading_error_max=float(heading_error(sim_quat, ref_quat[:n]).max()),
        travel_asked=path_length(np.asarray(ref_xy)[full_clip], fps),
        travel_achieved=path_length(np.asarray(sim_xy)[:n][ran_clip], fps))
