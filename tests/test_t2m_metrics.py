"""R-precision and matching score (s3.t2m_metrics) on embeddings whose answers are known by hand."""

import numpy as np
import pytest

from s3.t2m_metrics import (BATCH_SIZE, batch_order, distance_matrix, matching_distances,
                            matching_score, r_precision, top_k_hits)


def test_distance_matrix_is_euclidean():
    text = np.array([[0.0, 0.0], [3.0, 4.0]])
    motion = np.array([[0.0, 1.0], [0.0, 0.0], [3.0, 0.0]])
    np.testing.assert_allclose(distance_matrix(text, motion), [[1.0, 0.0, 3.0],
                                                              [np.sqrt(18.0), 5.0, 4.0]])


def test_matching_score_is_the_mean_paired_distance():
    text = np.array([[0.0, 0.0], [3.0, 4.0]])
    motion = np.array([[0.0, 1.0], [0.0, 0.0]])
    np.testing.assert_allclose(matching_distances(text, motion), [1.0, 5.0])
    assert matching_score(text, motion) == pytest.approx(3.0)


def test_top_k_hits_by_hand():
    # 1-D embeddings. Text 0 at 0: motions at 11, 1, 21 -> its own (11) is 2nd nearest.
    # Text 1 at 10: distances 1, 9, 11 -> own 2nd. Text 2 at 20: 9, 19, 1 -> own nearest.
    text = np.array([[0.0], [10.0], [20.0]])
    motion = np.array([[11.0], [1.0], [21.0]])
    hits = top_k_hits(distance_matrix(text, motion), top_k=3)
    np.testing.assert_array_equal(hits, [1, 3, 3])


def test_ties_are_broken_by_motion_index():
    # Every motion at the same place: row i's own motion ranks i-th, so k texts hit at top k.
    text = np.arange(BATCH_SIZE, dtype=float)[:, None]
    motion = np.zeros((BATCH_SIZE, 1))
    rp = r_precision(text, motion)
    np.testing.assert_allclose(rp, [1 / 32, 2 / 32, 3 / 32])


def test_r_precision_perfect_and_swapped_pairs():
    rng = np.random.default_rng(0)
    text = rng.normal(size=(64, 8))
    np.testing.assert_allclose(r_precision(text, text + 1e-3), [1.0, 1.0, 1.0])
    # One batch with motions swapped in pairs (0<->1, 2<->3, ...): each text's nearest motion
    # is its partner's (distance 0), its own comes later, so top 1 is 0.
    swapped = text[:32][np.arange(32) ^ 1]
    rp = r_precision(text[:32], swapped)
    assert rp[0] == 0.0
    assert rp[0] <= rp[1] <= rp[2] <= 1.0


def test_batches_are_full_and_reproducible():
    batches = batch_order(70, seed=3)
    assert [len(b) for b in batches] == [32, 32]          # 6 samples dropped
    assert len(set(np.concatenate(batches))) == 64
    np.testing.assert_array_equal(np.concatenate(batches), np.concatenate(batch_order(70, seed=3)))
    assert not np.array_equal(np.concatenate(batches), np.concatenate(batch_order(70, seed=4)))


def test_r_precision_counts_only_full_batches():
    # 40 pairs: one batch of 32 is counted; all 40 are perfect, so the figure stays 1.
    text = np.random.default_rng(1).normal(size=(40, 4))
    np.testing.assert_allclose(r_precision(text, text), [1.0, 1.0, 1.0])
    assert r_precision(text[:31], text[:31]) is None


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match="one motion per text"):
        matching_distances(np.zeros((3, 4)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match="square"):
        top_k_hits(np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"\(N, D\) and \(M, D\)"):
        distance_matrix(np.zeros((3, 4)), np.zeros((3, 5)))
