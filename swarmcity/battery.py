"""Batteries, return to base, queues at the pads and battery exchange (spec algorithm.md §9).

Agents that run low return to the nearest base, get a charged battery after 60 s and resume the
mission (excerpt §10.1.1, §10.1.2); every rule below is a design choice of spec §9 unless it
cites an excerpt equation. Modes are :class:`swarmcity.modes.Mode` codes in (N,) int8 arrays.

Public API (N drones, B bases; arrays float64 unless stated):

``BatteryParams``: frozen config (time / model_a endurance, reserve, margin, exchange, ring...).
``BatteryState``: frozen record of arrays ``charge`` (N,) in [0, 1], ``target_base`` (N,) int64
    (-1 none), ``queue_t_s`` (N,) time the agent joined its base's queue (inf none),
    ``timer_s`` (N,) remaining LANDED / TAKEOFF time.
``initial_battery(n: int, params) -> BatteryState``: e_i(0) = 1 − spread·i/N (spread 0.5).
``initial_bases(n: int, n_bases: int) -> (N,) int``: agent i starts at base i mod B.
``initial_positions(n, bases_m, params) -> (N, 2)``: airborne on that base's queue ring, slot
    i div B (slots 60° apart), so no two drones start at the same point.
``drain(charge, airborne, speed_m_s, dpsi_rad, dt_s, v_nominal_m_s, params) -> charge``: one
    tick of energy use: time model de = −dt/T_end; model_a (excerpt Eqs. 12.16-12.18)
    de = −(α_Ed·max(|v|, V_n)·dt + α_Δψ·|Δψ|/π)/E_max with E_max = α_Ed·V_n·T_end.
``needs_return(charge, positions_m, bases_m, v_nominal_m_s, params) -> (N,) bool``:
    e·T_end ≤ t_res + (1 + m)·d_b/V_n with d_b the distance to the nearest base.
``choose_base(positions_m, bases_m, v_nominal_m_s, params, base_load=None) -> (N,) int``:
    nearest base, or with ``least_eta`` d/V_n + exchange_s·load, load (B,) or (N, B) = agents
    known (from broadcasts) to be heading to / queued at / landed on each base.
``queue_targets(mode, state, positions_m, bases_m, params) -> (targets (N, 2), to_pad (N,) bool)``:
    where each RETURN / QUEUED agent must fly: the pad (base centre) for RETURN agents and the
    head of a free pad's queue once the landing zone (inside the ring) is clear, else its hover
    slot on the ring (slots 60° apart, heading convention (sin θ, cos θ), 6 per ring, further
    rings at k·ring radius), reached round the approach circle (the roundabout). NaN for others.
``approach_radius_m(params, ring) -> (..)``: the approach circle outside a ring, ring·(1.5 + i).
``battery_step(mode, state, positions_m, speed_m_s, dpsi_rad, t_s, dt_s, bases_m,
    v_nominal_m_s, params, base_load=None) -> BatteryUpdate``: one control tick of the whole mode
    logic of §9 at once: drain; depletion (e ≤ 0 airborne) -> LOST; SURVEY -> RETURN on the
    trigger (base chosen); RETURN -> QUEUED within the approach circle (1.5 × ring); queue
    head on a free pad within ``land_radius_m`` -> LANDED (exchange_s timer); LANDED timer
    over -> charge 1 and TAKEOFF (takeoff_s timer) or SURVEY at once if takeoff_s = 0;
    TAKEOFF timer over -> SURVEY.
``BatteryUpdate``: ``mode`` (N,) int8, ``state``, and event masks (N,) bool ``started_return``,
    ``queued``, ``landed``, ``resumed`` (entered SURVEY after an exchange: the swarm sets
    g = the base's search cell, no g⁻), ``lost``; ``resumed_base`` (N,) int, the base an agent
    resumed from this tick (-1 otherwise; ``state.target_base`` is then already -1).

Airborne modes (energy drawn): SURVEY, RETURN, QUEUED, TAKEOFF. LANDED agents must be held still
by the swarm (velocity 0 at the pad); LOST agents are removed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from swarmcity import energy as _en
from swarmcity.config import Config, param
from swarmcity.modes import LANDED as _LANDED
from swarmcity.modes import LOST as _LOST
from swarmcity.modes import QUEUED as _QUEUED
from swarmcity.modes import RETURN as _RETURN
from swarmcity.modes import TAKEOFF as _TAKEOFF
from swarmcity.records import make_record

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class BatteryParams(Config):
    """Battery and base rules (spec §9; all design choices unless an excerpt equation is named)."""

    model: Literal["time", "model_a"] = param(
        "time", choices=("time", "model_a"), doc="endurance model: time, or excerpt model A energy"
    )
    endurance_s: float = param(1200.0, lo=1.0, doc="T_end, flight time on a full battery, s")
    alpha_ed_per_m: float = param(0.1, lo=0.0, doc="α_Ed, model_a energy per metre (Eq. 12.16)")
    alpha_dpsi: float = param(0.3, lo=0.0, doc="α_Δψ, model_a energy per π of turn (Eq. 12.17)")
    reserve_s: float = param(60.0, lo=0.0, doc="t_res, reserve flight time at the trigger, s")
    margin: float = param(0.2, lo=0.0, doc="m, margin on the flight time to the base")
    exchange_s: float = param(60.0, lo=0.0, doc="battery exchange time while LANDED, s")
    queue_ring_m: float = param(15.0, lo=0.0, lo_open=True, doc="radius of the hover ring, m")
    slot_spacing_deg: float = param(60.0, lo=1.0, hi=360.0, doc="angle between ring slots")
    land_radius_m: float = param(1.0, lo=0.0, lo_open=True, doc="distance to the pad to land, m")
    base_choice: Literal["nearest", "least_eta"] = param(
        "nearest", choices=("nearest", "least_eta"), doc="base choice rule"
    )
    initial_spread: float = param(0.5, lo=0.0, hi=1.0, doc="e_i(0) = 1 − spread·i/N")
    takeoff_s: float = param(0.0, lo=0.0, doc="climb time after an exchange (sensing off), s")


@dataclass(frozen=True)
class BatteryState:
    """Per-drone battery and queue state, arrays of shape (N,)."""

    charge: FloatArray
    target_base: IntArray
    queue_t_s: FloatArray
    timer_s: FloatArray


@dataclass(frozen=True)
class BatteryUpdate:
    """Result of :func:`battery_step`: new modes and state, plus this tick's event masks."""

    mode: NDArray[np.int8]
    state: BatteryState
    started_return: BoolArray
    queued: BoolArray
    landed: BoolArray
    resumed: BoolArray
    resumed_base: IntArray
    lost: BoolArray


def initial_battery(n: int, params: BatteryParams) -> BatteryState:
    """Charged-state record with staggered charges e_i(0) = 1 − spread·i/N (spec §9 'start')."""
    i = np.arange(n, dtype=np.float64)
    return BatteryState(
        charge=1.0 - params.initial_spread * i / max(n, 1),
        target_base=np.full(n, -1, dtype=np.int64),
        queue_t_s=np.full(n, np.inf),
        timer_s=np.zeros(n),
    )


def initial_bases(n: int, n_bases: int) -> IntArray:
    """(N,) index of the base above which agent i starts: i mod B (spec §9 'start')."""
    return np.arange(n, dtype=np.int64) % n_bases


def initial_positions(n: int, bases_m: FloatArray, params: BatteryParams) -> FloatArray:
    """(N, 2) start positions, m: airborne on the queue rings of the bases (spec §9 'start').

    Agent i starts at base b = i mod B, in slot k = i div B of that base's ring: angle
    (k mod s)·spacing, radius ring·(1 + k div s), s = 360°/spacing slots per ring, heading
    convention (sin θ, cos θ) as :func:`queue_targets`. With the defaults (15 m ring, 60°) two
    drones of one base start 15 m apart, so no two drones start closer than R_s (design
    choice: agent i mod B alone would put drones i and i + B at the same point).
    """
    b = np.asarray(bases_m, dtype=np.float64).reshape(-1, 2)
    i = np.arange(n, dtype=np.int64)
    base = initial_bases(n, len(b))
    k = i // len(b)
    per_ring = max(1, round(360.0 / params.slot_spacing_deg))
    theta = np.deg2rad(params.slot_spacing_deg) * (k % per_ring)
    radius = params.queue_ring_m * (1 + k // per_ring)
    return b[base] + radius[:, None] * np.stack([np.sin(theta), np.cos(theta)], axis=1)


def drain(
    charge: FloatArray,
    airborne: BoolArray,
    speed_m_s: FloatArray,
    dpsi_rad: FloatArray,
    dt_s: float,
    v_nominal_m_s: float,
    params: BatteryParams,
) -> FloatArray:
    """Charge (N,) after one tick of dt_s; not clipped (e ≤ 0 means depleted).

    Args:
        charge: (N,) state of charge e in [0, 1].
        airborne: (N,) bool, only these draw energy.
        speed_m_s: (N,) |v| over the tick (model_a only).
        dpsi_rad: (N,) heading change |Δψ| made this tick, 0 if none (model_a only).

    The formulas are :func:`swarmcity.energy.energy_use_time` / ``energy_use_model_a``.
    """
    charge = np.asarray(charge, dtype=np.float64)
    air = np.asarray(airborne, dtype=bool)
    speed = np.broadcast_to(np.asarray(speed_m_s, dtype=np.float64), charge.shape)
    dpsi = np.broadcast_to(np.asarray(dpsi_rad, dtype=np.float64), charge.shape)
    out = charge.copy()
    e_max = params.alpha_ed_per_m * v_nominal_m_s * params.endurance_s
    for i in np.flatnonzero(air).tolist():
        if params.model == "time":
            out[i] = charge[i] - _en.energy_use_time(dt_s, params.endurance_s)
        else:
            use = _en.energy_use_model_a(
                speed[i], dpsi[i], dt_s, v_nominal_m_s, params.alpha_ed_per_m,
                params.alpha_dpsi, e_max,
            )  # fmt: skip
            out[i] = charge[i] - use
    return out


def needs_return(
    charge: FloatArray,
    positions_m: FloatArray,
    bases_m: FloatArray,
    v_nominal_m_s: float,
    params: BatteryParams,
) -> BoolArray:
    """(N,) bool return trigger: e·T_end ≤ t_res + (1 + m)·d_b/V_n, d_b to the nearest base
    (:func:`swarmcity.energy.return_due`, :func:`swarmcity.energy.nearest_base_m`)."""
    c = np.asarray(charge, dtype=np.float64)
    p = np.asarray(positions_m, dtype=np.float64).reshape(-1, 2)
    b = np.ascontiguousarray(bases_m, dtype=np.float64).reshape(-1, 2)
    out = np.zeros(len(c), dtype=bool)
    for i in range(len(c)):
        d_b = _en.nearest_base_m(p[i, 0], p[i, 1], b)
        out[i] = _en.return_due(
            c[i], d_b, params.endurance_s, params.reserve_s, 1.0 + params.margin, v_nominal_m_s
        )
    return out


def choose_base(
    positions_m: FloatArray,
    bases_m: FloatArray,
    v_nominal_m_s: float,
    params: BatteryParams,
    base_load: IntArray | None = None,
) -> IntArray:
    """(N,) chosen base index (:func:`swarmcity.energy.base_choice` per drone): nearest, or least
    ETA = d/V_n + exchange_s·load with ``base_load`` (B,) or (N, B) (ties: lowest)."""
    p = np.asarray(positions_m, dtype=np.float64).reshape(-1, 2)
    b = np.ascontiguousarray(bases_m, dtype=np.float64).reshape(-1, 2)
    least = params.base_choice != "nearest" and base_load is not None
    load = np.zeros((len(p), len(b)))
    if least:
        load = np.broadcast_to(np.asarray(base_load, dtype=np.float64), (len(p), len(b)))
    load = np.ascontiguousarray(load)
    return np.array(
        [
            _en.base_choice(p[i, 0], p[i, 1], b, least, load[i], v_nominal_m_s, params.exchange_s)
            for i in range(len(p))
        ],
        dtype=np.int64,
    )


def _pad_busy(mode: NDArray[np.int8], target: IntArray, n_bases: int) -> BoolArray:
    on_pad = (mode == _LANDED) | (mode == _TAKEOFF)
    busy = np.zeros(n_bases, dtype=bool)
    busy[target[on_pad & (target >= 0)]] = True
    return busy


def _queue_rank(mode: NDArray[np.int8], state: BatteryState, n_bases: int) -> IntArray:
    """(N,) 0-based FIFO rank of QUEUED agents in their base's queue (-1 for others)."""
    n = len(mode)
    q = mode == _QUEUED
    rank = np.full(n, -1, dtype=np.int64)
    if not q.any():
        return rank
    ids = np.flatnonzero(q)
    order = ids[np.lexsort((ids, state.queue_t_s[ids], state.target_base[ids]))]
    tb = state.target_base[order]
    first = np.searchsorted(tb, tb, side="left")  # start of each base's group
    rank[order] = np.arange(len(order)) - first
    return rank


def approach_radius_m(params: BatteryParams, ring: IntArray | int) -> NDArray[np.float64]:
    """Radius of the approach circle outside hover ring ``ring`` (0-based), m: halfway to the
    next ring, ring·(1.5 + ring index) (design choice, spec §9). RETURN agents join the queue
    on reaching the first one (1.5 × the ring radius: 22.5 m at the defaults)."""
    return params.queue_ring_m * (1.5 + np.asarray(ring, dtype=np.float64))


def _others_near(
    mode: NDArray[np.int8],
    target: IntArray,
    positions_m: FloatArray,
    points_m: FloatArray,
    base: IntArray,
    radius_m: float,
) -> BoolArray:
    """(K,) whether an airborne agent (not LANDED / LOST) other than the QUEUED agents of base
    ``base[k]`` is within ``radius_m`` of point k (K, 2) (the landing sequence of spec §9,
    design choice: a drone that has just taken off, or one passing by)."""
    p = np.asarray(positions_m, dtype=np.float64).reshape(-1, 2)
    air = (mode != _LANDED) & (mode != _LOST)
    out = np.zeros(len(points_m), dtype=bool)
    for k in range(len(points_m)):
        d = np.hypot(p[:, 0] - points_m[k, 0], p[:, 1] - points_m[k, 1])
        other = air & ~((mode == _QUEUED) & (target == base[k]))
        out[k] = bool((other & (d < radius_m)).any())
    return out


def queue_targets(
    mode: NDArray[np.int8],
    state: BatteryState,
    positions_m: FloatArray,
    bases_m: FloatArray,
    params: BatteryParams,
) -> tuple[FloatArray, BoolArray]:
    """Where RETURN / QUEUED agents fly: (targets (N, 2) m, NaN for others; to_pad (N,) bool).

    RETURN agents fly to their base's centre (they join the queue on reaching the approach
    circle, :func:`approach_radius_m`). QUEUED agents: the head (rank 0) of a free pad's queue
    flies to the pad once the landing zone is clear (:func:`_others_near`: no airborne drone
    but the queue's own inside the ring, such as the one that took off last), or goes on if it
    is within half the ring of the pad; the others hover at ring slot k = rank (rank − 1 when
    the head is heading for the pad), angle (k mod s)·spacing, radius ring·(1 + k div s), s =
    360°/spacing slots per ring. A drone whose bearing from the base is more than one slot
    spacing past its slot (or half a spacing short of it) goes round: it flies to the point of
    the approach circle of its ring half a spacing further on, towards decreasing bearings (a
    roundabout: no drone crosses the landing zone or meets another head on). A queued drone
    on the move (off its slot by more than 1 m, or the head before it is within half the ring)
    gives way: it holds where it is while another airborne drone (not of its queue) is within
    the ring's radius of it, so that drones leaving or passing meet only still ones.
    ``positions_m`` (N, 2) are the estimates p̂ of every agent (the base's landing controller
    hears them all).
    """
    mode = np.asarray(mode)
    b = np.asarray(bases_m, dtype=np.float64)
    n = len(mode)
    targets = np.full((n, 2), np.nan)
    to_pad = np.zeros(n, dtype=bool)
    tb = state.target_base
    ret = (mode == _RETURN) & (tb >= 0)
    targets[ret] = b[tb[ret]]
    to_pad |= ret
    rank = _queue_rank(mode, state, len(b))
    q = rank >= 0
    if q.any():
        pos_q = np.asarray(positions_m, dtype=np.float64).reshape(-1, 2)[q]
        tb_q = tb[q]
        bq = b[tb_q]
        rel = pos_q - bq
        dist = np.hypot(rel[:, 0], rel[:, 1])
        ring = params.queue_ring_m
        # the head of a free pad goes once nobody else is inside the ring (the drone that took
        # off last has left), or if it is already on its way in (within half the ring)
        free = ~_pad_busy(mode, tb, len(b))[tb_q]
        first = rank[q] == 0
        committed = free & first & (dist < 0.5 * ring)
        zone = _others_near(mode, tb, positions_m, b, np.arange(len(b)), ring)[tb_q]
        go_base = np.zeros(len(b), dtype=bool)
        go_base[tb_q[committed | (free & first & ~zone)]] = True
        free = go_base[tb_q]
        head = free & first
        # a queued drone on the move gives way: it holds where it is while another airborne
        # drone (not of its queue) is within the ring's radius of it
        near = _others_near(mode, tb, positions_m, pos_q, tb_q, ring)
        k = rank[q] - free.astype(np.int64)
        per_ring = max(1, round(360.0 / params.slot_spacing_deg))
        spacing = np.deg2rad(params.slot_spacing_deg)
        theta = spacing * (k % per_ring)
        radius = params.queue_ring_m * (1 + k // per_ring)
        slot = bq + radius[:, None] * np.stack([np.sin(theta), np.cos(theta)], axis=1)
        # the roundabout: a drone more than one slot from its slot's bearing (or 1/2 slot the
        # wrong way) travels round the approach circle of its ring, towards decreasing bearings
        bearing = np.arctan2(rel[:, 0], rel[:, 1])
        at_slot = slot.copy()
        ahead = np.mod(bearing - theta + np.pi, 2.0 * np.pi) - np.pi  # > 0: slot at lower bearing
        transit = ~head & ((ahead > 1.05 * spacing) | (ahead < -0.5 * spacing))
        if transit.any():
            t_b = bearing[transit] - 0.5 * spacing
            r_a = approach_radius_m(params, k[transit] // per_ring)
            slot[transit] = bq[transit] + r_a[:, None] * np.stack(
                [np.sin(t_b), np.cos(t_b)], axis=1
            )
        off_slot = np.hypot(at_slot[:, 0] - pos_q[:, 0], at_slot[:, 1] - pos_q[:, 1]) > 1.0
        hold = near & ~committed & (transit | off_slot | head)
        slot[head] = bq[head]
        slot[hold] = pos_q[hold]
        targets[q] = slot
        to_pad[np.flatnonzero(q)[head]] = True
    return targets, to_pad


_EMPTY = np.zeros(0)
_NO_LOAD = np.zeros((1, 1))


def battery_step(
    mode: NDArray[np.int8],
    state: BatteryState,
    positions_m: FloatArray,
    speed_m_s: FloatArray,
    dpsi_rad: FloatArray,
    t_s: float,
    dt_s: float,
    bases_m: FloatArray,
    v_nominal_m_s: float,
    params: BatteryParams,
    base_load: IntArray | None = None,
) -> BatteryUpdate:
    """One control tick of energy and of the mode logic of spec §9, for all agents at once.

    Args:
        mode: (N,) int8 Mode codes at the start of the tick.
        state: battery state at the start of the tick.
        positions_m: (N, 2) position estimates p̂ at the end of the tick (after the dynamics), m.
        speed_m_s, dpsi_rad: (N,) for :func:`drain` (model_a only; zeros otherwise is fine).
        t_s: time at the end of the tick, s (stamps queue arrival).
        bases_m: (B, 2) base (pad) positions, m.
        base_load: optional load for ``least_eta`` (see :func:`choose_base`).

    Order: drain -> depletion -> trigger -> ring arrival -> landing -> exchange -> take-off.
    A transition happens at most once per agent per tick (except LANDED -> SURVEY when
    takeoff_s = 0, which is one transition).

    The whole tick is :func:`swarmcity.energy.battery_tick` (one numba kernel); the inputs are
    converted to its dtypes (float64, target int64, mode int8), a ``least_eta`` load of shape
    (B,) or (N, B).
    """
    m = np.ascontiguousarray(mode, dtype=np.int8).reshape(-1)
    b = np.ascontiguousarray(bases_m, dtype=np.float64).reshape(-1, 2)
    n = m.shape[0]
    p = np.ascontiguousarray(positions_m, dtype=np.float64).reshape(n, 2)
    nb = b.shape[0]
    if n and nb == 0:
        raise ValueError("battery_step needs at least one base (bases_m is empty)")

    def _f(x: FloatArray) -> FloatArray:
        return np.ascontiguousarray(x, dtype=np.float64).reshape(n)

    charge, target = _f(state.charge), np.ascontiguousarray(state.target_base, dtype=np.int64)
    queue_t, timer = _f(state.queue_t_s), _f(state.timer_s)
    model_a = params.model != "time"
    if model_a:
        speed = np.ascontiguousarray(np.broadcast_to(speed_m_s, (n,)), dtype=np.float64)
        dpsi = np.ascontiguousarray(np.broadcast_to(dpsi_rad, (n,)), dtype=np.float64)
        e_max = params.alpha_ed_per_m * v_nominal_m_s * params.endurance_s
        use = 0.0
    else:
        speed = dpsi = _EMPTY
        e_max = 0.0
        use = _en.energy_use_time(dt_s, params.endurance_s)
    load = _NO_LOAD
    least = params.base_choice != "nearest" and base_load is not None
    per_row = False
    if least:
        load = np.asarray(base_load, dtype=np.float64)
        if load.shape == (nb,):
            load = load.reshape(1, nb)
        elif load.shape == (n, nb):
            per_row = True
        else:
            raise ValueError(f"base_load must be ({nb},) or ({n}, {nb}), got {load.shape}")
    consts = make_record(
        _en.BATTERY_RECORD,
        use_time=use,
        dt_s=dt_s,
        v_n_m_s=v_nominal_m_s,
        alpha_ed_per_m=params.alpha_ed_per_m,
        alpha_dpsi=params.alpha_dpsi,
        e_max=e_max,
        endurance_s=params.endurance_s,
        reserve_s=params.reserve_s,
        one_plus_margin=1.0 + params.margin,
        exchange_s=params.exchange_s,
        join_m=float(approach_radius_m(params, 0)),
        ring_m=params.queue_ring_m,
        land_radius_m=params.land_radius_m,
        takeoff_s=params.takeoff_s,
        t_s=t_s,
        model_a=model_a,
        least_eta=least,
        load_per_agent=per_row,
    )
    new_mode = np.empty(n, dtype=np.int8)
    fout = np.empty((3, n))
    iout = np.empty((2, n), dtype=np.int64)
    bout = np.empty((5, n), dtype=bool)
    _en.battery_tick(
        m, charge, target, queue_t, timer, p, speed, dpsi, b, load,
        consts, new_mode, fout, iout, bout,
    )  # fmt: skip
    return BatteryUpdate(
        mode=new_mode,
        state=BatteryState(fout[0], iout[0], fout[1], fout[2]),
        started_return=bout[0],
        queued=bout[1],
        landed=bout[2],
        resumed=bout[3],
        resumed_base=iout[1],
        lost=bout[4],
    )
