"""R-precision and matching score of text and motion embeddings (Guo et al. 2022).

The definitions of text-to-motion ``utils/metrics.py`` and ``final_evaluations.py``
(research/momask.md 3.4), as pure numpy functions:

* distances are Euclidean between every text and every motion embedding of a batch;
* R-precision top-k: the fraction of texts whose own motion (the same row) is among the k
  motions nearest to it, counted in batches of ``BATCH_SIZE`` = 32 (a shuffled test set cut
  into full batches, the last partial batch dropped) and divided by the number of texts
  counted; k = 1, 2, 3;
* matching score: the mean distance between each text and its own motion.

Ties between distances are broken by motion index (a stable sort); the official code uses
numpy's default sort, whose tie order is unspecified (ties do not occur between real
embeddings).
"""

from __future__ import annotations

import numpy as np

BATCH_SIZE = 32
"""Texts per R-precision batch (the official test loader's batch size)."""

TOP_K = 3
"""R-precision is reported at k = 1 .. TOP_K."""


def _pairs(text: np.ndarray, motion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(text, dtype=np.float64)
    m = np.asarray(motion, dtype=np.float64)
    if t.ndim != 2 or m.ndim != 2 or t.shape != m.shape:
        raise ValueError(f"text and motion embeddings must both be (N, D) with one motion per "
                         f"text, got {t.shape} and {m.shape}")
    return t, m


def distance_matrix(text: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """(N, M) Euclidean distances between (N, D) text and (M, D) motion embeddings."""
    t = np.asarray(text, dtype=np.float64)
    m = np.asarray(motion, dtype=np.float64)
    if t.ndim != 2 or m.ndim != 2 or t.shape[1] != m.shape[1]:
        raise ValueError(f"embeddings must be (N, D) and (M, D), got {t.shape} and {m.shape}")
    return np.linalg.norm(t[:, None, :] - m[None, :, :], axis=-1)


def matching_distances(text: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """(N,) distance between each text embedding and its own motion's (row i with row i)."""
    t, m = _pairs(text, motion)
    return np.linalg.norm(t - m, axis=-1)


def matching_score(text: np.ndarray, motion: np.ndarray) -> float:
    """Mean of ``matching_distances`` (the official "Matching Score"; lower is better)."""
    return float(matching_distances(text, motion).mean())


def top_k_hits(distances: np.ndarray, top_k: int = TOP_K) -> np.ndarray:
    """(top_k,) int: how many texts (rows of a square (B, B) distance matrix) have their own
    motion (the diagonal) among their k nearest, for k = 1 .. top_k."""
    d = np.asarray(distances, dtype=np.float64)
    if d.ndim != 2 or d.shape[0] != d.shape[1]:
        raise ValueError(f"distances must be a square (B, B) matrix, got shape {d.shape}")
    order = np.argsort(d, axis=1, kind="stable")
    rank = np.argmax(order == np.arange(d.shape[0])[:, None], axis=1)   # 0 = nearest
    return np.array([(rank < k).sum() for k in range(1, top_k + 1)], dtype=np.int64)


def batch_order(n: int, seed: int = 0, batch_size: int = BATCH_SIZE) -> list[np.ndarray]:
    """Index arrays of the full batches of a shuffled set of ``n`` samples (the last partial
    batch dropped, like the official loader's ``drop_last``); reproducible by ``seed``."""
    perm = np.random.default_rng(seed).permutation(n)
    return [perm[i:i + batch_size] for i in range(0, n - batch_size + 1, batch_size)]


def r_precision(text: np.ndarray, motion: np.ndarray, seed: int = 0,
                batch_size: int = BATCH_SIZE, top_k: int = TOP_K) -> np.ndarray | None:
    """(top_k,) R-precision at k = 1 .. top_k over the full batches of ``batch_order``.

    Args:
        text, motion: (N, D) embeddings, row i of each a pair.
    Returns:
        The fraction of counted texts whose motion is among their k nearest in their batch, or
        None when N < ``batch_size`` (no full batch: the figure would not be comparable).
    """
    t, m = _pairs(text, motion)
    batches = batch_order(t.shape[0], seed, batch_size)
    if not batches:
        return None
    hits = sum(top_k_hits(distance_matrix(t[b], m[b]), top_k) for b in batches)
    return hits / float(len(batches) * batch_size)
