"""The best-of-N curve: the arms' upright rate when only the first n samples were drawn.

At n = 1 the physics choice of a one-retargeter pool is the single sample; at the run's N it
is the physics best-of-N. Under the paper criterion a gate REJECT is exactly a fall, so the
physics choice is upright whenever any of its n samples is: its upright curve is the oracle's
at n, and what selection adds over n shows as the gap to the ceiling (the oracle at the run's
N) closing. The PASS rate of the chosen clip is the hardware gate's view of the same curve.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

from s3 import criteria
from s3.selection import RiskNormalizer
from s3_eval.arms import Prompt, Rate, choose, rate


@dataclass(frozen=True)
class CurvePoint:
    """At n samples: the physics choice's upright and PASS rates, the kinematic choice's
    upright rate, the oracle's (any of n upright), and the gap to the ceiling (the oracle at
    the largest n), as a rate difference."""

    n: int
    physics_upright: Rate
    physics_pass: Rate
    kinematic_upright: Rate
    oracle_upright: Rate
    gap_to_ceiling: float


def best_of_n_curve(prompts: Sequence[Prompt], pool: str, retargeters: Sequence[str],
                    normalizer: RiskNormalizer, max_n: int) -> list[CurvePoint]:
    """The curve for n = 1..``max_n`` over ``prompts`` (each counted at every n)."""
    if max_n < 1:
        raise ValueError(f"the best-of-N curve needs max_n >= 1, got {max_n}")
    points = []
    for n in range(1, max_n + 1):
        choices = [choose(p, pool, retargeters, normalizer, num_samples=n) for p in prompts]
        physics = [c.chosen["physics"] for c in choices]
        kinematic = [c.chosen["kinematic"] for c in choices]
        points.append(CurvePoint(
            n=n,
            physics_upright=rate([o is not None and o.upright for o in physics]),
            physics_pass=rate([o is not None and o.gate == criteria.PASS for o in physics]),
            kinematic_upright=rate([o is not None and o.upright for o in kinematic]),
            oracle_upright=rate([c.oracle_upright for c in choices]),
            gap_to_ceiling=0.0))
    ceiling = points[-1].oracle_upright.value
    return [replace(p, gap_to_ceiling=ceiling - p.physics_upright.value) for p in points]
