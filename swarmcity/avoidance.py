"""Collision avoidance: forecast, virtual force, goal-cell exchange (spec algorithm.md §8).

Excerpt §12.4: Eqs. 12.30-12.35 (forecast), 12.36-12.39 (virtual force), §12.4.3 (capture and
coincident-goal rules). Vectorised over all ordered pairs; no loop over drones.

Conventions: neighbour arrays are indexed ``[a, b]`` = what agent ``a`` knows of agent ``b``
(rows are owners): ``nbr_pos_m`` (N, N, 2) extrapolated positions q_b, ``nbr_vel_m_s`` (N, N, 2),
``nbr_goal`` (N, N, 2) int next_cell, ``nbr_exch`` (N, N, 2) int exchanged_next_cell, ``known``
(N, N) bool (entry present in a's table). (N, 2) arrays are accepted for a shared view (every
agent knows the same). The diagonal is always ignored. Cells are (I, J) search-cell indices,
(-1, -1) invalid. NB: ``radio.delivery_mask`` is ``[sender, receiver]``; pass its transpose as
``received``.

Public API:

``AvoidanceParams``: enabled, R_s = 4 m, α_c = 1, μ_c = 2, ρ̃0 = 2, T_c = 1 s, k_r = 5 (spec: 2.5),
    capture factor 0.75 (× R_f), horizon_s (0: l_s/V_n).
``resolution_radius_m(params, v_nominal_m_s, epoch_s) -> float``: R_r = k_r·V_n·T_b + R_s
    (Eq. 12.30 read as a distance; 16.5 m at the defaults, 10.25 m with the spec's k_r = 2.5).
``horizon_s(params, v_nominal_m_s, search_cell_m) -> float``: t_h = l_s/V_n unless set.
``forecast(p_hat_m, vel_m_s, nbr_pos_m, nbr_vel_m_s, known, r_r_m, r_s_m, horizon_s) ->
    Forecast``: per pair (N, N): r = q_b − p̂_a, dist, d_min, t_col (inf if none), in_range
    (|r| ≤ R_r), conflict (|r| < R_s, or closing with d_min < R_s and t_col ≤ t_h).
``virtual_force(fc, vel_m_s, nbr_vel_m_s, v_nominal_m_s, params) -> (N, 2)``: F_A = Σ over
    conflicts of V_n·α_c·max(0, 1 − |r|/ρ0)^μ_c·(−n + sign(V·p)·p), ρ0 = ρ̃0·R_s, n = r/|r|,
    p = (−r_y, r_x)/|r|, V = v_a − v_b, sign(0) = +1 (Eqs. 12.36-12.39 as spec §8.2 writes them).
``avoidance_force(p_hat_m, vel_m_s, nbr_pos_m, nbr_vel_m_s, known, v_nominal_m_s, epoch_s,
    search_cell_m, params, active=None) -> (F_A (N, 2), Forecast)``: forecast + force, zero when
    disabled or for inactive agents (LANDED ...); the swarm adds F_A to V_c and caps at 1.5 V_n.
``ExchangeState``: ``exchanged`` (N, N) bool (b in a's exchanged list), ``coincide_since_s``
    (N, N) float (start of a's T_c timer for b, NaN idle), ``exchanged_next_cell`` (N, 2) int.
``exchange_init(n) -> ExchangeState``; ``clear_lists(state, mask) -> ExchangeState``: clear
    the lists, timers and exchanged_next_cell of agents in mask (goal reached or new decision).
``capture_goals(p_hat_m, goal, nbr_pos_m, nbr_goal, known, fc, state, active, coarse,
    footprint_radius_m, v_nominal_m_s, params) -> CaptureResult``: the capture rule of §8.3;
    ``CaptureResult``: ``captured`` (N,) bool, ``partner`` (N,) int (-1), ``goal`` (N, 2) new
    next_cell, ``state`` (exchanged_next_cell ← old goal, partner added to the list). The swarm
    starts the new leg at p̂ for captured agents.
``resolve_coincident(goal, nbr_goal, nbr_exch, received, state, active, t_s, params) ->
    CoincidentResult``: the coincident-goal rules; ``goal`` (N, 2) new goals, ``took`` (N,) bool
    (took a sender's exchanged_next_cell), ``redecide`` (N,) bool (a lower-id agent has shared
    the goal for ≥ T_c: decide again among N8(cell of p̂) without g, see
    :func:`redecide_candidates`), ``state``.
``redecide_candidates(cell_of_pos, goal, valid) -> (cells (N, 8, 2), ok (N, 8) bool)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarmcity.config import Config, param
from swarmcity.grid import GridGeometry

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

_N8 = np.array([[-1, -1], [-1, 0], [-1, 1], [0, -1], [0, 1], [1, -1], [1, 0], [1, 1]])


@dataclass(frozen=True)
class AvoidanceParams(Config):
    """Collision-avoidance parameters (spec §8; excerpt §12.4)."""

    enabled: bool = param(True, doc="forecast, force and goal exchange on")
    r_s_m: float = param(4.0, lo=0.0, lo_open=True, hi=50.0, doc="safety radius R_s, m")
    alpha_c: float = param(1.0, lo=0.0, doc="force factor α_c (Eq. 12.36)")
    mu_c: float = param(2.0, lo=0.0, lo_open=True, doc="force exponent μ_c (Eq. 12.36)")
    rho0_factor: float = param(2.0, lo=0.0, lo_open=True, doc="ρ̃0: ρ0 = ρ̃0·R_s (Eq. 12.37)")
    t_c_s: float = param(1.0, lo=0.0, doc="coincident-goal timer T_c, s")
    # Design choice (spec §8.1 reading of Eq. 12.30): k_r = 5, R_r = 16.5 m at the defaults.
    # Measured: with the spec's k_r = 2.5 (R_r = 10.25 m) head-on pairs in the full swarm
    # (forecast + force + capture, models PM and Bn, several start offsets) got within
    # 0.2-4 m, below R_s = 4 m, because the capture came too late; k_r = 5 kept them apart
    # (tests/swarmcity/test_avoidance.py, test_swarm_full.py head-on tests, report_head_on()).
    k_r: float = param(5.0, lo=0.0, doc="R_r = k_r·V_n·T_b + R_s (Eq. 12.30); spec 2.5")
    capture_factor: float = param(0.75, lo=0.0, doc="capture only if |p̂ − c(g)| > this·R_f")
    horizon_s: float = param(0.0, lo=0.0, doc="forecast horizon t_h, s (0: l_s/V_n)")
    exchange: bool = param(True, doc="goal-cell exchange on (capture and coincident rules)")


def resolution_radius_m(params: AvoidanceParams, v_nominal_m_s: float, epoch_s: float) -> float:
    """R_r = k_r·V_n·T_b + R_s, m (excerpt Eq. 12.30 read as a distance, spec §8.1)."""
    return params.k_r * v_nominal_m_s * epoch_s + params.r_s_m


def horizon_s(params: AvoidanceParams, v_nominal_m_s: float, search_cell_m: float) -> float:
    """Forecast horizon t_h = l_s/V_n unless ``params.horizon_s`` > 0, s (spec §8.1)."""
    return params.horizon_s if params.horizon_s > 0 else search_cell_m / v_nominal_m_s


def _as_pairs(x: FloatArray | IntArray, n: int) -> NDArray:
    a = np.asarray(x)
    return np.broadcast_to(a[None], (n, *a.shape)) if a.ndim == 2 else a


def _pair_mask(known: BoolArray | None, n: int) -> BoolArray:
    m = np.ones((n, n), dtype=bool) if known is None else np.asarray(known, dtype=bool).copy()
    np.fill_diagonal(m, False)
    return m


@dataclass(frozen=True)
class Forecast:
    """Pairwise forecast (N, N) from each agent a to each neighbour b (spec §8.1)."""

    r_m: FloatArray  # (N, N, 2) q_b − p̂_a
    dist_m: FloatArray  # (N, N) |r|
    d_min_m: FloatArray  # (N, N) minimum future distance (inf if separating / no motion)
    t_col_s: FloatArray  # (N, N) time to reach R_s (0 if already inside, inf if never)
    in_range: BoolArray  # (N, N) |r| ≤ R_r, pair known
    conflict: BoolArray  # (N, N)
    r_s_m: float  # safety radius used
    horizon_s: float  # horizon t_h used


def _closest_approach(
    r: FloatArray, rel_v: FloatArray, r_s_m: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(dist, d_min, t_col) for offsets r (…, 2) and relative velocities V = v_a − v_b."""
    dist = np.linalg.norm(r, axis=-1)
    speed = np.linalg.norm(rel_v, axis=-1)
    moving = speed > 0
    s = np.where(moving, np.sum(r * rel_v, axis=-1) / np.where(moving, speed, 1.0), 0.0)
    closing = moving & (s > 0)  # Eq. 12.32: projection of r on V
    d_min = np.where(closing, np.sqrt(np.maximum(dist**2 - s**2, 0.0)), np.inf)  # Eq. 12.33
    pd_pc = np.sqrt(np.maximum(r_s_m**2 - np.minimum(d_min, r_s_m) ** 2, 0.0))  # Eq. 12.34
    t_col = np.where(
        closing & (d_min < r_s_m), (s - pd_pc) / np.where(moving, speed, 1.0), np.inf
    )  # Eq. 12.35 divided by |V|
    t_col = np.where(dist < r_s_m, 0.0, t_col)
    return dist, d_min, t_col


def forecast(
    p_hat_m: FloatArray,
    vel_m_s: FloatArray,
    nbr_pos_m: FloatArray,
    nbr_vel_m_s: FloatArray,
    known: BoolArray | None,
    r_r_m: float,
    r_s_m: float,
    horizon_s: float,
) -> Forecast:
    """Conflict forecast for all pairs (excerpt Eqs. 12.31-12.35, spec §8.1).

    Args:
        p_hat_m: (N, 2) own position estimates; vel_m_s: (N, 2) own velocities.
        nbr_pos_m, nbr_vel_m_s: (N, N, 2) as known by each agent, or (N, 2) shared.
        known: (N, N) bool, or None for all.
    """
    p = np.asarray(p_hat_m, dtype=np.float64)
    n = len(p)
    q = _as_pairs(nbr_pos_m, n)
    vb = _as_pairs(nbr_vel_m_s, n)
    r = q - p[:, None, :]
    rel_v = np.asarray(vel_m_s, dtype=np.float64)[:, None, :] - vb
    dist, d_min, t_col = _closest_approach(r, rel_v, r_s_m)
    in_range = _pair_mask(known, n) & (dist <= r_r_m)
    conflict = in_range & ((dist < r_s_m) | (t_col <= horizon_s))
    return Forecast(r, dist, d_min, t_col, in_range, conflict, r_s_m, horizon_s)


def virtual_force(
    fc: Forecast,
    vel_m_s: FloatArray,
    nbr_vel_m_s: FloatArray,
    v_nominal_m_s: float,
    params: AvoidanceParams,
) -> FloatArray:
    """Total virtual force F_A (N, 2), m/s, summed over each agent's conflicts (spec §8.2)."""
    n = len(fc.dist_m)
    rho0 = params.rho0_factor * params.r_s_m  # Eq. 12.37
    dist = fc.dist_m
    safe = np.where(dist > 0, dist, 1.0)
    mag = v_nominal_m_s * params.alpha_c * np.maximum(0.0, 1.0 - dist / rho0) ** params.mu_c
    nvec = fc.r_m / safe[..., None]  # Eq. 12.38a
    pvec = np.stack([-fc.r_m[..., 1], fc.r_m[..., 0]], axis=-1) / safe[..., None]
    rel_v = np.asarray(vel_m_s, dtype=np.float64)[:, None, :] - _as_pairs(nbr_vel_m_s, n)
    sgn = np.where(np.sum(rel_v * pvec, axis=-1) >= 0, 1.0, -1.0)  # sign(0) = +1
    f = mag[..., None] * (-nvec + sgn[..., None] * pvec)  # Eq. 12.36b, 12.38b
    f = np.where((fc.conflict & (dist > 0))[..., None], f, 0.0)
    return f.sum(axis=1)  # Eq. 12.39


def avoidance_force(
    p_hat_m: FloatArray,
    vel_m_s: FloatArray,
    nbr_pos_m: FloatArray,
    nbr_vel_m_s: FloatArray,
    known: BoolArray | None,
    v_nominal_m_s: float,
    epoch_s: float,
    search_cell_m: float,
    params: AvoidanceParams,
    active: BoolArray | None = None,
) -> tuple[FloatArray, Forecast]:
    """Forecast + virtual force for every agent: (F_A (N, 2) m/s, Forecast).

    ``active`` (N,) bool: agents that avoid (airborne); ``known`` should already exclude
    neighbours that are not airborne. With ``params.enabled`` False, F_A = 0 and no conflicts.
    """
    n = len(np.asarray(p_hat_m))
    mask = _pair_mask(known, n)
    if active is not None:
        mask &= np.asarray(active, dtype=bool)[:, None]
    if not params.enabled:
        mask[:] = False
    fc = forecast(
        p_hat_m,
        vel_m_s,
        nbr_pos_m,
        nbr_vel_m_s,
        mask,
        resolution_radius_m(params, v_nominal_m_s, epoch_s),
        params.r_s_m,
        horizon_s(params, v_nominal_m_s, search_cell_m),
    )
    return virtual_force(fc, vel_m_s, nbr_vel_m_s, v_nominal_m_s, params), fc


# --- goal-cell exchange (spec §8.3) -----------------------------------------------------------
@dataclass(frozen=True)
class ExchangeState:
    """Exchanged lists (N, N), coincidence timers (N, N) and exchanged_next_cell (N, 2)."""

    exchanged: BoolArray
    coincide_since_s: FloatArray
    exchanged_next_cell: IntArray


def exchange_init(n: int) -> ExchangeState:
    """Empty lists, idle timers, invalid exchanged_next_cell for n agents."""
    return ExchangeState(
        np.zeros((n, n), dtype=bool), np.full((n, n), np.nan), np.full((n, 2), -1, dtype=np.int64)
    )


def clear_lists(state: ExchangeState, mask: BoolArray) -> ExchangeState:
    """Clear the list, timers and exchanged_next_cell of agents in ``mask`` (N,) (goal reached,
    new decision; spec §8.3 rule 3, §3.3)."""
    m = np.asarray(mask, dtype=bool)
    return ExchangeState(
        np.where(m[:, None], False, state.exchanged),
        np.where(m[:, None], np.nan, state.coincide_since_s),
        np.where(m[:, None], -1, state.exchanged_next_cell),
    )


@dataclass(frozen=True)
class CaptureResult:
    """Outcome of :func:`capture_goals`."""

    captured: BoolArray
    partner: IntArray
    goal: IntArray
    state: ExchangeState


def _valid_cell(c: IntArray) -> BoolArray:
    return np.all(np.asarray(c) >= 0, axis=-1)


def capture_goals(
    p_hat_m: FloatArray,
    goal: IntArray,
    nbr_pos_m: FloatArray,
    nbr_goal: IntArray,
    known: BoolArray | None,
    fc: Forecast,
    state: ExchangeState,
    active: BoolArray,
    coarse: GridGeometry,
    footprint_radius_m: float,
    v_nominal_m_s: float,
    params: AvoidanceParams,
) -> CaptureResult:
    """Capture rule of spec §8.3 (excerpt §12.4.3) for all agents at once.

    Args:
        p_hat_m: (N, 2); goal: (N, 2) int own next_cell; nbr_pos_m (N, N, 2) | (N, 2);
        nbr_goal: (N, N, 2) | (N, 2) int neighbours' next_cell; fc: this epoch's forecast;
        active: (N,) bool agents allowed to capture (SURVEY); coarse: the search grid.
    """
    p = np.asarray(p_hat_m, dtype=np.float64)
    n = len(p)
    goal = np.asarray(goal, dtype=np.int64)
    q = _as_pairs(nbr_pos_m, n)
    gb = _as_pairs(nbr_goal, n).astype(np.int64)
    c_a = coarse.centre_of(goal)  # (N, 2)
    c_b = coarse.centre_of(gb)  # (N, N, 2)
    d_aa = np.linalg.norm(p - c_a, axis=-1)  # |p̂_A − c(g_A)|
    far = np.asarray(active, dtype=bool) & _valid_cell(goal)
    far &= d_aa > params.capture_factor * footprint_radius_m  # rule 1
    cand = fc.conflict & _pair_mask(known, n) & ~state.exchanged & far[:, None]
    cand &= _valid_cell(gb) & np.any(gb != goal[:, None, :], axis=-1)
    d_ab = np.linalg.norm(p[:, None, :] - c_b, axis=-1)  # |p̂_A − c(g_B)|
    d_ba = np.linalg.norm(q - c_a[:, None, :], axis=-1)  # |q_B − c(g_A)|
    d_bb = np.linalg.norm(q - c_b, axis=-1)
    saving = (d_aa[:, None] + d_bb) - (d_ab + d_ba)
    cand &= saving > 0  # rule 2: shorter total distance
    cell_a = coarse.index_of(p)
    cand &= np.max(np.abs(gb - cell_a[:, None, :]), axis=-1) <= 1  # g_B adjacent to A's cell
    # rule 3: the conflict disappears if both fly at V_n towards the swapped goals at once
    u_a = c_b - p[:, None, :]
    u_b = c_a[:, None, :] - q
    v_a = v_nominal_m_s * u_a / np.maximum(np.linalg.norm(u_a, axis=-1, keepdims=True), 1e-12)
    v_b = v_nominal_m_s * u_b / np.maximum(np.linalg.norm(u_b, axis=-1, keepdims=True), 1e-12)
    dist, _, t_col = _closest_approach(fc.r_m, v_a - v_b, fc.r_s_m)
    still = (dist < fc.r_s_m) | (t_col <= fc.horizon_s)
    cand &= ~still
    score = np.where(cand, saving, -np.inf)  # rule 4: largest saving
    best = np.argmax(score, axis=1)
    captured = np.isfinite(score[np.arange(n), best])
    partner = np.where(captured, best, -1)
    new_goal = goal.copy()
    new_goal[captured] = gb[captured, best[captured]]
    exch_cell = state.exchanged_next_cell.copy()
    exch_cell[captured] = goal[captured]
    listed = state.exchanged.copy()
    listed[np.flatnonzero(captured), best[captured]] = True
    return CaptureResult(
        captured,
        partner.astype(np.int64),
        new_goal,
        ExchangeState(listed, state.coincide_since_s, exch_cell),
    )


@dataclass(frozen=True)
class CoincidentResult:
    """Outcome of :func:`resolve_coincident`."""

    goal: IntArray
    took: BoolArray
    redecide: BoolArray
    state: ExchangeState


def resolve_coincident(
    goal: IntArray,
    nbr_goal: IntArray,
    nbr_exch: IntArray,
    received: BoolArray,
    state: ExchangeState,
    active: BoolArray,
    t_s: float,
    params: AvoidanceParams,
) -> CoincidentResult:
    """Coincident-goal rules of spec §8.3 (excerpt §12.4.3, Fig. 12.10) at epoch t_s.

    Args:
        goal: (N, 2) own next_cell; nbr_goal, nbr_exch: (N, N, 2) | (N, 2) the senders'
            next_cell and exchanged_next_cell from this epoch's messages.
        received: (N, N) bool ``[a, b]`` a received b's message this epoch
            (``delivery_mask(...).T``).
        active: (N,) bool agents running the rules (SURVEY).

    Rule 1: a sender b with g_b = g_a, not in a's list, with a valid exchanged_next_cell: a
    takes that cell (lowest such b) and adds b to its list. Rule 2: otherwise a lower-id b with
    g_b = g_a runs a's timer for b; when one has run T_c, ``redecide``. Timers of pairs seen
    not coinciding are stopped; pairs without a message this epoch keep their timer.
    """
    goal = np.asarray(goal, dtype=np.int64)
    n = len(goal)
    gb = _as_pairs(nbr_goal, n).astype(np.int64)
    eb = _as_pairs(nbr_exch, n).astype(np.int64)
    act = np.asarray(active, dtype=bool)
    rec = _pair_mask(received, n) & act[:, None]
    same = rec & np.all(gb == goal[:, None, :], axis=-1) & _valid_cell(goal)[:, None]
    take_pair = same & ~state.exchanged & _valid_cell(eb)
    took = take_pair.any(axis=1)
    first = np.argmax(take_pair, axis=1)
    new_goal = goal.copy()
    new_goal[took] = eb[took, first[took]]
    listed = state.exchanged.copy()
    listed[np.flatnonzero(took), first[took]] = True

    ids = np.arange(n)
    lower = same & (ids[None, :] < ids[:, None]) & ~took[:, None]
    since = state.coincide_since_s.copy()
    since = np.where(rec & ~lower, np.nan, since)  # seen and not (still) coinciding: stop
    since = np.where(lower & np.isnan(since), t_s, since)  # start
    since = np.where(~act[:, None] | took[:, None], np.nan, since)
    redecide = np.any(lower & (t_s - since >= params.t_c_s - 1e-9), axis=1)
    since = np.where(redecide[:, None], np.nan, since)
    return CoincidentResult(
        new_goal, took, redecide, ExchangeState(listed, since, state.exchanged_next_cell)
    )


def redecide_candidates(
    cell_of_pos: IntArray, goal: IntArray, valid: BoolArray
) -> tuple[IntArray, BoolArray]:
    """Cells (N, 8, 2) of N8(cell of p̂) and ok (N, 8): inside the grid, valid, not g."""
    c = np.asarray(cell_of_pos, dtype=np.int64)[:, None, :] + _N8[None]
    valid = np.asarray(valid, dtype=bool)
    inside = (
        (c[..., 0] >= 0)
        & (c[..., 0] < valid.shape[0])
        & (c[..., 1] >= 0)
        & (c[..., 1] < valid.shape[1])
    )
    ok = inside.copy()
    ok[inside] = valid[c[inside][:, 0], c[inside][:, 1]]
    ok &= np.any(c != np.asarray(goal, dtype=np.int64)[:, None, :], axis=-1)
    return c, ok
