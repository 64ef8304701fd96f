"""Collision avoidance: forecast, virtual force, goal-cell exchange (spec algorithm.md §8).

Excerpt §12.4: Eqs. 12.30-12.35 (forecast), 12.36-12.39 (virtual force), §12.4.3 (capture and
coincident-goal rules). The formulas are the numba kernels of :mod:`swarmcity.forces` and
:mod:`swarmcity.exchange_rules`; this module holds the parameters, the exchange state and the
array-level entry points over all ordered pairs.

Conventions: neighbour arrays are indexed ``[a, b]`` = what agent ``a`` knows of agent ``b``
(rows are owners): ``nbr_pos_m`` (N, N, 2) extrapolated positions q_b, ``nbr_vel_m_s`` (N, N, 2),
``nbr_goal`` (N, N, 2) int next_cell, ``nbr_exch`` (N, N, 2) int exchanged_next_cell, ``known``
(N, N) bool (entry present in a's table). (N, 2) arrays are accepted for a shared view (every
agent knows the same). The diagonal is always ignored. Cells are (I, J) search-cell indices,
(-1, -1) invalid. NB: ``radio.delivery_mask`` is ``[sender, receiver]``; pass its transpose as
``received``.

Public API:

``AvoidanceParams``: enabled, R_s = 4 m, α_c = 3 (ours; with α_c = 1 pairs came to 0.65 m),
    μ_c = 2, ρ̃0 = 2, T_c = 1 s, k_r = 5 (spec: 2.5), capture factor 0.75 (× R_f), horizon_s
    (0: l_s/V_n), proximity_m (onboard proximity sense range, 0 = off: the forecast and the
    force of the tick then take the neighbours within it from the sense, ``forces.sensed``,
    instead of the neighbour table).
``resolution_radius_m(params, v_nominal_m_s, epoch_s) -> float``: R_r = k_r·V_n·T_b + R_s
    (Eq. 12.30 read as a distance; 16.5 m at the defaults, 10.25 m with the spec's k_r = 2.5).
``horizon_s(params, v_nominal_m_s, search_cell_m) -> float``: t_h = l_s/V_n unless set.
``pair_record(params, v_nominal_m_s, epoch_s, search_cell_m, ...) -> forces.PAIR_RECORD``: the
    scalars of the forecast, force and capture kernels for a run.
The forecast and force of a pair are :func:`swarmcity.forces.pair_forces` (per pair
    ``closest_conflict`` and ``pair_force``, Eqs. 12.31-12.39); the tick calls them through
    ``forces.rows_forces``, sums F_A over each agent's conflicts, adds it to V_c and caps at
    1.5 V_n.
``ExchangeState``: ``exchanged`` (N, N) bool (b in a's exchanged list), ``coincide_since_s``
    (N, N) float (start of a's T_c timer for b, NaN idle), ``exchanged_next_cell`` (N, 2) int.
``exchange_init(n) -> ExchangeState``; ``clear_lists(state, mask) -> ExchangeState``: clear
    the lists, timers and exchanged_next_cell of agents in mask (goal reached or new decision).
``capture_step(est, vel, goal, q, nb_v, nxt, ok, state, active, rec) -> (CaptureResult, n)``:
    the capture rule of §8.3 (:func:`swarmcity.exchange_rules.capture_rules`, with this
    epoch's forecast); ``CaptureResult``: ``captured`` (N,) bool, ``partner`` (N,) int (-1),
    ``goal`` (N, 2) new next_cell, ``state`` (exchanged_next_cell ← old goal, partner added to
    the list). The swarm starts the new leg at p̂ for captured agents.
``coincident_step(goal, nxt, nb_exch, delivered, state, active, t_s, params) ->
    (CoincidentResult, first)``: the coincident-goal rules
    (:func:`swarmcity.exchange_rules.coincident_rules`); ``goal`` (N, 2) new goals, ``took`` (N,)
    bool (took a sender's exchanged_next_cell), ``redecide`` (N,) bool (a lower-id agent has
    shared the goal for ≥ T_c: decide again among N8(cell of p̂) without g, the candidates of
    ``ticks.decide_prep`` with an excluded cell), ``state``.

Array-level forms over all ordered pairs from hand-written arrays live with the tests
(``tests/swarmcity/_pairs.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarmcity.config import Config, param
from swarmcity.exchange_rules import capture_rules, coincident_rules
from swarmcity.forces import PAIR_RECORD
from swarmcity.records import make_record

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class AvoidanceParams(Config):
    """Collision-avoidance parameters (spec §8; excerpt §12.4)."""

    enabled: bool = param(True, doc="forecast, force and goal exchange on")
    r_s_m: float = param(4.0, lo=0.0, lo_open=True, hi=50.0, doc="safety radius R_s, m")
    # Design choice (spec §8.2 leaves α_c to us): α_c = 3. With α_c = 1 the push-back
    # V_n·α_c·(1 − |r|/ρ0)² reaches V_n only at |r| = 0, so a drone whose carrot points at a
    # neighbour (a hovering one at a base, or one with no goal to exchange: RETURN, QUEUED) is
    # never stopped, and pairs came to 0.65-1.3 m in nominal hours; with α_c = 3 the carrot and
    # the force balance at |r| = ρ0(1 − 1/√3) = 3.4 m (tests/swarmcity/test_separation.py).
    alpha_c: float = param(3.0, lo=0.0, doc="force factor α_c (Eq. 12.36); 3, see the comment")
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
    # Design choice (spec §8 is silent): an onboard proximity sense (ranging radio, camera,
    # ...) that measures the neighbours within this range directly, whatever the radio does;
    # off by default, so that avoidance uses the neighbour table alone as the source's does.
    proximity_m: float = param(
        0.0, lo=0.0, hi=50.0, doc="onboard proximity sense range, m (0: off; forces only)"
    )


def resolution_radius_m(params: AvoidanceParams, v_nominal_m_s: float, epoch_s: float) -> float:
    """R_r = k_r·V_n·T_b + R_s, m (excerpt Eq. 12.30 read as a distance, spec §8.1)."""
    return params.k_r * v_nominal_m_s * epoch_s + params.r_s_m


def horizon_s(params: AvoidanceParams, v_nominal_m_s: float, search_cell_m: float) -> float:
    """Forecast horizon t_h = l_s/V_n unless ``params.horizon_s`` > 0, s (spec §8.1)."""
    return params.horizon_s if params.horizon_s > 0 else search_cell_m / v_nominal_m_s


def pair_record(
    params: AvoidanceParams,
    v_nominal_m_s: float,
    epoch_s: float,
    search_cell_m: float,
    *,
    t_stale_s: float = np.inf,
    extrapolate_max_s: float = 2.0,
    capture_far_m: float = 0.0,
    origin_m: tuple[float, float] = (0.0, 0.0),
) -> NDArray[np.void]:
    """The ``forces.PAIR_RECORD`` of a run: R_r, R_s, R_s**2, t_h, V_n·α_c, ρ0 = ρ̃0·R_s
    (Eq. 12.37), μ_c, V_n; the neighbour table's T_stale and extrapolation cap (spec §6.2);
    capture_far_m = capture factor · R_f; the search grid's origin and l_s = search_cell_m."""
    return make_record(
        PAIR_RECORD,
        t_stale_s=float(t_stale_s),
        extrapolate_max_s=float(extrapolate_max_s),
        enabled=bool(params.enabled),
        r_r_m=float(resolution_radius_m(params, v_nominal_m_s, epoch_s)),
        r_s_m=float(params.r_s_m),
        r_s2_m2=float(params.r_s_m**2),
        horizon_s=float(horizon_s(params, v_nominal_m_s, search_cell_m)),
        force_scale_m_s=float(v_nominal_m_s * params.alpha_c),
        rho0_m=float(params.rho0_factor * params.r_s_m),
        mu_c=float(params.mu_c),
        v_n_m_s=float(v_nominal_m_s),
        capture_far_m=float(capture_far_m),
        origin_x_m=float(origin_m[0]),
        origin_y_m=float(origin_m[1]),
        cell_m=float(search_cell_m),
        proximity_m=float(params.proximity_m),
    )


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
    """Outcome of :func:`capture_step`."""

    captured: BoolArray
    partner: IntArray
    goal: IntArray
    state: ExchangeState


def capture_step(
    est: FloatArray,
    vel: FloatArray,
    goal: IntArray,
    q: FloatArray,
    nb_v: FloatArray,
    nxt: IntArray,
    ok: BoolArray,
    state: ExchangeState,
    active: BoolArray,
    rec: NDArray[np.void],
) -> tuple[CaptureResult, int]:
    """:func:`swarmcity.exchange_rules.capture_rules` on C-contiguous arrays (est, vel (N, 2);
    goal (N, 2) int; q, nb_v (N, N, 2); nxt (N, N, 2) int; ok (N, N) usable pairs; active
    (N,)) and a ``PAIR_RECORD``: (the result, the number captured)."""
    n = len(goal)
    captured = np.empty(n, dtype=bool)
    partner = np.empty(n, dtype=np.int64)
    new_goal = np.empty((n, 2), dtype=np.int64)
    listed = np.array(state.exchanged, dtype=bool, order="C")
    exch_cell = np.array(state.exchanged_next_cell, dtype=np.int64, order="C")
    n_cap = capture_rules(
        est, vel, q, nb_v, ok, goal, nxt, active, rec, captured, partner, new_goal, listed,
        exch_cell,
    )  # fmt: skip
    st = ExchangeState(listed, state.coincide_since_s, exch_cell)
    return CaptureResult(captured, partner, new_goal, st), n_cap


@dataclass(frozen=True)
class CoincidentResult:
    """Outcome of :func:`coincident_step`."""

    goal: IntArray
    took: BoolArray
    redecide: BoolArray
    state: ExchangeState


def coincident_step(
    goal: IntArray,
    nxt: IntArray,
    nb_exch: IntArray,
    delivered: BoolArray,
    state: ExchangeState,
    active: BoolArray,
    t_s: float,
    params: AvoidanceParams,
) -> tuple[CoincidentResult, IntArray]:
    """:func:`swarmcity.exchange_rules.coincident_rules` on C-contiguous arrays (goal (N, 2)
    int; nxt, nb_exch (N, N, 2) int; delivered (N, N) ``[sender, receiver]``; active (N,)):
    (the result, the sender each agent took its cell from (N,), -1 none)."""
    n = len(goal)
    new_goal = np.empty((n, 2), dtype=np.int64)
    took = np.empty(n, dtype=bool)
    first = np.empty(n, dtype=np.int64)
    redecide = np.empty(n, dtype=bool)
    listed = np.empty((n, n), dtype=bool)
    since = np.empty((n, n))
    coincident_rules(
        goal, nxt, nb_exch, delivered, np.ascontiguousarray(state.exchanged, dtype=bool),
        np.ascontiguousarray(state.coincide_since_s, dtype=np.float64), active, float(t_s),
        float(params.t_c_s - 1e-9), new_goal, took, first, redecide, listed, since,
    )  # fmt: skip
    st = ExchangeState(listed, since, state.exchanged_next_cell)
    return CoincidentResult(new_goal, took, redecide, st), first
