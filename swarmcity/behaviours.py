"""Behaviours B1-B6 of BB-SvA: one numba function per formula, and their registry (spec §3.2, §4).

Each behaviour is a *row scorer* ``fn(k, d, out)``: it reads the decision arrays ``k``
(:data:`DecisionArrays`, the numba view of a :class:`DecisionContext`), writes the scores of
the 8 Moore candidates of decision row ``d`` into ``out`` (8,), in [0, 1]. Invalid candidates
may get any value: the fusion masks them. These functions are the code that runs: the fused
kernel of :mod:`swarmcity.decision` calls the scorers of :data:`BEHAVIOURS` in the order of the
weights w1..w6; edit one here, or replace it in the registry, and the decisions change.

A registered scorer may also be a plain Python function ``fn(ctx) -> (D, 8)`` over a
:class:`DecisionContext` (numpy, no numba needed); the kernel then reads its precomputed scores.

Provenance: excerpt §11.2.1 (behaviours score the 8 surrounding cells, fused by weights; the
motion is unpredictable), §10.1.2 (only the surveillance behaviour changes with the task). The
formulas of B2-B6 and the task field of B5 are spec design choices.
"""

from __future__ import annotations

import math
from collections import namedtuple
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numba.extending import is_jitted
from numpy.typing import NDArray

from swarmcity.pairwise import pairwise_sum
from swarmcity.params import BehaviourParams, LayerParams

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = [
    "BEHAVIOURS",
    "DecisionArrays",
    "DecisionContext",
    "behaviour",
    "decision_arrays",
    "far_field_offsets",
    "kappa_by_task",
    "minmax_row",
    "register_behaviour",
    "score",
]

TASK_ENV, TASK_TRAFFIC, TASK_PED = 0, 1, 2
#: Map layers of each task code, in ``DecisionContext.coarse`` (B1's first layer first).
TASK_LAYERS = (
    ("environment/P",),
    ("traffic/L1", "traffic/L2"),
    ("pedestrians/L1", "pedestrians/L2"),
)

_jit = njit(cache=True, nogil=True, error_model="numpy")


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


#: The arrays of a :class:`DecisionContext` as the row scorers read them (a numba namedtuple):
#: the DecisionContext fields of the same meaning, plus f_env / f_tl1 / f_tl2 / f_pl1 / f_pl2
#: (M, NI, NJ) the environment P, traffic L1/L2 and pedestrian L1/L2 means (a dummy
#: (1, 1, 1) map for an absent task), kappa (3,) per task code (:func:`kappa_by_task`), and the
#: scalars d_r (m), n_s, d_b (m) of :class:`BehaviourParams`; then scratch space, so that the
#: scorers allocate nothing per row (any scorer may overwrite it): w8 (6, 8), w_nb (N,), w_ff (K,).
DecisionArrays = namedtuple(
    "DecisionArrays",
    "owner task goal prev has_prev cand valid c_goal c_cand q ok nxt "
    "f_env f_tl1 f_tl2 f_pl1 f_pl2 kappa d_inv valid_cells ff u_random d_r n_s d_b "
    "w8 w_nb w_ff",
)

Scorer = Callable[..., Any]
#: Registry: behaviour name -> scorer, in the order of the weights w1..w6 (filled below).
BEHAVIOURS: dict[str, Scorer] = {}


def register_behaviour(name: str, fn: Scorer, replace: bool = False) -> Scorer:
    """Put scorer ``fn`` under ``name``: a numba row scorer ``fn(k, d, out)`` (``@njit``) or a
    Python ``fn(ctx: DecisionContext) -> (D, 8)``. A new name is appended to the fusion order
    (it then needs a weight); ``replace=True`` swaps an existing one in place (same weight)."""
    if name in BEHAVIOURS and not replace:
        raise ValueError(f"behaviour {name!r} already registered (replace=True swaps it)")
    if replace and name not in BEHAVIOURS:
        raise ValueError(f"no behaviour {name!r} to replace; known: {', '.join(BEHAVIOURS)}")
    BEHAVIOURS[name] = fn
    return fn


def behaviour(name: str) -> Callable[[Scorer], Scorer]:
    """Decorator form of :func:`register_behaviour` (appends a new name)."""
    return lambda fn: register_behaviour(name, fn)


def kappa_by_task(layers: LayerParams) -> FloatArray:
    """The kappa table (3,) by task code: 0 for the environment, kappa of traffic, pedestrians
    (spec §4.2: b1 = (1 - kappa) mm(Phi_L1) + kappa mm(Phi_L2), and B5's task field)."""
    return np.array([0.0, layers.traffic.kappa, layers.pedestrians.kappa])


_DUMMY_MAP = np.zeros((1, 1, 1))


def decision_arrays(ctx: DecisionContext) -> Any:
    """The :data:`DecisionArrays` of ``ctx`` (what a row scorer reads)."""
    co, bp = ctx.coarse, ctx.params
    return DecisionArrays(
        ctx.owner, ctx.task, ctx.goal, ctx.prev, ctx.has_prev, ctx.cand, ctx.valid,
        ctx.c_goal_m, ctx.c_cand_m, np.ascontiguousarray(ctx.nbr_q_m), ctx.nbr_ok,
        np.ascontiguousarray(ctx.nbr_next), co.get("environment/P", _DUMMY_MAP),
        co.get("traffic/L1", _DUMMY_MAP), co.get("traffic/L2", _DUMMY_MAP),
        co.get("pedestrians/L1", _DUMMY_MAP), co.get("pedestrians/L2", _DUMMY_MAP),
        kappa_by_task(ctx.layers), ctx.d_inv_cell_m, ctx.valid_cells, ctx.ff_offsets,
        np.ascontiguousarray(ctx.u_random), float(bp.d_r_m), int(bp.n_s), float(bp.d_b_m),
        np.empty((6, 8)), np.empty(ctx.nbr_q_m.shape[1]), np.empty(len(ctx.ff_offsets)),
    )  # fmt: skip


def score(scorer: Scorer, ctx: DecisionContext) -> FloatArray:
    """(D, 8) scores of one behaviour over ``ctx`` (a numba row scorer row by row, or a Python
    scorer called once): to look at, or test, a single behaviour."""
    if not is_jitted(scorer):
        return np.asarray(scorer(ctx), dtype=np.float64)
    k = decision_arrays(ctx)
    out = np.zeros((len(ctx.agent), 8))
    for d in range(len(ctx.agent)):
        scorer(k, d, out[d])
    return out


# ------------------------------------------------------------------ helpers of the formulas
@_jit
def minmax_row(x: FloatArray, valid: BoolArray, out: FloatArray) -> None:
    """mm(x) = (x - min)/(max - min) over the valid entries of x (C,); 0.5 for all when
    max = min; 0 at invalid entries (spec §3.2)."""
    lo = math.inf
    hi = -math.inf
    for j in range(x.shape[0]):
        if valid[j]:
            lo = min(lo, x[j])
            hi = max(hi, x[j])
    span = hi - lo
    ok = math.isfinite(span) and span > 0
    for j in range(x.shape[0]):
        if not valid[j]:
            out[j] = 0.0
        elif ok:
            out[j] = (x[j] - lo) / span
        else:
            out[j] = 0.5


@_jit
def _clip(v: int, hi: int) -> int:
    return min(max(v, 0), hi)


@_jit
def _inside(ci: int, cj: int, valid_cells: BoolArray) -> bool:
    """Whether search cell (ci, cj) lies in the grid and is a valid cell."""
    ni, nj = valid_cells.shape
    return ci >= 0 and ci < ni and cj >= 0 and cj < nj and valid_cells[ci, cj]


@_jit
def _road_maps(k: Any, tk: int) -> tuple[FloatArray, FloatArray]:
    """(Phi_L1, Phi_L2) maps (M, NI, NJ) of road task ``tk`` (1 traffic, 2 pedestrians)."""
    if tk == TASK_PED:
        return k.f_pl1, k.f_pl2
    return k.f_tl1, k.f_tl2


@_jit
def _unit_to_candidates(k: Any, d: int) -> tuple[FloatArray, FloatArray]:
    """e_j = unit(c_j - c_g) of row d: (x (8,), y (8,)) components (in scratch w8[4:6])."""
    ex = k.w8[4]
    ey = k.w8[5]
    for j in range(8):
        dx = k.c_cand[d, j, 0] - k.c_goal[d, 0]
        dy = k.c_cand[d, j, 1] - k.c_goal[d, 1]
        n = max(math.sqrt(dx * dx + dy * dy), 1e-12)
        ex[j] = dx / n
        ey[j] = dy / n
    return ex, ey


# ------------------------------------------------------------------ the six behaviours
@_jit
def b1_surveillance(k: Any, d: int, out: FloatArray) -> None:
    """B1 task behaviour (spec §4): b1 = mm(Phi_P) for the environment; for traffic and
    pedestrians b1 = (1 - kappa) mm(Phi_L1) + kappa mm(Phi_L2); 0 for another task code."""
    o = k.owner[d]
    tk = k.task[d]
    ni, nj = k.valid_cells.shape
    x1, x2, m1, m2 = k.w8[0], k.w8[1], k.w8[2], k.w8[3]  # Phi_L1, Phi_L2, their mm
    f_l1, f_l2 = _road_maps(k, tk)
    for j in range(8):
        ci = _clip(k.cand[d, j, 0], ni - 1)
        cj = _clip(k.cand[d, j, 1], nj - 1)
        if tk == TASK_ENV:
            x1[j] = k.f_env[o, ci, cj]
        else:
            x1[j] = f_l1[o, ci, cj]
            x2[j] = f_l2[o, ci, cj]
    minmax_row(x1, k.valid[d], m1)
    if tk == TASK_ENV:
        out[:] = m1
    elif tk == TASK_TRAFFIC or tk == TASK_PED:
        minmax_row(x2, k.valid[d], m2)
        for j in range(8):
            out[j] = (1.0 - k.kappa[tk]) * m1[j] + k.kappa[tk] * m2[j]
    else:
        out[:] = 0.0


@_jit
def b2_keep_distance(k: Any, d: int, out: FloatArray) -> None:
    """B2: r_j = sum_k max(0, 1 - |c_j - q_k|/d_R)^2 over usable neighbours k (numpy's
    pairwise order); b2 = 1 - min(1, r_j); b2 = 0 if c_j is some neighbour's next_cell g_k."""
    n_nb = k.q.shape[1]
    r = k.w_nb  # (N,) the terms of r_j
    for j in range(8):
        for m in range(n_nb):
            dx = k.c_cand[d, j, 0] - k.q[d, m, 0]
            dy = k.c_cand[d, j, 1] - k.q[d, m, 1]
            dist = math.sqrt(dx * dx + dy * dy)
            if k.ok[d, m]:
                t = max(0.0, 1.0 - dist / k.d_r)
                r[m] = t * t
            else:
                r[m] = 0.0
        b = 1.0 - min(1.0, pairwise_sum(r))
        taken = False
        for m in range(n_nb):
            same = k.cand[d, j, 0] == k.nxt[d, m, 0] and k.cand[d, j, 1] == k.nxt[d, m, 1]
            if k.ok[d, m] and same:
                taken = True
        out[j] = 0.0 if taken else b


@_jit
def b3_straight(k: Any, d: int, out: FloatArray) -> None:
    """B3: ((1 + u.e_j)/2)^n_s with u = unit(c_g - c_g-) (in cell units); 0.5 for every j
    without g^- (or g = g^-)."""
    ex, ey = _unit_to_candidates(k, d)
    ux = float(k.goal[d, 0] - k.prev[d, 0])
    uy = float(k.goal[d, 1] - k.prev[d, 1])
    nu = math.sqrt(ux * ux + uy * uy)
    if not (k.has_prev[d] and nu > 0):
        out[:] = 0.5
        return
    ux = ux / max(nu, 1e-12)
    uy = uy / max(nu, 1e-12)
    for j in range(8):
        x = (1.0 + (ux * ex[j] + uy * ey[j])) / 2.0
        if k.n_s == 1:
            out[j] = x
        elif k.n_s == 2:
            out[j] = x * x
        else:
            out[j] = math.pow(x, float(k.n_s))


@_jit
def b4_borders(k: Any, d: int, out: FloatArray) -> None:
    """B4: min(1, d_inv(c_j)/d_B), d_inv the distance to the border / no-fly at the centre."""
    ni, nj = k.valid_cells.shape
    for j in range(8):
        ci = _clip(k.cand[d, j, 0], ni - 1)
        cj = _clip(k.cand[d, j, 1], nj - 1)
        out[j] = min(1.0, k.d_inv[ci, cj] / k.d_b)


@_jit
def task_field(k: Any, d: int, tf: FloatArray) -> None:
    """B5's task field T (spec §3.2) at the far-field cells g + ff (K,) of row d into ``tf``;
    -inf outside the area. T = Phi_P for the environment; for road tasks
    T = (1 - kappa) Phi_L1/max Phi_L1 + kappa Phi_L2/max Phi_L2, maxima over the disc, a term
    dropped when its maximum is 0."""
    o = k.owner[d]
    tk = k.task[d]
    ni, nj = k.valid_cells.shape
    f_l1, f_l2 = _road_maps(k, tk)
    max1 = -math.inf
    max2 = -math.inf
    for m in range(k.ff.shape[0]):
        ci = k.goal[d, 0] + k.ff[m, 0]
        cj = k.goal[d, 1] + k.ff[m, 1]
        inside = _inside(ci, cj, k.valid_cells)
        cci = _clip(ci, ni - 1)
        ccj = _clip(cj, nj - 1)
        if tk == TASK_ENV:
            tf[m] = k.f_env[o, cci, ccj] if inside else -math.inf
        elif inside:
            max1 = max(max1, f_l1[o, cci, ccj])
            max2 = max(max2, f_l2[o, cci, ccj])
    if tk == TASK_ENV:
        return
    ok1 = math.isfinite(max1) and max1 > 0
    ok2 = math.isfinite(max2) and max2 > 0
    w1 = 1.0 - k.kappa[tk]
    w2 = k.kappa[tk]
    for m in range(k.ff.shape[0]):
        ci = k.goal[d, 0] + k.ff[m, 0]
        cj = k.goal[d, 1] + k.ff[m, 1]
        if not _inside(ci, cj, k.valid_cells):
            tf[m] = -math.inf
            continue
        cci = _clip(ci, ni - 1)
        ccj = _clip(cj, nj - 1)
        t1 = w1 * f_l1[o, cci, ccj] / max1 if ok1 else 0.0
        t2 = w2 * f_l2[o, cci, ccj] / max2 if ok2 else 0.0
        tf[m] = (0.0 + t1) + t2


@_jit
def b5_far_field(k: Any, d: int, out: FloatArray) -> None:
    """B5: (1 + e_j . unit(x* - c_g))/2, x* the cell of highest task field T within R_ff of
    c_g outside {g} + N8(g) (first of equal maxima); 0.5 if T is constant there or no cell."""
    n_ff = k.ff.shape[0]
    if n_ff == 0:
        out[:] = 0.5
        return
    tf = k.w_ff  # (K,) T at the far-field cells
    task_field(k, d, tf)
    t_max = -math.inf
    t_min = math.inf
    best = 0
    for m in range(n_ff):
        if tf[m] > t_max:
            t_max = tf[m]
            best = m
        if tf[m] != -math.inf:  # inside
            t_min = min(t_min, tf[m])
    if (not math.isfinite(t_max)) or t_max <= t_min:
        out[:] = 0.5
        return
    sx = float(k.ff[best, 0])
    sy = float(k.ff[best, 1])
    ns = max(math.sqrt(sx * sx + sy * sy), 1e-12)
    sx = sx / ns
    sy = sy / ns
    ex, ey = _unit_to_candidates(k, d)
    for j in range(8):
        out[j] = (1.0 + (sx * ex[j] + sy * ey[j])) / 2.0


@_jit
def b6_random(k: Any, d: int, out: FloatArray) -> None:
    """B6: b6 ~ U(0, 1) per candidate and decision (the agent's decision stream)."""
    for j in range(8):
        out[j] = k.u_random[d, j]


for _name, _fn in (
    ("surveillance", b1_surveillance),
    ("keep_distance", b2_keep_distance),
    ("straight", b3_straight),
    ("borders", b4_borders),
    ("far_field", b5_far_field),
    ("random", b6_random),
):
    register_behaviour(_name, _fn)
#: The six scorers of BB-SvA as shipped (to restore the registry).
DEFAULT_BEHAVIOURS: tuple[tuple[str, Scorer], ...] = tuple(BEHAVIOURS.items())


def far_field_offsets(r_ff_m: float, cell_m: float) -> IntArray:
    """(K, 2) search-cell offsets with centre distance <= R_ff, excluding {0} and N8 (B5)."""
    r = int(np.floor(r_ff_m / cell_m))
    di, dj = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
    keep = ((di * cell_m) ** 2 + (dj * cell_m) ** 2 <= r_ff_m**2 + 1e-9) & (
        np.maximum(np.abs(di), np.abs(dj)) > 1
    )
    return np.stack([di[keep], dj[keep]], axis=1).astype(np.int64)
