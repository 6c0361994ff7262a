"""s3.stats against scipy and scikit-learn on fixed inputs, Wilson against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import binomtest, pearsonr
from sklearn.metrics import roc_auc_score

from s3.stats import auroc, pearson_r, wilson_interval

RNG = np.random.default_rng(12)
X = RNG.normal(size=40)
Y = 0.6 * X + RNG.normal(scale=0.8, size=40)


@pytest.mark.parametrize("x, y", [
    (X, Y),
    (X[:3], Y[:3]),
    ([0.12, 0.15, 0.19, 0.14, 0.30], [0.14, 0.16, 0.22, 0.13, 0.41]),
    ([1.0, 2.0, 3.0], [3.0, 2.0, 1.0]),
])
def test_pearson_r_equals_scipy(x, y):
    assert pearson_r(x, y) == pytest.approx(pearsonr(x, y).statistic, abs=1e-12)


def test_pearson_r_refuses_what_has_no_value():
    with pytest.raises(ValueError, match="constant"):
        pearson_r([1.0, 1.0, 1.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="at least 2"):
        pearson_r([1.0], [2.0])
    with pytest.raises(ValueError, match="length"):
        pearson_r([1.0, 2.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="NaN"):
        pearson_r([1.0, np.nan, 2.0], [1.0, 2.0, 3.0])


@pytest.mark.parametrize("labels, scores", [
    ((Y > 0.3).astype(int), X),
    ([0, 0, 1, 1], [0.1, 0.4, 0.35, 0.8]),
    ([True, False, True, False, True], [0.5, 0.5, 0.7, 0.2, 0.5]),  # ties across classes
    ([1, 0, 1, 0], [0.2, 0.2, 0.2, 0.2]),  # all tied: 0.5
    ([0, 1, 0, 1, 1, 0], np.round(RNG.uniform(size=6), 1)),
])
def test_auroc_equals_sklearn(labels, scores):
    assert auroc(labels, scores) == pytest.approx(roc_auc_score(labels, scores), abs=1e-12)


def test_auroc_refuses_one_class_and_non_binary_labels():
    with pytest.raises(ValueError, match="both classes"):
        auroc([1, 1, 1], [0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="0/1"):
        auroc([0, 2, 1], [0.1, 0.2, 0.3])


# Hand-computed with z = 1.96: centre = (p + z^2/2n) / (1 + z^2/n),
# half = z sqrt(p(1-p)/n + z^2/4n^2) / (1 + z^2/n). 8 of 10 -> centre 0.71674, half 0.22658
# (the textbook [0.490, 0.943]); 0 of 10 -> [0, z^2/(n + z^2)]; 5 of 5 -> [n/(n + z^2), 1];
# 50 of 100 -> 0.5 +- 0.09617.
@pytest.mark.parametrize("k, n, low, high", [
    (8, 10, 0.49016, 0.94332),
    (0, 10, 0.0, 0.27754),
    (5, 5, 0.56551, 1.0),
    (50, 100, 0.40383, 0.59617),
])
def test_wilson_interval_hand_computed(k, n, low, high):
    lo, hi = wilson_interval(k, n, z=1.96)
    assert (lo, hi) == (pytest.approx(low, abs=1e-5), pytest.approx(high, abs=1e-5))


def test_wilson_interval_refuses_impossible_counts():
    with pytest.raises(ValueError, match="positive"):
        wilson_interval(0, 0)
    with pytest.raises(ValueError, match="0..3"):
        wilson_interval(4, 3)


@pytest.mark.parametrize("k, n", [(0, 1), (1, 1), (3, 8), (8, 8), (167, 200), (179, 200), (0, 200)])
def test_wilson_interval_equals_scipy(k, n):
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = wilson_interval(k, n)
    assert (lo, hi) == (pytest.approx(ci.low, abs=1e-12), pytest.approx(ci.high, abs=1e-12))


def test_pearson_r_and_auroc_by_hand():
    # x - mean = (-1, 0, 1), y - mean = (-4/3, -1/3, 5/3): r = 3 / sqrt(2 * 42/9).
    assert pearson_r([1.0, 2.0, 3.0], [1.0, 2.0, 4.0]) == pytest.approx(3 / np.sqrt(2 * 42 / 9))
    # Positives 0.9, 0.3 against negatives 0.8, 0.1: 3 of 4 pairs ordered.
    assert auroc([1, 0, 1, 0], [0.9, 0.8, 0.3, 0.1]) == pytest.approx(0.75)
    # Positives 0.9, 0.5 against negatives 0.5, 0.6: 2 pairs ordered, one tie (a half), of 4.
    assert auroc([1, 0, 1, 0], [0.9, 0.5, 0.5, 0.6]) == pytest.approx(0.625)
    assert auroc([1, 1, 0, 0], [0.1, 0.2, 0.3, 0.4]) == 0.0


@pytest.mark.parametrize("trials", [1, 3, 7, 24, 34, 204])
def test_wilson_bounds_are_exact_at_none_and_all(trials):
    # Rounding once put the upper bound at N of N a hair below 1 (below p itself), and a
    # figure's error bar went negative.
    assert wilson_interval(trials, trials)[1] == 1.0
    assert wilson_interval(0, trials)[0] == 0.0
    for k in range(trials + 1):
        lo, hi = wilson_interval(k, trials)
        assert lo <= k / trials <= hi
