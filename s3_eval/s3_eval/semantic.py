"""The semantic arm's per-sample distances: how well each executed motion matches its prompt.

Preferred: the HumanML3D text-motion evaluator's matching distance between the caption and the
rollout projected back to the 22 joints (lower = better match). When the evaluator's files are
absent, the documented fallback: the executed motion's distance to the generated one
(:func:`s3_eval.fidelity.executed_distance`, m). Either needs the run's per-sample cache and
the G1 -> 22-joint projection; without them the arm is skipped and ``skipped`` says why.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from s3_eval.arms import SampleKey
from s3_eval.table import SampleRow


@dataclass(frozen=True)
class SemanticDistances:
    """distances: per sample key, lower = better match (missing or NaN: no value); kind
    'matching' (the evaluator's) or 'fidelity' (the fallback), '' when skipped."""

    distances: dict[SampleKey, float] = field(default_factory=dict)
    kind: str = ""
    unit: str = ""
    skipped: str = ""

    @property
    def available(self) -> bool:
        return not self.skipped

    @property
    def description(self) -> str:
        if self.skipped:
            return f"skipped ({self.skipped})"
        if self.kind == "matching":
            return ("the HumanML3D evaluator's matching distance between the caption and the "
                    "executed motion projected to the 22 joints (lower = better)")
        return ("fallback (the evaluator's files are absent): the executed motion's mean "
                "per-joint position error against the generated motion after aligning the "
                "root, m (lower = closer to what was generated)")


def skipped(reason: str) -> SemanticDistances:
    return SemanticDistances(skipped=reason)


def semantic_distances(rows: Sequence[SampleRow], cache_dir: Path | None) -> SemanticDistances:
    """The distances of ``rows`` from the samples cached under ``cache_dir``."""
    if cache_dir is None:
        return skipped("no per-sample cache was given, so there are no motions to score")
    if not Path(cache_dir).is_dir():
        return skipped(f"the per-sample cache {cache_dir} does not exist")
    return skipped("the G1 -> 22-joint projection of the text-motion evaluator is not in "
                   "this tree")

