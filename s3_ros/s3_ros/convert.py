"""Every conversion between the core library's types and the S3 / unitree_hg messages.

The one module that knows both sides: nodes call these and never build arrays from message
fields themselves. Arrays travel flattened row-major as float32 with their shape in fields;
robot joint arrays carry ``joint_names`` and are reordered to MuJoCo order by name on arrival.
Every ``*_from_message`` raises ValueError naming the problem for a malformed message.
"""

from __future__ import annotations

import struct

import numpy as np
from s3_msgs.msg import ClipStream, MotionCandidate, RolloutOutcome
from s3_msgs.msg import RobotReference as RobotReferenceMsg
from unitree_hg.msg import LowCmd, LowState

from s3 import g1_spec
from s3.humanml3d import MotionClip
from s3.lowlevel import LowLevelState, MotorCommands
from s3.outcome import Outcome
from s3.robot_reference import RobotReference
from s3.unitree_crc import LOWSTATE_FORMAT, MotorCommand, crc_of_packed, lowcmd_crc


def _f32(arr: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(arr, dtype=np.float32).ravel()


def _array(values, shape: tuple[int, ...], name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.size != int(np.prod(shape)):
        raise ValueError(f"{name} has {arr.size} values, expected {int(np.prod(shape))} "
                         f"for shape {shape}")
    return arr.reshape(shape)


# --- candidates -----------------------------------------------------------------------------

def candidate_to_message(clip: MotionClip, request_id: str, prompt: str, index: int,
                         total: int) -> MotionCandidate:
    """A MotionCandidate carrying ``clip`` (joints (T, 22, 3) m, flattened row-major)."""
    msg = MotionCandidate(request_id=request_id, prompt=prompt, candidate_index=index,
                          num_candidates=total, generator=clip.generator, seed=clip.seed,
                          note=clip.note[:1000], fps=float(clip.fps),
                          num_frames=clip.num_frames, num_joints=int(clip.joints.shape[1]))
    msg.joint_positions = _f32(clip.joints)
    return msg


def candidate_from_message(msg: MotionCandidate) -> MotionClip:
    """The clip a MotionCandidate carries."""
    joints = _array(msg.joint_positions, (msg.num_frames, msg.num_joints, 3), "joint_positions")
    return MotionClip(joints=joints, fps=msg.fps, generator=msg.generator, seed=msg.seed,
                      note=msg.note)


# --- references -----------------------------------------------------------------------------

def reference_to_message(ref: RobotReference, cand: MotionCandidate, num_retargeters: int = 1,
                         risk_features: np.ndarray | None = None) -> RobotReferenceMsg:
    """A RobotReference message for ``ref``, retargeted from candidate ``cand``;
    ``risk_features`` (6,) in ``s3.risk_features.FEATURE_NAMES`` order."""
    msg = RobotReferenceMsg(request_id=cand.request_id, candidate_index=cand.candidate_index,
                            num_candidates=cand.num_candidates, retargeter=ref.retargeter,
                            generator=cand.generator, seed=cand.seed, fps=float(ref.fps),
                            num_frames=ref.num_frames, joint_names=list(ref.joint_names),
                            num_retargeters=int(num_retargeters))
    msg.joint_positions = _f32(ref.joint_pos)
    msg.joint_velocities = _f32(ref.joint_vel)
    msg.base_position = _f32(ref.base_pos)
    msg.base_orientation = _f32(ref.base_quat)
    if risk_features is not None:
        msg.risk_features = _f32(risk_features)
    return msg


def _robot_arrays(msg) -> RobotReference:
    """The RobotReference in a RobotReference or ClipStream message (MuJoCo joint order)."""
    t = int(msg.num_frames)
    names = list(msg.joint_names)
    if sorted(names) != sorted(g1_spec.JOINT_NAMES):
        raise ValueError(f"joint_names must be the 29 G1 joints, got {len(names)} names")
    order = [names.index(n) for n in g1_spec.JOINT_NAMES]
    ref = RobotReference(
        joint_pos=_array(msg.joint_positions, (t, 29), "joint_positions")[:, order],
        joint_vel=_array(msg.joint_velocities, (t, 29), "joint_velocities")[:, order],
        base_pos=_array(msg.base_position, (t, 3), "base_position"),
        base_quat=_array(msg.base_orientation, (t, 4), "base_orientation"),
        fps=float(msg.fps), retargeter=msg.retargeter)
    if not np.isfinite(ref.fps) or ref.fps <= 0:
        raise ValueError(f"fps must be positive, got {msg.fps}")
    ref.validate()
    return ref


def reference_from_message(msg: RobotReferenceMsg) -> RobotReference:
    """The RobotReference a message carries (joints reordered to MuJoCo order by name)."""
    return _robot_arrays(msg)


def risk_features_from_message(msg) -> np.ndarray | None:
    """(6,) risk features of a RobotReference or RolloutOutcome message, None if absent."""
    values = np.asarray(msg.risk_features, dtype=np.float64)
    return values if values.size == 6 else None


# --- outcomes -------------------------------------------------------------------------------

_OUTCOME_FIELDS = ("request_id", "candidate_index", "retargeter", "verifier_id", "policy",
                   "policy_is_deployment", "error", "gate", "upright", "tracked",
                   "fallen_reason", "failed_part", "time_of_fall", "tracking_error",
                   "min_pelvis_height", "max_tilt", "max_joint_rate", "max_joint_rate_rollout",
                   "start_deviation", "above_export_floor", "compute_time", "reference_hash",
                   "num_candidates", "num_retargeters", "fps", "base_error_mean",
                   "base_error_max", "heading_error_max", "travel_asked", "travel_achieved",
                   "tracked_strict", "gate_strict", "reference_lag", "lag_bound_hit")
_FLOAT_FIELDS = {"time_of_fall", "tracking_error", "min_pelvis_height", "max_tilt",
                 "max_joint_rate", "max_joint_rate_rollout", "start_deviation", "compute_time",
                 "fps", "base_error_mean", "base_error_max", "heading_error_max", "travel_asked",
                 "travel_achieved", "reference_lag"}
_TEXT_LIMIT = 500


def outcome_to_message(o: Outcome) -> RolloutOutcome:
    """A RolloutOutcome for ``o`` (texts cut to 500 characters; NaN stays NaN)."""
    msg = RolloutOutcome()
    for name in _OUTCOME_FIELDS:
        value = getattr(o, name)
        if isinstance(value, str):
            value = value[:_TEXT_LIMIT]
        elif name in _FLOAT_FIELDS:
            value = float(value)
        elif isinstance(value, (bool, np.bool_)):
            value = bool(value)
        else:
            value = int(value)
        setattr(msg, name, value)
    if o.risk_features is not None:
        msg.risk_features = _f32(o.risk_features)
    if o.achieved_q is not None:
        msg.num_frames = int(o.achieved_q.shape[0])
        msg.achieved_joint_positions = _f32(o.achieved_q)
        msg.achieved_base_position = _f32(o.achieved_base_pos)
        msg.achieved_base_orientation = _f32(o.achieved_base_quat)
    return msg


def outcome_from_message(msg: RolloutOutcome) -> Outcome:
    """The Outcome a RolloutOutcome carries (achieved trajectory when present)."""
    o = Outcome(**{name: getattr(msg, name) for name in _OUTCOME_FIELDS})
    o.gate = int(o.gate)
    o.gate_strict = int(o.gate_strict)
    o.risk_features = risk_features_from_message(msg)
    t = int(msg.num_frames)
    if t and len(msg.achieved_joint_positions):
        o.achieved_q = _array(msg.achieved_joint_positions, (t, 29), "achieved_joint_positions")
        o.achieved_base_pos = _array(msg.achieved_base_position, (t, 3), "achieved_base_position")
        o.achieved_base_quat = _array(msg.achieved_base_orientation, (t, 4),
                                      "achieved_base_orientation")
    return o


# --- the clip stream ------------------------------------------------------------------------

def clip_stream_to_message(ref: RobotReference, outcome: Outcome, blend_in: float,
                           blend_out: float) -> ClipStream:
    """The ClipStream that executes ``ref``, verified as ``outcome``."""
    msg = ClipStream(request_id=outcome.request_id, candidate_index=outcome.candidate_index,
                     retargeter=ref.retargeter, policy=outcome.policy,
                     verified=not outcome.error, gate=int(outcome.gate),
                     reference_hash=outcome.reference_hash, fps=float(ref.fps),
                     num_frames=ref.num_frames, joint_names=list(ref.joint_names),
                     blend_in_duration=float(blend_in), blend_out_duration=float(blend_out))
    msg.joint_positions = _f32(ref.joint_pos)
    msg.joint_velocities = _f32(ref.joint_vel)
    msg.base_position = _f32(ref.base_pos)
    msg.base_orientation = _f32(ref.base_quat)
    return msg


def clip_stream_from_message(msg: ClipStream) -> RobotReference:
    """The clip a ClipStream carries (MuJoCo joint order); ValueError when malformed."""
    return _robot_arrays(msg)


# --- unitree_hg LowCmd / LowState -----------------------------------------------------------

def lowcmd_motor_list(msg: LowCmd) -> list[MotorCommand]:
    """The 35 motor commands of ``msg`` as plain values (for packing and CRC)."""
    return [MotorCommand(m.mode, m.q, m.dq, m.tau, m.kp, m.kd, m.reserve) for m in msg.motor_cmd]


def lowcmd_expected_crc(msg: LowCmd) -> int:
    """The CRC ``msg.crc`` must carry."""
    return lowcmd_crc(msg.mode_pr, msg.mode_machine, lowcmd_motor_list(msg), list(msg.reserve))


def sign_lowcmd(msg: LowCmd) -> LowCmd:
    """Set ``msg.crc`` to the CRC of its content; returns ``msg``."""
    msg.crc = lowcmd_expected_crc(msg)
    return msg


def lowcmd_to_commands(msg: LowCmd) -> MotorCommands:
    """The 29 body-motor commands of a LowCmd (slots 29..34 are unused on the G1 29-DoF)."""
    body = msg.motor_cmd[: g1_spec.NUM_JOINTS]
    return MotorCommands(
        mode=np.array([m.mode for m in body], dtype=np.uint8),
        q=np.array([m.q for m in body]), dq=np.array([m.dq for m in body]),
        tau=np.array([m.tau for m in body]), kp=np.array([m.kp for m in body]),
        kd=np.array([m.kd for m in body]))


def commands_to_lowcmd(c: MotorCommands, mode_machine: int) -> LowCmd:
    """A signed LowCmd (``mode_pr`` = PR) carrying the 29 body-motor commands."""
    msg = LowCmd()
    msg.mode_pr = g1_spec.MODE_PR
    msg.mode_machine = mode_machine
    for i in range(g1_spec.NUM_JOINTS):
        m = msg.motor_cmd[i]
        m.mode, m.q, m.dq = int(c.mode[i]), float(c.q[i]), float(c.dq[i])
        m.tau, m.kp, m.kd = float(c.tau[i]), float(c.kp[i]), float(c.kd[i])
    return sign_lowcmd(msg)


def state_to_lowstate(s: LowLevelState, mode_machine: int) -> LowState:
    """A LowState with a valid CRC from the robot's state arrays."""
    msg = LowState()
    msg.mode_pr = g1_spec.MODE_PR
    msg.mode_machine = mode_machine
    msg.tick = s.tick & 0xFFFFFFFF
    imu = msg.imu_state
    imu.quaternion = s.quaternion.astype(np.float32)
    imu.gyroscope = s.gyroscope.astype(np.float32)
    imu.accelerometer = s.accelerometer.astype(np.float32)
    imu.rpy = s.rpy.astype(np.float32)
    for i in range(g1_spec.NUM_JOINTS):
        m = msg.motor_state[i]
        m.mode = 1
        m.q, m.dq, m.ddq, m.tau_est = float(s.q[i]), float(s.dq[i]), float(s.ddq[i]), float(s.tau_est[i])
    msg.crc = lowstate_expected_crc(msg)
    return msg


def lowstate_expected_crc(msg: LowState) -> int:
    """The CRC ``msg.crc`` must carry (over LowState's C-struct packing)."""
    imu = msg.imu_state
    values: list = [*msg.version, msg.mode_pr, msg.mode_machine, msg.tick,
                    *imu.quaternion, *imu.gyroscope, *imu.accelerometer, *imu.rpy, imu.temperature]
    for m in msg.motor_state:
        values += [m.mode, m.q, m.dq, m.ddq, m.tau_est, *m.temperature, m.vol, *m.sensor,
                   m.motorstate, *m.reserve]
    values += [*msg.wireless_remote, *msg.reserve, 0]
    return crc_of_packed(struct.pack(LOWSTATE_FORMAT, *values))


def lowstate_to_arrays(msg: LowState) -> tuple[np.ndarray, np.ndarray]:
    """(q (29,) rad, dq (29,) rad/s) of a LowState's body motors."""
    body = msg.motor_state[: g1_spec.NUM_JOINTS]
    return np.array([m.q for m in body]), np.array([m.dq for m in body])


def lowstate_to_state(msg: LowState) -> LowLevelState:
    """The arrays of a LowState (``pelvis_position`` NaN: a robot does not measure it), with
    the motors' temperatures and voltages as reported."""
    body = msg.motor_state[: g1_spec.NUM_JOINTS]
    imu = msg.imu_state
    return LowLevelState(
        q=np.array([m.q for m in body]), dq=np.array([m.dq for m in body]),
        ddq=np.array([m.ddq for m in body]), tau_est=np.array([m.tau_est for m in body]),
        quaternion=np.asarray(imu.quaternion, dtype=np.float64),
        gyroscope=np.asarray(imu.gyroscope, dtype=np.float64),
        accelerometer=np.asarray(imu.accelerometer, dtype=np.float64),
        rpy=np.asarray(imu.rpy, dtype=np.float64), tick=int(msg.tick),
        pelvis_position=np.full(3, np.nan),
        motor_temperature=np.array([m.temperature for m in body], dtype=np.float64),
        motor_voltage=np.array([m.vol for m in body], dtype=np.float64))


# --- selections (appended by the selector) --------------------------------------------------

from s3_msgs.msg import Selection as SelectionMsg  # noqa: E402

from s3.selection import SelectionResult  # noqa: E402


def selection_to_message(s: SelectionResult) -> SelectionMsg:
    """A Selection message for ``s``: the whole table (without achieved trajectories) and the
    other arms (index / gate -1 where an arm's outcome is missing or not computed)."""
    msg = SelectionMsg(request_id=s.request_id, prompt=s.prompt[:_TEXT_LIMIT],
                       has_choice=s.has_choice, reason=s.reason[:_TEXT_LIMIT],
                       criterion=s.criterion, num_expected=int(s.num_expected),
                       num_missing=int(s.num_missing),
                       first_sample_index=0, first_sample_retargeter=s.first_sample_retargeter,
                       first_sample_gate=int(s.first_sample.gate) if s.first_sample else -1,
                       oracle_any_pass=bool(s.oracle_any_pass))
    if s.chosen is not None:
        msg.chosen_index = int(s.chosen.candidate_index)
        msg.chosen_retargeter = s.chosen.retargeter
        msg.chosen_reference_hash = s.chosen.reference_hash
    k = s.kinematic_best
    msg.kinematic_best_index = int(k.candidate_index) if k else -1
    msg.kinematic_best_retargeter = k.retargeter if k else ""
    msg.kinematic_best_gate = int(k.gate) if k else -1
    table = []
    for o in s.outcomes:
        row = outcome_to_message(o)
        row.num_frames = 0  # the table carries verdicts; trajectories stay on /s3/outcomes
        row.achieved_joint_positions = []
        row.achieved_base_position = []
        row.achieved_base_orientation = []
        table.append(row)
    msg.outcomes = table
    return msg


def selection_from_message(msg: SelectionMsg) -> SelectionResult:
    """The SelectionResult a Selection message carries (arms matched back into its table)."""
    table = [outcome_from_message(o) for o in msg.outcomes]
    by_key = {o.key: o for o in table}
    chosen = None
    if msg.has_choice:
        chosen = by_key.get((int(msg.chosen_index), msg.chosen_retargeter))
        if chosen is None:
            raise ValueError(f"chosen outcome ({msg.chosen_index}, {msg.chosen_retargeter!r}) "
                             "is not in the selection's table")
    kinematic = (by_key.get((int(msg.kinematic_best_index), msg.kinematic_best_retargeter))
                 if msg.kinematic_best_index >= 0 else None)
    return SelectionResult(
        request_id=msg.request_id, prompt=msg.prompt, criterion=msg.criterion, chosen=chosen,
        reason=msg.reason, outcomes=table, num_expected=int(msg.num_expected),
        num_missing=int(msg.num_missing), first_sample_retargeter=msg.first_sample_retargeter,
        first_sample=by_key.get((0, msg.first_sample_retargeter)), kinematic_best=kinematic,
        oracle_any_pass=bool(msg.oracle_any_pass))


# --- sim_g1 at 500 Hz: LowCmd from / LowState to wire bytes, the sim's base state -----------
# (appended by the "sim" engineer, issue 11: the simulated G1 receives every command of a
# flood and sends 500 LowStates a second, so these skip building and walking message objects.)

def lowcmd_image_from_serialized(data: bytes) -> bytes:
    """The 1004-byte C-struct image of a serialized LowCmd (what a ``raw=True`` subscription
    delivers): rebuilt from little-endian CDR directly, any other encoding deserialized first.
    Raises ValueError when the bytes are not a LowCmd."""
    from s3.unitree_crc import lowcmd_image_from_cdr, pack_lowcmd
    try:
        return lowcmd_image_from_cdr(data)
    except ValueError:
        pass
    from rclpy.serialization import deserialize_message
    try:
        msg = deserialize_message(data, LowCmd)
    except Exception as exc:  # rclpy raises its own error types for undecodable bytes
        raise ValueError(f"undecodable LowCmd ({len(data)} bytes): {exc}") from exc
    return pack_lowcmd(msg.mode_pr, msg.mode_machine, lowcmd_motor_list(msg), list(msg.reserve),
                       msg.crc)


def lowstate_to_serialized(s: LowLevelState, mode_machine: int) -> bytes:
    """The serialized LowState (little-endian CDR, for ``publisher.publish(bytes)``) that
    :func:`state_to_lowstate` would build, CRC set, made from the arrays without a message
    object: tens of microseconds instead of the message's ~1 ms at 500 Hz."""
    from s3.lowlevel import lowstate_image
    from s3.unitree_crc import crc_of_packed, lowstate_cdr_from_image
    image = lowstate_image(s, g1_spec.MODE_PR, mode_machine)
    image["crc"] = crc_of_packed(image.tobytes())
    return lowstate_cdr_from_image(image.tobytes())


def base_state_to_odometry(b: BaseState, msg: Odometry | None = None) -> Odometry:
    """``/s3/sim/base_state``: a nav_msgs/Odometry for the sim's :class:`s3.lowlevel.BaseState`
    (stamp = sim time, world -> pelvis, twist.linear world frame, twist.angular pelvis frame);
    fills ``msg`` when given (reused between calls)."""
    from nav_msgs.msg import Odometry
    msg = msg if msg is not None else Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(round(b.time * 1e9)), 10**9)
    msg.header.frame_id, msg.child_frame_id = "world", "pelvis"
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = (float(v) for v in b.position)
    o.w, o.x, o.y, o.z = (float(v) for v in b.quaternion)
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    lin.x, lin.y, lin.z = (float(v) for v in b.linear_velocity)
    ang.x, ang.y, ang.z = (float(v) for v in b.angular_velocity)
    return msg


def odometry_to_base_state(msg: Odometry) -> BaseState:
    """The :class:`s3.lowlevel.BaseState` of a ``/s3/sim/base_state`` Odometry (quaternion wxyz)."""
    from s3.lowlevel import BaseState
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    return BaseState(position=np.array([p.x, p.y, p.z]), quaternion=np.array([o.w, o.x, o.y, o.z]),
                     linear_velocity=np.array([lin.x, lin.y, lin.z]),
                     angular_velocity=np.array([ang.x, ang.y, ang.z]),
                     time=msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
