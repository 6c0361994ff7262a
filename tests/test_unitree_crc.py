"""CRC-32/MPEG-2 of unitree_hg messages over the C-struct packing."""

import random
import struct

import pytest

from s3.unitree_crc import (LOWCMD_SIZE, LOWSTATE_SIZE, MotorCommand, crc32_mpeg2_words,
                            crc32_mpeg2_words_bitwise, crc_of_packed, lowcmd_crc, pack_lowcmd)


def test_all_zero_lowcmd_has_the_known_crc():
    assert lowcmd_crc(0, 0, [MotorCommand()] * 35) == 0xFE172F9F


def test_struct_sizes_match_unitree():
    assert LOWCMD_SIZE == 1004
    assert LOWSTATE_SIZE == 2092


def test_table_crc_equals_unitree_bitwise_loop():
    rng = random.Random(7)
    for _ in range(20):
        words = [rng.getrandbits(32) for _ in range(rng.randint(1, 300))]
        assert crc32_mpeg2_words(words) == crc32_mpeg2_words_bitwise(words)


def test_crc_excludes_the_crc_word_and_sees_every_field():
    motors = [MotorCommand(mode=1, q=0.1 * i, kp=40.0, kd=1.0) for i in range(35)]
    base = lowcmd_crc(0, 5, motors)
    assert crc_of_packed(pack_lowcmd(0, 5, motors, crc=0x12345678)) == base
    motors2 = list(motors)
    motors2[28] = MotorCommand(mode=1, q=2.8, kp=40.0, kd=1.0001)
    assert lowcmd_crc(0, 5, motors2) != base
    assert lowcmd_crc(1, 5, motors) != base
    assert lowcmd_crc(0, 5, motors, reserve=(0, 0, 0, 1)) != base


def test_padding_is_zero_in_the_packing():
    packed = pack_lowcmd(0xAB, 0xCD, [MotorCommand(mode=1)] * 35)
    assert packed[:4] == bytes([0xAB, 0xCD, 0, 0])
    assert packed[4:8] == bytes([1, 0, 0, 0])
    assert struct.unpack_from("<f", packed, 8)[0] == 0.0


def test_wrong_motor_count_is_refused():
    with pytest.raises(ValueError, match="35 motor commands"):
        lowcmd_crc(0, 0, [MotorCommand()] * 29)
