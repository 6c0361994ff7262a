"""The ``wbc`` whole-body controller: behaviour that must never regress (with margins).

Standing still, arm motions, a deep squat, walking in place and forward walking at 0.3 m/s stay
upright and tracked, the walks with the base near the reference and on the reference's clock;
lockstep equals one at a time; a reference the controller cannot follow ends in a clean outcome;
a failing QP falls back and is counted. The real 1 m/s captures are an expected failure (known
limit, see the test's reason).
Benchmark figures (wbc vs pd on the full suite) come from ``./s3 bench wbc``.
"""

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from s3 import g1_spec
from s3.g1_model import load_g1
from s3.robot_reference import RobotReference, joint_velocities

from s3.policies import wbc as wbc_module
from s3.policies import wbc_contacts, wbc_dcm, wbc_footsteps, wbc_qp
from s3.policies.wbc import WBCPolicy
from s3.rollout import rollout_batch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "helpers"))
from reference_suite import (cmu_capture, generated, grounded, overhead, smooth,  # noqa: E402
                             squat, walk_at, wave)

FPS = 50.0


@pytest.fixture(scope="module")
def g1():
    return load_g1()


def test_stands_still_for_ten_seconds(g1):
    q = np.tile(g1_spec.DEFAULT_STANCE, (int(10 * FPS), 1))
    policy = WBCPolicy(g1)
    res = rollout_batch(g1, policy, [grounded(g1, q)])[0]
    v = res.verdict
    assert v.upright and v.tracked
    assert v.tracking_error < 0.03            # measured ~0.002 rad
    assert v.min_pelvis_height > 0.70         # nominal 0.757 m
    assert v.max_tilt < np.radians(10.0)
    assert int(policy.infeasible_count[0]) == 0
    assert res.cpu_seconds < 6.0              # ~1 s for 15 s simulated; generous for slow CI


def test_arm_motions_are_tracked_upright(g1):
    refs = [wave(g1, both=False), wave(g1, both=True), overhead(g1)]
    policy = WBCPolicy(g1)
    results = rollout_batch(g1, policy, refs)   # three robots in lockstep
    for kind, res in zip(("wave_one", "wave_both", "overhead"), results):
        v = res.verdict
        assert v.upright and v.tracked, kind
        assert v.tracking_error <= 0.15, kind  # measured 0.006 to 0.04 rad
        assert v.min_pelvis_height > 0.65, kind
    assert (policy.infeasible_count == 0).all()


def test_squats_to_045_and_stands_back_up(g1):
    ref = squat(g1, 0.45)
    assert abs(ref.base_pos[:, 2].min() - 0.45) < 0.01
    res = rollout_batch(g1, WBCPolicy(g1), [ref])[0]
    v = res.verdict
    assert v.upright and v.tracked
    assert v.min_pelvis_height < 0.53         # went down (measured ~0.47 m)
    assert res.achieved_base_pos[-1, 2] > 0.70  # and back up
    assert v.tracking_error <= 0.15


def test_unfollowable_reference_ends_in_a_clean_outcome(g1):
    # Legs thrashing at full range with the pelvis asked to lie flat: no solver exception.
    t = np.arange(int(3 * FPS)) / FPS
    q = np.tile(g1_spec.DEFAULT_STANCE, (t.size, 1))
    q[:, :12] += 1.2 * np.sin(2 * np.pi * 2.0 * t)[:, None] * np.tile([1, 1, 1, 1, 1, 1, -1, -1, -1, -1, -1, -1], (t.size, 1))
    q = np.clip(q, g1_spec.JOINT_LOWER, g1_spec.JOINT_UPPER)
    pitch = np.radians(85.0) * smooth(t, 0.0, 1.0)
    quat = Rotation.from_euler("y", pitch[:, None]).as_quat(scalar_first=True)
    ref = RobotReference(joint_pos=q, joint_vel=joint_velocities(q, FPS),
                         base_pos=np.tile([0.0, 0.0, 0.757], (t.size, 1)), base_quat=quat,
                         retargeter="test")
    res = rollout_batch(g1, WBCPolicy(g1), [ref])[0]
    assert res.verdict.fallen or not res.verdict.tracked


def test_refuses_a_model_whose_gravity_is_not_the_pendulums(g1):
    saved = g1.model.opt.gravity.copy()
    g1.model.opt.gravity[:] = (0.0, 0.0, -3.71)     # Mars
    try:
        with pytest.raises(ValueError, match="gravity"):
            WBCPolicy(g1)
    finally:
        g1.model.opt.gravity[:] = saved


def test_refuses_a_floor_that_is_not_the_plane_z0(g1):
    assert g1.floor_is_plane_z0()
    floor = g1.floor_geom_id
    g1.model.geom_pos[floor, 2] = 0.05       # a raised floor: touch heights measured from z = 0
    try:
        assert not g1.floor_is_plane_z0()
        with pytest.raises(ValueError, match="plane z = 0"):
            WBCPolicy(g1)
    finally:
        g1.model.geom_pos[floor, 2] = 0.0


def test_failed_qp_falls_back_to_pd_and_is_counted(g1, monkeypatch):
    class FailingWorkspace:     # DAQP's workspace, answering every solve with a failure
        def setup(self, H, *args):
            self.n = H.shape[0]

        def update(self, **kwargs):
            pass

        def solve(self):
            return np.full(self.n, np.nan), 0.0, -1, {}

    monkeypatch.setattr(wbc_qp.daqp, "Model", FailingWorkspace)
    policy = WBCPolicy(g1)
    q = np.tile(g1_spec.DEFAULT_STANCE, (20, 1))
    res = rollout_batch(g1, policy, [grounded(g1, q)])[0]
    ticks = res.achieved_q.shape[0]   # the tick that detects a fall issues no command
    assert ticks - 1 <= int(policy.infeasible_count[0]) <= ticks
    assert np.isfinite(res.achieved_q).all()
    assert res.verdict.fallen or res.verdict.upright   # an outcome, not an exception


def test_walks_forward_on_the_reference_clock(g1):
    policy = WBCPolicy(g1)
    res = rollout_batch(g1, policy, [walk_at(g1, 0.3)])[0]
    v = res.verdict
    assert v.upright and v.tracked
    assert v.min_pelvis_height > 0.60                 # measured ~0.70 m
    assert v.base_error_max <= 0.3                    # measured 0.13 m
    assert v.travel_ratio > 0.8                       # measured 1.45 of 1.57 m
    assert res.reference_lag == 0.0                   # the clock never pauses
    assert (policy.infeasible_count == 0).all()


def test_walks_forward_at_half_a_metre_per_second(g1):
    # The faster walk needs on-time touchdowns and footsteps moved by the full DCM error.
    res = rollout_batch(g1, WBCPolicy(g1), [walk_at(g1, 0.5)])[0]
    v = res.verdict
    assert v.upright and v.tracked
    assert v.base_error_max <= 0.3                    # measured 0.27 m
    assert v.travel_ratio > 0.8                       # measured 2.30 of 2.54 m
    assert res.reference_lag == 0.0


def test_walks_in_place_without_drifting(g1):
    res = rollout_batch(g1, WBCPolicy(g1), [generated(g1, "a person walks in place", 0)])[0]
    v = res.verdict
    assert v.upright and v.tracked
    assert v.base_error_max <= 0.1                    # measured 0.03 m
    assert res.reference_lag == 0.0


def test_walking_in_lockstep_equals_one_at_a_time(g1):
    refs = [walk_at(g1, 0.3, seconds=2.0), wave(g1, both=True, seconds=2.0)]
    together = rollout_batch(g1, WBCPolicy(g1), refs)
    for ref, res in zip(refs, together):
        alone = rollout_batch(g1, WBCPolicy(g1), [ref])[0]
        assert np.array_equal(alone.achieved_q, res.achieved_q)
        assert np.array_equal(alone.achieved_base_pos, res.achieved_base_pos)


def _capture(g1, clip):
    try:
        return cmu_capture(g1, clip, "direction")
    except FileNotFoundError as e:
        pytest.skip(f"real captures need ../shared/data/cmu: {e}")


_FALLS_16_27 = (
    "known limit (issue 13): 16_27 (direction matching): the clip starts with the right foot in "
    "the air, so the schedule swings it for 1.9 s through the blend-in; in the turn's single "
    "supports the CoP is saturated, the QP gets ~2 of the 3-5 m/s^2 forward CoM acceleration "
    "asked, tilts the pelvis 0.15 rad and lets the CoM sink 13 cm; the next swing's foot rises "
    "with the body as the CoM height task lifts it back, lands late and the robot falls at 5.1 s")


@pytest.mark.parametrize("clip", ["07_01", pytest.param(
    "16_27", marks=pytest.mark.xfail(strict=True, reason=_FALLS_16_27))])
def test_real_capture_walks_on_upright(g1, clip):
    # 07_01 starts at 1.2 m/s right after the standing blend-in: the robot lags (up to ~1.1 m)
    # but walks on and stays upright (footholds kept capturable where the correction saturates).
    res = rollout_batch(g1, WBCPolicy(g1), [_capture(g1, clip)])[0]
    assert res.verdict.upright


_BEHIND_07_01 = (
    "known limit (issue 13): 07_01 (1 m/s): the reference's pelvis goes from rest to 1.2 m/s "
    "at the clip's first frame (standing blend-in); the robot is 0.20 m behind at its first "
    "touchdown and its steps land short of the reference's, the base error reaches 1.09 m "
    "(it stays upright)")


@pytest.mark.parametrize("clip", [
    pytest.param("07_01", marks=pytest.mark.xfail(strict=True, reason=_BEHIND_07_01)),
    pytest.param("16_27", marks=pytest.mark.xfail(strict=True, reason=_FALLS_16_27))])
def test_real_capture_walks_near_the_reference(g1, clip):
    res = rollout_batch(g1, WBCPolicy(g1), [_capture(g1, clip)])[0]
    assert res.verdict.upright
    assert res.verdict.base_error_max <= 0.3


def test_capturable_foothold_keeps_the_dcm_ahead_and_inside():
    fwd, lat = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    xi = np.array([0.3, 0.0])
    # Left foot planned ahead of the DCM and to its right: moved back and out to the left.
    out = wbc_footsteps.capturable(np.array([0.4, -0.02]), xi, fwd, lat, 1.0, 0.03, 0.05)
    np.testing.assert_allclose(out, [0.27, 0.05])
    # Already capturable: unchanged.
    ok = np.array([0.2, 0.1])
    np.testing.assert_allclose(wbc_footsteps.capturable(ok, xi, fwd, lat, 1.0, 0.03, 0.05), ok)


def test_cop_projection_onto_sole_polygon():
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.5, 0.5]])
    np.testing.assert_allclose(wbc_module._into_hull(np.array([0.3, 0.6]), sq, 0.0), [0.3, 0.6])
    np.testing.assert_allclose(wbc_module._into_hull(np.array([2.0, 0.5]), sq, 0.0), [1.0, 0.5])
    # A yawed sole: a point inside its world box but outside the sole lands on the sole's edge.
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    sole = np.array([[-0.1, -0.02], [0.1, -0.02], [0.1, 0.02], [-0.1, 0.02]]) @ np.array([[c, s], [-s, c]])
    p = wbc_module._into_hull(np.array([0.06, -0.06]), sole, 0.0)
    assert abs(p @ np.array([-s, c])) <= 0.02 + 1e-9      # within the sole's half width


def test_contact_schedule_has_no_flight_in_a_walk_and_keeps_a_jump():
    fps, t = 50.0, 100
    k = np.arange(t)
    # Feet alternately swing 6 cm high at 2.5 m/s, on a floor that rises 5 cm over the clip.
    lift = np.stack([np.sin(np.pi * (k % 50) / 25.0) * ((k % 50) < 25),
                     np.sin(np.pi * ((k + 25) % 50) / 25.0) * (((k + 25) % 50) < 25)], axis=1)
    sole = 0.0005 * k[:, None] + 0.06 * lift
    vel = np.zeros((t, 2, 3))
    vel[..., 0] = 2.5 * (lift > 0.05)
    contact = wbc_contacts.contact_schedule(sole, vel, fps, wbc_contacts.ContactScheduleConfig())
    assert contact.any(axis=1).all()                      # a walk never flies
    assert (~contact[lift[:, 0] > 0.5, 0]).all()          # high, fast swing feet do swing
    jump = np.concatenate([np.zeros((40, 2)), np.full((10, 2), 0.2), np.zeros((40, 2))])
    flight = wbc_contacts.contact_schedule(jump, np.zeros((90, 2, 3)), fps,
                                           wbc_contacts.ContactScheduleConfig())
    assert (~flight[40:50]).all() and flight[:40].all() and flight[50:].all()


def test_contact_phases_number_each_stance():
    c = np.array([[1, 1], [1, 0], [0, 0], [0, 1], [1, 1], [1, 0]], dtype=bool)
    phase, upcoming, starts = wbc_contacts.contact_phases(c)
    np.testing.assert_array_equal(phase[:, 0], [0, 0, -1, -1, 1, 1])
    np.testing.assert_array_equal(upcoming[:, 1], [0, 1, 1, 1, 1, 2])
    np.testing.assert_array_equal(starts[1], [0, 3])
    np.testing.assert_array_equal(wbc_contacts.next_touchdown(c)[:, 1], [0, 3, 3, 3, 4, 6])


def test_dcm_preview_is_the_bounded_lipm_solution():
    rng = np.random.default_rng(0)
    cop = rng.uniform(-0.2, 0.2, size=(60, 2))
    omega, fps = 3.6, 50.0
    xi = wbc_dcm.preview_dcm(cop, omega, fps)
    np.testing.assert_allclose(xi, wbc_dcm.reference_dcm(cop, np.full(60, omega), fps), atol=1e-12)
    # Exact for a CoP held over each frame: xi_{k+1} = p_k + (xi_k - p_k) exp(omega dt).
    np.testing.assert_allclose(xi[1:], cop[:-1] + (xi[:-1] - cop[:-1]) * np.exp(omega / fps), atol=1e-12)
    np.testing.assert_allclose(wbc_dcm.preview_dcm(np.ones((30, 2)), omega, fps), 1.0)


def test_footstep_helpers():
    corr = wbc_footsteps.step_correction(np.array([0.5, 0.0]), np.array([0.0, 0.1]), 1.1, 0.25)
    np.testing.assert_allclose(corr, [0.25, -0.11])
    lift, hold = np.array([0.0, 0.1]), np.array([0.4, 0.2])
    p0, v0 = wbc_footsteps.swing_path(lift, hold, 0.0, 0.4, 0.8)
    p1, v1 = wbc_footsteps.swing_path(lift, hold, 0.9, 0.4, 0.8)
    np.testing.assert_allclose(p0, lift)
    np.testing.assert_allclose(p1, hold)
    np.testing.assert_allclose([v0, v1], 0.0)
    lat = np.array([0.0, 1.0])
    kept = wbc_footsteps.keep_clear(np.array([0.3, -0.05]), np.zeros(2), lat, 1.0, 0.16, 0.6)
    np.testing.assert_allclose(kept, [0.3, 0.16])          # the left foot kept left of the right
    far = wbc_footsteps.keep_clear(np.array([1.0, 0.2]), np.zeros(2), lat, 1.0, 0.16, 0.6)
    assert abs(np.linalg.norm(far) - 0.6) < 1e-12


def test_swing_height_is_down_before_the_scheduled_touchdown():
    # Peak at half the airborne part, on the floor at ``land``, ``depth`` below it at touchdown.
    z_mid, v_mid = wbc_footsteps.swing_height(0.425, 0.4, 0.08, 0.85, 0.03)
    assert abs(z_mid - 0.08) < 1e-12 and abs(v_mid) < 1e-12
    z_land, _ = wbc_footsteps.swing_height(0.85, 0.4, 0.08, 0.85, 0.03)
    assert abs(z_land) < 1e-12
    z_td, v_td = wbc_footsteps.swing_height(1.0, 0.4, 0.08, 0.85, 0.03)
    assert abs(z_td + 0.03) < 1e-12 and abs(v_td) < 1e-12
    z_rise, v_rise = wbc_footsteps.swing_height(0.1, 0.4, 0.08, 0.85, 0.03)
    assert 0.0 < z_rise < 0.08 and v_rise > 0.0
