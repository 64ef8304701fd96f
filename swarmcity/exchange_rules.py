"""Goal-cell exchange kernels (numba): capture and coincident goals (spec algorithm.md §8.3;
excerpt §12.4.3), run after the epoch's messages.

- ``exchange_idle``: True when no rule can change anything this epoch (no delivered coincident
  goal, no running T_c timer, no SURVEY agent with a usable neighbour within R_r).
- ``coincident_rules``: rules 1-2 of the coincident goals (take the partner's exchanged cell,
  or the T_c timer and a new decision).
- ``capture_rules``: the forecast conflicts and the capture rule (rules 1-4).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from swarmcity.forces import closest_conflict, neighbour_position, neighbour_usable, np_max
from swarmcity.grid import centre_1d

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = ["capture_rules", "coincident_rules", "exchange_idle"]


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
    consts: NDArray[np.void],
) -> bool:
    """Whether the goal exchange of this epoch provably changes nothing (spec §8.3): no
    delivered coincident goal to a SURVEY agent (delivered[b, a], nb_next[a, b] == goal[a],
    b != a), no running T_c timer (coincide_since all NaN), and no SURVEY agent with a
    usable neighbour (``Knowledge.neighbours``) within R_r of its estimate; ``consts`` a
    ``forces.PAIR_RECORD`` (T_stale, extrapolation cap, R_r)."""
    k = consts[0]
    t_stale, extrap, r_r = k.t_stale_s, k.extrapolate_max_s, k.r_r_m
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
            if not neighbour_usable(nb_t, nb_mode, a, b, t_s, t_stale):
                continue
            qx, qy = neighbour_position(nb_xy, nb_v, nb_t, a, b, t_s, extrap)
            dx = qx - est[a, 0]
            dy = qy - est[a, 1]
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
    """The coincident-goal rules (spec §8.3) with delivered ``[sender, receiver]``, into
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
    consts: NDArray[np.void],
    captured: BoolArray,
    partner: IntArray,
    new_goal: IntArray,
    listed: BoolArray,
    exch_cell: IntArray,
) -> int:
    """The forecast conflicts (``forces.closest_conflict``) and the capture rule (spec §8.1,
    §8.3) in one pass; returns the number captured.

    est, vel (N, 2) own estimates and velocities; q, nb_v (N, N, 2) the neighbours'
    extrapolated positions and velocities, ok (N, N) usable; goal (N, 2), nxt (N, N, 2)
    own and neighbours' next_cell; active (N,) agents allowed to capture; ``consts`` a
    ``forces.PAIR_RECORD`` (search grid, capture factor · R_f, V_n, R_r, R_s, R_s**2, t_h). Writes
    captured (N,), partner (N,) (-1), new_goal (N, 2), and for captured agents
    listed[a, partner] = True and exch_cell[a] = goal[a] (in place).
    """
    k = consts[0]
    ox, oy, cell = k.origin_x_m, k.origin_y_m, k.cell_m
    far_m, v_n, r_r = k.capture_far_m, k.v_n_m_s, k.r_r_m
    r_s, r_s2, horizon = k.r_s_m, k.r_s2_m2, k.horizon_s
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
        cax = centre_1d(ga0, ox, cell)
        cay = centre_1d(ga1, oy, cell)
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
            dist, conf = closest_conflict(
                rx, ry, vel[a, 0] - nb_v[a, b, 0], vel[a, 1] - nb_v[a, b, 1], r_s, r_s2,
                horizon,
            )  # fmt: skip
            if not (dist <= r_r and conf):  # not a conflict this epoch
                continue
            cbx = centre_1d(gb0, ox, cell)
            cby = centre_1d(gb1, oy, cell)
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
            na = np_max(np.sqrt(uax * uax + uay * uay), 1e-12)
            nb = np_max(np.sqrt(ubx * ubx + uby * uby), 1e-12)
            wx = v_n * uax / na - v_n * ubx / nb
            wy = v_n * uay / na - v_n * uby / nb
            _, still = closest_conflict(rx, ry, wx, wy, r_s, r_s2, horizon)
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
