"""s3_ros.convert: every core type survives its message and back, without DDS; malformed
messages are refused with the field named."""

import math

import numpy as np
import pytest

pytest.importorskip("s3_msgs")
from s3_msgs.msg import MotionCandidate  # noqa: E402

from s3 import criteria, g1_spec  # noqa: E402
from s3.humanml3d import MotionClip  # noqa: E402
from s3.lowlevel import LowLevelState, MotorCommands  # noqa: E402
from s3.outcome import Outcome  # noqa: E402
from s3.robot_reference import RobotReference, joint_velocities, reference_hash  # noqa: E402
from s3_ros import convert  # noqa: E402

RNG = np.random.default_rng(3)


def reference(t: int = 12) -> RobotReference:
    q = g1_spec.DEFAULT_STANCE + 0.1 * RNG.standard_normal((t, 29))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (t, 1))
    pos = np.column_stack([np.linspace(0, 0.3, t), np.zeros(t), np.full(t, 0.78)])
    return RobotReference(joint_pos=q, joint_vel=joint_velocities(q, 50.0), base_pos=pos,
                          base_quat=quat, fps=50.0, retargeter="direction")


def test_candidate_round_trip():
    joints = RNG.standard_normal((7, 22, 3))
    clip = MotionClip(joints=joints, fps=20.0, generator="procedural", seed=4, note="n")
    back = convert.candidate_from_message(convert.candidate_to_message(clip, "r1", "wave", 2, 8))
    np.testing.assert_allclose(back.joints, joints.astype(np.float32))
    assert (back.fps, back.seed, back.generator, back.note) == (20.0, 4, "procedural", "n")


def test_reference_round_trip_keeps_the_hash_and_reorders_joints_by_name():
    ref = reference()
    cand = MotionCandidate(request_id="r", candidate_index=3, num_candidates=8)
    msg = convert.reference_to_message(ref, cand, num_retargeters=2, risk_features=np.arange(6.0))
    back = convert.reference_from_message(msg)
    assert reference_hash(back) == reference_hash(ref)
    assert msg.num_retargeters == 2
    np.testing.assert_array_equal(convert.risk_features_from_message(msg), np.arange(6.0))
    # A sender with another joint order: the same reference after reordering by name.
    order = RNG.permutation(29)
    msg.joint_names = [g1_spec.JOINT_NAMES[i] for i in order]
    msg.joint_positions = np.asarray(ref.joint_pos[:, order], np.float32).ravel()
    msg.joint_velocities = np.asarray(ref.joint_vel[:, order], np.float32).ravel()
    assert reference_hash(convert.reference_from_message(msg)) == reference_hash(ref)


@pytest.mark.parametrize("field, value, words", [
    ("joint_positions", np.zeros(5, np.float32), "joint_positions has 5 values"),
    ("joint_names", ["a"] * 29, "joint_names must be the 29 G1 joints"),
    ("fps", 0.0, "fps must be positive"),
    ("base_orientation", np.full(48, np.nan, np.float32), "base_quat contains NaN"),
])
def test_malformed_references_are_named(field, value, words):
    msg = convert.reference_to_message(reference(), MotionCandidate())
    setattr(msg, field, value)
    with pytest.raises(ValueError, match=words):
        convert.reference_from_message(msg)


def test_outcome_round_trip_with_nan_and_trajectory():
    o = Outcome(request_id="r", candidate_index=1, retargeter="position", gate=criteria.CAUTION,
                upright=True, tracked=False, tracking_error=0.12, min_pelvis_height=0.7,
                max_tilt=0.2, max_joint_rate=3.0, max_joint_rate_rollout=float("nan"),
                start_deviation=0.65, above_export_floor=True, policy="wbc",
                reference_hash="ab" * 32, num_candidates=8, num_retargeters=2,
                risk_features=np.arange(6.0), fps=50.0, achieved_q=np.ones((4, 29)),
                achieved_base_pos=np.zeros((4, 3)), achieved_base_quat=np.tile([1, 0, 0, 0.], (4, 1)),
                error="x" * 900, base_error_mean=0.1, base_error_max=0.25,
                heading_error_max=0.3, travel_asked=2.0, travel_achieved=1.5,
                tracked_strict=True, gate_strict=criteria.CAUTION, reference_lag=0.4,
                lag_bound_hit=True)
    back = convert.outcome_from_message(convert.outcome_to_message(o))
    assert back.gate_strict == criteria.CAUTION and back.tracked_strict is True
    assert back.travel_ratio == pytest.approx(0.75, abs=1e-6)
    assert back.base_error_max == pytest.approx(0.25, abs=1e-6)
    assert back.reference_lag == pytest.approx(0.4, abs=1e-6) and back.lag_bound_hit is True
    assert back.key == (1, "position") and back.gate == criteria.CAUTION
    assert back.reference_hash == o.reference_hash and len(back.error) == 500
    assert math.isnan(back.max_joint_rate_rollout)
    assert back.tracking_error == pytest.approx(0.12, abs=1e-6)
    np.testing.assert_array_equal(back.risk_features, np.arange(6.0))
    np.testing.assert_array_equal(back.achieved_q, np.ones((4, 29)))
    assert convert.outcome_from_message(convert.outcome_to_message(
        Outcome(request_id="r", candidate_index=0, retargeter="d"))).achieved_q is None


def test_clip_stream_round_trip_carries_the_verified_hash():
    ref = reference()
    o = Outcome(request_id="r", candidate_index=2, retargeter="direction", gate=criteria.PASS,
                reference_hash=reference_hash(ref), policy="wbc")
    msg = convert.clip_stream_to_message(ref, o, 3.0, 2.0)
    assert msg.reference_hash == reference_hash(convert.clip_stream_from_message(msg))
    assert (msg.verified, msg.gate, msg.blend_in_duration) == (True, criteria.PASS, 3.0)


def test_lowcmd_and_lowstate_round_trip_with_crc():
    c = MotorCommands(mode=np.ones(29, np.uint8), q=g1_spec.DEFAULT_STANCE.copy(),
                      dq=np.zeros(29), tau=np.full(29, 0.5), kp=g1_spec.KP.copy(),
                      kd=g1_spec.KD.copy())
    msg = convert.commands_to_lowcmd(c, mode_machine=5)
    assert msg.crc == convert.lowcmd_expected_crc(msg) and msg.mode_machine == 5
    back = convert.lowcmd_to_commands(msg)
    np.testing.assert_allclose(back.q, c.q, atol=1e-6)
    np.testing.assert_allclose(back.kp, c.kp, atol=1e-4)
    s = LowLevelState(q=g1_spec.DEFAULT_STANCE.copy(), dq=np.zeros(29), ddq=np.zeros(29),
                      tau_est=np.zeros(29), quaternion=np.array([1.0, 0, 0, 0]),
                      gyroscope=np.array([0.1, 0, 0]), accelerometer=np.array([0, 0, 9.81]),
                      rpy=np.zeros(3), tick=1234, pelvis_position=np.zeros(3))
    ls = convert.state_to_lowstate(s, mode_machine=5)
    assert ls.crc == convert.lowstate_expected_crc(ls)
    arrays = convert.lowstate_to_state(ls)
    np.testing.assert_allclose(arrays.q, s.q, atol=1e-6)
    assert arrays.tick == 1234 and np.isnan(arrays.pelvis_position).all()
