"""The evaluation's arms: per prompt, what each selection rule would execute from its pool.

A pool is one prompt's N samples under one retargeter (the paper's setting) or under all of
the run's retargeters together (``UNION``: S3's selector ranks that union). The arms, on the
same pool (``s3.selection`` computes each):

- ``single``: sample 0 under the pool's first retargeter (no selection);
- ``kinematic``: the lowest combined kinematic risk score (:class:`s3.selection.RiskNormalizer`
  fitted on every sample of the evaluated population, so the choice does not depend on the
  order prompts ran in);
- ``physics``: S3's selection under the paper criterion, the lowest (gate, e);
- ``strict``: S3's selection under the strict criterion (the paper's tracking plus the base
  and heading bounds of ``s3.criteria``, its own gate), what ``criterion: strict`` executes;
- ``oracle``: no choice, the ceiling: does any sample of the pool stay upright;
- ``semantic`` (beyond the paper): :func:`s3.selection.semantic_select`, when text-motion
  distances are given.

A choice of nothing (every sample REJECT, or no features for the kinematic arm) executes
nothing: it is not upright.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from s3 import criteria
from s3.outcome import Outcome
from s3.selection import RiskNormalizer, first_sample, kinematic_best, select, semantic_select
from s3.stats import wilson_interval
from s3_eval.table import RISK_FIELDS, SampleRow

ARMS = ("single", "kinematic", "physics", "strict", "oracle", "semantic")
ARM_TITLES = {
    "single": "single sample",
    "kinematic": "kinematic best-of-N",
    "physics": "physics best-of-N (S3, paper criterion)",
    "strict": "physics best-of-N (S3, strict criterion)",
    "oracle": "oracle any-of-N upright",
    "semantic": "semantic-aware best-of-N",
}
UNION = "union"
"""The pool name of all retargeters together."""

SampleKey = tuple[str, int, int, str]
"""(source, prompt_id, sample, retargeter): one row of the table."""


def sample_key(row: SampleRow) -> SampleKey:
    return (row.source, row.prompt_id, row.sample, row.retargeter)


def _gate_level(name: str) -> int:
    return criteria.GATE_NAMES.index(name) if name in criteria.GATE_NAMES else criteria.REJECT


def row_outcome(row: SampleRow) -> Outcome:
    """The row as the selection's :class:`Outcome` (candidate_index = sample; a failed sample,
    or one without a gate, is REJECT)."""
    features = np.array([getattr(row, name) for name in RISK_FIELDS], dtype=np.float64)
    gate = criteria.REJECT if row.error else _gate_level(row.gate)
    return Outcome(
        request_id=f"{row.source}/{row.prompt_id}", candidate_index=row.sample,
        retargeter=row.retargeter, gate=gate, upright=bool(row.upright and not row.error),
        tracked=bool(row.tracked and not row.error), tracking_error=float(row.e),
        min_pelvis_height=float(row.min_pelvis_height), max_tilt=float(row.max_tilt),
        base_error_max=float(row.base_error_max), tracked_strict=bool(row.tracked_strict),
        gate_strict=criteria.REJECT if row.error else _gate_level(row.gate_strict),
        policy=row.policy, error=row.error,
        risk_features=features if np.isfinite(features).all() else None)


@dataclass(frozen=True)
class Prompt:
    """One prompt of one source with its rows (every sample under every retargeter)."""

    source: str
    prompt_id: int
    caption: str
    category: str
    excluded: bool
    low_pelvis: bool
    rows: tuple[SampleRow, ...]


def group_prompts(rows: Sequence[SampleRow]) -> list[Prompt]:
    """Rows grouped by (source, prompt_id), in order of first appearance. ValueError when a
    prompt's rows disagree on its caption, category or labels, or repeat a sample key."""
    groups: dict[tuple[str, int], list[SampleRow]] = {}
    for row in rows:
        groups.setdefault((row.source, row.prompt_id), []).append(row)
    prompts = []
    for (source, pid), members in groups.items():
        head = members[0]
        labels = {(r.caption, r.category, r.excluded, r.low_pelvis) for r in members}
        if len(labels) > 1:
            raise ValueError(f"prompt {pid} ({source}) has rows of different captions or labels")
        keys = [sample_key(r) for r in members]
        if len(set(keys)) != len(keys):
            raise ValueError(f"prompt {pid} ({source}) repeats a (sample, retargeter) row")
        prompts.append(Prompt(source, pid, head.caption, head.category, head.excluded,
                              head.low_pelvis, tuple(members)))
    return prompts


def retargeter_order(rows: Sequence[SampleRow]) -> tuple[str, ...]:
    """The run's retargeters in order of first appearance (the first is the single sample's)."""
    return tuple(dict.fromkeys(r.retargeter for r in rows))


def pool_names(retargeters: Sequence[str]) -> tuple[str, ...]:
    """Each retargeter's pool, then ``UNION`` when there is more than one retargeter."""
    return tuple(retargeters) + ((UNION,) if len(retargeters) > 1 else ())


def fitted_normalizer(rows: Sequence[SampleRow]) -> RiskNormalizer:
    """A :class:`RiskNormalizer` that has observed the features of every row that has them."""
    normalizer = RiskNormalizer()
    for row in rows:
        features = np.array([getattr(row, name) for name in RISK_FIELDS], dtype=np.float64)
        if not row.error and np.isfinite(features).all():
            normalizer.observe(features)
    return normalizer


@dataclass
class PromptChoice:
    """What each arm chose for one prompt from one pool (``chosen[arm]``; None: nothing)."""

    prompt: Prompt
    pool: str
    outcomes: list[Outcome]
    chosen: dict[str, Outcome | None] = field(default_factory=dict)
    oracle_upright: bool = False
    oracle_tracked: bool = False
    oracle_tracked_strict: bool = False


def choose(prompt: Prompt, pool: str, retargeters: Sequence[str], normalizer: RiskNormalizer,
           distances: Mapping[SampleKey, float] | None = None,
           num_samples: int | None = None) -> PromptChoice:
    """The arms' choices for ``prompt`` from ``pool`` (a retargeter name or ``UNION``), using
    its first ``num_samples`` samples (sample index below it; None: all). Without
    ``distances`` the semantic arm is not computed (no ``chosen['semantic']``)."""
    order = tuple(retargeters) if pool == UNION else (pool,)
    outcomes = [row_outcome(r) for r in prompt.rows if r.retargeter in order
                and (num_samples is None or r.sample < num_samples)]
    result = select(outcomes, retargeters=order, criterion="paper")
    choice = PromptChoice(prompt=prompt, pool=pool, outcomes=result.outcomes)
    choice.chosen["single"] = first_sample(result.outcomes, order)
    choice.chosen["kinematic"] = kinematic_best(result.outcomes, normalizer, order)
    choice.chosen["physics"] = result.chosen
    choice.chosen["strict"] = select(outcomes, retargeters=order, criterion="strict").chosen
    choice.oracle_upright = any(o.upright for o in outcomes)
    choice.oracle_tracked = any(o.tracked for o in outcomes)
    choice.oracle_tracked_strict = any(o.tracked_strict for o in outcomes)
    if distances is not None:
        by_key = {(s, r): d for (src, pid, s, r), d in distances.items()
                  if src == prompt.source and pid == prompt.prompt_id}
        choice.chosen["semantic"] = semantic_select(result.outcomes, by_key, retargeters=order)
    return choice


@dataclass(frozen=True)
class Rate:
    """k of n with its Wilson 95 % interval (NaN for n = 0)."""

    k: int
    n: int

    @property
    def value(self) -> float:
        return self.k / self.n if self.n else math.nan

    @property
    def interval(self) -> tuple[float, float]:
        return wilson_interval(self.k, self.n) if self.n else (math.nan, math.nan)

    def text(self) -> str:
        """'0.835 [0.777, 0.880] (167/200)', or 'n/a (0 prompts)'."""
        if not self.n:
            return "n/a (0 prompts)"
        lo, hi = self.interval
        return f"{self.value:.3f} [{lo:.3f}, {hi:.3f}] ({self.k}/{self.n})"


def rate(flags: Sequence[bool]) -> Rate:
    return Rate(int(sum(bool(f) for f in flags)), len(flags))


@dataclass(frozen=True)
class ArmSummary:
    """One arm over a set of prompts. gates: (PASS, CAUTION, REJECT, nothing chosen) counts of
    the chosen clips (under the paper's gate); mean_e: rad, over the chosen clips with a finite
    e (NaN if none); tracked_strict: the chosen clip met the strict criterion. The oracle
    chooses no clip: gates and mean_e are None, upright / tracked / tracked_strict say whether
    any sample was."""

    arm: str
    upright: Rate
    tracked: Rate
    gates: tuple[int, int, int, int] | None
    mean_e: float | None
    tracked_strict: Rate = Rate(0, 0)


def chosen_upright(choice: PromptChoice, arm: str) -> bool:
    """Whether ``arm``'s choice for the prompt stayed upright (the oracle: any sample did)."""
    if arm == "oracle":
        return choice.oracle_upright
    o = choice.chosen.get(arm)
    return o is not None and o.upright


def summarize(choices: Sequence[PromptChoice], arm: str) -> ArmSummary:
    """``arm`` over ``choices`` (one per prompt)."""
    if arm == "oracle":
        return ArmSummary(arm, rate([c.oracle_upright for c in choices]),
                          rate([c.oracle_tracked for c in choices]), None, None,
                          rate([c.oracle_tracked_strict for c in choices]))
    picked = [c.chosen.get(arm) for c in choices]
    gates = [0, 0, 0, 0]
    for o in picked:
        gates[3 if o is None else o.gate] += 1
    errors = [o.tracking_error for o in picked
              if o is not None and not o.error and math.isfinite(o.tracking_error)]
    return ArmSummary(arm, rate([o is not None and o.upright for o in picked]),
                      rate([o is not None and o.tracked for o in picked]), tuple(gates),
                      float(np.mean(errors)) if errors else math.nan,
                      rate([o is not None and o.tracked_strict for o in picked]))
