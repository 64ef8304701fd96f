"""Behaviours B1-B6 of BB-SvA as registered, vectorised scorers (spec algorithm.md §3.2, §4).

Each scorer maps a :class:`DecisionContext` (D deciding agents x 8 Moore candidates) to a
(D, 8) score array in [0, 1]. Invalid candidates may get any value: fusion masks them. Scorers are
registered with :func:`behaviour` in :data:`BEHAVIOURS` in the fusion order B1..B6 (the order
of the weights); the code never branches on behaviour names.

Provenance: excerpt §11.2.1 (behaviours score the 8 surrounding cells, fused by weights; the
motion is unpredictable), §10.1.2 (only the surveillance behaviour changes with the task). The
formulas of B2-B6 and the task field of B5 are spec design choices.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarmcity.params import BehaviourParams, LayerParams

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = ["BEHAVIOURS", "DecisionContext", "behaviour", "minmax", "score_all", "task_field"]

TASK_ENV, TASK_TRAFFIC, TASK_PED = 0, 1, 2
_TASK_NAMES = ("environment", "traffic", "pedestrians")


@dataclass(frozen=True, eq=False)
class DecisionContext:
    """Inputs of one vectorised decision round (D agents, 8 candidates, N agents, NI x NJ cells).

    Attributes:
        agent: (D,) deciding agent ids.
        owner: (D,) index of each agent's map copy in ``coarse`` arrays.
        task: (D,) task code (0 environment, 1 traffic, 2 pedestrians).
        goal: (D, 2) current goal cell g; prev: (D, 2) g^- ; has_prev: (D,) bool.
        cand: (D, 8) x 2 candidate cells g + MOORE; valid: (D, 8) bool.
        c_goal_m: (D, 2) centre of g, m; c_cand_m: (D, 8, 2) centres of candidates, m.
        nbr_q_m: (D, N, 2) extrapolated neighbour positions q_k, m; nbr_ok: (D, N) bool usable
            (airborne, fresh, not self); nbr_next: (D, N, 2) neighbours' next_cell (-1 invalid).
        coarse: layer name -> (M, NI, NJ) search-cell means Phi of every owner's map.
        d_inv_cell_m: (NI, NJ) distance to the border / no-fly at cell centres, m.
        valid_cells: (NI, NJ) bool valid search cells.
        ff_offsets: (K, 2) cell offsets within R_ff of a cell, excluding {0} and N8.
        u_random: (D, 8) U(0, 1) draws of B6 (from each agent's decision stream).
        params: behaviour parameters; layers: layer parameters (kappa).
    """

    agent: IntArray
    owner: IntArray
    task: IntArray
    goal: IntArray
    prev: IntArray
    has_prev: BoolArray
    cand: IntArray
    valid: BoolArray
    c_goal_m: FloatArray
    c_cand_m: FloatArray
    nbr_q_m: FloatArray
    nbr_ok: BoolArray
    nbr_next: IntArray
    coarse: dict[str, FloatArray]
    d_inv_cell_m: FloatArray
    valid_cells: BoolArray
    ff_offsets: IntArray
    u_random: FloatArray
    params: BehaviourParams
    layers: LayerParams


Scorer = Callable[[DecisionContext], FloatArray]

#: Registry: behaviour name -> scorer, in the order of the weights w1..w6.
BEHAVIOURS: dict[str, Scorer] = {}


def behaviour(name: str) -> Callable[[Scorer], Scorer]:
    """Register a scorer under ``name`` (appended to the fusion order)."""

    def deco(fn: Scorer) -> Scorer:
        if name in BEHAVIOURS:
            raise ValueError(f"behaviour {name!r} already registered")
        BEHAVIOURS[name] = fn
        return fn

    return deco


def minmax(x: FloatArray, valid: BoolArray) -> FloatArray:
    """mm(x) = (x - min)/(max - min) over the valid candidates of each row; 0.5 if max = min."""
    big = np.where(valid, x, np.inf).min(axis=1, keepdims=True)
    top = np.where(valid, x, -np.inf).max(axis=1, keepdims=True)
    span = top - big
    ok = np.isfinite(span) & (span > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(ok, (x - big) / np.where(ok, span, 1.0), 0.5)
    return np.where(valid, out, 0.0)


def _gather(field_m: FloatArray, owner: IntArray, cells: IntArray) -> FloatArray:
    """field_m (M, NI, NJ) at owner (D,) and cells (D, ..., 2), clipped indices."""
    ni, nj = field_m.shape[1:]
    i = np.clip(cells[..., 0], 0, ni - 1)
    j = np.clip(cells[..., 1], 0, nj - 1)
    o = owner.reshape(owner.shape + (1,) * (cells.ndim - 2))
    return field_m[o, i, j]


def _road_task_b1(ctx: DecisionContext, task: str, kappa: float, rows: BoolArray) -> FloatArray:
    o, c, v = ctx.owner[rows], ctx.cand[rows], ctx.valid[rows]
    l1 = _gather(ctx.coarse[f"{task}/L1"], o, c)
    l2 = _gather(ctx.coarse[f"{task}/L2"], o, c)
    return (1.0 - kappa) * minmax(l1, v) + kappa * minmax(l2, v)


@behaviour("surveillance")
def b1_surveillance(ctx: DecisionContext) -> FloatArray:
    """B1 task behaviour (spec §4): mm(Phi_P), or (1-kappa) mm(Phi_L1) + kappa mm(Phi_L2)."""
    out = np.zeros(ctx.valid.shape)
    rows = ctx.task == TASK_ENV
    if rows.any():
        vals = _gather(ctx.coarse["environment/P"], ctx.owner[rows], ctx.cand[rows])
        out[rows] = minmax(vals, ctx.valid[rows])
    for code, name in ((TASK_TRAFFIC, "traffic"), (TASK_PED, "pedestrians")):
        rows = ctx.task == code
        if rows.any():
            kappa = getattr(ctx.layers, name).kappa
            out[rows] = _road_task_b1(ctx, name, kappa, rows)
    return out


@behaviour("keep_distance")
def b2_keep_distance(ctx: DecisionContext) -> FloatArray:
    """B2: 1 - min(1, sum_k max(0, 1 - |c_j - q_k|/d_R)^2); 0 if c_j is some g_k."""
    diff = ctx.c_cand_m[:, :, None, :] - ctx.nbr_q_m[:, None, :, :]  # (D, 8, N, 2)
    dist = np.sqrt(np.sum(diff * diff, axis=-1))
    r = np.where(ctx.nbr_ok[:, None, :], np.maximum(0.0, 1.0 - dist / ctx.params.d_r_m) ** 2, 0)
    b = 1.0 - np.minimum(1.0, r.sum(axis=2))
    same = np.all(ctx.cand[:, :, None, :] == ctx.nbr_next[:, None, :, :], axis=-1)
    taken = np.any(same & ctx.nbr_ok[:, None, :], axis=2)
    return np.where(taken, 0.0, b)


@behaviour("straight")
def b3_straight(ctx: DecisionContext) -> FloatArray:
    """B3: ((1 + u.e_j)/2)^n_s, u = unit(c_g - c_g-); 0.5 without g^-."""
    e = ctx.c_cand_m - ctx.c_goal_m[:, None, :]
    e /= np.maximum(np.linalg.norm(e, axis=-1, keepdims=True), 1e-12)
    u = (ctx.goal - ctx.prev).astype(np.float64)
    nu = np.linalg.norm(u, axis=-1, keepdims=True)
    has = ctx.has_prev & (nu[:, 0] > 0)
    u = np.where(has[:, None], u / np.maximum(nu, 1e-12), 0.0)
    b = ((1.0 + np.einsum("dk,djk->dj", u, e)) / 2.0) ** ctx.params.n_s
    return np.where(has[:, None], b, 0.5)


@behaviour("borders")
def b4_borders(ctx: DecisionContext) -> FloatArray:
    """B4: min(1, d_inv(c_j)/d_B)."""
    d = _gather(ctx.d_inv_cell_m[None], np.zeros(len(ctx.agent), np.int64), ctx.cand)
    return np.minimum(1.0, d / ctx.params.d_b_m)


def task_field(ctx: DecisionContext, cells: IntArray, inside: BoolArray) -> FloatArray:
    """B5 task field T at cells (D, K, 2) (spec §3.2); maxima over the disc, -inf outside."""
    out = np.full(cells.shape[:2], -np.inf)
    rows = ctx.task == TASK_ENV
    if rows.any():
        out[rows] = _gather(ctx.coarse["environment/P"], ctx.owner[rows], cells[rows])
    for code, name in ((TASK_TRAFFIC, "traffic"), (TASK_PED, "pedestrians")):
        rows = ctx.task == code
        if not rows.any():
            continue
        kappa = getattr(ctx.layers, name).kappa
        t = np.zeros((int(rows.sum()), cells.shape[1]))
        for w, lay in ((1.0 - kappa, "L1"), (kappa, "L2")):
            f = _gather(ctx.coarse[f"{name}/{lay}"], ctx.owner[rows], cells[rows])
            fmax = np.where(inside[rows], f, -np.inf).max(axis=1, keepdims=True)
            ok = np.isfinite(fmax) & (fmax > 0)
            t += np.where(ok, w * f / np.where(ok, fmax, 1.0), 0.0)
        out[rows] = t
    return np.where(inside, out, -np.inf)


@behaviour("far_field")
def b5_far_field(ctx: DecisionContext) -> FloatArray:
    """B5: (1 + e_j . unit(x* - c_g))/2, x* = argmax of T within R_ff outside {g} + N8(g)."""
    n = len(ctx.agent)
    if ctx.ff_offsets.size == 0 or n == 0:
        return np.full(ctx.valid.shape, 0.5)
    cells = ctx.goal[:, None, :] + ctx.ff_offsets[None, :, :]  # (D, K, 2)
    ni, nj = ctx.valid_cells.shape
    inb = (cells[..., 0] >= 0) & (cells[..., 0] < ni) & (cells[..., 1] >= 0) & (cells[..., 1] < nj)
    inside = (
        inb & ctx.valid_cells[np.clip(cells[..., 0], 0, ni - 1), np.clip(cells[..., 1], 0, nj - 1)]
    )
    t = task_field(ctx, cells, inside)
    best = np.argmax(t, axis=1)
    tmax = t[np.arange(n), best]
    tmin = np.where(inside, t, np.inf).min(axis=1)
    flat = ~np.isfinite(tmax) | (tmax <= tmin)
    x_star = ctx.ff_offsets[best].astype(np.float64)  # direction in cell units
    x_star /= np.maximum(np.linalg.norm(x_star, axis=-1, keepdims=True), 1e-12)
    e = ctx.c_cand_m - ctx.c_goal_m[:, None, :]
    e /= np.maximum(np.linalg.norm(e, axis=-1, keepdims=True), 1e-12)
    b = (1.0 + np.einsum("dk,djk->dj", x_star, e)) / 2.0
    return np.where(flat[:, None], 0.5, b)


@behaviour("random")
def b6_random(ctx: DecisionContext) -> FloatArray:
    """B6: U(0, 1) per candidate and decision (agent's decision stream)."""
    return ctx.u_random


def far_field_offsets(r_ff_m: float, cell_m: float) -> IntArray:
    """(K, 2) search-cell offsets with centre distance <= R_ff, excluding {0} and N8 (B5)."""
    r = int(np.floor(r_ff_m / cell_m))
    di, dj = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
    keep = ((di * cell_m) ** 2 + (dj * cell_m) ** 2 <= r_ff_m**2 + 1e-9) & (
        np.maximum(np.abs(di), np.abs(dj)) > 1
    )
    return np.stack([di[keep], dj[keep]], axis=1).astype(np.int64)


def score_all(ctx: DecisionContext) -> FloatArray:
    """(D, B, 8) score matrix of every registered behaviour, in registry order."""
    return np.stack([fn(ctx) for fn in BEHAVIOURS.values()], axis=1)
