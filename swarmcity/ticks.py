"""Kernels (numba) of the control tick (spec algorithm.md §3.1, §7.1, §7.3, §9) and of the
decision round, for every vehicle and battery model.

The kernels keep numpy's element-wise semantics where the swarm's other code uses numpy
(``np.maximum``/``np.minimum`` NaN rules, ``x**2`` as ``x*x``); the formulas they use are stated
once elsewhere: carrot chasing and the speed cap in :mod:`swarmcity.control`, the ZOH step of
PM in :mod:`swarmcity.models`, drain and return trigger in :mod:`swarmcity.energy`:

- ``due_decisions``: the decision test of §3.1 (|p̂ − c(g)| < r_dec by ``hypot``, or passed c(g)
  along the leg), for SURVEY agents.
- ``motion_tick``: the velocity command of every agent (carrot towards its goal point for SURVEY
  agents; for RETURN / QUEUED agents the reference velocity computed by the caller, or, when no
  agent is QUEUED, the RETURN carrot towards the base centre in the kernel; plus the collision
  force F_A, the speed cap; 0 for LANDED / TAKEOFF / LOST). With ``integrate_pm`` (model PM) it
  also takes the exact ZOH step (held agents keep their position, velocity 0), and with
  ``fused_battery`` (PM and the battery model ``time``) the drain and the return trigger, into
  separate buffers: the caller commits the charge only when every agent is in SURVEY or LOST and
  none starts a return or is depleted; otherwise it runs the full battery logic from the old state.
  Other vehicle models are stepped by the caller (``control.drive``) from the command.

- ``decide_prep``, ``decide_commit``: the candidates of a decision round (valid cells of
  N8(g), spec §3.1) and the state updates after the choice.

The scalars of the tick are one record (``TICK_RECORD``, built by ``tick_record``). The avoidance
kernels are in :mod:`swarmcity.forces`, the goal exchange in :mod:`swarmcity.exchange_rules`, the
footprints in :mod:`swarmcity.footprints`.

Arrays: positions/velocities (N, 2) float64 C-contiguous, cells (N, 2) int64; goal points
``goal_m`` (N, 2), NaN in column 0 for "the centre of the goal cell".
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from swarmcity.control import cap, carrot
from swarmcity.energy import drained, nearest_base_m, return_due
from swarmcity.grid import centre_1d
from swarmcity.models import zoh_step
from swarmcity.modes import LOST as _LOST
from swarmcity.modes import QUEUED as _QUEUED
from swarmcity.modes import RETURN as _RETURN
from swarmcity.modes import SURVEY as _SURVEY
from swarmcity.records import make_record

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = [
    "TICK_RECORD",
    "decide_commit",
    "decide_prep",
    "due_decisions",
    "motion_tick",
    "tick_record",
]

#: The scalars of the control tick, fixed for a run (one numpy record: named fields in the kernels).
TICK_RECORD = np.dtype(
    [
        ("origin_x_m", np.float64),  # search grid origin and cell l_s (GridGeometry.centre_of)
        ("origin_y_m", np.float64),
        ("cell_m", np.float64),
        ("r_dec_m", np.float64),  # decision radius r_dec (spec §3.1)
        ("v_n_m_s", np.float64),  # nominal speed V_n
        ("alpha_t_per_m", np.float64),  # carrot gain α_t, 1/m (spec §7.1)
        ("v_max_m_s", np.float64),  # speed cap 1.5 V_n
        ("dt_s", np.float64),  # control tick dt_c
        ("integrate_pm", np.bool_),  # model PM: the kernel takes the ZOH step
        ("zoh_a", np.float64),  # e^(−dt/τ_pm) (models.zoh_coefficients)
        ("zoh_gain_s", np.float64),  # τ_pm (1 − zoh_a)
        ("fused_battery", np.bool_),  # PM and battery model time: drain + trigger here
        ("charge_per_tick", np.float64),  # dt/T_end (energy.energy_use_time)
        ("reserve_s", np.float64),  # t_res of the return trigger (spec §9)
        ("one_plus_margin", np.float64),  # 1 + m of the return trigger
        ("endurance_s", np.float64),  # T_end
    ],
    align=True,
)


def tick_record(**fields: float | bool) -> NDArray[np.void]:
    """A (1,) array of ``TICK_RECORD`` with every field given by name (the kernels read
    ``consts[0]``)."""
    return make_record(TICK_RECORD, **fields)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _goal_point(
    a: int, goal: IntArray, goal_m: FloatArray, ox: float, oy: float, cell: float
) -> tuple[float, float]:
    """Goal point of agent a, m: the waypoint goal_m[a] if finite, else c(goal[a])."""
    if math.isfinite(goal_m[a, 0]):
        return goal_m[a, 0], goal_m[a, 1]
    return centre_1d(goal[a, 0], ox, cell), centre_1d(goal[a, 1], oy, cell)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def due_decisions(
    pos: FloatArray,
    err: FloatArray,
    goal: IntArray,
    goal_m: FloatArray,
    leg: FloatArray,
    has_prev: BoolArray,
    mode: NDArray[np.int8],
    consts: NDArray[np.void],
    due: BoolArray,
    active: BoolArray,
) -> tuple[int, int, int, int]:
    """Write the (N,) decision-due mask into ``due`` (spec §3.1; SURVEY agents only) and
    the (N,) mask of the modes that fly, avoid and sense (SURVEY, RETURN, QUEUED:
    ``modes.is_sensing``) into ``active``.

    Returns (number due, and the numbers in SURVEY, RETURN, QUEUED).
    """
    k = consts[0]
    n = pos.shape[0]
    count = 0
    n_surv = 0
    n_ret = 0
    n_que = 0
    for a in range(n):
        due[a] = False
        m = mode[a]
        active[a] = m == _SURVEY or m == _RETURN or m == _QUEUED
        if m != _SURVEY:
            if m == _RETURN:
                n_ret += 1
            elif m == _QUEUED:
                n_que += 1
            continue
        n_surv += 1
        cx, cy = _goal_point(a, goal, goal_m, k.origin_x_m, k.origin_y_m, k.cell_m)
        dx = (pos[a, 0] + err[a, 0]) - cx
        dy = (pos[a, 1] + err[a, 1]) - cy
        near = math.hypot(dx, dy) < k.r_dec_m
        passed = has_prev[a] and (dx * (cx - leg[a, 0]) + dy * (cy - leg[a, 1])) > 0
        if near or passed:
            due[a] = True
            count += 1
    return count, n_surv, n_ret, n_que


@numba.njit(cache=True, nogil=True, error_model="numpy")
def motion_tick(
    pos: FloatArray,
    vel: FloatArray,
    err: FloatArray,
    goal: IntArray,
    goal_m: FloatArray,
    leg: FloatArray,
    mode: NDArray[np.int8],
    ret_carrot: bool,
    target_base: IntArray,
    vref: FloatArray,
    force_rows: IntArray,
    force: FloatArray,
    charge: FloatArray,
    bases: FloatArray,
    consts: NDArray[np.void],
    v_cmd: FloatArray,
    pos_out: FloatArray,
    vel_out: FloatArray,
    charge_out: FloatArray,
) -> int:
    """One control tick (see the module docstring) into ``v_cmd`` (N, 2) and, with
    ``integrate_pm``, ``pos_out``, ``vel_out`` (N, 2); ``charge_out`` (N,) the charge after
    the plain drain (``fused_battery``) or the charge unchanged.

    ``vref`` (N, 2) holds the reference velocity of the RETURN / QUEUED agents (other rows
    are not read), except that with ``ret_carrot`` the RETURN agents fly the carrot of their
    leg towards the centre of base ``target_base[a]`` (N,) (NaN when -1: battery.queue_targets'
    RETURN targets). ``force`` (R, 2) is the collision force F_A of the agents ``force_rows``
    (R,) (a later row wins for a repeated agent, as numpy's ``f[rows] = force`` does).

    Returns 0 if the battery tick is the plain drain (charge_out committed by the caller),
    1 otherwise (no fused battery, or some agent is depleted, starts a return or is in a
    battery mode: RETURN, QUEUED, LANDED, TAKEOFF): the caller then runs the full logic.
    """
    k = consts[0]
    n = pos.shape[0]
    f_row = np.full(n, -1, dtype=np.int64)  # agent -> its row of force, -1 none
    for r in range(force_rows.shape[0]):
        f_row[force_rows[r]] = r
    fused = k.fused_battery and k.integrate_pm
    flag = 0 if fused else 1
    for a in range(n):
        m = mode[a]
        home = m == _RETURN or m == _QUEUED
        if m != _SURVEY and m != _LOST:
            flag = 1
        charge_out[a] = charge[a]
        if m != _SURVEY and not home:  # LANDED / TAKEOFF / LOST: held (models.hold)
            v_cmd[a, 0] = 0.0
            v_cmd[a, 1] = 0.0
            pos_out[a, 0] = pos[a, 0]
            pos_out[a, 1] = pos[a, 1]
            vel_out[a, 0] = 0.0
            vel_out[a, 1] = 0.0
            continue
        px = pos[a, 0] + err[a, 0]
        py = pos[a, 1] + err[a, 1]
        if m == _RETURN and ret_carrot:  # the carrot towards the base
            b = target_base[a]
            w2x = bases[b, 0] if b >= 0 else math.nan
            w2y = bases[b, 1] if b >= 0 else math.nan
            vx, vy = carrot(px, py, leg[a, 0], leg[a, 1], w2x, w2y, k.alpha_t_per_m, k.v_n_m_s)
        elif home:
            vx = vref[a, 0]
            vy = vref[a, 1]
        else:
            w2x, w2y = _goal_point(a, goal, goal_m, k.origin_x_m, k.origin_y_m, k.cell_m)
            vx, vy = carrot(px, py, leg[a, 0], leg[a, 1], w2x, w2y, k.alpha_t_per_m, k.v_n_m_s)
        r = f_row[a]
        if r >= 0:
            vx += force[r, 0]
            vy += force[r, 1]
        vx, vy = cap(vx, vy, k.v_max_m_s)
        v_cmd[a, 0] = vx
        v_cmd[a, 1] = vy
        if not k.integrate_pm:
            continue
        dt, za, zg = k.dt_s, k.zoh_a, k.zoh_gain_s
        pos_out[a, 0], vel_out[a, 0] = zoh_step(pos[a, 0], vel[a, 0], vx, dt, za, zg)
        pos_out[a, 1], vel_out[a, 1] = zoh_step(pos[a, 1], vel[a, 1], vy, dt, za, zg)
        if not fused:
            continue
        # energy (time model) and the return trigger at the new estimate (swarmcity.energy)
        c, depleted = drained(charge[a], k.charge_per_tick)
        charge_out[a] = c
        d_b = nearest_base_m(pos_out[a, 0] + err[a, 0], pos_out[a, 1] + err[a, 1], bases)
        if depleted or return_due(c, d_b, k.endurance_s, k.reserve_s, k.one_plus_margin, k.v_n_m_s):
            flag = 1
    return flag


@numba.njit(cache=True, nogil=True, error_model="numpy")
def decide_prep(
    goal: IntArray,
    exclude: IntArray,
    has_exclude: bool,
    valid_cells: BoolArray,
    moore: IntArray,
    ox: float,
    oy: float,
    cell: float,
    cand: IntArray,
    valid: BoolArray,
    c_goal: FloatArray,
    c_cand: FloatArray,
) -> None:
    """Candidates of a decision round (``Swarm._decide``, spec §3.1) into the buffers.

    goal (D, 2) centre cells; exclude (D, 2) a cell each row may not take (used when
    ``has_exclude``); valid_cells (NI, NJ); moore (8, 2) offsets. Writes cand (D, 8, 2) =
    goal + moore, valid (D, 8) (inside the grid, a valid cell, not the excluded one),
    c_goal (D, 2) and c_cand (D, 8, 2) cell centres origin + (idx + 0.5) cell, m (the
    float operations of ``GridGeometry.centre_of``).
    """
    ni = valid_cells.shape[0]
    nj = valid_cells.shape[1]
    for r in range(goal.shape[0]):
        g0 = goal[r, 0]
        g1 = goal[r, 1]
        c_goal[r, 0] = centre_1d(g0, ox, cell)
        c_goal[r, 1] = centre_1d(g1, oy, cell)
        for c in range(moore.shape[0]):
            i = g0 + moore[c, 0]
            j = g1 + moore[c, 1]
            cand[r, c, 0] = i
            cand[r, c, 1] = j
            c_cand[r, c, 0] = centre_1d(i, ox, cell)
            c_cand[r, c, 1] = centre_1d(j, oy, cell)
            ok = i >= 0 and i < ni and j >= 0 and j < nj and valid_cells[i, j]
            if ok and has_exclude and i == exclude[r, 0] and j == exclude[r, 1]:
                ok = False
            valid[r, c] = ok


@numba.njit(cache=True, nogil=True, error_model="numpy")
def decide_commit(
    agents: IntArray,
    idx: IntArray,
    goal: IntArray,
    cand: IntArray,
    c_goal: FloatArray,
    c_cand: FloatArray,
    pos: FloatArray,
    err: FloatArray,
    redecide: bool,
    ox: float,
    oy: float,
    cell: float,
    goal_cell: IntArray,
    prev_cell: IntArray,
    has_prev: BoolArray,
    leg_start: FloatArray,
    new_leg: BoolArray,
    old_dir: FloatArray,
    new_dir: FloatArray,
    turn: BoolArray,
) -> int:
    """The state updates after a decision round (``Swarm._decide``), in place.

    For each row r with idx[r] >= 0 (agents unique): old_dir = c(goal_cell) - leg start;
    g- = goal[r]; g = cand[r, idx]; has_prev; the leg starts at p̂ = pos + err (redecide)
    or at c_goal[r]; new_dir = c_cand[r, idx] - leg start; new leg. ``turn`` (D,) marks
    the rows with both directions non-zero (the caller computes their heading change).
    Returns the number of rows updated.
    """
    count = 0
    for r in range(agents.shape[0]):
        turn[r] = False
        k = idx[r]
        if k < 0:
            continue
        count += 1
        a = agents[r]
        ox_d = centre_1d(goal_cell[a, 0], ox, cell) - leg_start[a, 0]
        oy_d = centre_1d(goal_cell[a, 1], oy, cell) - leg_start[a, 1]
        prev_cell[a, 0] = goal[r, 0]
        prev_cell[a, 1] = goal[r, 1]
        goal_cell[a, 0] = cand[r, k, 0]
        goal_cell[a, 1] = cand[r, k, 1]
        has_prev[a] = True
        if redecide:
            leg_start[a, 0] = pos[a, 0] + err[a, 0]
            leg_start[a, 1] = pos[a, 1] + err[a, 1]
        else:
            leg_start[a, 0] = c_goal[r, 0]
            leg_start[a, 1] = c_goal[r, 1]
        nx_d = c_cand[r, k, 0] - leg_start[a, 0]
        ny_d = c_cand[r, k, 1] - leg_start[a, 1]
        new_leg[a] = True
        old_dir[r, 0] = ox_d
        old_dir[r, 1] = oy_d
        new_dir[r, 0] = nx_d
        new_dir[r, 1] = ny_d
        turn[r] = (ox_d != 0 or oy_d != 0) and (nx_d != 0 or ny_d != 0)
    return count
