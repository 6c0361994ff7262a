"""The paper's criteria and gate, on hand-built trajectories on both sides of every threshold."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from s3 import criteria, g1_spec

FPS = 50.0
T = 200


def quat_tilt(deg):
    return Rotation.from_euler("Y", np.full((T, 1), deg), degrees=True).as_quat(scalar_first=True)


def run(sim_h=0.75, ref_h=0.75, sim_tilt=0.0, ref_tilt=0.0, q_err=0.0, start=None, rate=0.0,
        phase=None):
    sim_h = np.broadcast_to(np.asarray(sim_h, float), (T,)).copy()
    ref_h = np.broadcast_to(np.asarray(ref_h, float), (T,)).copy()
    ref_q = np.tile(g1_spec.DEFAULT_STANCE, (T, 1))
    if start is not None:
        ref_q[:] = start
    ref_qdot = np.zeros((T, 29))
    ref_qdot[100, 3] = rate
    sim_q = ref_q + q_err
    phase = np.ones(T, dtype=int) if phase is None else phase
    return criteria.evaluate(sim_h, quat_tilt(sim_tilt), sim_q, ref_h, quat_tilt(ref_tilt), ref_q,
                             ref_qdot, phase, FPS)


def test_upright_tracking_passes():
    v = run()
    assert v.upright and v.tracked and v.gate == criteria.PASS and v.above_export_floor
    assert v.time_of_fall == -1.0 and v.failed_part == ""


@pytest.mark.parametrize("height, fallen", [(0.26, False), (0.24, True)])
def test_pelvis_height_threshold(height, fallen):
    h = np.full(T, 0.75)
    h[150:] = height
    v = run(sim_h=h, ref_h=np.full(T, height + 0.05))  # reference goes low too: no drop fall
    assert v.fallen is fallen
    if fallen:
        assert "pelvis below 0.25" in v.fallen_reason and v.gate == criteria.REJECT
        assert v.time_of_fall == pytest.approx(150 / FPS)


@pytest.mark.parametrize("deg, fallen", [(59.0, False), (61.0, True)])
def test_tilt_threshold(deg, fallen):
    v = run(sim_tilt=deg, ref_tilt=deg)
    assert v.fallen is fallen
    assert v.max_tilt == pytest.approx(np.radians(deg), abs=1e-6)


@pytest.mark.parametrize("seconds, fallen", [(0.48, False), (0.52, True)])
def test_drop_below_reference_for_half_a_second(seconds, fallen):
    h = np.full(T, 0.75)
    n = int(round(seconds * FPS))
    h[50:50 + n] = 0.75 - 0.31
    v = run(sim_h=h)
    assert v.fallen is fallen
    assert not v.tracked  # 0.31 m below the reference is never tracked


@pytest.mark.parametrize("drop, tracked", [(0.29, True), (0.31, False)])
def test_tracked_drop_bound(drop, tracked):
    h = np.full(T, 0.75)
    h[50:55] = 0.75 - drop  # short: not a fall
    assert run(sim_h=h).tracked is tracked


@pytest.mark.parametrize("deg, tracked", [(44.0, True), (46.0, False)])
def test_tracked_orientation_bound(deg, tracked):
    v = run(sim_tilt=deg, ref_tilt=0.0)
    assert v.tracked is tracked and v.upright


@pytest.mark.parametrize("err, tracked", [(0.29, True), (0.31, False)])
def test_tracked_joint_error_and_e(err, tracked):
    v = run(q_err=err)
    assert v.tracked is tracked
    assert v.tracking_error == pytest.approx(err)  # per-joint mean, not a sum over joints


def test_e_is_measured_on_the_clip_only():
    phase = np.r_[np.zeros(50, int), np.ones(100, int), np.full(50, 2)]
    sim_q_err = np.zeros((T, 29))
    sim_q_err[:50] = 1.0  # bad blend-in, perfect clip
    ref_q = np.tile(g1_spec.DEFAULT_STANCE, (T, 1))
    v = criteria.evaluate(np.full(T, 0.75), quat_tilt(0), ref_q + sim_q_err, np.full(T, 0.75),
                          quat_tilt(0), ref_q, np.zeros((T, 29)), phase, FPS)
    assert v.tracking_error == 0.0


@pytest.mark.parametrize("offset, gate", [(0.59, criteria.PASS), (0.61, criteria.CAUTION)])
def test_gate_start_deviation(offset, gate):
    start = g1_spec.DEFAULT_STANCE.copy()
    start[15] += offset  # L2 norm = offset
    v = run(start=start)
    assert v.gate == gate and v.start_deviation == pytest.approx(offset)


@pytest.mark.parametrize("rate, gate", [(7.9, criteria.PASS), (8.1, criteria.CAUTION)])
def test_gate_joint_rate(rate, gate):
    v = run(rate=rate)
    assert v.gate == gate and v.max_joint_rate == pytest.approx(rate)


@pytest.mark.parametrize("height, ok", [(0.51, True), (0.49, False)])
def test_export_floor(height, ok):
    h = np.full(T, 0.75)
    h[100] = height
    assert run(sim_h=h, ref_h=h).above_export_floor is ok


def test_failed_part_is_named():
    phase = np.r_[np.zeros(50, int), np.ones(100, int), np.full(50, 2)]
    h = np.full(T, 0.75)
    h[170:] = 0.2
    v = run(sim_h=h, phase=phase)
    assert v.fallen and v.failed_part == "blend_out"


# --- base tracking and the strict criterion -----------------------------------------------

def walk_xy(speed: float, seconds_stalled: float = 0.0) -> np.ndarray:
    """(T, 2) m, a pelvis walking along +x at ``speed`` m/s after standing ``seconds_stalled``."""
    t = np.arange(T) / FPS
    return np.stack([speed * np.clip(t - seconds_stalled, 0.0, None), np.zeros(T)], axis=1)


def run_base(sim_xy, ref_xy, sim_yaw=0.0, ref_yaw=0.0, **kw):
    yaw = lambda deg: Rotation.from_euler("Z", np.full((T, 1), deg),  # noqa: E731
                                          degrees=True).as_quat(scalar_first=True)
    ref_q = np.tile(g1_spec.DEFAULT_STANCE, (T, 1))
    return criteria.evaluate(np.full(T, 0.75), yaw(sim_yaw), ref_q, np.full(T, 0.75), yaw(ref_yaw),
                             ref_q, np.zeros((T, 29)), np.ones(T, dtype=int), FPS,
                             sim_xy=sim_xy, ref_xy=ref_xy, **kw)


def test_a_robot_that_stands_while_its_reference_walks_is_tracked_by_the_paper_only():
    v = run_base(sim_xy=np.zeros((T, 2)), ref_xy=walk_xy(0.5))  # 4 s at 0.5 m/s: 2 m behind
    assert v.tracked and v.gate == criteria.PASS          # the paper never looks at the base
    assert not v.tracked_strict and v.gate_strict == criteria.REJECT
    assert v.base_error_max == pytest.approx(0.5 * (T - 1) / FPS, rel=1e-9)
    assert v.travel_achieved == pytest.approx(0.0, abs=1e-12)
    assert v.travel_ratio == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("stall, strict", [(0.55, True), (0.65, False)])
def test_strict_base_error_bound(stall, strict):
    # Standing ``stall`` s at 0.5 m/s, then walking at the reference's speed: a constant lag.
    v = run_base(sim_xy=walk_xy(0.5, stall), ref_xy=walk_xy(0.5))
    assert v.base_error_max == pytest.approx(0.5 * stall, abs=1e-9)
    assert v.tracked_strict is strict and (v.gate_strict == criteria.PASS) is strict
    assert v.gate == criteria.PASS


@pytest.mark.parametrize("deg, strict", [(29.0, True), (31.0, False)])
def test_strict_heading_bound(deg, strict):
    v = run_base(sim_xy=np.zeros((T, 2)), ref_xy=np.zeros((T, 2)), sim_yaw=deg)
    assert v.heading_error_max == pytest.approx(np.radians(deg), abs=1e-9)
    assert v.tracked_strict is strict and v.tracked  # 31 deg is within the paper's 45


def test_heading_error_wraps_around_pi():
    v = run_base(sim_xy=np.zeros((T, 2)), ref_xy=np.zeros((T, 2)), sim_yaw=179.0, ref_yaw=-179.0)
    assert v.heading_error_max == pytest.approx(np.radians(2.0), abs=1e-9)


def test_travel_ignores_step_sway_and_counts_a_walk():
    ref = walk_xy(0.5)
    sway = ref + np.stack([np.zeros(T), 0.04 * np.sin(2 * np.pi * 1.0 * np.arange(T) / FPS)], axis=1)
    v = run_base(sim_xy=sway, ref_xy=ref)
    assert v.travel_ratio == pytest.approx(1.0, abs=0.02)
    in_place = run_base(sim_xy=sway - ref, ref_xy=np.zeros((T, 2)))
    assert np.isnan(in_place.travel_ratio) and in_place.travel_achieved < 0.02


def test_without_base_positions_the_strict_criterion_fails():
    v = run()
    assert v.tracked and np.isnan(v.base_error_max) and not v.tracked_strict
    assert v.gate_strict == criteria.REJECT


def test_a_fallen_rollout_is_rejected_by_both():
    h = np.full(T, 0.75)
    h[150:] = 0.2
    ref_q = np.tile(g1_spec.DEFAULT_STANCE, (T, 1))
    quat = quat_tilt(0.0)
    v = criteria.evaluate(h, quat, ref_q, np.full(T, 0.75), quat, ref_q, np.zeros((T, 29)),
                          np.ones(T, dtype=int), FPS, sim_xy=np.zeros((T, 2)),
                          ref_xy=np.zeros((T, 2)))
    assert v.gate == criteria.REJECT and v.gate_strict == criteria.REJECT
