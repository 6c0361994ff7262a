"""The paper's two criteria side by side: upright (did not fall) against tracked (followed the
reference within the tracking bounds), per sample.

Tracked implies upright (``s3.criteria``: a fall is never tracked), so the off-diagonal cell
that matters is upright but not tracked: the robot stood but did something else.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from s3_eval.table import SampleRow


@dataclass(frozen=True)
class Confusion:
    """Counts of samples by (upright, tracked)."""

    upright_tracked: int
    upright_not_tracked: int
    fallen_tracked: int
    fallen_not_tracked: int

    @property
    def total(self) -> int:
        return (self.upright_tracked + self.upright_not_tracked + self.fallen_tracked
                + self.fallen_not_tracked)

    @property
    def agreement(self) -> float:
        """Fraction of samples the two criteria judge alike (NaN for none)."""
        same = self.upright_tracked + self.fallen_not_tracked
        return same / self.total if self.total else float("nan")


def confusion(rows: Sequence[SampleRow]) -> Confusion:
    """Upright against tracked over the rows whose rollout ran (failed rows are left out)."""
    ran = [r for r in rows if not r.error]
    return Confusion(
        upright_tracked=sum(r.upright and r.tracked for r in ran),
        upright_not_tracked=sum(r.upright and not r.tracked for r in ran),
        fallen_tracked=sum(not r.upright and r.tracked for r in ran),
        fallen_not_tracked=sum(not r.upright and not r.tracked for r in ran))
