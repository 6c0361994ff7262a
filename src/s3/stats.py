"""Small statistics for the evaluation and the replay, pure numpy.

``wilson_interval``: a binomial proportion's confidence interval (success rates over N clips);
``pearson_r``: linear correlation of two samples (simulated against executed tracking error);
``auroc``: how well a score ranks positives above negatives (simulated max tilt against clips
labelled unstable). Each raises ``ValueError`` naming the problem when its input cannot give a
number; callers report "n/a" then.
"""

from __future__ import annotations

import math

import numpy as np

Z_95 = 1.959963984540054
"""Two-sided 95 % normal quantile."""


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """(low, high) Wilson score interval of the proportion ``successes / trials``.

    Unlike the normal approximation it stays inside [0, 1] and is not degenerate at 0 or N
    successes, which small evaluations (N of 8 to 100) often hit."""
    if trials <= 0:
        raise ValueError(f"trials must be positive, got {trials}")
    if not 0 <= successes <= trials:
        raise ValueError(f"successes must lie in 0..{trials}, got {successes}")
    p = successes / trials
    z2 = z * z
    centre = (p + z2 / (2 * trials)) / (1 + z2 / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z2 / (4 * trials * trials)) / (1 + z2 / trials)
    # At 0 or N successes the bound is exactly 0 or 1; rounding would put it a hair inside,
    # on the wrong side of p itself.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high


def _paired(x, y) -> tuple[np.ndarray, np.ndarray]:
    a, b = np.asarray(x, dtype=np.float64).ravel(), np.asarray(y, dtype=np.float64).ravel()
    if a.shape != b.shape:
        raise ValueError(f"samples differ in length: {a.size} and {b.size}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("samples contain NaN or inf")
    return a, b


def pearson_r(x, y) -> float:
    """Pearson's correlation coefficient of two equally long samples (at least 2 values, neither
    constant)."""
    a, b = _paired(x, y)
    if a.size < 2:
        raise ValueError(f"Pearson r needs at least 2 pairs, got {a.size}")
    da, db = a - a.mean(), b - b.mean()
    norm = math.sqrt(float(np.dot(da, da)) * float(np.dot(db, db)))
    if norm == 0.0:
        raise ValueError("Pearson r is undefined for a constant sample")
    return float(np.clip(np.dot(da, db) / norm, -1.0, 1.0))


def auroc(labels, scores) -> float:
    """Area under the ROC curve of ``scores`` (higher: more likely positive) for binary
    ``labels`` (1/True positive): the probability that a random positive scores above a random
    negative, ties counting one half (the Mann-Whitney U statistic over n_pos * n_neg)."""
    y, s = _paired(labels, scores)
    if not np.isin(y, (0.0, 1.0)).all():
        raise ValueError("labels must be 0/1 or False/True")
    n_pos, n_neg = int(y.sum()), int(y.size - y.sum())
    if n_pos == 0 or n_neg == 0:
        raise ValueError(f"AUROC needs both classes, got {n_pos} positive and {n_neg} negative")
    ranks = _average_ranks(s)
    u = ranks[y == 1].sum() - n_pos * (n_pos + 1) / 2.0
    return float(u / (n_pos * n_neg))


def _average_ranks(s: np.ndarray) -> np.ndarray:
    """1-based ranks of ``s``, tied values sharing the mean of their ranks."""
    order = np.argsort(s, kind="mergesort")
    sorted_s = s[order]
    ranks = np.empty(s.size, dtype=np.float64)
    starts = np.flatnonzero(np.r_[True, sorted_s[1:] != sorted_s[:-1]])
    ends = np.r_[starts[1:], s.size]
    for lo, hi in zip(starts, ends):
        ranks[order[lo:hi]] = (lo + 1 + hi) / 2.0
    return ranks
