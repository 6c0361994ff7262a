"""CRC of Unitree ``unitree_hg`` LowCmd / LowState over their C-struct packing.

The robot checks ``LowCmd.crc``: CRC-32/MPEG-2 (poly 0x04C11DB7, init 0xFFFFFFFF, no reflection,
no final XOR) over the message packed as Unitree's C struct (natural alignment, zeroed padding),
read as little-endian 32-bit words, all words but the last (the crc itself). It is *not* computed
over the CDR bytes on the wire, whose layout differs (research/g1.md, section 2.4).

Plain values in, no ROS types: callers pass the message's fields (see ``lowcmd_fields``).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

NUM_MOTORS = 35

# uint8 mode_pr, uint8 mode_machine, 2 pad; 35 x {uint8 mode, 3 pad, float q, dq, tau, kp, kd,
# uint32 reserve}; uint32 reserve[4]; uint32 crc  -> 1004 bytes
LOWCMD_FORMAT = "<2B2x" + "B3x5fI" * NUM_MOTORS + "5I"
LOWCMD_SIZE = struct.calcsize(LOWCMD_FORMAT)
# uint32 version[2], uint8 mode_pr, uint8 mode_machine, 2 pad, uint32 tick;
# imu {float quaternion[4], gyroscope[3], accelerometer[3], rpy[3]; int16 temperature; 2 pad};
# 35 x {uint8 mode, 3 pad, float q, dq, ddq, tau_est; int16 temperature[2]; float vol;
# uint32 sensor[2], motorstate, reserve[4]}; uint8 wireless_remote[40]; uint32 reserve[4], crc
LOWSTATE_FORMAT = "<2I2B2xI" + "13fh2x" + "B3x4f2hf7I" * NUM_MOTORS + "40B5I"
LOWSTATE_SIZE = struct.calcsize(LOWSTATE_FORMAT)

_POLY = 0x04C11DB7


@dataclass(frozen=True)
class MotorCommand:
    """One ``unitree_hg/MotorCmd``: mode (1 enable), q rad, dq rad/s, tau N m, kp, kd."""

    mode: int = 0
    q: float = 0.0
    dq: float = 0.0
    tau: float = 0.0
    kp: float = 0.0
    kd: float = 0.0
    reserve: int = 0


def _byte_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 24
        for _ in range(8):
            crc = ((crc << 1) ^ _POLY) & 0xFFFFFFFF if crc & 0x80000000 else (crc << 1) & 0xFFFFFFFF
        table.append(crc)
    return tuple(table)


_TABLE = _byte_table()


def crc32_mpeg2_words(words: Sequence[int]) -> int:
    """CRC-32/MPEG-2 over 32-bit words fed most significant bit first (Unitree's crc32_core).

    Feeding a word MSB-first equals the standard byte-wise CRC-32/MPEG-2 over its big-endian
    bytes, so a 256-entry table does it a byte at a time.
    """
    crc = 0xFFFFFFFF
    table = _TABLE
    for word in words:
        for shift in (24, 16, 8, 0):
            crc = ((crc << 8) & 0xFFFFFFFF) ^ table[((crc >> 24) ^ (word >> shift)) & 0xFF]
    return crc


def crc32_mpeg2_words_bitwise(words: Sequence[int]) -> int:
    """The same CRC bit by bit, as Unitree's loop reads; kept as the reference for tests."""
    crc = 0xFFFFFFFF
    for word in words:
        crc ^= word & 0xFFFFFFFF
        for _ in range(32):
            crc = ((crc << 1) ^ _POLY) & 0xFFFFFFFF if crc & 0x80000000 else (crc << 1) & 0xFFFFFFFF
    return crc


def crc_of_packed(packed: bytes) -> int:
    """CRC of a packed Unitree struct: all little-endian words except the trailing crc word."""
    if len(packed) % 4:
        raise ValueError(f"packed struct length {len(packed)} is not a multiple of 4")
    n = len(packed) // 4 - 1
    return crc32_mpeg2_words(struct.unpack_from(f"<{n}I", packed))


def pack_lowcmd(mode_pr: int, mode_machine: int, motors: Sequence[MotorCommand],
                reserve: Sequence[int] = (0, 0, 0, 0), crc: int = 0) -> bytes:
    """The 1004-byte C-struct image of a LowCmd (``motors``: exactly 35)."""
    if len(motors) != NUM_MOTORS:
        raise ValueError(f"LowCmd needs {NUM_MOTORS} motor commands, got {len(motors)}")
    if len(reserve) != 4:
        raise ValueError(f"LowCmd.reserve has 4 words, got {len(reserve)}")
    values: list[float | int] = [mode_pr, mode_machine]
    for m in motors:
        values += [m.mode, m.q, m.dq, m.tau, m.kp, m.kd, m.reserve]
    values += [*reserve, crc]
    return struct.pack(LOWCMD_FORMAT, *values)


def lowcmd_crc(mode_pr: int, mode_machine: int, motors: Sequence[MotorCommand],
               reserve: Sequence[int] = (0, 0, 0, 0)) -> int:
    """The value to put in ``LowCmd.crc``."""
    return crc_of_packed(pack_lowcmd(mode_pr, mode_machine, motors, reserve))


def lowstate_crc(packed_lowstate: bytes) -> int:
    """CRC of a 2092-byte LowState C-struct image (to check ``LowState.crc``)."""
    if len(packed_lowstate) != LOWSTATE_SIZE:
        raise ValueError(f"LowState image must be {LOWSTATE_SIZE} bytes, got {len(packed_lowstate)}")
    return crc_of_packed(packed_lowstate)
