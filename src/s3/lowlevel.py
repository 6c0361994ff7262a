"""The G1's low-level command and state as arrays: what unitree_hg LowCmd and LowState carry
for the 29 body motors, without the message types (``s3_ros.convert`` converts)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from s3 import g1_spec


@dataclass
class MotorCommands:
    """Joint commands for the 29 body motors, (29,) each, MuJoCo == Unitree motor order."""

    mode: np.ndarray = field(default_factory=lambda: np.zeros(g1_spec.NUM_JOINTS, dtype=np.uint8))
    q: np.ndarray = field(default_factory=lambda: np.zeros(g1_spec.NUM_JOINTS))
    dq: np.ndarray = field(default_factory=lambda: np.zeros(g1_spec.NUM_JOINTS))
    tau: np.ndarray = field(default_factory=lambda: np.zeros(g1_spec.NUM_JOINTS))
    kp: np.ndarray = field(default_factory=lambda: np.zeros(g1_spec.NUM_JOINTS))
    kd: np.ndarray = field(default_factory=lambda: np.zeros(g1_spec.NUM_JOINTS))


@dataclass
class LowLevelState:
    """What LowState reports: joints (29,) rad, rad/s, rad/s^2, N m; pelvis IMU.

    ``quaternion`` (4,) w, x, y, z of the pelvis in the world; ``gyroscope`` (3,) rad/s and
    ``accelerometer`` (3,) m/s^2 in the pelvis IMU frame; ``rpy`` (3,) rad; ``tick`` ms;
    ``motor_temperature`` (29, 2) deg C (two sensors per motor) and ``motor_voltage`` (29,) V as
    the motors report them (NaN by default: a simulator that models neither; ``s3.motor_health``
    reads them).
    """

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    tau_est: np.ndarray
    quaternion: np.ndarray
    gyroscope: np.ndarray
    accelerometer: np.ndarray
    rpy: np.ndarray
    tick: int
    pelvis_position: np.ndarray
    motor_temperature: np.ndarray = field(
        default_factory=lambda: np.full((g1_spec.NUM_JOINTS, 2), np.nan))
    motor_voltage: np.ndarray = field(default_factory=lambda: np.full(g1_spec.NUM_JOINTS, np.nan))


@dataclass
class BaseState:
    """The floating base (pelvis) as only a simulator knows it; what ``/s3/sim/base_state`` says.

    ``position`` (3,) m and ``linear_velocity`` (3,) m/s in the world frame; ``quaternion`` (4,)
    w, x, y, z of the pelvis in the world; ``angular_velocity`` (3,) rad/s in the pelvis frame;
    ``time`` s of simulated time.
    """

    position: np.ndarray
    quaternion: np.ndarray
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray
    time: float


# --- the C-struct images of LowCmd / LowState as numpy records ------------------------------
# Field for field the packing of s3.unitree_crc (LOWCMD_FORMAT, LOWSTATE_FORMAT), so a receiver
# reads a whole command, or a sender writes a whole state, in a few numpy operations.

MOTOR_CMD_DTYPE = np.dtype([("mode", "u1"), ("_pad", "V3"), ("q", "<f4"), ("dq", "<f4"),
                            ("tau", "<f4"), ("kp", "<f4"), ("kd", "<f4"), ("reserve", "<u4")])
LOWCMD_DTYPE = np.dtype([("mode_pr", "u1"), ("mode_machine", "u1"), ("_pad", "V2"),
                         ("motor_cmd", MOTOR_CMD_DTYPE, (g1_spec.NUM_MOTOR_SLOTS,)),
                         ("reserve", "<u4", (4,)), ("crc", "<u4")])
MOTOR_STATE_DTYPE = np.dtype([("mode", "u1"), ("_pad", "V3"), ("q", "<f4"), ("dq", "<f4"),
                              ("ddq", "<f4"), ("tau_est", "<f4"), ("temperature", "<i2", (2,)),
                              ("vol", "<f4"), ("sensor", "<u4", (2,)), ("motorstate", "<u4"),
                              ("reserve", "<u4", (4,))])
IMU_STATE_DTYPE = np.dtype([("quaternion", "<f4", (4,)), ("gyroscope", "<f4", (3,)),
                            ("accelerometer", "<f4", (3,)), ("rpy", "<f4", (3,)),
                            ("temperature", "<i2"), ("_pad", "V2")])
LOWSTATE_DTYPE = np.dtype([("version", "<u4", (2,)), ("mode_pr", "u1"), ("mode_machine", "u1"),
                           ("_pad", "V2"), ("tick", "<u4"), ("imu_state", IMU_STATE_DTYPE),
                           ("motor_state", MOTOR_STATE_DTYPE, (g1_spec.NUM_MOTOR_SLOTS,)),
                           ("wireless_remote", "u1", (40,)), ("reserve", "<u4", (4,)),
                           ("crc", "<u4")])


@dataclass
class DecodedLowCmd:
    """A LowCmd read from its C-struct image: header fields, the 29 body motors, the crc."""

    mode_pr: int
    mode_machine: int
    commands: MotorCommands
    crc: int


def decode_lowcmd_image(image: bytes) -> DecodedLowCmd:
    """The fields of a 1004-byte LowCmd image (``s3.unitree_crc.pack_lowcmd`` layout)."""
    rec = np.frombuffer(image, dtype=LOWCMD_DTYPE, count=1)[0]
    body = rec["motor_cmd"][: g1_spec.NUM_JOINTS]
    f64 = np.float64
    return DecodedLowCmd(
        mode_pr=int(rec["mode_pr"]), mode_machine=int(rec["mode_machine"]), crc=int(rec["crc"]),
        commands=MotorCommands(mode=body["mode"].copy(), q=body["q"].astype(f64),
                               dq=body["dq"].astype(f64), tau=body["tau"].astype(f64),
                               kp=body["kp"].astype(f64), kd=body["kd"].astype(f64)))


def lowstate_image(state: LowLevelState, mode_pr: int, mode_machine: int) -> np.ndarray:
    """The LowState C-struct image (a ``LOWSTATE_DTYPE`` record, crc 0) a robot in ``state``
    sends: body motors mode 1, unused slots and fields zero, as ``s3_ros.convert`` fills them."""
    rec = np.zeros((), dtype=LOWSTATE_DTYPE)
    rec["mode_pr"], rec["mode_machine"] = mode_pr, mode_machine
    rec["tick"] = state.tick & 0xFFFFFFFF
    imu = rec["imu_state"]
    imu["quaternion"], imu["gyroscope"] = state.quaternion, state.gyroscope
    imu["accelerometer"], imu["rpy"] = state.accelerometer, state.rpy
    body = rec["motor_state"][: g1_spec.NUM_JOINTS]
    body["mode"] = 1
    body["q"], body["dq"] = state.q, state.dq
    body["ddq"], body["tau_est"] = state.ddq, state.tau_est
    rec["motor_state"][: g1_spec.NUM_JOINTS] = body
    return rec


# --- what a motor driver accepts ------------------------------------------------------------
# Commands outside these bounds are refused as a whole, like a bad CRC: they are either a bug of
# the sender (units, joint order, an uninitialised array) or would drive the simulation unstable.

Q_LIMIT_MARGIN = 0.2
"""rad a position target may lie beyond the joint's range (g1_spec.JOINT_LOWER/UPPER); targets
slightly past a limit are common (the joint stops there), degrees or a wrong order are not."""
GAIN_LIMIT_FACTOR = 10.0
"""kp and kd may be at most this many times SONIC's stiffest joint's (g1_spec.KP.max(), about
99 N m/rad; KD.max(), about 6.3 N m s/rad): Unitree's own examples use up to 1.5 times."""
KP_LIMIT = GAIN_LIMIT_FACTOR * float(g1_spec.KP.max())
"""N m/rad, largest accepted kp on any motor."""
KD_LIMIT = GAIN_LIMIT_FACTOR * float(g1_spec.KD.max())
"""N m s/rad, largest accepted kd on any motor."""
MOTOR_MODES = (0, 1)
"""``MotorCmd.mode``: 0 released (no torque), 1 enabled (the PD law)."""


@dataclass(frozen=True)
class Refusal:
    """Why a command was refused: ``kind`` a short name to count by, ``message`` for people."""

    kind: str
    message: str


def _first_bad(bad: np.ndarray, values: np.ndarray, label: str, unit: str) -> str:
    i = int(np.flatnonzero(bad)[0])
    return (f"{label} of {g1_spec.JOINT_NAMES[i]} (motor {i}) is {values[i]:g} {unit}"
            f"{f' and {int(bad.sum()) - 1} more' if bad.sum() > 1 else ''}")


_FIELDS = ("q", "dq", "tau", "kp", "kd")
_LABELS = ("q target", "dq target", "tau", "kp", "kd")
_UNITS = ("rad", "rad/s", "N m", "N m/rad", "N m s/rad")
_LOW = np.stack([g1_spec.JOINT_LOWER - Q_LIMIT_MARGIN, -g1_spec.VELOCITY_LIMIT,
                 -g1_spec.EFFORT_LIMIT, np.zeros(g1_spec.NUM_JOINTS), np.zeros(g1_spec.NUM_JOINTS)])
_HIGH = np.stack([g1_spec.JOINT_UPPER + Q_LIMIT_MARGIN, g1_spec.VELOCITY_LIMIT,
                  g1_spec.EFFORT_LIMIT, np.full(g1_spec.NUM_JOINTS, KP_LIMIT),
                  np.full(g1_spec.NUM_JOINTS, KD_LIMIT)])
_BOUNDS = (f"the joint range by more than {Q_LIMIT_MARGIN} rad", "the joint speed limit",
           "the effort limit", f"[0, {KP_LIMIT:.0f}]", f"[0, {KD_LIMIT:.1f}]")
_KINDS = ("q_range", "dq_range", "tau_range", "kp_range", "kd_range")


def refuse_motor_commands(c: MotorCommands, mode_pr: int = g1_spec.MODE_PR) -> Refusal | None:
    """Why the body-motor commands ``c`` must not be applied, or None when they are acceptable.

    Checks, most basic first: array shapes, ``mode_pr`` (only PR, the joint-space series mode,
    is simulated and used by S3), motor modes 0/1, finite values everywhere (a released motor's
    fields too: NaN is never a command), then for enabled motors q within the joint range plus
    :data:`Q_LIMIT_MARGIN`, |dq| within the joint's speed limit, |tau| within its effort limit,
    0 <= kp <= :data:`KP_LIMIT`, 0 <= kd <= :data:`KD_LIMIT`. All values are checked in one
    (5, 29) array: a receiver runs this on every command (tens of microseconds).
    """
    n = g1_spec.NUM_JOINTS
    for name in ("mode", *_FIELDS):
        shape = np.shape(getattr(c, name))
        if shape != (n,):
            return Refusal("shape", f"{name} has shape {shape}, expected ({n},)")
    if mode_pr != g1_spec.MODE_PR:
        return Refusal("mode_pr", f"mode_pr {mode_pr} is not {g1_spec.MODE_PR} (PR, joint space): "
                       "the AB (motor space) ankle/waist mode is not supported")
    mode = np.asarray(c.mode)
    bad = (mode != 0) & (mode != 1)
    if bad.any():
        return Refusal("mode", _first_bad(bad, mode, "mode", "(must be 0 or 1)"))
    values = np.array([c.q, c.dq, c.tau, c.kp, c.kd], dtype=np.float64)
    finite = np.isfinite(values)
    if not finite.all():
        row = int(np.flatnonzero(~finite.all(axis=1))[0])
        return Refusal("non_finite", _first_bad(~finite[row], values[row], _FIELDS[row],
                                                _UNITS[row]))
    with np.errstate(invalid="ignore"):
        bad = (mode == 1) & ((values < _LOW) | (values > _HIGH))
    if bad.any():
        row = int(np.flatnonzero(bad.any(axis=1))[0])
        return Refusal(_KINDS[row], _first_bad(bad[row], values[row], _LABELS[row], _UNITS[row])
                       + f", outside {_BOUNDS[row]}")
    return None
