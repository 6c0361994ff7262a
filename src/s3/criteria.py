"""The S3 paper's rollout criteria and hardware gate, thresholds in one place.

Inputs are plain trajectories at the control rate (50 Hz): the simulated pelvis height and
orientation and joint angles, and the same of the reference, plus the phase of every frame
(blend in, clip, blend out; see ``s3.stance_blend``).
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

    @property
    def gate_name(self) -> str:
        return GATE_NAMES[self.gate]


def tilt(quat_wxyz: np.ndarray) -> np.ndarray:
    """(T,) rad, angle of the body up-axis from the world vertical."""
    up = Rotation.from_quat(quat_wxyz, scalar_first=True).apply([0.0, 0.0, 1.0])
    return np.arccos(np.clip(up[:, 2], -1.0, 1.0))


def orientation_error(quat_a: np.ndarray, quat_b: np.ndarray) -> np.ndarray:
    """(T,) rad, rotation angle between two (T, 4) wxyz orientation sequences."""
    ra = Rotation.from_quat(quat_a, scalar_first=True)
    rb = Rotation.from_quat(quat_b, scalar_first=True)
    return (ra.inv() * rb).magnitude()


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
             sim_qdot: np.ndarray | None = None) -> Verdict:
    """The verdict of a rollout. Arrays are per control frame, (T,), (T, 4) wxyz, (T, 29) rad,
    (T, 29) rad/s; ``phase`` (T,) 0 blend in, 1 clip, 2 blend out. A rollout that stopped early
    (after a fall) passes shorter sim arrays; the reference arrays are cut to match."""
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
    return Verdict(
        fallen=fallen, fallen_reason="; ".join(reasons),
        time_of_fall=fall_index / fps if fallen else -1.0, failed_part=failed_part,
        upright=not fallen, tracked=tracked, tracking_error=e,
        min_pelvis_height=float(sim_height.min()), max_tilt=float(tilts.max()),
        max_joint_rate=rate, max_joint_rate_rollout=rate_sim, start_deviation=start_dev,
        above_export_floor=bool(sim_height.min() >= EXPORT_FLOOR), gate=gate)
