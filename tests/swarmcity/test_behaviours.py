"""Behaviours B1-B6 (spec algorithm.md §3.2, §4), each against numbers worked out by hand.

One deciding agent on a 5 x 5 grid of 10 m search cells, goal g = (2, 2) with centre
c_g = (25, 25) m. The 8 candidates are g + MOORE in the order E, NE, N, NW, W, SW, S, SE
(MOORE = (1,0), (1,1), (0,1), (-1,1), (-1,0), (-1,-1), (0,-1), (1,-1)), so their centres are
c_g + 10 m * MOORE and the unit vectors e_j are (1, 0), (1, 1)/sqrt2, (0, 1), ...
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from swarmcity.behaviours import (
    BEHAVIOURS,
    DecisionContext,
    b1_surveillance,
    b2_keep_distance,
    b3_straight,
    b4_borders,
    b5_far_field,
    b6_random,
    far_field_offsets,
    kappa_by_task,
    minmax_row,
    score,
)
from swarmcity.config import from_mapping
from swarmcity.grid import MOORE
from swarmcity.pairwise import pairwise_sum
from swarmcity.params import SwarmParams

R2 = math.sqrt(2.0)
E, NE, N, NW, W, SW, S, SE = range(8)


def ctx1(
    maps: dict[str, np.ndarray] | None = None,
    task: int = 0,
    prev: tuple[int, int] | None = None,
    valid: list[bool] | None = None,
    q: list[tuple[float, float]] = (),
    q_ok: list[bool] = (),
    q_next: list[tuple[int, int]] = (),
    d_inv: np.ndarray | None = None,
    ff_r_m: float = 20.0,
    u: np.ndarray | None = None,
    **params: Any,
) -> DecisionContext:
    """A one-agent context (see the module docstring); maps are (5, 5) per layer name."""
    p = from_mapping(SwarmParams, params.pop("over", {}))
    goal = np.array([[2, 2]])
    cand = goal[:, None, :] + MOORE[None]
    coarse = {k: np.asarray(v, float)[None] for k, v in (maps or {}).items()}
    n = max(len(q), 1)
    qa = np.zeros((1, n, 2))
    ok = np.zeros((1, n), bool)
    nxt = np.full((1, n, 2), -1, np.int64)
    for i, (xy, o) in enumerate(zip(q, q_ok, strict=True)):
        qa[0, i], ok[0, i] = xy, o
    for i, c in enumerate(q_next):
        nxt[0, i] = c
    return DecisionContext(
        agent=np.array([0]),
        owner=np.array([0]),
        task=np.array([task]),
        goal=goal,
        prev=np.array([prev or (0, 0)]),
        has_prev=np.array([prev is not None]),
        cand=cand,
        valid=np.array([valid or [True] * 8]),
        c_goal_m=(goal + 0.5) * 10.0,
        c_cand_m=(cand + 0.5) * 10.0,
        nbr_q_m=qa,
        nbr_ok=ok,
        nbr_next=nxt,
        coarse=coarse,
        d_inv_cell_m=np.full((5, 5), 100.0) if d_inv is None else d_inv,
        valid_cells=np.ones((5, 5), bool),
        ff_offsets=far_field_offsets(ff_r_m, 10.0),
        u_random=np.zeros((1, 8)) if u is None else u,
        params=p.behaviours,
        layers=p.layers,
    )


def at(values: dict[int, float], rest: float = 0.0) -> np.ndarray:
    """(5, 5) map, ``rest`` everywhere but at the given candidates of g = (2, 2)."""
    m = np.full((5, 5), rest)
    for j, v in values.items():
        m[2 + MOORE[j][0], 2 + MOORE[j][1]] = v
    return m


def test_minmax_row() -> None:
    out = np.empty(4)
    # min 1, max 3 over the valid three: (1-1)/2, (3-1)/2, (2-1)/2; the invalid 9 gives 0
    minmax_row(np.array([1.0, 3.0, 2.0, 9.0]), np.array([True, True, True, False]), out)
    np.testing.assert_array_equal(out, [0.0, 1.0, 0.5, 0.0])
    minmax_row(np.ones(4), np.ones(4, bool), out)  # max = min: 0.5 for all
    np.testing.assert_array_equal(out, 0.5)


def test_b1_environment_is_minmax_of_phi_p() -> None:
    # Phi_P: E 5, NE 3, SE 9, others 1 -> min 1, span 8: E 4/8, NE 2/8, SE 1, others 0
    ctx = ctx1({"environment/P": at({E: 5, NE: 3, SE: 9}, rest=1.0)})
    np.testing.assert_allclose(score(b1_surveillance, ctx)[0], [0.5, 0.25, 0, 0, 0, 0, 0, 1])
    # SE invalid: max 5, span 4 over the valid ones: E 1, NE 0.5; SE masked to 0
    ctx = ctx1({"environment/P": at({E: 5, NE: 3, SE: 9}, rest=1.0)}, valid=[True] * 7 + [False])
    np.testing.assert_allclose(score(b1_surveillance, ctx)[0], [1, 0.5, 0, 0, 0, 0, 0, 0])
    ctx = ctx1({"environment/P": np.full((5, 5), 7.0)})  # constant: 0.5 everywhere
    np.testing.assert_allclose(score(b1_surveillance, ctx)[0], 0.5)


@pytest.mark.parametrize("task,name", [(1, "traffic"), (2, "pedestrians")])
def test_b1_road_tasks_mix_l1_and_l2_by_kappa(task: int, name: str) -> None:
    # kappa 0.25: b1 = 0.75 mm(L1) + 0.25 mm(L2); mm(L1) = E .5, NE .25, SE 1 (as above),
    # mm(L2) = N 1 (L2 is 2 at N, 0 elsewhere): E .375, NE .1875, N .25, SE .75, others 0
    maps = {f"{name}/L1": at({E: 5, NE: 3, SE: 9}, rest=1.0), f"{name}/L2": at({N: 2.0})}
    other = "pedestrians" if name == "traffic" else "traffic"
    maps |= {f"{other}/L1": np.zeros((5, 5)), f"{other}/L2": np.full((5, 5), 3.0)}
    ctx = ctx1(maps, task=task, over={"layers": {name: {"kappa": 0.25}}})
    np.testing.assert_allclose(
        score(b1_surveillance, ctx)[0], [0.375, 0.1875, 0.25, 0, 0, 0, 0, 0.75]
    )


def test_b2_keep_distance() -> None:
    # d_R = 20 m; one usable neighbour at q = (35, 25), the centre of E; r_j = (1 - |c_j-q|/20)^2
    # E: dist 0 -> r 1 -> b 0;  NE, SE: dist 10 -> r 0.25 -> 0.75
    # N, S: dist 10 sqrt2 -> r = (1 - 1/sqrt2)^2 = 1.5 - sqrt2 -> b = sqrt2 - 0.5
    # W: dist 20, NW, SW: dist 22.4 -> r 0 -> 1.  N is the neighbour's next cell -> 0.
    # A second, stale neighbour (ok False) on NW changes nothing.
    ctx = ctx1(
        q=[(35.0, 25.0), (15.0, 35.0)],
        q_ok=[True, False],
        q_next=[(2, 3), (1, 3)],
        over={"behaviours": {"d_r_m": 20.0}},
    )
    want = [0.0, 0.75, 0.0, 1.0, 1.0, 1.0, R2 - 0.5, 0.75]
    np.testing.assert_allclose(score(b2_keep_distance, ctx)[0], want, atol=1e-15)
    # two usable neighbours on E: r_E = 2 -> min(1, 2) -> 0; r_NE = 0.5 -> 0.5
    ctx = ctx1(q=[(35.0, 25.0)] * 2, q_ok=[True, True], over={"behaviours": {"d_r_m": 20.0}})
    b = score(b2_keep_distance, ctx)[0]
    assert b[E] == 0.0 and b[NE] == pytest.approx(0.5) and b[W] == 1.0


def test_b3_straight() -> None:
    # g- = (1, 2): u = (1, 0); n_s = 2: b3 = ((1 + u.e_j)/2)^2
    # E 1; NE, SE ((1 + 1/sqrt2)/2)^2 = (3 + 2 sqrt2)/8; N, S 1/4; NW, SW (3 - 2 sqrt2)/8; W 0
    hi, lo = (3 + 2 * R2) / 8, (3 - 2 * R2) / 8
    ctx = ctx1(prev=(1, 2), over={"behaviours": {"n_s": 2}})
    np.testing.assert_allclose(
        score(b3_straight, ctx)[0], [1, hi, 0.25, lo, 0, lo, 0.25, hi], atol=1e-15
    )
    ctx = ctx1(prev=(1, 2), over={"behaviours": {"n_s": 4}})  # the power n_s: x^4
    np.testing.assert_allclose(score(b3_straight, ctx)[0][[E, N, W]], [1, 0.0625, 0], atol=1e-15)
    np.testing.assert_array_equal(score(b3_straight, ctx1())[0], 0.5)  # no g-: 0.5


def test_b4_borders() -> None:
    # d_B = 20 m, d_inv = 10 m * I: cells of I = 1 (NW, W, SW) 10/20 = 0.5, the others >= 1
    d_inv = np.repeat(10.0 * np.arange(5)[:, None], 5, axis=1)
    ctx = ctx1(d_inv=d_inv, over={"behaviours": {"d_b_m": 20.0}})
    np.testing.assert_array_equal(score(b4_borders, ctx)[0], [1, 1, 1, 0.5, 0.5, 0.5, 1, 1])


def test_b5_far_field_environment() -> None:
    # R_ff = 20 m, l_s = 10 m: the disc outside {g} + N8(g) is g + (+-2, 0), (0, +-2).
    # Phi_P 3 at (2, 4) (two cells north), 1 elsewhere: x* north, b5 = (1 + e_j.(0, 1))/2:
    # N 1, NE, NW (1 + 1/sqrt2)/2, E, W 0.5, SE, SW (1 - 1/sqrt2)/2, S 0
    assert sorted(map(tuple, far_field_offsets(20.0, 10.0))) == [(-2, 0), (0, -2), (0, 2), (2, 0)]
    m = np.ones((5, 5))
    m[2, 4] = 3.0
    ctx = ctx1({"environment/P": m})
    hi, lo = (1 + 1 / R2) / 2, (1 - 1 / R2) / 2
    want = [0.5, hi, 1.0, hi, 0.5, lo, 0.0, lo]
    np.testing.assert_allclose(score(b5_far_field, ctx)[0], want, atol=1e-15)
    flat = ctx1({"environment/P": np.ones((5, 5))})  # T constant on the disc: 0.5
    np.testing.assert_array_equal(score(b5_far_field, flat)[0], 0.5)


@pytest.mark.parametrize("kappa,best", [(0.25, E), (0.75, N)])
def test_b5_task_field_of_road_tasks(kappa: float, best: int) -> None:
    # T = (1-k) L1/max L1 + k L2/max L2 over the disc. L1: 2 at (4, 2) (east), 1 elsewhere
    # -> 1 east, 0.5 on the rest; L2: 5 at (2, 4) (north), 0 elsewhere -> 1 north.
    # k = 0.25: T east 0.75, north 0.375 + 0.25 = 0.625 -> x* east.
    # k = 0.75: T east 0.25, north 0.125 + 0.75 = 0.875 -> x* north.
    l1 = np.ones((5, 5))
    l1[4, 2] = 2.0
    l2 = np.zeros((5, 5))
    l2[2, 4] = 5.0
    maps = {"traffic/L1": l1, "traffic/L2": l2}
    ctx = ctx1(maps, task=1, over={"layers": {"traffic": {"kappa": kappa}}})
    b = score(b5_far_field, ctx)[0]
    assert b[best] == 1.0 and b[(best + 4) % 8] == 0.0  # towards x*, and away from it


def test_b6_random_is_the_decision_draws() -> None:
    u = np.linspace(0.05, 0.95, 8)[None]
    np.testing.assert_array_equal(score(b6_random, ctx1(u=u)), u)


def test_kappa_table() -> None:
    p = from_mapping(
        SwarmParams, {"layers": {"traffic": {"kappa": 0.3}, "pedestrians": {"kappa": 0.7}}}
    )
    np.testing.assert_array_equal(kappa_by_task(p.layers), [0.0, 0.3, 0.7])


def test_python_scorer_is_scored_as_is() -> None:
    ctx = ctx1()
    np.testing.assert_array_equal(score(lambda c: np.full((1, 8), 0.25), ctx), 0.25)


def test_registry_order_is_the_weight_order() -> None:
    assert list(BEHAVIOURS.values()) == [
        b1_surveillance,
        b2_keep_distance,
        b3_straight,
        b4_borders,
        b5_far_field,
        b6_random,
    ]


def test_pairwise_sum_is_numpy_pairwise() -> None:
    rng = np.random.default_rng(0)
    for n in [*range(0, 140), 255, 256, 257, 1000, 1025]:
        a = rng.random(n) * rng.choice([1.0, 1e-8, 1e8], n)
        assert pairwise_sum(a) == np.add.reduce(a)
