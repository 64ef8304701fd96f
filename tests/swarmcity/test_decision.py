"""Fusion and argmax (spec §3.3)."""

from __future__ import annotations

import numpy as np

from swarmcity.decision import argmax_ties, fuse


def test_picks_highest_weighted_score() -> None:
    scores = np.zeros((1, 2, 8))
    scores[0, 0, 3] = 1.0  # behaviour 0 likes 3
    scores[0, 1, 5] = 1.0  # behaviour 1 likes 5
    valid = np.ones((1, 8), bool)
    idx, tie = argmax_ties(fuse(scores, np.array([0.7, 0.3]), valid), np.array([0.5]))
    assert idx[0] == 3 and not tie[0]
    idx, _ = argmax_ties(fuse(scores, np.array([0.2, 0.8]), valid), np.array([0.5]))
    assert idx[0] == 5
    valid[0, 5] = False
    idx, _ = argmax_ties(fuse(scores, np.array([0.2, 0.8]), valid), np.array([0.5]))
    assert idx[0] == 3


def test_ties_uniform() -> None:
    v = np.zeros((4000, 8))
    v[:, [1, 4, 6]] = 1.0
    idx, tie = argmax_ties(v, np.random.default_rng(0).random(4000))
    assert tie.all()
    counts = np.bincount(idx, minlength=8)
    assert set(np.flatnonzero(counts)) == {1, 4, 6}
    assert counts[[1, 4, 6]].min() > 1200
