"""The candidate table an operator reads: one row per outcome, the chosen one marked."""

from __future__ import annotations

import math

from s3.outcome import Outcome
from s3.selection import choices_by_criterion

COLUMNS = ("cand", "retargeter", "gate", "strict", "upright", "tracked", "e [rad]",
           "base err [m]", "travel", "lag [s]", "min pelvis [m]", "max tilt [deg]",
           "start dev [rad]", "policy", "note")
"""gate: the paper's; strict: the strict criterion's gate (``s3.criteria``); base err: max
horizontal pelvis error; travel: travel achieved / asked ('-' when the clip asks for little);
lag: the policy's reference clock behind the rollout's at its end."""


def _num(x: float, digits: int) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def outcome_row(o: Outcome) -> tuple[str, ...]:
    """The cells of ``o`` in ``COLUMNS`` order."""
    note = o.error or (f"fell in {o.failed_part}: {o.fallen_reason}" if not o.upright else "")
    return (str(o.candidate_index), o.retargeter, "ERROR" if o.error else o.gate_name,
            "ERROR" if o.error else o.gate_strict_name,
            "yes" if o.upright else "no", "yes" if o.tracked else "no",
            _num(o.tracking_error, 3), _num(o.base_error_max, 2), _num(o.travel_ratio, 2),
            _num(o.reference_lag, 1), _num(o.min_pelvis_height, 2),
            _num(math.degrees(o.max_tilt) if math.isfinite(o.max_tilt) else float("nan"), 1),
            _num(o.start_deviation, 2), o.policy, note[:60])


def format_outcome_table(outcomes: list[Outcome], chosen: tuple[int, str] | None = None) -> str:
    """A fixed-width text table of ``outcomes`` sorted by (candidate, retargeter); the row
    whose key is ``chosen`` is marked with '>'."""
    rows = [(">" if chosen == o.key else " ", *outcome_row(o))
            for o in sorted(outcomes, key=lambda o: o.key)]
    header = (" ", *COLUMNS)
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip()
             for r in [header, *rows]]
    return "\n".join(lines)


def format_choices(outcomes: list[Outcome], retargeters: tuple[str, ...] = ()) -> str:
    """One line: what each selection criterion would choose from ``outcomes``."""
    parts = []
    for name, o in choices_by_criterion(outcomes, retargeters).items():
        parts.append(f"{name}: " + ("nothing executable" if o is None else
                     f"candidate {o.candidate_index} / {o.retargeter} ({o.gate_name}, "
                     f"e {_num(o.tracking_error, 3)} rad, base err "
                     f"{_num(o.base_error_max, 2)} m)"))
    return "choice by criterion: " + "; ".join(parts)
