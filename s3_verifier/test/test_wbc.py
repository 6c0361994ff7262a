"""The ``wbc`` whole-body controller: behaviour that must never regress (with margins).

Standing still, arm motions, a deep squat and forward walking (0.3 and 0.5 m/s) stay upright and
tracked; a reference the controller cannot follow ends in a clean outcome; a failing QP falls
back and is counted.
Benchmark figures (wbc vs pd on the full suite) come from ``./s3 bench wbc``.
"""

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from s3 import g1_spec
from s3.g1_model import load_g1
from s3.robot_reference import RobotReference, joint_velocities

from s3_verifier.policies import wbc as wbc_module
from s3_verifier.policies.wbc import WBCPolicy
from s3_verifier.rollout import rollout_batch

FPS = 50.0
J = {n: i for i, n in enumerate(g1_spec.JOINT_NAMES)}


@pytest.fixture(scope="module")
def g1():
    return load_g1()


def _ramp(t, t0, t1):
    u = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * u)


def _grounded(g1, q, quat=None):
    """Reference with the pelvis placed so the soles touch z = 0, feet centred on the origin."""
    t = q.shape[0]
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (t, 1)) if quat is None else quat
    m, d = g1.model, mujoco.MjData(g1.model)
    base = np.zeros((t, 3))
    for k in range(t):
        d.qpos[:] = 0.0
        d.qpos[3:7] = quat[k]
        d.qpos[g1.qpos_adr] = q[k]
        mujoco.mj_kinematics(m, d)
        low = min(d.geom_xpos[g][2] - m.geom_size[g][0] for s in g1.foot_geom_ids for g in s)
        mid = 0.5 * (d.xpos[g1.foot_ids[0]] + d.xpos[g1.foot_ids[1]])
        base[k] = (-mid[0], -mid[1], -low)
    return RobotReference(joint_pos=q, joint_vel=joint_velocities(q, FPS), base_pos=base,
                          base_quat=quat, retargeter="test")


def _arms(g1, kind, seconds=5.0):
    t = np.arange(int(seconds * FPS)) / FPS
    q = np.tile(g1_spec.DEFAULT_STANCE, (t.size, 1))
    up = _ramp(t, 0.0, 1.5) * (1.0 - _ramp(t, seconds - 1.5, seconds))
    osc = up * np.sin(2.0 * np.pi * np.clip(t - 1.0, 0.0, None))
    sides = {"wave_one": [("right", -1.0)], "wave_both": [("right", -1.0), ("left", 1.0)],
             "overhead": [("right", -1.0), ("left", 1.0)]}[kind]
    for side, sign in sides:
        if kind == "overhead":
            q[:, J[f"{side}_shoulder_pitch_joint"]] += -2.9 * up
            q[:, J[f"{side}_elbow_joint"]] += -0.5 * up
        else:
            q[:, J[f"{side}_shoulder_pitch_joint"]] += -1.2 * up
            q[:, J[f"{side}_shoulder_roll_joint"]] += sign * 1.0 * up
            q[:, J[f"{side}_elbow_joint"]] += -0.3 * up + 0.45 * osc
    return _grounded(g1, q)


def _squat(g1, height=0.45, seconds=5.0):
    knee0 = g1_spec.DEFAULT_STANCE[J["left_knee_joint"]]
    hip0 = g1_spec.DEFAULT_STANCE[J["left_hip_pitch_joint"]]

    def pose(knee):
        lean = 0.3 * (knee - knee0) / (2.0 - knee0)
        q = g1_spec.DEFAULT_STANCE.copy()
        hip = hip0 * knee / knee0 - lean
        for side in ("left", "right"):
            q[J[f"{side}_knee_joint"]] = knee
            q[J[f"{side}_hip_pitch_joint"]] = hip
            q[J[f"{side}_ankle_pitch_joint"]] = -(knee + hip + lean)
        return q, lean

    def height_at(knee):
        q, lean = pose(knee)
        quat = Rotation.from_euler("y", [[lean]]).as_quat(scalar_first=True)
        return _grounded(g1, q[None], quat).base_pos[0, 2]

    lo, hi = knee0, 2.4
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if height_at(mid) > height else (lo, mid)
    t = np.arange(int(seconds * FPS)) / FPS
    w = _ramp(t, 0.2, 2.2) * (1.0 - _ramp(t, 2.8, 4.8))
    poses = [pose(knee0 + (lo - knee0) * x) for x in w]
    q = np.stack([p[0] for p in poses])
    quat = Rotation.from_euler("y", np.array([p[1] for p in poses])[:, None]).as_quat(scalar_first=True)
    return _grounded(g1, q, quat)


def test_stands_still_for_ten_seconds(g1):
    q = np.tile(g1_spec.DEFAULT_STANCE, (int(10 * FPS), 1))
    policy = WBCPolicy(g1)
    res = rollout_batch(g1, policy, [_grounded(g1, q)])[0]
    v = res.verdict
    assert v.upright and v.tracked
    assert v.tracking_error < 0.03            # measured ~0.002 rad
    assert v.min_pelvis_height > 0.70         # nominal 0.757 m
    assert v.max_tilt < np.radians(10.0)
    assert int(policy.infeasible_count[0]) == 0
    assert res.cpu_seconds < 6.0              # ~1 s for 15 s simulated; generous for slow CI


def test_arm_motions_are_tracked_upright(g1):
    refs = [_arms(g1, k) for k in ("wave_one", "wave_both", "overhead")]
    policy = WBCPolicy(g1)
    results = rollout_batch(g1, policy, refs)   # three robots in lockstep
    for kind, res in zip(("wave_one", "wave_both", "overhead"), results):
        v = res.verdict
        assert v.upright and v.tracked, kind
        assert v.tracking_error <= 0.15, kind  # measured 0.006 to 0.04 rad
        assert v.min_pelvis_height > 0.65, kind
    assert (policy.infeasible_count == 0).all()


def test_squats_to_045_and_stands_back_up(g1):
    ref = _squat(g1, 0.45)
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
    pitch = np.radians(85.0) * _ramp(t, 0.0, 1.0)
    quat = Rotation.from_euler("y", pitch[:, None]).as_quat(scalar_first=True)
    ref = RobotReference(joint_pos=q, joint_vel=joint_velocities(q, FPS),
                         base_pos=np.tile([0.0, 0.0, 0.757], (t.size, 1)), base_quat=quat,
                         retargeter="test")
    res = rollout_batch(g1, WBCPolicy(g1), [ref])[0]
    assert res.verdict.fallen or not res.verdict.tracked


def test_failed_qp_falls_back_to_pd_and_is_counted(g1, monkeypatch):
    def failing(*args, **kwargs):
        return np.full(1, np.nan), 0.0, -1, {}

    monkeypatch.setattr(wbc_module.daqp, "solve", failing)
    policy = WBCPolicy(g1)
    q = np.tile(g1_spec.DEFAULT_STANCE, (20, 1))
    res = rollout_batch(g1, policy, [_grounded(g1, q)])[0]
    ticks = res.achieved_q.shape[0]   # the tick that detects a fall issues no command
    assert ticks - 1 <= int(policy.infeasible_count[0]) <= ticks
    assert np.isfinite(res.achieved_q).all()
    assert res.verdict.fallen or res.verdict.upright   # an outcome, not an exception


def _walk_at(g1, speed, seconds=5.0):
    """The procedural 12-step forward walk, resampled to a mean pelvis speed of ``speed`` m/s."""
    from scipy.spatial.transform import Slerp

    from s3_generator.backends import make_backend
    from s3_retarget.direction_matching import DirectionMatchingRetargeter

    ref = DirectionMatchingRetargeter(g1).retarget(
        make_backend("procedural").generate("a person walks forward 12 steps", 0))
    rate = speed / max(np.linalg.norm(ref.base_pos[-1, :2] - ref.base_pos[0, :2]) / ref.duration, 1e-6)
    src = np.arange(ref.num_frames) / ref.fps
    n = int(min(seconds, ref.duration / rate) * ref.fps)
    t = np.minimum(np.arange(n) / ref.fps * rate, src[-1])
    q = np.stack([np.interp(t, src, ref.joint_pos[:, j]) for j in range(29)], axis=1)
    pos = np.stack([np.interp(t, src, ref.base_pos[:, j]) for j in range(3)], axis=1)
    quat = Slerp(src, Rotation.from_quat(ref.base_quat, scalar_first=True))(t).as_quat(scalar_first=True)
    return RobotReference(joint_pos=q, joint_vel=joint_velocities(q, ref.fps), base_pos=pos,
                          base_quat=quat, fps=ref.fps, retargeter=ref.retargeter)


def test_walks_forward_upright(g1):
    speeds = (0.3, 0.5)
    policy = WBCPolicy(g1)
    results = rollout_batch(g1, policy, [_walk_at(g1, s) for s in speeds])
    for speed, res in zip(speeds, results):
        v = res.verdict
        assert v.upright and v.tracked, speed
        assert v.min_pelvis_height > 0.60, speed      # measured ~0.70 m
        travel = np.linalg.norm(res.achieved_base_pos[-1, :2] - res.achieved_base_pos[0, :2])
        assert travel > 0.6, speed                    # measured ~0.95 m (0.3) and ~1.35 m (0.5)
    assert (policy.infeasible_count == 0).all()


def test_cop_projection_onto_sole_polygon():
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.5, 0.5]])
    np.testing.assert_allclose(wbc_module._into_hull(np.array([0.3, 0.6]), sq, 0.0), [0.3, 0.6])
    np.testing.assert_allclose(wbc_module._into_hull(np.array([2.0, 0.5]), sq, 0.0), [1.0, 0.5])
    # A yawed sole: a point inside its world box but outside the sole lands on the sole's edge.
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    sole = np.array([[-0.1, -0.02], [0.1, -0.02], [0.1, 0.02], [-0.1, 0.02]]) @ np.array([[c, s], [-s, c]])
    p = wbc_module._into_hull(np.array([0.06, -0.06]), sole, 0.0)
    assert abs(p @ np.array([-s, c])) <= 0.02 + 1e-9      # within the sole's half width
