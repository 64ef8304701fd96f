"""Array-level entry points of the avoidance kernels, for the tests (spec algorithm.md §8).

Each calls the one kernel the run calls (:func:`swarmcity.forces.pair_forces`,
:func:`swarmcity.avoidance.capture_step` -> ``exchange_rules.capture_rules``,
:func:`swarmcity.avoidance.coincident_step` -> ``exchange_rules.coincident_rules``) over all
ordered pairs, from the (N, N, 2) or shared (N, 2) arrays a test writes by hand. Neighbour
arrays are indexed ``[a, b]`` = what agent ``a`` knows of agent ``b``; ``known`` (N, N) bool;
the diagonal is ignored.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarmcity.avoidance import (
    AvoidanceParams,
    CaptureResult,
    CoincidentResult,
    ExchangeState,
    capture_step,
    coincident_step,
    pair_record,
)
from swarmcity.control import _rows2 as _rows
from swarmcity.forces import pair_forces
from swarmcity.grid import GridGeometry

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]


def _as_pairs(x: FloatArray | IntArray, n: int, dtype: type = np.float64) -> NDArray:
    """(N, N, 2) C-contiguous pair array of ``dtype`` from (N, N, 2) or a shared (N, 2)."""
    a = np.asarray(x, dtype=dtype)
    a = np.broadcast_to(a[None], (n, *a.shape)) if a.ndim == 2 else a
    return np.ascontiguousarray(a)


def _pair_mask(known: BoolArray | None, n: int) -> BoolArray:
    m = np.ones((n, n), dtype=bool) if known is None else np.asarray(known, dtype=bool).copy()
    np.fill_diagonal(m, False)
    return m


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
) -> tuple[FloatArray, BoolArray]:
    """Forecast + virtual force for every agent (spec §8.1-§8.2): (F_A (N, 2) m/s, conflict
    (N, N) bool).

    Args:
        p_hat_m: (N, 2) own position estimates; vel_m_s: (N, 2) own velocities.
        nbr_pos_m, nbr_vel_m_s: (N, N, 2) as known by each agent, or (N, 2) shared.
        known: (N, N) bool usable pairs, or None for all (the diagonal is ignored).
        active: (N,) bool agents that avoid (airborne), None for all.
    """
    p = _rows(p_hat_m)
    n = len(p)
    act = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    f = np.empty((n, n, 2))
    conflict = np.empty((n, n), dtype=bool)
    pair_forces(
        p, _rows(vel_m_s), _as_pairs(nbr_pos_m, n), _as_pairs(nbr_vel_m_s, n),
        _pair_mask(known, n), np.ascontiguousarray(act),
        pair_record(params, v_nominal_m_s, epoch_s, search_cell_m), f, conflict,
    )  # fmt: skip
    return f.sum(axis=1), conflict  # Eq. 12.39


def capture_goals(
    p_hat_m: FloatArray,
    vel_m_s: FloatArray,
    goal: IntArray,
    nbr_pos_m: FloatArray,
    nbr_vel_m_s: FloatArray,
    nbr_goal: IntArray,
    known: BoolArray | None,
    state: ExchangeState,
    active: BoolArray,
    coarse: GridGeometry,
    footprint_radius_m: float,
    v_nominal_m_s: float,
    epoch_s: float,
    params: AvoidanceParams,
) -> CaptureResult:
    """Capture rule of spec §8.3 (excerpt §12.4.3) for all agents at once, with this epoch's
    forecast (:func:`swarmcity.exchange_rules.capture_rules`).

    Args:
        p_hat_m, vel_m_s: (N, 2); goal: (N, 2) int own next_cell; nbr_pos_m, nbr_vel_m_s
        (N, N, 2) | (N, 2); nbr_goal: (N, N, 2) | (N, 2) int neighbours' next_cell; known
        (N, N) usable pairs or None; active: (N,) bool agents allowed to capture (SURVEY);
        coarse: the search grid.
    """
    rec = pair_record(
        params, v_nominal_m_s, epoch_s, coarse.cell_m,
        capture_far_m=params.capture_factor * footprint_radius_m,
        origin_m=(float(coarse.origin_m[0]), float(coarse.origin_m[1])),
    )  # fmt: skip
    n = len(np.asarray(goal))
    return capture_step(
        _rows(p_hat_m), _rows(vel_m_s), np.ascontiguousarray(goal, dtype=np.int64),
        _as_pairs(nbr_pos_m, n), _as_pairs(nbr_vel_m_s, n), _as_pairs(nbr_goal, n, np.int64),
        _pair_mask(known, n), state, np.ascontiguousarray(active, dtype=bool), rec,
    )[0]  # fmt: skip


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
    """Coincident-goal rules of spec §8.3 (excerpt §12.4.3, Fig. 12.10) at epoch t_s
    (:func:`swarmcity.exchange_rules.coincident_rules`).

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
    g = np.ascontiguousarray(goal, dtype=np.int64)
    n = len(g)
    return coincident_step(
        g, _as_pairs(nbr_goal, n, np.int64), _as_pairs(nbr_exch, n, np.int64),
        np.ascontiguousarray(np.asarray(received, dtype=bool).T), state,
        np.ascontiguousarray(active, dtype=bool), t_s, params,
    )[0]  # fmt: skip
