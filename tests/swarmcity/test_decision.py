"""Fusion, argmax and the fused kernel (spec §3.3); edits of the registry reach the decisions."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from _plain import plain_world, small_params
from numba import njit

from swarmcity import behaviours
from swarmcity.behaviours import BEHAVIOURS, DEFAULT_BEHAVIOURS, minmax_row, score
from swarmcity.decision import argmax_ties, argmax_ties_row, fuse, fuse_row, fused_kernel
from swarmcity.swarm import Detections, Swarm


def test_fuse_row_by_hand() -> None:
    # weights (3, 1) normalised to (0.75, 0.25); two behaviours over three candidates:
    # V0 = .75*1 + .25*0 = .75; V1 = .75*.5 + .25*1 = .625; V2 invalid -> -inf
    scores = np.array([[1.0, 0.5, 1.0], [0.0, 1.0, 1.0]])
    values = np.empty(3)
    fuse_row(scores, np.array([0.75, 0.25]), np.array([True, True, False]), values)
    np.testing.assert_array_equal(values, [0.75, 0.625, -np.inf])
    v = fuse(scores[None], np.array([3.0, 1.0]), np.array([[True, True, False]]))
    np.testing.assert_array_equal(v, values[None])  # fuse normalises the weights itself


def test_argmax_ties_row_by_hand() -> None:
    v = np.array([1.0, 0.5, 1.0, 1.0, -np.inf])  # three equal maxima at 0, 2, 3
    # rank min(floor(u * 3), 2): u 0 -> first (0), u .5 -> rank 1 (2), u .99 -> rank 2 (3)
    assert argmax_ties_row(v, 0.0) == (0, True)
    assert argmax_ties_row(v, 0.5) == (2, True)
    assert argmax_ties_row(v, 0.99) == (3, True)
    assert argmax_ties_row(np.array([0.2, 0.7, -np.inf]), 0.9) == (1, False)
    assert argmax_ties_row(np.full(3, -np.inf), 0.5) == (-1, False)  # nothing valid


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


# ------------------------------------------------------------------ the registry reaches the run
@njit(cache=True, error_model="numpy")
def _inverted_b1(k: Any, d: int, out: np.ndarray) -> None:
    """1 - mm(Phi_P): towards the freshest cells (the opposite of B1)."""
    x = np.empty(8)
    ni, nj = k.valid_cells.shape
    for j in range(8):
        ci = min(max(k.cand[d, j, 0], 0), ni - 1)
        cj = min(max(k.cand[d, j, 1], 0), nj - 1)
        x[j] = k.f_env[k.owner[d], ci, cj]
    minmax_row(x, k.valid[d], out)
    for j in range(8):
        out[j] = 1.0 - out[j]


def _fly(n_s: int = 40) -> tuple[list[Any], list[list[float]]]:
    """A small fake-world run (3 drones, 20 s): the decisions and their B1 scores."""
    sw = Swarm(plain_world(40, 30), small_params(), 3, "bbsva", 4)
    for k in range(n_s):
        sw.epoch(k * 0.5, Detections.empty())
        for _ in range(5):
            sw.step()
    dec = [e for e in sw.drain_events() if e["type"] == "decision"]
    return [(e["agent"], e["goal"], e["chosen"]) for e in dec], [e["scores"][0] for e in dec]


@pytest.fixture
def registry() -> Iterator[dict[str, Any]]:
    yield BEHAVIOURS
    BEHAVIOURS.clear()
    BEHAVIOURS.update(DEFAULT_BEHAVIOURS)


@pytest.mark.parametrize("kind", ["numba", "python"])
def test_replacing_a_behaviour_changes_the_decisions(registry: dict, kind: str) -> None:
    base, b1 = _fly()
    assert len(base) > 10
    if kind == "numba":
        registry["surveillance"] = _inverted_b1
    else:
        registry["surveillance"] = lambda ctx: 1.0 - score(behaviours.b1_surveillance, ctx)
    got, b1_new = _fly()
    # the first decision sees the same maps: its logged B1 is the inverse of the default one
    np.testing.assert_allclose(b1_new[0], 1.0 - np.array(b1[0]), atol=1e-15)
    assert got != base  # and the swarm flies elsewhere
    registry.update(DEFAULT_BEHAVIOURS)
    assert _fly()[0] == base  # the default registry again: the default decisions


def test_fused_kernel_equals_its_parts() -> None:
    """The kernel's scores are the registered scorers' (`score`), its choice fuse + argmax."""
    sw = Swarm(plain_world(40, 30), small_params(), 4, "bbsva", 7)
    w = np.asarray(sw.params.behaviours.weights)
    orig = sw._strategy.choose
    n_rounds = [0]

    def spy(swarm: Swarm, ctx: Any, u_tie: Any) -> Any:  # checked now: the maps move on
        ch = orig(swarm, ctx, u_tie)
        parts = np.stack([score(fn, ctx) for fn in BEHAVIOURS.values()], axis=1)
        np.testing.assert_array_equal(ch.scores, parts)
        v = fuse(parts, w, ctx.valid)
        np.testing.assert_array_equal(ch.values, v)
        idx, tie = argmax_ties(v, u_tie)
        np.testing.assert_array_equal(ch.idx, idx)
        np.testing.assert_array_equal(ch.tie, tie)
        n_rounds[0] += 1
        return ch

    sw._strategy.choose = spy  # type: ignore[method-assign]
    for k in range(30):
        sw.epoch(k * 0.5, Detections.empty())
        for _ in range(5):
            sw.step()
    assert n_rounds[0] > 5


def test_kernel_built_once_per_registry_content() -> None:
    scorers = tuple(BEHAVIOURS.values())
    assert fused_kernel(scorers) is fused_kernel(list(scorers))
    assert fused_kernel(scorers[::-1]) is not fused_kernel(scorers)
