"""The operator's candidate table and the line saying what each criterion would choose."""

from s3 import criteria
from s3.outcome import Outcome
from s3.outcome_table import COLUMNS, format_choices, format_outcome_table


def outcomes():
    still = Outcome(request_id="r", candidate_index=0, retargeter="direction", gate=criteria.PASS,
                    upright=True, tracked=True, tracking_error=0.05, base_error_max=1.6,
                    travel_asked=2.0, travel_achieved=0.1, tracked_strict=False,
                    gate_strict=criteria.REJECT)
    walks = Outcome(request_id="r", candidate_index=1, retargeter="direction", gate=criteria.PASS,
                    upright=True, tracked=True, tracking_error=0.09, base_error_max=0.12,
                    travel_asked=2.0, travel_achieved=1.9, tracked_strict=True,
                    gate_strict=criteria.PASS, reference_lag=0.0)
    return [still, walks]


def test_table_shows_both_gates_base_error_and_travel():
    text = format_outcome_table(outcomes(), chosen=(0, "direction"))
    header, first, second = text.splitlines()
    assert header.split()[:5] == ["cand", "retargeter", "gate", "strict", "upright"]
    assert len(COLUMNS) == 15
    assert first.startswith(">") and first.split()[1:5] == ["0", "direction", "PASS", "REJECT"]
    assert "1.60" in first and "0.05" in first  # base error, travel ratio
    assert second.split()[:4] == ["1", "direction", "PASS", "PASS"] and "0.95" in second


def test_choices_line_names_each_criterion():
    line = format_choices(outcomes())
    assert line.startswith("choice by criterion: ")
    assert "paper: candidate 0 / direction (PASS" in line
    assert "strict: candidate 1 / direction (PASS, e 0.090 rad, base err 0.12 m)" in line
    assert "strict: nothing executable" in format_choices(outcomes()[:1])
