"""Collision avoidance kernels (numba): the forecast and the virtual force (spec algorithm.md
§8.1-§8.2; excerpt Eqs. 12.30-12.39) and the gate of the agents that can be in range.

- ``closest_approach`` / ``closest_conflict``: the forecast of one pair (Eqs. 12.31-12.35);
  ``pair_force``: the virtual force of one pair (Eqs. 12.36-12.38); both with numpy's
  element-wise semantics (``np.maximum`` / ``np.minimum`` NaN rules, ``x**2`` as ``x*x``).
- ``pair_forces``: per pair of a set of agents, the conflict and the force; the caller sums
  the pairs (Eq. 12.39).
- ``rows_forces``: the neighbour tables of the rows, then ``pair_forces``.
- ``sensed``: the onboard proximity sense of one pair (off by default).
- ``avoid_gate``: the agents that can be within R_r of a usable neighbour (or within the
  proximity range of any airborne drone) before the next epoch.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from swarmcity.modes import LANDED as _LANDED
from swarmcity.modes import LOST as _LOST

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = [
    "PAIR_RECORD",
    "avoid_gate",
    "closest_approach",
    "closest_conflict",
    "neighbour_position",
    "neighbour_usable",
    "np_max",
    "np_min",
    "pair_force",
    "pair_forces",
    "rows_forces",
    "sensed",
]

#: The scalars of the forecast, the force and the capture rule, fixed for a run
#: (``avoidance.pair_record`` builds it; spec §6.2, §8.1-§8.3).
PAIR_RECORD = np.dtype(
    [
        ("t_stale_s", np.float64),  # T_stale of the neighbour table
        ("extrapolate_max_s", np.float64),  # cap of the extrapolation, 2 s
        ("enabled", np.bool_),  # avoidance on
        ("r_r_m", np.float64),  # resolution radius R_r
        ("r_s_m", np.float64),  # safety radius R_s
        ("r_s2_m2", np.float64),  # R_s**2 (the Python power)
        ("horizon_s", np.float64),  # t_h = l_s / V_n unless set
        ("force_scale_m_s", np.float64),  # V_n α_c
        ("rho0_m", np.float64),  # ρ0 = ρ̃0 R_s
        ("mu_c", np.float64),  # exponent μ_c
        ("v_n_m_s", np.float64),  # V_n (capture rule 3)
        ("capture_far_m", np.float64),  # capture factor · R_f (capture rule 1)
        ("origin_x_m", np.float64),  # search grid origin and cell l_s
        ("origin_y_m", np.float64),
        ("cell_m", np.float64),
        ("proximity_m", np.float64),  # range of the onboard proximity sense (0: off)
    ],
    align=True,
)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def np_max(a: float, b: float) -> float:
    """``np.maximum(a, b)`` for scalars (NaN in ``a`` wins, then ``b``)."""
    return a if (a >= b or a != a) else b


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def np_min(a: float, b: float) -> float:
    """``np.minimum(a, b)`` for scalars."""
    return a if (a <= b or a != a) else b


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def neighbour_position(
    nb_xy: FloatArray, nb_v: FloatArray, nb_t: FloatArray, a: int, b: int, t_s: float,
    extrap_s: float,
) -> tuple[float, float]:  # fmt: skip
    """Where agent a places neighbour b at t_s (spec §6.2): q = x_b + v_b·min(t − t_b, extrap),
    0 where not finite (never heard); tables (N, N[, 2]) ``[a, b]``."""
    m = np_min(t_s - nb_t[a, b], extrap_s)
    qx = nb_xy[a, b, 0] + nb_v[a, b, 0] * m
    qy = nb_xy[a, b, 1] + nb_v[a, b, 1] * m
    return (qx if np.isfinite(qx) else 0.0), (qy if np.isfinite(qy) else 0.0)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def neighbour_usable(
    nb_t: FloatArray, nb_mode: NDArray[np.int8], a: int, b: int, t_s: float, t_stale_s: float
) -> bool:
    """Whether a's entry of b is usable at t_s (spec §6.2): fresh (t − t_b ≤ T_stale), b
    airborne (not LANDED / LOST) and b ≠ a."""
    md = nb_mode[a, b]
    return t_s - nb_t[a, b] <= t_stale_s and md != _LANDED and md != _LOST and a != b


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
def closest_approach(
    rx: float, ry: float, vx: float, vy: float, r_s: float, r_s2: float
) -> tuple[float, float, float]:
    """(|r|, d_min, t_col) of one pair (excerpt Eqs. 12.31-12.35, spec §8.1): offset r = q_b − p̂_a,
    relative velocity V = v_a − v_b, R_s and R_s**2 (the Python power). s = r·V/|V| (Eq. 12.32);
    closing when s > 0: d_min = sqrt(max(|r|² − s², 0)) (Eq. 12.33), else inf;
    t_col = (s − sqrt(max(R_s² − min(d_min, R_s)², 0)))/|V| when closing with d_min < R_s
    (Eqs. 12.34-12.35 divided by |V|), 0 when |r| < R_s, else inf."""
    dist = np.sqrt(rx * rx + ry * ry)
    speed = np.sqrt(vx * vx + vy * vy)
    moving = speed > 0
    s = (rx * vx + ry * vy) / speed if moving else 0.0
    closing = moving and s > 0
    d_min = np.sqrt(np_max(dist * dist - s * s, 0.0)) if closing else np.inf
    m = np_min(d_min, r_s)
    pd_pc = np.sqrt(np_max(r_s2 - m * m, 0.0))
    t_col = (s - pd_pc) / speed if (closing and d_min < r_s) else np.inf
    if dist < r_s:
        t_col = 0.0
    return dist, d_min, t_col


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def closest_conflict(
    rx: float, ry: float, vx: float, vy: float, r_s: float, r_s2: float, horizon: float
) -> tuple[float, bool]:
    """(|r|, |r| < R_s or t_col <= t_h) of :func:`closest_approach` for one pair."""
    dist, _, t_col = closest_approach(rx, ry, vx, vy, r_s, r_s2)
    return dist, (dist < r_s or t_col <= horizon)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def pair_force(
    rx: float, ry: float, vx: float, vy: float, dist: float, v_alpha: float, rho0: float,
    mu: float,
) -> tuple[float, float]:  # fmt: skip
    """Virtual force on agent a from one conflicting pair, m/s (excerpt Eqs. 12.36-12.38, spec
    §8.2): V_n·α_c·max(0, 1 − |r|/ρ0)^μ_c·(−n + sign(V·p)·p), n = r/|r|, p = (−r_y, r_x)/|r|,
    sign(0) = +1; r, V and |r| > 0 as in :func:`closest_approach`, v_alpha = V_n·α_c."""
    mag = v_alpha * _np_pow(np_max(0.0, 1.0 - dist / rho0), mu)
    nx = rx / dist
    ny = ry / dist
    px = -ry / dist
    py = rx / dist
    sgn = 1.0 if (vx * px + vy * py) >= 0 else -1.0
    return mag * (-nx + sgn * px), mag * (-ny + sgn * py)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def pair_forces(
    p: FloatArray,
    v: FloatArray,
    q: FloatArray,
    vb: FloatArray,
    known: BoolArray,
    active: BoolArray,
    consts: NDArray[np.void],
    f_out: FloatArray,
    conflict: BoolArray,
) -> None:
    """Per-pair forces F (R, R, 2) into ``f_out`` and the conflict mask (R, R) (spec §8.1-§8.2):
    a pair (a, b) is in conflict when known, a active, avoidance enabled, |r| ≤ R_r and
    :func:`closest_conflict`; its force is :func:`pair_force` (0 otherwise); the caller sums
    the pairs (Eq. 12.39).

    p, v: (R, 2) own estimates and velocities; q, vb: (R, R, 2) neighbour positions and
    velocities as known by each agent; known (R, R) usable pairs; active (R,) agents that
    avoid; ``consts`` a ``PAIR_RECORD``.
    """
    k = consts[0]
    n = p.shape[0]
    for a in range(n):
        for b in range(n):
            rx = q[a, b, 0] - p[a, 0]
            ry = q[a, b, 1] - p[a, 1]
            vx = v[a, 0] - vb[a, b, 0]
            vy = v[a, 1] - vb[a, b, 1]
            dist, hit = closest_conflict(rx, ry, vx, vy, k.r_s_m, k.r_s2_m2, k.horizon_s)
            mask = known[a, b] and active[a] and k.enabled and a != b
            c = mask and dist <= k.r_r_m and hit
            conflict[a, b] = c
            if not (c and dist > 0):
                f_out[a, b, 0] = 0.0
                f_out[a, b, 1] = 0.0
                continue
            f_out[a, b, 0], f_out[a, b, 1] = pair_force(
                rx, ry, vx, vy, dist, k.force_scale_m_s, k.rho0_m, k.mu_c
            )


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def sensed(pos: FloatArray, mode: NDArray[np.int8], a: int, b: int, proximity_m: float) -> bool:
    """Whether agent a senses agent b with its onboard proximity sense (design choice, spec
    §8): b ≠ a airborne (not LANDED / LOST) within ``proximity_m`` of a's TRUE position
    (a relative measurement: no radio, no position error); never when proximity_m ≤ 0."""
    if proximity_m <= 0.0 or a == b or mode[b] == _LANDED or mode[b] == _LOST:
        return False
    dx = pos[b, 0] - pos[a, 0]
    dy = pos[b, 1] - pos[a, 1]
    return np.sqrt(dx * dx + dy * dy) <= proximity_m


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
    consts: NDArray[np.void],
    f_out: FloatArray,
    conflict: BoolArray,
    pos: FloatArray,
    mode: NDArray[np.int8],
) -> int:
    """:func:`pair_forces` among the agents ``rows`` (R,), reading the neighbour tables
    (N, N[, 2]) as ``Knowledge.neighbours`` does (q = x + v min(t - t_k, extrap), non-finite
    -> 0; usable: fresh, airborne, not self); est, vel (N, 2), active (N,); ``consts`` a
    ``PAIR_RECORD``.

    With the proximity sense on (``proximity_m`` > 0), a neighbour b that a senses
    (:func:`sensed`, from the true positions ``pos`` (N, 2) and the modes ``mode`` (N,)) is
    taken from the sense instead of the table: q = p̂_a + (p_b − p_a), its velocity v_b, usable.

    Returns the number of True entries of ``conflict`` (R, R)."""
    k = consts[0]
    t_stale = k.t_stale_s
    extrap = k.extrapolate_max_s
    prox = k.proximity_m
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
            if sensed(pos, mode, a, b, prox):
                q[ia, ib, 0] = est[a, 0] + (pos[b, 0] - pos[a, 0])
                q[ia, ib, 1] = est[a, 1] + (pos[b, 1] - pos[a, 1])
                vb[ia, ib, 0] = vel[b, 0]
                vb[ia, ib, 1] = vel[b, 1]
                known[ia, ib] = True
                continue
            q[ia, ib, 0], q[ia, ib, 1] = neighbour_position(nb_xy, nb_v, nb_t, a, b, t_s, extrap)
            vb[ia, ib, 0] = nb_v[a, b, 0]
            vb[ia, ib, 1] = nb_v[a, b, 1]
            known[ia, ib] = neighbour_usable(nb_t, nb_mode, a, b, t_s, t_stale)
    pair_forces(p, v, q, vb, known, act, consts, f_out, conflict)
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
    consts: NDArray[np.void],
    move: float,
    rows: BoolArray,
    pos: FloatArray,
    mode: NDArray[np.int8],
) -> None:
    """The agents of ``Swarm._avoid_gate`` into ``rows`` (N,): a or b of a usable pair
    (fresh, b not LANDED/LOST, b != a) with |x_b - p̂_a| <= R_r + ext |v_b| + move + 1
    (``consts`` a ``PAIR_RECORD``: T_stale, R_r, ext = the extrapolation cap); with the
    proximity sense on, also a and b of a pair that can come within ``proximity_m`` before the
    next epoch: b airborne and |p_b − p_a| <= proximity_m + 2 move + 1 (true positions pos
    (N, 2), modes (N,))."""
    k = consts[0]
    t_stale, r_r, ext, prox = k.t_stale_s, k.r_r_m, k.extrapolate_max_s, k.proximity_m
    n = est.shape[0]
    for a in range(n):
        rows[a] = False
    for a in range(n):
        for b in range(n):
            if prox > 0.0 and sensed(pos, mode, a, b, prox + 2.0 * move + 1.0):
                rows[a] = True
                rows[b] = True
                continue
            if not neighbour_usable(nb_t, nb_mode, a, b, t_s, t_stale):
                continue
            dx = nb_xy[a, b, 0] - est[a, 0]
            dy = nb_xy[a, b, 1] - est[a, 1]
            vx = nb_v[a, b, 0]
            vy = nb_v[a, b, 1]
            reach = r_r + ext * np.sqrt(vx * vx + vy * vy) + move + 1.0
            if np.sqrt(dx * dx + dy * dy) <= reach:
                rows[a] = True
                rows[b] = True
