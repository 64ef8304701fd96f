"""Fused kernels (numba) of the control tick (spec algorithm.md §3.1, §7.1, §7.3 model PM,
§9 time endurance) and of the decision round.

The kernels keep numpy's element-wise semantics where the swarm's other code uses numpy
(``np.maximum``/``np.minimum`` NaN rules, ``x**2`` as ``x*x``), so the fused and the vectorised
parts of the swarm agree; energy and the return trigger come from :mod:`swarmcity.energy`:

- ``due_decisions``: the decision test of §3.1 (|p̂ − c(g)| < r_dec by ``hypot``, or passed c(g)
  along the leg), for SURVEY agents.
- ``motion_pm``: carrot chasing (Eqs. 12.25-12.28) towards c(g) for SURVEY agents, the
  reference velocity computed by the caller (numpy, as in the full path) for RETURN / QUEUED
  agents (or, when no agent is QUEUED, the RETURN carrot towards the base centre in the
  kernel), plus the collision force F_A on the rows that have one, speed cap, the exact ZOH step
  of PM; LANDED / TAKEOFF / LOST agents held (V_cmd = 0, then position kept, velocity 0); then
  the time-model drain and the return trigger, into separate buffers (the caller commits the
  charge only when every agent is in SURVEY or LOST and none starts a return or is depleted;
  otherwise it runs the full battery logic from the old state).

- ``decide_prep``, ``decide_commit``: the candidates of a decision round (valid cells of
  N8(g), spec §3.1) and the state updates after the choice.

The avoidance kernels are in :mod:`swarmcity.forces`, the goal exchange in
:mod:`swarmcity.exchange_rules`, the footprints in :mod:`swarmcity.footprints`.

Applicability of ``motion_pm`` (checked by the caller): model PM, battery model ``time``.
Arrays: positions/velocities (N, 2) float64 C-contiguous, cells (N, 2) int64.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from swarmcity.energy import nearest_base_m, return_due
from swarmcity.modes import LOST as _LOST
from swarmcity.modes import QUEUED as _QUEUED
from swarmcity.modes import RETURN as _RETURN
from swarmcity.modes import SURVEY as _SURVEY

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = ["decide_commit", "decide_prep", "due_decisions", "motion_pm"]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def due_decisions(
    pos: FloatArray,
    err: FloatArray,
    goal: IntArray,
    leg: FloatArray,
    has_prev: BoolArray,
    mode: NDArray[np.int8],
    ox: float,
    oy: float,
    cell: float,
    r_dec: float,
    due: BoolArray,
    active: BoolArray,
) -> tuple[int, int, int, int, int]:
    """Write the (N,) decision-due mask into ``due`` (spec §3.1; SURVEY agents only) and
    the (N,) mask of the modes that fly, avoid and sense (SURVEY, RETURN, QUEUED:
    ``modes.is_sensing``) into ``active``.

    Returns (number due, and the numbers in SURVEY, RETURN, QUEUED, LOST).
    """
    n = pos.shape[0]
    count = 0
    n_surv = 0
    n_ret = 0
    n_que = 0
    n_lost = 0
    for a in range(n):
        due[a] = False
        m = mode[a]
        active[a] = m == _SURVEY or m == _RETURN or m == _QUEUED
        if m != _SURVEY:
            if m == _RETURN:
                n_ret += 1
            elif m == _QUEUED:
                n_que += 1
            elif m == _LOST:
                n_lost += 1
            continue
        n_surv += 1
        cx = ox + (float(goal[a, 0]) + 0.5) * cell
        cy = oy + (float(goal[a, 1]) + 0.5) * cell
        dx = (pos[a, 0] + err[a, 0]) - cx
        dy = (pos[a, 1] + err[a, 1]) - cy
        near = math.hypot(dx, dy) < r_dec
        passed = has_prev[a] and (dx * (cx - leg[a, 0]) + dy * (cy - leg[a, 1])) > 0
        if near or passed:
            due[a] = True
            count += 1
    return count, n_surv, n_ret, n_que, n_lost


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _unit2(x: float, y: float) -> tuple[float, float]:
    n = math.sqrt(x * x + y * y)
    if n > 0:
        return x / n, y / n
    return 0.0, 0.0


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _carrot(
    px: float, py: float, w1x: float, w1y: float, w2x: float, w2y: float, alpha_t: float,
    v_n: float,
) -> tuple[float, float]:  # fmt: skip
    """control.carrot_velocity for one row (Eqs. 12.25-12.28), the same float operations."""
    rax, ray = _unit2(w2x - px, w2y - py)  # Eq. 12.25
    rwx, rwy = _unit2(w2x - w1x, w2y - w1y)
    dot = rwx * rax + rwy * ray
    rtx = rax - rwx * dot  # Eq. 12.27c
    rty = ray - rwy * dot
    ux, uy = _unit2(rax + alpha_t * rtx, ray + alpha_t * rty)
    return v_n * ux, v_n * uy  # Eq. 12.28


@numba.njit(cache=True, nogil=True, error_model="numpy")
def motion_pm(
    pos: FloatArray,
    vel: FloatArray,
    err: FloatArray,
    goal: IntArray,
    leg: FloatArray,
    mode: NDArray[np.int8],
    ret_carrot: bool,
    target_base: IntArray,
    vref: FloatArray,
    force_rows: IntArray,
    force: FloatArray,
    ox: float,
    oy: float,
    cell: float,
    v_n: float,
    alpha_t: float,
    v_max: float,
    dt: float,
    zoh_a: float,
    zoh_gain: float,
    charge: FloatArray,
    use: float,
    bases: FloatArray,
    reserve_s: float,
    margin: float,
    endurance_s: float,
    pos_out: FloatArray,
    vel_out: FloatArray,
    charge_out: FloatArray,
) -> int:
    """One PM control tick (see the module docstring); ``vref`` (N, 2) holds the reference
    velocity of the RETURN / QUEUED agents (other rows are not read), except that with
    ``ret_carrot`` the RETURN agents fly the carrot of their leg towards the centre of
    base ``target_base[a]`` (N,) (NaN when -1: battery.queue_targets' RETURN targets).
    ``force`` (R, 2) is the collision force F_A of the agents ``force_rows`` (R,) (a later
    row wins for a repeated agent, as numpy's ``f[rows] = force`` does).

    Returns 0 if the battery tick is the plain drain (charge_out committed by the caller),
    1 if some agent is depleted, starts a return or is in a battery mode (RETURN, QUEUED,
    LANDED, TAKEOFF): the caller then runs the full logic.
    """
    n = pos.shape[0]
    f_row = np.full(n, -1, dtype=np.int64)  # agent -> its row of force, -1 none
    for r in range(force_rows.shape[0]):
        f_row[force_rows[r]] = r
    flag = 0
    for a in range(n):
        m = mode[a]
        home = m == _RETURN or m == _QUEUED
        if m != _SURVEY and m != _LOST:
            flag = 1
        if m != _SURVEY and not home:  # LANDED / TAKEOFF / LOST: held (models.hold)
            pos_out[a, 0] = pos[a, 0]
            pos_out[a, 1] = pos[a, 1]
            vel_out[a, 0] = 0.0
            vel_out[a, 1] = 0.0
            charge_out[a] = charge[a]
            continue
        if m == _RETURN and ret_carrot:  # control.carrot_velocity towards the base
            b = target_base[a]
            w2x = bases[b, 0] if b >= 0 else math.nan
            w2y = bases[b, 1] if b >= 0 else math.nan
            px = pos[a, 0] + err[a, 0]
            py = pos[a, 1] + err[a, 1]
            vx, vy = _carrot(px, py, leg[a, 0], leg[a, 1], w2x, w2y, alpha_t, v_n)
        elif home:
            vx = vref[a, 0]
            vy = vref[a, 1]
        else:
            px = pos[a, 0] + err[a, 0]
            py = pos[a, 1] + err[a, 1]
            w2x = ox + (float(goal[a, 0]) + 0.5) * cell
            w2y = oy + (float(goal[a, 1]) + 0.5) * cell
            vx, vy = _carrot(px, py, leg[a, 0], leg[a, 1], w2x, w2y, alpha_t, v_n)
        r = f_row[a]
        if r >= 0:
            vx += force[r, 0]
            vy += force[r, 1]
        nv = math.sqrt(vx * vx + vy * vy)  # cap |V_cmd| <= 1.5 V_n (spec §7.1)
        if nv > v_max:
            s = v_max / (nv if nv > 0 else 1.0)
            vx = vx * s
            vy = vy * s
        else:
            vx = vx * 1.0
            vy = vy * 1.0
        dvx = vel[a, 0] - vx  # exact ZOH of tau dv/dt = w - v (models.first_order_zoh)
        dvy = vel[a, 1] - vy
        pos_out[a, 0] = pos[a, 0] + vx * dt + dvx * zoh_gain
        pos_out[a, 1] = pos[a, 1] + vy * dt + dvy * zoh_gain
        vel_out[a, 0] = vx + dvx * zoh_a
        vel_out[a, 1] = vy + dvy * zoh_a
        # energy (time model) and the return trigger at the new estimate (swarmcity.energy)
        c = charge[a] - use
        if c <= 0.0:
            flag = 1
        c = max(c, 0.0)
        charge_out[a] = c
        d_b = nearest_base_m(pos_out[a, 0] + err[a, 0], pos_out[a, 1] + err[a, 1], bases)
        if return_due(c, d_b, endurance_s, reserve_s, 1.0 + margin, v_n):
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
        c_goal[r, 0] = ox + (float(g0) + 0.5) * cell
        c_goal[r, 1] = oy + (float(g1) + 0.5) * cell
        for c in range(moore.shape[0]):
            i = g0 + moore[c, 0]
            j = g1 + moore[c, 1]
            cand[r, c, 0] = i
            cand[r, c, 1] = j
            c_cand[r, c, 0] = ox + (float(i) + 0.5) * cell
            c_cand[r, c, 1] = oy + (float(j) + 0.5) * cell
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
        ox_d = (ox + (float(goal_cell[a, 0]) + 0.5) * cell) - leg_start[a, 0]
        oy_d = (oy + (float(goal_cell[a, 1]) + 0.5) * cell) - leg_start[a, 1]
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
