"""Fused kernels (numba) of the control tick and of the epoch (spec algorithm.md §3.1, §7.1,
§7.3 model PM, §8 avoidance, §9 time endurance, §5.3 footprints).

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

- ``pair_forces``: the conflict forecast (Eqs. 12.31-12.35) and the per-pair virtual forces
  (Eqs. 12.36-12.38) of ``avoidance.avoidance_force`` for one set of agents, pair by pair with
  numpy's element-wise semantics (``np.maximum``/``np.minimum`` NaN rules, ``x**2`` as
  ``x*x``); the caller sums the pairs with ``f.sum(axis=1)`` as the reference does.

- ``footprint_union``: the sorted unique flat fine cells of the footprints of some drones
  (centres within R_f, inside the grid), per epoch for F_k and the age metric.

Applicability of ``motion_pm`` (checked by the caller): model PM, battery model ``time``.
Arrays: positions/velocities (N, 2) float64 C-contiguous, cells (N, 2) int64.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from swarmcity.energy import nearest_base_m, return_due
from swarmcity.modes import LANDED as _LANDED
from swarmcity.modes import LOST as _LOST
from swarmcity.modes import QUEUED as _QUEUED
from swarmcity.modes import RETURN as _RETURN
from swarmcity.modes import SURVEY as _SURVEY

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = [
    "avoid_gate",
    "capture_rules",
    "coincident_rules",
    "decide_commit",
    "decide_prep",
    "due_decisions",
    "exchange_idle",
    "footprint_union",
    "motion_pm",
    "pair_forces",
    "rows_forces",
]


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


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _np_max(a: float, b: float) -> float:
    """``np.maximum(a, b)`` for scalars (NaN in ``a`` wins, then ``b``)."""
    return a if (a >= b or a != a) else b


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _np_min(a: float, b: float) -> float:
    """``np.minimum(a, b)`` for scalars."""
    return a if (a <= b or a != a) else b


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _np_pow(x: float, mu: float) -> float:
    """``x ** mu``: exact operations for mu = 2, 1, 0.5 (as numpy's fast scalar powers), libm's
    ``pow`` otherwise."""
    if mu == 2.0:
        return x * x
    if mu == 1.0:
        return x
    if mu == 0.5:
        return np.sqrt(x)
    return x**mu


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _closest_conflict(
    rx: float, ry: float, vx: float, vy: float, r_s: float, r_s2: float, horizon: float
) -> tuple[float, bool]:
    """(|r|, |r| < R_s or t_col <= t_h) of ``avoidance._closest_approach`` for one pair:
    offset r, relative velocity V, R_s, R_s**2 (the Python power), horizon t_h."""
    dist = np.sqrt(rx * rx + ry * ry)
    speed = np.sqrt(vx * vx + vy * vy)
    moving = speed > 0
    s = (rx * vx + ry * vy) / speed if moving else 0.0
    closing = moving and s > 0
    d_min = np.sqrt(_np_max(dist * dist - s * s, 0.0)) if closing else np.inf
    m = _np_min(d_min, r_s)
    pd_pc = np.sqrt(_np_max(r_s2 - m * m, 0.0))
    t_col = (s - pd_pc) / speed if (closing and d_min < r_s) else np.inf
    if dist < r_s:
        t_col = 0.0
    return dist, (dist < r_s or t_col <= horizon)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def pair_forces(
    p: FloatArray,
    v: FloatArray,
    q: FloatArray,
    vb: FloatArray,
    known: BoolArray,
    active: BoolArray,
    enabled: bool,
    r_r: float,
    r_s: float,
    r_s2: float,
    horizon: float,
    v_alpha: float,
    rho0: float,
    mu: float,
    f_out: FloatArray,
    conflict: BoolArray,
) -> None:
    """Per-pair forces F (R, R, 2) into ``f_out`` and the conflict mask (R, R).

    p, v: (R, 2) own estimates and velocities; q, vb: (R, R, 2) neighbour positions and
    velocities as known by each agent; known (R, R) usable pairs; active (R,) agents that
    avoid. Scalars as in ``avoidance.forecast`` / ``virtual_force``: R_r, R_s, R_s**2 (the
    Python power), t_h, V_n·α_c, ρ0, μ_c.
    """
    n = p.shape[0]
    for a in range(n):
        for b in range(n):
            rx = q[a, b, 0] - p[a, 0]
            ry = q[a, b, 1] - p[a, 1]
            vx = v[a, 0] - vb[a, b, 0]
            vy = v[a, 1] - vb[a, b, 1]
            dist, hit = _closest_conflict(rx, ry, vx, vy, r_s, r_s2, horizon)
            mask = known[a, b] and active[a] and enabled and a != b
            c = mask and dist <= r_r and hit
            conflict[a, b] = c
            if not (c and dist > 0):
                f_out[a, b, 0] = 0.0
                f_out[a, b, 1] = 0.0
                continue
            safe = dist
            mag = v_alpha * _np_pow(_np_max(0.0, 1.0 - dist / rho0), mu)
            nx = rx / safe
            ny = ry / safe
            px = -ry / safe
            py = rx / safe
            sgn = 1.0 if (vx * px + vy * py) >= 0 else -1.0
            f_out[a, b, 0] = mag * (-nx + sgn * px)
            f_out[a, b, 1] = mag * (-ny + sgn * py)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def rows_forces(
    rows: IntArray,
    est: FloatArray,
    vel: FloatArray,
    active: BoolArray,
    nb_xy: FloatArray,
    nb_v: FloatArray,
    nb_t: FloatArray,
    nb_mode: NDArray[np.int8],
    t_s: float,
    t_stale: float,
    extrap: float,
    enabled: bool,
    r_r: float,
    r_s: float,
    r_s2: float,
    horizon: float,
    v_alpha: float,
    rho0: float,
    mu: float,
    f_out: FloatArray,
    conflict: BoolArray,
) -> int:
    """:func:`pair_forces` among the agents ``rows`` (R,), reading the neighbour tables
    (N, N[, 2]) as ``Knowledge.neighbours`` does (q = x + v min(t - t_k, extrap), non-finite
    -> 0; usable: fresh, airborne, not self); est, vel (N, 2), active (N,).

    Returns the number of True entries of ``conflict`` (R, R)."""
    nr = rows.shape[0]
    p = np.empty((nr, 2))
    v = np.empty((nr, 2))
    act = np.empty(nr, dtype=np.bool_)
    q = np.empty((nr, nr, 2))
    vb = np.empty((nr, nr, 2))
    known = np.empty((nr, nr), dtype=np.bool_)
    for ia in range(nr):
        a = rows[ia]
        p[ia, 0] = est[a, 0]
        p[ia, 1] = est[a, 1]
        v[ia, 0] = vel[a, 0]
        v[ia, 1] = vel[a, 1]
        act[ia] = active[a]
        for ib in range(nr):
            b = rows[ib]
            age = t_s - nb_t[a, b]
            m = _np_min(age, extrap)
            for c in range(2):
                x = nb_xy[a, b, c] + nb_v[a, b, c] * m
                q[ia, ib, c] = x if np.isfinite(x) else 0.0
                vb[ia, ib, c] = nb_v[a, b, c]
            md = nb_mode[a, b]
            known[ia, ib] = age <= t_stale and md != _LANDED and md != _LOST and a != b
    pair_forces(
        p, v, q, vb, known, act, enabled, r_r, r_s, r_s2, horizon, v_alpha, rho0, mu,
        f_out, conflict,
    )  # fmt: skip
    n_conf = 0
    for ia in range(nr):
        for ib in range(nr):
            if conflict[ia, ib]:
                n_conf += 1
    return n_conf


@numba.njit(cache=True, nogil=True, error_model="numpy")
def avoid_gate(
    nb_xy: FloatArray,
    nb_v: FloatArray,
    nb_t: FloatArray,
    nb_mode: NDArray[np.int8],
    est: FloatArray,
    t_s: float,
    t_stale: float,
    r_r: float,
    ext: float,
    move: float,
    rows: BoolArray,
) -> None:
    """The agents of ``Swarm._avoid_gate`` into ``rows`` (N,): a or b of a usable pair
    (fresh, b not LANDED/LOST, b != a) with |x_b - p̂_a| <= R_r + ext |v_b| + move + 1."""
    n = est.shape[0]
    for a in range(n):
        rows[a] = False
    for a in range(n):
        for b in range(n):
            if b == a:
                continue
            md = nb_mode[a, b]
            if not (t_s - nb_t[a, b] <= t_stale and md != _LANDED and md != _LOST):
                continue
            dx = nb_xy[a, b, 0] - est[a, 0]
            dy = nb_xy[a, b, 1] - est[a, 1]
            vx = nb_v[a, b, 0]
            vy = nb_v[a, b, 1]
            reach = r_r + ext * np.sqrt(vx * vx + vy * vy) + move + 1.0
            if np.sqrt(dx * dx + dy * dy) <= reach:
                rows[a] = True
                rows[b] = True


@numba.njit(cache=True, nogil=True, error_model="numpy")
def exchange_idle(
    delivered: BoolArray,
    surv: BoolArray,
    goal: IntArray,
    coincide_since: FloatArray,
    nb_next: IntArray,
    nb_xy: FloatArray,
    nb_v: FloatArray,
    nb_t: FloatArray,
    nb_mode: NDArray[np.int8],
    est: FloatArray,
    t_s: float,
    t_stale: float,
    extrap: float,
    r_r: float,
) -> bool:
    """Whether the goal exchange of this epoch provably changes nothing (spec §8.3): no
    delivered coincident goal to a SURVEY agent (delivered[b, a], nb_next[a, b] == goal[a],
    b != a), no running T_c timer (coincide_since all NaN), and no SURVEY agent with a
    usable neighbour (``Knowledge.neighbours``) within R_r of its estimate."""
    n = est.shape[0]
    for a in range(n):
        for b in range(n):
            if not np.isnan(coincide_since[a, b]):
                return False
    for a in range(n):
        if not surv[a]:
            continue
        for b in range(n):
            if b == a:
                continue
            if (
                delivered[b, a]
                and nb_next[a, b, 0] == goal[a, 0]
                and (nb_next[a, b, 1] == goal[a, 1])
            ):
                return False
            age = t_s - nb_t[a, b]
            md = nb_mode[a, b]
            if not (age <= t_stale and md != _LANDED and md != _LOST):
                continue
            m = _np_min(age, extrap)
            qx = nb_xy[a, b, 0] + nb_v[a, b, 0] * m
            qy = nb_xy[a, b, 1] + nb_v[a, b, 1] * m
            dx = (qx if np.isfinite(qx) else 0.0) - est[a, 0]
            dy = (qy if np.isfinite(qy) else 0.0) - est[a, 1]
            if np.sqrt(dx * dx + dy * dy) <= r_r:
                return False
    return True


@numba.njit(cache=True, nogil=True, error_model="numpy")
def coincident_rules(
    goal: IntArray,
    nxt: IntArray,
    nb_exch: IntArray,
    delivered: BoolArray,
    exchanged: BoolArray,
    since_in: FloatArray,
    active: BoolArray,
    t_s: float,
    t_c_eps: float,
    new_goal: IntArray,
    took: BoolArray,
    first: IntArray,
    redecide: BoolArray,
    listed: BoolArray,
    since: FloatArray,
) -> None:
    """``avoidance.resolve_coincident`` with received = ``delivered.T`` (spec §8.3), into
    buffers: new_goal (N, 2), took (N,), first (N,) the sender taken from (-1 none),
    redecide (N,), listed (N, N) the new exchanged lists, since (N, N) the new T_c timers.

    goal (N, 2) own next_cell; nxt, nb_exch (N, N, 2) the senders' next_cell and
    exchanged_next_cell; delivered (N, N) ``[sender, receiver]``; exchanged, since_in
    (N, N) the old lists and timers; active (N,) SURVEY; t_c_eps = T_c - 1e-9, s.
    """
    n = goal.shape[0]
    for a in range(n):
        ga0 = goal[a, 0]
        ga1 = goal[a, 1]
        act = active[a]
        valid_a = ga0 >= 0 and ga1 >= 0
        new_goal[a, 0] = ga0
        new_goal[a, 1] = ga1
        took[a] = False
        first[a] = -1
        for b in range(n):
            listed[a, b] = exchanged[a, b]
        if act and valid_a:  # rule 1: the lowest sender with the same goal and a cell
            for b in range(n):
                if (
                    b != a
                    and delivered[b, a]
                    and nxt[a, b, 0] == ga0
                    and nxt[a, b, 1] == ga1
                    and not exchanged[a, b]
                    and nb_exch[a, b, 0] >= 0
                    and nb_exch[a, b, 1] >= 0
                ):
                    took[a] = True
                    first[a] = b
                    new_goal[a, 0] = nb_exch[a, b, 0]
                    new_goal[a, 1] = nb_exch[a, b, 1]
                    listed[a, b] = True
                    break
        red = False
        for b in range(n):
            rec = b != a and delivered[b, a] and act
            same = rec and valid_a and nxt[a, b, 0] == ga0 and nxt[a, b, 1] == ga1
            lower = same and b < a and not took[a]
            s = since_in[a, b]
            if rec and not lower:  # seen and not (still) coinciding: stop
                s = np.nan
            if lower and np.isnan(s):  # start
                s = t_s
            if not act or took[a]:
                s = np.nan
            since[a, b] = s
            if lower and t_s - s >= t_c_eps:
                red = True
        redecide[a] = red
        if red:
            for b in range(n):
                since[a, b] = np.nan


@numba.njit(cache=True, nogil=True, error_model="numpy")
def capture_rules(
    est: FloatArray,
    vel: FloatArray,
    q: FloatArray,
    nb_v: FloatArray,
    ok: BoolArray,
    goal: IntArray,
    nxt: IntArray,
    active: BoolArray,
    ox: float,
    oy: float,
    cell: float,
    far_m: float,
    v_n: float,
    r_r: float,
    r_s: float,
    r_s2: float,
    horizon: float,
    captured: BoolArray,
    partner: IntArray,
    new_goal: IntArray,
    listed: BoolArray,
    exch_cell: IntArray,
) -> int:
    """The forecast conflicts of ``avoidance.avoidance_force`` and the capture rule of
    ``avoidance.capture_goals`` (spec §8.1, §8.3) in one pass; returns the number captured.

    est, vel (N, 2) own estimates and velocities; q, nb_v (N, N, 2) the neighbours'
    extrapolated positions and velocities, ok (N, N) usable; goal (N, 2), nxt (N, N, 2)
    own and neighbours' next_cell; active (N,) agents allowed to capture; the search grid
    origin and cell, m; far_m = capture factor · R_f; V_n; R_r, R_s, R_s**2, t_h. Writes
    captured (N,), partner (N,) (-1), new_goal (N, 2), and for captured agents
    listed[a, partner] = True and exch_cell[a] = goal[a] (in place).
    """
    n = est.shape[0]
    count = 0
    for a in range(n):
        ga0 = goal[a, 0]
        ga1 = goal[a, 1]
        captured[a] = False
        partner[a] = -1
        new_goal[a, 0] = ga0
        new_goal[a, 1] = ga1
        px = est[a, 0]
        py = est[a, 1]
        cax = ox + (float(ga0) + 0.5) * cell
        cay = oy + (float(ga1) + 0.5) * cell
        ex = px - cax
        ey = py - cay
        d_aa = np.sqrt(ex * ex + ey * ey)
        if not (active[a] and ga0 >= 0 and ga1 >= 0 and d_aa > far_m):  # rule 1
            continue
        ia = np.int64(np.floor((px - ox) / cell))
        ja = np.int64(np.floor((py - oy) / cell))
        best = -1
        best_s = -np.inf
        for b in range(n):
            if b == a or not ok[a, b] or listed[a, b]:
                continue
            gb0 = nxt[a, b, 0]
            gb1 = nxt[a, b, 1]
            if gb0 < 0 or gb1 < 0 or (gb0 == ga0 and gb1 == ga1):
                continue
            if max(abs(gb0 - ia), abs(gb1 - ja)) > 1:  # g_B adjacent to A's cell
                continue
            qx = q[a, b, 0]
            qy = q[a, b, 1]
            rx = qx - px
            ry = qy - py
            dist, conf = _closest_conflict(
                rx, ry, vel[a, 0] - nb_v[a, b, 0], vel[a, 1] - nb_v[a, b, 1], r_s, r_s2,
                horizon,
            )  # fmt: skip
            if not (dist <= r_r and conf):  # not a conflict this epoch
                continue
            cbx = ox + (float(gb0) + 0.5) * cell
            cby = oy + (float(gb1) + 0.5) * cell
            x1 = px - cbx
            y1 = py - cby
            d_ab = np.sqrt(x1 * x1 + y1 * y1)
            x2 = qx - cax
            y2 = qy - cay
            d_ba = np.sqrt(x2 * x2 + y2 * y2)
            x3 = qx - cbx
            y3 = qy - cby
            d_bb = np.sqrt(x3 * x3 + y3 * y3)
            saving = (d_aa + d_bb) - (d_ab + d_ba)
            if not saving > 0:  # rule 2
                continue
            # rule 3: both at V_n towards the swapped goals
            uax = cbx - px
            uay = cby - py
            ubx = cax - qx
            uby = cay - qy
            na = _np_max(np.sqrt(uax * uax + uay * uay), 1e-12)
            nb = _np_max(np.sqrt(ubx * ubx + uby * uby), 1e-12)
            wx = v_n * uax / na - v_n * ubx / nb
            wy = v_n * uay / na - v_n * uby / nb
            _, still = _closest_conflict(rx, ry, wx, wy, r_s, r_s2, horizon)
            if still:
                continue
            if saving > best_s:  # rule 4: the largest saving, the first on ties
                best_s = saving
                best = b
        if best >= 0:
            count += 1
            captured[a] = True
            partner[a] = best
            new_goal[a, 0] = nxt[a, best, 0]
            new_goal[a, 1] = nxt[a, best, 1]
            listed[a, best] = True
            exch_cell[a, 0] = ga0
            exch_cell[a, 1] = ga1
    return count


@numba.njit(cache=True, nogil=True, error_model="numpy")
def footprint_union(
    pts: FloatArray,
    who: BoolArray,
    x0: float,
    y0: float,
    dl: float,
    nx: int,
    ny: int,
    r_cells: int,
    r2: float,
) -> IntArray:
    """Sorted unique flat indices (ix * ny + iy) of the fine cells whose centres lie within
    sqrt(r2) of the points ``pts`` (N, 2) of the drones in ``who`` (N,) bool.

    Per point the stencil is the (2 r_cells + 1)^2 cells around floor((p - origin) / dl);
    a cell is kept when (x0 + (i + 0.5) dl - px)^2 + (y0 + (j + 0.5) dl - py)^2 <= r2 (the
    float operations of ``swarm._footprints``) and it lies inside the (nx, ny) grid.

    Per stencil row the kept cells are one interval of j (the centre offset in y is
    non-decreasing in j, so the rounded distance test falls then rises): each row's
    interval is found from both ends of the stencil, the intervals of all points are
    sorted by (row, start) and merged row by row, which gives the cells in flat order
    with no sort of the cells.
    """
    n = pts.shape[0]
    w = 2 * r_cells + 1
    iv_row = np.empty(n * w, dtype=np.int64)
    iv_lo = np.empty(n * w, dtype=np.int64)
    iv_hi = np.empty(n * w, dtype=np.int64)
    k = 0
    for a in range(n):
        if not who[a]:
            continue
        px = pts[a, 0]
        py = pts[a, 1]
        bi = int(np.floor((px - x0) / dl))
        bj = int(np.floor((py - y0) / dl))
        j_lo = max(bj - r_cells, 0)
        j_hi = min(bj + r_cells, ny - 1)
        for di in range(-r_cells, r_cells + 1):
            ci = bi + di
            if ci < 0 or ci >= nx:
                continue
            ddx = (x0 + (float(ci) + 0.5) * dl) - px
            dx2 = ddx * ddx
            lo = j_lo
            while lo <= j_hi:
                ddy = (y0 + (float(lo) + 0.5) * dl) - py
                if dx2 + ddy * ddy <= r2:
                    break
                lo += 1
            if lo > j_hi:
                continue
            hi = j_hi
            while hi > lo:
                ddy = (y0 + (float(hi) + 0.5) * dl) - py
                if dx2 + ddy * ddy <= r2:
                    break
                hi -= 1
            # insertion by (row, lo): the list is short (at most N (2 r_cells + 1))
            m = k
            while m > 0 and (iv_row[m - 1] > ci or (iv_row[m - 1] == ci and iv_lo[m - 1] > lo)):
                iv_row[m] = iv_row[m - 1]
                iv_lo[m] = iv_lo[m - 1]
                iv_hi[m] = iv_hi[m - 1]
                m -= 1
            iv_row[m] = ci
            iv_lo[m] = lo
            iv_hi[m] = hi
            k += 1
    # merge overlapping / adjacent intervals of the same row, in place
    m = 0
    total = 0
    for i in range(k):
        if m > 0 and iv_row[i] == iv_row[m - 1] and iv_lo[i] <= iv_hi[m - 1] + 1:
            if iv_hi[i] > iv_hi[m - 1]:
                total += iv_hi[i] - iv_hi[m - 1]
                iv_hi[m - 1] = iv_hi[i]
            continue
        iv_row[m] = iv_row[i]
        iv_lo[m] = iv_lo[i]
        iv_hi[m] = iv_hi[i]
        total += iv_hi[i] - iv_lo[i] + 1
        m += 1
    out = np.empty(total, dtype=np.int64)
    c = 0
    for i in range(m):
        base = iv_row[i] * ny
        for j in range(iv_lo[i], iv_hi[i] + 1):
            out[c] = base + j
            c += 1
    return out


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
