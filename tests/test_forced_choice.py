"""The operator's forced choice (s3.selection.parse_choice / forced_choice): the named candidate
is executed when it exists and is not REJECT under the request's criterion; otherwise nothing
is chosen and the reason names the problem."""

import pytest

from s3 import criteria
from s3.outcome import Outcome
from s3.selection import Choice, forced_choice, parse_choice, select

PASS, CAUTION, REJECT = criteria.PASS, criteria.CAUTION, criteria.REJECT
R = ("direction_matching", "position_matching")


def out(i, r="direction_matching", gate=PASS, e=0.1, error="", **kw):
    return Outcome(request_id="r", candidate_index=i, retargeter=r, gate=gate, tracking_error=e,
                   upright=gate != REJECT, error=error, reference_hash=f"{i:02d}{len(r):02d}abcdef",
                   fallen_reason="pelvis below 0.25 m" if gate == REJECT else "", **kw)


POOL = [out(0, R[0], PASS, 0.05), out(0, R[1], CAUTION, 0.20),
        out(1, R[0], REJECT, 0.30), out(1, R[1], PASS, 0.12, error="mujoco diverged")]


def test_parse_choice():
    assert parse_choice("3:position_matching") == Choice(3, "position_matching")
    assert parse_choice(" 0:direction_matching:0a1b2c3d ") == Choice(0, "direction_matching",
                                                                    "0a1b2c3d")
    assert Choice(3, "position_matching", "0a1b2c3d").text() == "3:position_matching:0a1b2c3d"
    for bad in ("", "3", "x:position", "-1:position", "3:", "3:pos ition", "3:position:XYZ",
                "3:position:", "1:a:b:c"):
        with pytest.raises(ValueError, match="malformed choose option"):
            parse_choice(bad)


def test_a_non_reject_candidate_other_than_the_criterions_is_chosen():
    base = select(POOL, retargeters=R)
    assert base.chosen.key == (0, R[0]) and not base.operator_choice
    forced = forced_choice(base, Choice(0, R[1]))
    assert forced.has_choice and forced.chosen.key == (0, R[1]) and forced.operator_choice
    assert "operator's choice 0:position_matching" in forced.reason
    assert "CAUTION" in forced.reason and "chose candidate 0 / direction_matching" in forced.reason
    # The table and the other arms are the criterion's.
    assert forced.outcomes == base.outcomes and forced.first_sample is base.first_sample
    assert forced.summary()["operator_choice"] is True
    assert forced.summary()["chosen"]["retargeter"] == R[1]


def test_a_unique_prefix_names_the_retargeter_and_the_hash_pins_the_reference():
    base = select(POOL, retargeters=R)
    assert forced_choice(base, Choice(0, "position")).chosen.key == (0, R[1])
    pinned = forced_choice(base, Choice(0, "position", POOL[1].reference_hash))
    assert pinned.chosen is POOL[1]
    other = forced_choice(base, Choice(0, "position", "ffffffff"))
    assert other.chosen is None and "its reference is not the one chosen" in other.reason


@pytest.mark.parametrize("choice, words", [
    (Choice(1, R[0]), ["candidate 1 / direction_matching is REJECT under the criterion 'paper'",
                       "pelvis below 0.25 m"]),
    (Choice(1, R[1]), ["REJECT", "rollout failed: mujoco diverged"]),
    (Choice(7, R[0]), ["no such outcome in this request", "candidates 0, 1"]),
    (Choice(0, "dance"), ["no such outcome", "retargeters direction_matching, "
                                             "position_matching"]),
    (Choice(0, ""), ["no such outcome"]),  # '' is a prefix of both: ambiguous
])
def test_reject_unknown_or_ambiguous_choices_choose_nothing_and_say_why(choice, words):
    forced = forced_choice(select(POOL, retargeters=R), choice)
    assert forced.chosen is None and not forced.has_choice and forced.operator_choice
    for w in words:
        assert w in forced.reason
    assert "nothing executed" in forced.reason


def test_the_generator_lets_the_option_through_to_the_selector():
    requests = pytest.importorskip("s3_generator.requests")
    checked = requests.check_request("a person waves", 2, 0, {"choose": "1:position"},
                                     requests.GeneratorLimits())
    assert checked.num_candidates == 2


def test_the_requests_criterion_decides_what_is_reject():
    still = Outcome(request_id="r", candidate_index=0, retargeter="direction", gate=PASS,
                    upright=True, tracked=True, tracking_error=0.05, tracked_strict=False,
                    gate_strict=REJECT)
    walks = Outcome(request_id="r", candidate_index=1, retargeter="direction", gate=PASS,
                    upright=True, tracked=True, tracking_error=0.09, tracked_strict=True,
                    gate_strict=PASS)
    assert forced_choice(select([still, walks], criterion="paper"),
                         Choice(0, "direction")).chosen is still
    strict = forced_choice(select([still, walks], criterion="strict"), Choice(0, "direction"))
    assert strict.chosen is None and "REJECT under the criterion 'strict'" in strict.reason
