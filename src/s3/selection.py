"""Choosing one clip from a request's pool of rollout outcomes, and the paper's other arms.

The pool is every outcome of one request: all candidates times all retargeters (the union of
both is one pool). The paper's physics best-of-N is the lexicographic minimum of (gate level,
tracking error e). Beside it the selection reports, on the same candidates:

- first sample: candidate 0 with the request's first retargeter (what a system without
  selection would execute);
- kinematic best-of-N: the lowest mean of the six risk features, z-scored over the features
  of every candidate the selector has seen so far (a :class:`RiskNormalizer` the caller keeps)
  and sign-aligned so that larger is riskier;
- oracle any-of-N: whether any outcome passed the gate.

Beyond the paper, :func:`semantic_select` breaks near-ties in tracking error by how well the
executed motion matches the text (the evaluation's fifth arm).

Deterministic ties: equal ranks go to the lower candidate index, then to the retargeter that
comes first in the order given (retargeters not in that order after it, by name). Outcomes
whose rollout failed (``error``) count as REJECT and are never chosen.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from s3 import criteria
from s3.outcome import Outcome
from s3.risk_features import FEATURE_NAMES, RISK_SIGNS

Rank = tuple[int, float]
"""(level, cost): level a gate level (PASS, CAUTION, REJECT), cost the tie-break (lower wins)."""


def paper_rank(o: Outcome) -> Rank:
    """The paper's physics best-of-N: (gate, e). A failed rollout is REJECT with infinite e;
    a NaN e ranks after every number."""
    if o.error:
        return (criteria.REJECT, math.inf)
    e = float(o.tracking_error)
    return (int(o.gate), e if math.isfinite(e) else math.inf)


def strict_rank(o: Outcome) -> Rank:
    """S3's strict criterion (``s3.criteria`` module doc): (gate_strict, e). A rollout whose
    base did not follow the reference (or that was not tracked) is REJECT, so a candidate that
    stands still never wins a walking prompt."""
    if o.error:
        return (criteria.REJECT, math.inf)
    e = float(o.tracking_error)
    return (int(o.gate_strict), e if math.isfinite(e) else math.inf)


CRITERIA: dict[str, Callable[[Outcome], Rank]] = {
    "paper": paper_rank,
    "strict": strict_rank,
}
"""Ranking criteria by name; a stricter one is one more entry (level REJECT = not executable)."""


def rank_function(criterion: str) -> Callable[[Outcome], Rank]:
    """The rank function of ``criterion``; ValueError naming the known ones otherwise."""
    try:
        return CRITERIA[criterion]
    except KeyError:
        raise ValueError(f"unknown selection criterion {criterion!r}; known: "
                         f"{', '.join(CRITERIA)}") from None


class RiskNormalizer:
    """Running mean and standard deviation of the six risk features of every candidate seen.

    Population statistics (numpy's default ``ddof=0``) over all observations so far; a
    feature whose spread is zero scores 0 (it cannot tell candidates apart).
    """

    def __init__(self) -> None:
        self.count = 0
        self._mean = np.zeros(len(FEATURE_NAMES))
        self._m2 = np.zeros(len(FEATURE_NAMES))  # sum of squared deviations (Welford)

    def observe(self, features: np.ndarray) -> None:
        """Add one candidate's (6,) features; ValueError for a wrong size or non-finite value."""
        f = np.asarray(features, dtype=np.float64)
        if f.shape != (len(FEATURE_NAMES),):
            raise ValueError(f"risk features have shape {f.shape}, expected "
                             f"({len(FEATURE_NAMES)},)")
        if not np.isfinite(f).all():
            raise ValueError("risk features contain NaN or inf")
        # Welford's update: stable where sums of squares would cancel.
        self.count += 1
        delta = f - self._mean
        self._mean = self._mean + delta / self.count
        self._m2 = self._m2 + delta * (f - self._mean)

    @property
    def mean(self) -> np.ndarray:
        """(6,) mean of the observed features (zeros before any)."""
        return self._mean.copy()

    @property
    def std(self) -> np.ndarray:
        """(6,) population standard deviation of the observed features (zeros before any)."""
        return np.sqrt(np.maximum(self._m2, 0.0) / max(self.count, 1))

    def score(self, features: np.ndarray) -> float:
        """Mean sign-aligned z-score of (6,) features: larger is riskier."""
        std = self.std
        spread = std > 0.0
        z = np.where(spread, (np.asarray(features, dtype=np.float64) - self._mean)
                     / np.where(spread, std, 1.0), 0.0)
        return float(np.mean(RISK_SIGNS * z))


@dataclass
class SelectionResult:
    """The decision for one request (the core type behind ``s3_msgs/Selection``).

    chosen: the outcome to execute, None when none may be (``reason`` says why).
    outcomes: the whole table, in ranking order of candidates and retargeters.
    first_sample / kinematic_best: those arms' outcomes, None when missing / not computed.
    num_expected: outcomes waited for (N x retargeters - dropped); num_missing: of those, how
    many had not arrived when the selection was made.
    """

    request_id: str
    prompt: str
    criterion: str
    chosen: Outcome | None
    reason: str
    outcomes: list[Outcome] = field(default_factory=list)
    num_expected: int = 0
    num_missing: int = 0
    first_sample_retargeter: str = ""
    first_sample: Outcome | None = None
    kinematic_best: Outcome | None = None
    oracle_any_pass: bool = False
    operator_choice: bool = False
    """True: ``chosen`` (or its absence) is the operator's forced choice, not the criterion's."""

    @property
    def has_choice(self) -> bool:
        return self.chosen is not None

    def summary(self) -> dict:
        """Plain values for logs and the session log (no arrays)."""
        def key(o: Outcome | None):
            return None if o is None else {"candidate_index": o.candidate_index,
                                           "retargeter": o.retargeter, "gate": o.gate_name,
                                           "tracking_error": float(o.tracking_error)}
        return {"criterion": self.criterion, "reason": self.reason,
                "chosen": key(self.chosen), "num_outcomes": len(self.outcomes),
                "num_expected": self.num_expected, "num_missing": self.num_missing,
                "first_sample": key(self.first_sample),
                "kinematic_best": key(self.kinematic_best),
                "oracle_any_pass": self.oracle_any_pass,
                "operator_choice": self.operator_choice}


def _order_key(retargeters: Sequence[str]) -> Callable[[Outcome], tuple]:
    """Sort key of the deterministic tie-break: candidate index, then retargeter order."""
    position = {name: i for i, name in enumerate(retargeters)}
    return lambda o: (o.candidate_index, position.get(o.retargeter, len(position)), o.retargeter)


def _describe(o: Outcome) -> str:
    return f"candidate {o.candidate_index} / {o.retargeter}"


def first_sample(outcomes: Sequence[Outcome], retargeters: Sequence[str]) -> Outcome | None:
    """Candidate 0 with the first retargeter of ``retargeters`` (None if it did not arrive)."""
    if not retargeters:
        return None
    return next((o for o in outcomes if o.key == (0, retargeters[0])), None)


def kinematic_best(outcomes: Sequence[Outcome], normalizer: RiskNormalizer,
                   retargeters: Sequence[str]) -> Outcome | None:
    """The outcome whose risk features score lowest under ``normalizer`` (ties: the order of
    the tie-break); None when no outcome carries features."""
    scored = [o for o in sorted(outcomes, key=_order_key(retargeters))
              if o.risk_features is not None and np.asarray(o.risk_features).size == len(FEATURE_NAMES)
              and np.isfinite(o.risk_features).all()]
    if not scored or normalizer.count == 0:
        return None
    return min(scored, key=lambda o: normalizer.score(o.risk_features))


def select(outcomes: Sequence[Outcome], *, request_id: str = "", prompt: str = "",
           retargeters: Sequence[str] = (), criterion: str = "paper",
           normalizer: RiskNormalizer | None = None, num_expected: int | None = None
           ) -> SelectionResult:
    """Choose among one request's ``outcomes`` by ``criterion`` and compute the other arms.

    ``retargeters`` is the request's retargeter order (first = the first sample's); outcomes
    are one per (candidate_index, retargeter), a repeated key is a ValueError. ``normalizer``
    holds the risk-feature statistics (the caller has observed these outcomes' features);
    without one the kinematic arm is not computed. ``num_expected`` defaults to the pool size.
    """
    rank = rank_function(criterion)
    keys = [o.key for o in outcomes]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise ValueError(f"outcome {dup} appears more than once in the pool")
    table = sorted(outcomes, key=_order_key(retargeters))
    expected = len(table) if num_expected is None else int(num_expected)
    missing = max(0, expected - len(table))
    order = {id(o): i for i, o in enumerate(table)}
    # Ties in rank keep the table order: lower candidate index, then retargeter order.
    ranked = sorted(table, key=lambda o: (rank(o), order[id(o)]))
    eligible = [o for o in ranked if not o.error and rank(o)[0] < criteria.REJECT]
    of = f"{len(table)} outcomes" + (f" ({missing} of {expected} missing)" if missing else "")
    chosen = eligible[0] if eligible else None
    if chosen is not None:
        reason = (f"lowest (gate, e) by '{criterion}' of {of}: {_describe(chosen)}, "
                  f"{chosen.gate_name}, e = {chosen.tracking_error:.3f} rad")
    elif not table and expected == 0:
        reason = "no outcome to choose from: every candidate failed before verification"
    elif not table:
        reason = f"no outcome arrived (expected {expected})"
    else:
        best = ranked[0]
        why = best.failure_reason or f"rejected by criterion '{criterion}'"
        reason = f"all {of} REJECT; best {_describe(best)}: {why}"
    retargeter_order = list(retargeters) or sorted({o.retargeter for o in table})
    return SelectionResult(
        request_id=request_id, prompt=prompt, criterion=criterion, chosen=chosen,
        reason=reason, outcomes=table, num_expected=expected, num_missing=missing,
        first_sample_retargeter=retargeter_order[0] if retargeter_order else "",
        first_sample=first_sample(table, retargeter_order),
        kinematic_best=(kinematic_best(table, normalizer, retargeter_order)
                        if normalizer is not None else None),
        oracle_any_pass=any(not o.error and o.gate == criteria.PASS for o in table))


def choices_by_criterion(outcomes: Sequence[Outcome], retargeters: Sequence[str] = ()
                         ) -> dict[str, Outcome | None]:
    """What each criterion of ``CRITERIA`` would choose from ``outcomes`` (None: nothing
    executable), so a report can show the paper's choice beside the strict one."""
    return {name: select(outcomes, retargeters=retargeters, criterion=name).chosen
            for name in CRITERIA}


SEMANTIC_E_TOLERANCE = 0.02
"""rad: how much more tracking error than the best candidate's a candidate may have and still
compete on text-motion match (about a fifth of a typical e of 0.1 rad: differences below it are
within what a different seed of the same motion changes)."""


def semantic_select(outcomes: Sequence[Outcome], match_distance: Mapping[tuple[int, str], float],
                    *, retargeters: Sequence[str] = (), criterion: str = "paper",
                    e_tolerance: float = SEMANTIC_E_TOLERANCE) -> Outcome | None:
    """Semantic-aware selection (beyond the paper): among the outcomes of the best gate level
    whose tracking error is within ``e_tolerance`` rad of that level's best, the one whose
    executed motion matches the text best.

    ``match_distance`` maps an outcome's key (candidate_index, retargeter) to its text-motion
    distance (lower = better match: the evaluator's matching distance, or a fallback such as
    the executed motion's distance to the generated one). Outcomes without a finite distance
    compete after those with one; ties, and a pool with no distances at all, fall back to the
    ranking of ``criterion`` (so the choice is then :func:`select`'s). None when nothing is
    executable. ValueError for a negative or non-finite tolerance.
    """
    if not (math.isfinite(e_tolerance) and e_tolerance >= 0.0):
        raise ValueError(f"e_tolerance must be a finite number >= 0 rad, got {e_tolerance}")
    rank = rank_function(criterion)
    table = sorted(outcomes, key=_order_key(retargeters))
    order = {id(o): i for i, o in enumerate(table)}
    eligible = sorted((o for o in table if not o.error and rank(o)[0] < criteria.REJECT),
                      key=lambda o: (rank(o), order[id(o)]))
    if not eligible:
        return None
    level, best_e = rank(eligible[0])
    near = [o for o in eligible if rank(o)[0] == level and rank(o)[1] <= best_e + e_tolerance]

    def distance(o: Outcome) -> float:
        d = match_distance.get(o.key, math.nan)
        return float(d) if d is not None and math.isfinite(d) else math.inf

    # ``near`` is in rank order, so min() keeps the best-tracked of equal distances.
    return min(near, key=distance)


CHOOSE_OPTION = "choose"
"""The request option (``s3_msgs/Option`` key) that forces the executed candidate; its value is
``<candidate_index>:<retargeter>`` or ``<candidate_index>:<retargeter>:<reference_hash>`` (the
hash pins the very reference the operator looked at; see :func:`parse_choice`)."""
_CHOICE = re.compile(r"^(\d{1,6}):([A-Za-z0-9_.-]{1,64})(?::([0-9a-f]{8,128}))?$")


@dataclass(frozen=True)
class Choice:
    """An operator's forced choice: ``reference_hash`` '' accepts any reference of the key."""

    candidate_index: int
    retargeter: str
    reference_hash: str = ""

    def text(self) -> str:
        return f"{self.candidate_index}:{self.retargeter}" + (
            f":{self.reference_hash}" if self.reference_hash else "")


def parse_choice(value: str) -> Choice:
    """The :class:`Choice` of a ``choose`` option value; ValueError naming the problem.

    >>> parse_choice("3:position_matching")
    Choice(candidate_index=3, retargeter='position_matching', reference_hash='')
    """
    m = _CHOICE.match(value.strip()) if isinstance(value, str) else None
    if m is None:
        raise ValueError(f"malformed {CHOOSE_OPTION} option {str(value)[:80]!r}: expected "
                         "<candidate_index>:<retargeter>[:<reference_hash>], e.g. "
                         "3:position_matching")
    return Choice(int(m.group(1)), m.group(2), m.group(3) or "")


def _retargeter_named(name: str, known: Sequence[str]) -> str | None:
    """``name`` if known, else the one known retargeter it starts (``position`` for
    ``position_matching``), else None."""
    if name in known:
        return name
    starting = [k for k in known if k.startswith(name)]
    return starting[0] if len(starting) == 1 else None


def forced_choice(result: SelectionResult, choice: Choice) -> SelectionResult:
    """``result`` with the operator's ``choice`` in place of the criterion's: chosen when that
    outcome is in the pool, its reference is the pinned one and it is not REJECT under the
    result's criterion (failed rollouts are REJECT); otherwise nothing is chosen and ``reason``
    names the problem. The other arms and the table stay as the criterion computed them."""
    rank = rank_function(result.criterion)
    known = sorted({o.retargeter for o in result.outcomes})
    own = (f"the criterion '{result.criterion}' chose "
           + (_describe(result.chosen) if result.chosen is not None else "none"))
    retargeter = _retargeter_named(choice.retargeter, known)
    found = None if retargeter is None else next(
        (o for o in result.outcomes if o.key == (choice.candidate_index, retargeter)), None)
    asked = f"operator's choice {choice.candidate_index}:{choice.retargeter}"
    if found is None:
        indices = sorted({o.candidate_index for o in result.outcomes})
        problem = (f"{asked}: no such outcome in this request (candidates "
                   f"{', '.join(map(str, indices)) or 'none'}; retargeters "
                   f"{', '.join(known) or 'none'})")
    elif choice.reference_hash and found.reference_hash != choice.reference_hash:
        problem = (f"{asked}: its reference is not the one chosen (reference_hash "
                   f"{found.reference_hash[:12] or 'none'} here, {choice.reference_hash[:12]} "
                   "asked)")
    elif found.error or rank(found)[0] >= criteria.REJECT:
        why = found.failure_reason or f"rejected by criterion '{result.criterion}'"
        problem = (f"{asked}: {_describe(found)} is REJECT under the criterion "
                   f"'{result.criterion}' ({why})")
    else:
        return replace(result, chosen=found, operator_choice=True,
                       reason=(f"{asked}: {_describe(found)}, {found.gate_name}, e = "
                               f"{found.tracking_error:.3f} rad; {own}"))
    return replace(result, chosen=None, operator_choice=True,
                   reason=f"{problem}; nothing executed ({own})")
