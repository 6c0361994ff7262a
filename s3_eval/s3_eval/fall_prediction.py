"""How well the kinematic risk features, alone and combined, predict a fall (the paper's
kinematic verifier): the AUROC of each over the samples, a fall (not upright) the positive.

Each feature is sign-aligned first (``s3.risk_features.RISK_SIGNS``: a low pelvis is the risk),
so an AUROC above 0.5 means the feature ranks falls above upright samples as intended; the
combined score is :meth:`s3.selection.RiskNormalizer.score`, the kinematic arm's ranking.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from s3.risk_features import FEATURE_NAMES, RISK_SIGNS
from s3.selection import RiskNormalizer
from s3.stats import auroc
from s3_eval.table import RISK_FIELDS, SampleRow

COMBINED = "combined score"


@dataclass(frozen=True)
class FeatureAuroc:
    """name: a feature of ``FEATURE_NAMES`` or ``COMBINED``; auroc NaN with ``note`` saying
    why when it has no value (one class only)."""

    name: str
    auroc: float
    num_falls: int
    num_samples: int
    note: str = ""


def fall_aurocs(rows: Sequence[SampleRow], normalizer: RiskNormalizer) -> list[FeatureAuroc]:
    """The AUROC of each feature and of the combined score over the rows that ran and have
    finite features."""
    usable = []
    for row in rows:
        f = np.array([getattr(row, name) for name in RISK_FIELDS], dtype=np.float64)
        if not row.error and np.isfinite(f).all():
            usable.append((not row.upright, f))
    falls = [fell for fell, _ in usable]
    features = np.array([f for _, f in usable]).reshape(-1, len(FEATURE_NAMES))
    scores = {name: RISK_SIGNS[i] * features[:, i] for i, name in enumerate(FEATURE_NAMES)}
    scores[COMBINED] = np.array([normalizer.score(f) for f in features])
    results = []
    for name, s in scores.items():
        try:
            value, note = auroc(falls, s), ""
        except ValueError as exc:
            value, note = float("nan"), str(exc)
        results.append(FeatureAuroc(name, value, int(sum(falls)), len(falls), note))
    return results
