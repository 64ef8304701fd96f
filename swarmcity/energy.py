"""Energy of one drone (spec algorithm.md §9): drain, return trigger, and the battery tick.

The formulas, each once, as small numba functions that every caller uses (the battery tick
below, the fused PM tick of :mod:`swarmcity.ticks`, the vectorised helpers of
:mod:`swarmcity.battery`):

- :func:`energy_use_model_a`: model_a (excerpt Eqs. 12.16-12.18), one tick costs
  (α_Ed·max(|v|, V_n)·dt + α_Δψ·|Δψ|/π)/E_max, E_max = α_Ed·V_n·T_end (hovering costs cruise
  power); the time model costs dt/T_end (:func:`energy_use_time`).
- :func:`drained`: e − use clipped at 0, depleted when e − use ≤ 0.
- :func:`base_distance_m`, :func:`nearest_base_m`: d_b, the distance to the nearest base (NaN
  propagates, as ``min`` does).
- :func:`base_choice`: the base of a return, nearest or least ETA.
- :func:`return_due`: the trigger e·T_end ≤ t_res + (1 + m)·d_b/V_n.

``battery_tick`` runs drain -> depletion -> return trigger -> base choice -> arrival on the
approach circle -> landing check -> exchange -> take-off for all agents in three loops (the
landing check needs the modes of every agent after the arrivals; the other stages are per agent):

- landing: the candidate's pad is free (no LANDED / TAKEOFF agent targets it) and the candidate
  is first of its base's QUEUED agents in the order (queue time, index) (NaN last).
- take-off: when the exchange is over, a LANDED agent waits on the pad while another airborne
  agent (not one of its base's QUEUED ones) is within the ring of the pad (:func:`_pad_clear`).

Shapes: N agents, B bases; arrays C-contiguous; float64 unless stated; mode int8, target int64.
The caller (``battery.battery_step``) allocates the outputs.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from swarmcity.modes import LANDED as _LANDED
from swarmcity.modes import LOST as _LOST
from swarmcity.modes import QUEUED as _QUEUED
from swarmcity.modes import RETURN as _RETURN
from swarmcity.modes import SURVEY as _SURVEY
from swarmcity.modes import TAKEOFF as _TAKEOFF

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = [
    "BATTERY_RECORD",
    "base_choice",
    "base_distance_m",
    "battery_tick",
    "drained",
    "energy_use_model_a",
    "energy_use_time",
    "nearest_base_m",
    "return_due",
]


#: The scalars of one battery tick (``battery.battery_step`` builds it; spec §9).
BATTERY_RECORD = np.dtype(
    [
        ("use_time", np.float64),  # dt/T_end (time model)
        ("dt_s", np.float64),
        ("v_n_m_s", np.float64),  # V_n
        ("alpha_ed_per_m", np.float64),  # α_Ed (model_a)
        ("alpha_dpsi", np.float64),  # α_Δψ (model_a)
        ("e_max", np.float64),  # E_max = α_Ed·V_n·T_end (model_a)
        ("endurance_s", np.float64),  # T_end
        ("reserve_s", np.float64),  # t_res
        ("one_plus_margin", np.float64),  # 1 + m
        ("exchange_s", np.float64),  # battery exchange time
        ("join_m", np.float64),  # RETURN -> QUEUED radius: the approach circle, 1.5 x the ring
        ("ring_m", np.float64),  # hover ring radius: a take-off waits while another is inside
        ("land_radius_m", np.float64),
        ("takeoff_s", np.float64),
        ("t_s", np.float64),  # time at the end of the tick
        ("model_a", np.bool_),  # energy model model_a (else time)
        ("least_eta", np.bool_),  # base choice least_eta, with a load
        ("load_per_agent", np.bool_),  # the load has a row per agent
    ],
    align=True,
)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _np_maximum(a: float, b: float) -> float:
    """``np.maximum`` of two floats: NaN if either is, else ``a`` if ``a > b`` else ``b``."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a > b else b


@numba.njit(cache=True, nogil=True, error_model="numpy")
def energy_use_time(dt_s: float, endurance_s: float) -> float:
    """Charge used by one airborne tick in the time model: dt/T_end (spec §9)."""
    return dt_s / endurance_s


@numba.njit(cache=True, nogil=True, error_model="numpy")
def energy_use_model_a(
    speed_m_s: float,
    dpsi_rad: float,
    dt_s: float,
    v_n: float,
    alpha_ed_per_m: float,
    alpha_dpsi: float,
    e_max: float,
) -> float:
    """Charge used by one airborne tick in model_a (excerpt Eqs. 12.16-12.18, spec §9):
    (α_Ed·d + α_Δψ·|Δψ|/π)/E_max with d = max(|v|, V_n)·dt (hovering costs cruise power)."""
    d = _np_maximum(speed_m_s, v_n) * dt_s
    turn = alpha_dpsi * abs(dpsi_rad) / math.pi
    return (alpha_ed_per_m * d + turn) / e_max


@numba.njit(cache=True, nogil=True, error_model="numpy")
def drained(charge: float, use: float) -> tuple[float, bool]:
    """Charge after an airborne tick that used ``use``, clipped at 0, and whether it is
    depleted (e ≤ 0: the agent is lost, spec §9)."""
    c = charge - use
    return _np_maximum(c, 0.0), c <= 0.0


@numba.njit(cache=True, nogil=True, error_model="numpy")
def base_distance_m(x: float, y: float, bases: FloatArray, j: int) -> float:
    """|p − b_j|, m, for p = (x, y) and bases (B, 2)."""
    dx = x - bases[j, 0]
    dy = y - bases[j, 1]
    return math.sqrt(dx * dx + dy * dy)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def nearest_base_m(x: float, y: float, bases: FloatArray) -> float:
    """d_b = min_j |p − b_j|, m (NaN if a distance is NaN; +inf without bases)."""
    nb = bases.shape[0]
    if nb == 0:
        return math.inf
    d_b = base_distance_m(x, y, bases, 0)
    for j in range(1, nb):
        if d_b != d_b:
            break
        dj = base_distance_m(x, y, bases, j)
        if dj < d_b or dj != dj:
            d_b = dj
    return d_b


@numba.njit(cache=True, nogil=True, error_model="numpy")
def return_due(
    charge: float,
    d_b_m: float,
    endurance_s: float,
    reserve_s: float,
    one_plus_margin: float,
    v_n: float,
) -> bool:
    """The return trigger of spec §9: e·T_end ≤ t_res + (1 + m)·d_b/V_n."""
    return charge * endurance_s <= reserve_s + one_plus_margin * d_b_m / v_n


@numba.njit(cache=True, nogil=True, error_model="numpy")
def base_choice(
    x: float,
    y: float,
    bases: FloatArray,
    least_eta: bool,
    load: FloatArray,
    v_n: float,
    exchange_s: float,
) -> int:
    """The base a drone at p = (x, y) returns to (spec §9): the nearest (argmin_j |p − b_j|), or
    with ``least_eta`` the least |p − b_j|/V_n + exchange_s·load_j (load (B,)); the first
    minimum, the first NaN (``np.argmin``)."""
    best = 0
    bv = 0.0
    for j in range(bases.shape[0]):
        v = base_distance_m(x, y, bases, j)
        if least_eta:
            v = v / v_n + exchange_s * load[j]
        if j == 0 or v < bv or (v != v and bv == bv):
            best = j
            bv = v
        if bv != bv:
            break
    return best


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _dist(pos: FloatArray, i: int, bases: FloatArray, j: int) -> float:
    """|p_i − b_j|, m (:func:`base_distance_m`)."""
    return base_distance_m(pos[i, 0], pos[i, 1], bases, j)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _queued_before(qj: float, j: int, qi: float, i: int) -> bool:
    """Whether agent j precedes agent i in the (queue time, index) order of np.lexsort."""
    ni = qi != qi
    nj = qj != qj
    if ni or nj:
        if ni and nj:
            return j < i
        return ni  # NaN sorts last
    if qj < qi:
        return True
    return qj == qi and j < i


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pad_clear(
    i: int, mode: NDArray[np.int8], target: IntArray, pos: FloatArray, bases: FloatArray,
    ring_m: float,
) -> bool:  # fmt: skip
    """Whether LANDED agent i may take off (design choice, spec §9): no other airborne agent
    (not LANDED / LOST) except the QUEUED agents of its base is within the hover ring of its
    pad (a drone passing over the pad); otherwise it waits on the pad, charged."""
    j = target[i]
    for a in range(mode.shape[0]):
        m = mode[a]
        if a == i or m == _LANDED or m == _LOST or (m == _QUEUED and target[a] == j):
            continue
        if _dist(pos, a, bases, j) < ring_m:
            return False
    return True


@numba.njit(cache=True, nogil=True, error_model="numpy")
def battery_tick(
    mode_in: NDArray[np.int8],
    charge_in: FloatArray,
    target_in: IntArray,
    queue_in: FloatArray,
    timer_in: FloatArray,
    pos: FloatArray,
    speed: FloatArray,
    dpsi: FloatArray,
    bases: FloatArray,
    load: FloatArray,
    consts: FloatArray,
    mode: NDArray[np.int8],
    fout: FloatArray,
    iout: IntArray,
    bout: BoolArray,
) -> None:
    """One battery tick of N agents into the preallocated outputs.

    Args:
        mode_in, charge_in, target_in, queue_in, timer_in: (N,) state at the tick's start.
        pos: (N, 2) position estimates at the end of the tick, m.
        speed, dpsi: (N,) |v|, m/s, and |Δψ|, rad (read for model_a only).
        bases: (B, 2) pads, m.
        load: (R, B) float64 ``least_eta`` load, R = N (row per agent) or 1 (shared).
        consts: a ``BATTERY_RECORD``.
        mode: (N,) int8 new modes (output).
        fout: (3, N) float64 output rows charge, queue_t_s, timer_s.
        iout: (2, N) int64 output rows target_base, resumed_base.
        bout: (5, N) bool output rows started_return, queued, landed, resumed, lost.
    """
    n = mode_in.shape[0]
    k = consts[0]
    use_time = k.use_time
    dt_s = k.dt_s
    v_n = k.v_n_m_s
    alpha_ed = k.alpha_ed_per_m
    alpha_dpsi = k.alpha_dpsi
    e_max = k.e_max
    endurance = k.endurance_s
    reserve = k.reserve_s
    one_m = k.one_plus_margin
    exchange_s = k.exchange_s
    join = k.join_m
    land_r = k.land_radius_m
    takeoff_s = k.takeoff_s
    t_s = k.t_s
    model_a = k.model_a
    least_eta = k.least_eta
    per_row = k.load_per_agent
    dist = np.empty(n)
    any_land = False
    # drain, depletion, trigger + base choice, ring arrival; landing candidates
    for i in range(n):
        m = mode_in[i]
        c = charge_in[i]
        tb = target_in[i]
        qt = queue_in[i]
        air = m <= _TAKEOFF and m != _LANDED
        lost = False
        if air:
            if model_a:
                use = energy_use_model_a(speed[i], dpsi[i], dt_s, v_n, alpha_ed, alpha_dpsi, e_max)
            else:
                use = use_time
            c, lost = drained(c, use)
        if lost:
            m = _LOST
        start = False
        if m == _SURVEY:
            d_b = nearest_base_m(pos[i, 0], pos[i, 1], bases)
            if return_due(c, d_b, endurance, reserve, one_m, v_n):
                start = True
                r = i if per_row else 0
                tb = base_choice(pos[i, 0], pos[i, 1], bases, least_eta, load[r], v_n, exchange_s)
                m = _RETURN
        di = math.inf
        if tb >= 0:
            di = _dist(pos, i, bases, tb)
        dist[i] = di
        arrive = m == _RETURN and not (lost or start) and di <= join
        if arrive:
            m = _QUEUED
            qt = t_s
        cand = m == _QUEUED and not (lost or start or arrive) and di <= land_r
        any_land = any_land or cand
        mode[i] = m
        fout[0, i] = c
        fout[1, i] = qt
        fout[2, i] = timer_in[i]
        iout[0, i] = tb
        bout[0, i] = start
        bout[1, i] = arrive
        bout[2, i] = cand
        bout[4, i] = lost
    # landing: only the head of a free pad's queue (to_pad of queue_targets)
    if any_land:
        for i in range(n):
            if not bout[2, i]:
                continue
            tb = iout[0, i]
            qi = fout[1, i]
            ok = True
            for j in range(n):
                if iout[0, j] != tb:
                    continue
                mj = mode[j]
                if mj == _LANDED or mj == _TAKEOFF:
                    ok = False  # busy pad
                    break
                if j != i and mj == _QUEUED and _queued_before(fout[1, j], j, qi, i):
                    ok = False  # not the head of the queue
                    break
            bout[2, i] = ok
    # landing, exchange, take-off
    for i in range(n):
        m = mode[i]
        done = bout[0, i] or bout[1, i] or bout[4, i]
        if bout[2, i]:
            m = _LANDED
            fout[2, i] = exchange_s
            fout[1, i] = math.inf
            done = True
        exchanged = False
        if m == _LANDED and not done:
            fout[2, i] = fout[2, i] - dt_s
            exchanged = fout[2, i] <= 1e-9 and _pad_clear(i, mode, iout[0], pos, bases, k.ring_m)
            if exchanged:
                fout[0, i] = 1.0
        resumed = exchanged
        if takeoff_s > 0.0:
            if exchanged:
                m = _TAKEOFF
                fout[2, i] = takeoff_s
            resumed = False
            if m == _TAKEOFF and not done and not exchanged:
                fout[2, i] = fout[2, i] - dt_s
                resumed = fout[2, i] <= 1e-9
        iout[1, i] = -1
        if resumed:
            m = _SURVEY
            fout[2, i] = 0.0
            iout[1, i] = iout[0, i]
            iout[0, i] = -1
            fout[1, i] = math.inf
        mode[i] = m
        bout[3, i] = resumed
