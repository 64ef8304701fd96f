"""Fusion of behaviour scores and the goal-cell argmax (spec algorithm.md §3.3).

V(j) = sum_k w_k b_k(j), weights normalised to sum 1; g_new = argmax_j V(j) over valid candidates,
ties broken uniformly at random with the agent's decision stream (excerpt §11.2.1: the highest
punctuation wins; normalisation and ties are design choices).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = ["argmax_ties", "fuse", "normalise_weights"]


def normalise_weights(weights: FloatArray) -> FloatArray:
    """w / sum(w) (weights >= 0, not all zero)."""
    w = np.asarray(weights, dtype=np.float64)
    if np.any(w < 0) or w.sum() <= 0:
        raise ValueError("weights must be >= 0 and not all zero")
    return w / w.sum()


def fuse(scores: FloatArray, weights: FloatArray, valid: BoolArray) -> FloatArray:
    """V (D, C) = sum_k w_k b_k over scores (D, B, C); -inf at invalid candidates."""
    w = normalise_weights(weights)
    v = np.einsum("b,dbc->dc", w, scores)
    return np.where(valid, v, -np.inf)


def argmax_ties(values: FloatArray, u_tie: FloatArray) -> tuple[IntArray, BoolArray]:
    """Index of the best candidate per row (D, C), ties uniform by ``u_tie`` (D,) in [0, 1).

    Returns (idx (D,), tie (D,) bool). Rows with no finite value return -1.
    """
    top = values.max(axis=1, keepdims=True)
    is_top = (values == top) & np.isfinite(values)
    n_top = is_top.sum(axis=1)
    pick = np.minimum((np.asarray(u_tie) * n_top).astype(np.int64), np.maximum(n_top - 1, 0))
    rank = np.cumsum(is_top, axis=1) - 1
    chosen = is_top & (rank == pick[:, None])
    idx = np.where(n_top > 0, np.argmax(chosen, axis=1), -1)
    return idx.astype(np.int64), n_top > 1
