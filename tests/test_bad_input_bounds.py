"""Bounds on candidates and references (s3.bounds) and the generator's request checks: each bad
input of the adversarial run is refused up front with a reason naming the problem."""

import re

import numpy as np
import pytest

from s3 import bounds
from s3 import humanml3d as hm
from s3.bounds import OutOfBounds
from s3.generation import make_backend
from s3.generation.base import GenerationError
from s3.bounds import text_problem
from s3_generator.requests import SEED_RANGE, GeneratorLimits, check_request


@pytest.fixture(scope="module")
def walk() -> hm.MotionClip:
    return make_backend("procedural").generate("a person walks forward", 0)


def test_generated_candidates_and_their_references_are_within_bounds(walk, g1):
    from s3.retarget.direction_matching import DirectionMatchingRetargeter
    bounds.check_candidate(walk.joints, walk.fps)
    ref = DirectionMatchingRetargeter(g1).retarget(walk)
    bounds.check_reference(ref.base_pos, ref.fps)


@pytest.mark.parametrize("fps", [0.001, 0.0, -20.0, float("nan"), float("inf"), 19.0, 50.0])
def test_candidate_rate_must_be_the_contract_rate(walk, fps):
    with pytest.raises(OutOfBounds, match="fps .* must be 20"):
        bounds.check_candidate(walk.joints, fps)


def test_candidate_length_is_bounded_from_the_fields_alone():
    bounds.check_candidate_header(20.0, bounds.CANDIDATE_MAX_FRAMES)  # 60 s exactly
    with pytest.raises(OutOfBounds, match=r"lasts 5000\.0 s .*at most 60 s \(1201 frames\)"):
        bounds.check_candidate_header(20.0, 100_001)
    with pytest.raises(OutOfBounds, match="at most 5 s"):
        bounds.check_candidate_header(20.0, 102, max_duration_s=5.0)
    with pytest.raises(OutOfBounds, match="at least 2 frames"):
        bounds.check_candidate_header(20.0, 1)


def test_candidate_a_million_metres_up_is_not_grounded(walk):
    with pytest.raises(OutOfBounds, match="not grounded"):
        bounds.check_candidate(walk.joints + np.array([0.0, 0.0, 1e6]), walk.fps)


@pytest.mark.parametrize("change, message", [
    (lambda j: j + np.array([3.0, 0.0, 0.0]), "frame-0 pelvis"),
    (lambda j: _set(j, (slice(5, None), slice(None), 2), 5.0), "joint heights"),
    (lambda j: _set(j, (slice(5, None), slice(None), 0), 200.0), "from the start at frame 5"),
    (lambda j: _set(j, (7, 3, 1), np.nan), "NaN"),
])
def test_candidate_coordinates(walk, change, message):
    with pytest.raises(OutOfBounds, match=message):
        bounds.check_candidate(change(walk.joints.copy()), walk.fps)


def _set(j, index, value):
    j[index] = value
    return j


def test_walks_travel_a_long_way_within_the_speed_bound():
    # 60 s at 10 m/s: 600 m from the start, still accepted (no fixed box around the origin).
    t = np.arange(bounds.CANDIDATE_MAX_FRAMES) / 20.0
    pos = np.zeros((t.size, 3))
    pos[:, 0] = 10.0 * t
    pos[:, 2] = 0.79
    bounds.check_reference_coordinates(pos[::1], fps=20.0)


def test_reference_bounds(walk, g1):
    from s3.retarget.direction_matching import DirectionMatchingRetargeter
    ref = DirectionMatchingRetargeter(g1).retarget(walk)
    with pytest.raises(OutOfBounds, match="must be 50"):
        bounds.check_reference(ref.base_pos, 0.001)
    with pytest.raises(OutOfBounds, match=r"at most 60 s \(3001 frames\)"):
        bounds.check_reference_header(50.0, 2_500_000)
    with pytest.raises(OutOfBounds, match="not grounded"):
        bounds.check_reference(ref.base_pos + np.array([0.0, 0.0, 1e6]), 50.0)
    with pytest.raises(OutOfBounds, match="from the origin"):
        bounds.check_reference(ref.base_pos + np.array([1e4, 0.0, 0.0]), 50.0)
    jump = ref.base_pos.copy()
    jump[10:, 1] += 50.0
    with pytest.raises(OutOfBounds, match="at frame 10"):
        bounds.check_reference(jump, 50.0)


def test_direction_retargeter_names_a_zero_frame_rate(walk, g1):
    from s3.retarget.base import RetargetError
    from s3.retarget.direction_matching import DirectionMatchingRetargeter
    with pytest.raises(RetargetError, match="frame rate 0.0 is not positive"):
        DirectionMatchingRetargeter(g1).retarget(hm.MotionClip(joints=walk.joints, fps=0.0))


# --- requests --------------------------------------------------------------------------------

LIMITS = GeneratorLimits()


@pytest.mark.parametrize("text, code", [("a person\x00walks", "U+0000"), ("wave\x01", "U+0001"),
                                        ("jump\x1b[31m", "U+001B"), ("kick\x7f", "U+007F"),
                                        ("run\x85", "U+0085")])
def test_control_characters_are_refused_with_a_named_reason(text, code):
    assert code in text_problem(text)
    with pytest.raises(GenerationError, match=re.escape(f"control character {code}")):
        check_request(text, 1, 0, {}, LIMITS)


@pytest.mark.parametrize("text", ["a person waves 👋", "a family 👨‍👩‍👧 walks",
                                  "a person\twalks\r\nand waves", "ein Mensch läuft"])
def test_emoji_and_ordinary_whitespace_are_fine(text):
    assert text_problem(text) == ""
    assert check_request(text, 1, 0, {}, LIMITS).text == text.strip()


def test_seeds_whose_candidates_overflow_int64_are_refused():
    high = SEED_RANGE[1]
    assert check_request("a person waves", 8, high - 7, {}, LIMITS).seed == high - 7
    with pytest.raises(GenerationError, match=r"seed .* out of range: .*seed \+ 7"):
        check_request("a person waves", 8, high - 6, {}, LIMITS)
    with pytest.raises(GenerationError, match="out of range"):
        check_request("a person waves", 0, high, {}, LIMITS)  # N = 0: the default 8
    assert check_request("a person waves", 1, SEED_RANGE[0], {}, LIMITS).seed == SEED_RANGE[0]
