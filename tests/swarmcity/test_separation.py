"""Separation of the drones (issue 15 item 6, issue 16 item 3): the landing sequence and the
roundabout at the bases (battery.queue_targets), the force factor α_c, the onboard proximity
sense (forces.sensed / rows_forces), and a whole swarm cycling through one base."""

from __future__ import annotations

import numpy as np
import pytest
from _pairs import avoidance_force

from swarmcity.avoidance import AvoidanceParams, pair_record
from swarmcity.battery import BatteryParams, BatteryState, approach_radius_m, queue_targets
from swarmcity.forces import avoid_gate, rows_forces
from swarmcity.modes import Mode

BASE = np.array([[0.0, 0.0]])
S, Q, L = Mode.SURVEY, Mode.QUEUED, Mode.LANDED


def _state(n: int, target: list[int], queued_at: list[float]) -> BatteryState:
    return BatteryState(
        np.full(n, 0.5), np.array(target, dtype=np.int64), np.array(queued_at), np.zeros(n)
    )


def test_head_waits_until_the_drone_that_took_off_has_left() -> None:
    """The pad is free, but the drone that has just taken off is still inside the ring: the
    head keeps its slot; once it has left, the head goes to the pad, unless the drone leaving
    is still within the ring's radius of the head itself (then it holds where it is)."""
    p = BatteryParams()
    ring = p.queue_ring_m
    mode = np.array([Q, S], dtype=np.int8)
    st = _state(2, [0, -1], [10.0, np.inf])
    slot0 = np.array([0.0, ring])  # bearing 0: (sin 0, cos 0)·ring
    assert float(approach_radius_m(p, 0)) == pytest.approx(1.5 * ring)
    for leaving, to_pad in (([3.0, -3.0], False), ([0.0, -(ring - 0.5)], False),
                            ([0.0, -(ring + 0.5)], True)):  # fmt: skip
        pos = np.array([slot0, leaving])
        tg, pad = queue_targets(mode, st, pos, BASE, p)
        assert bool(pad[0]) is to_pad
        np.testing.assert_allclose(tg[0], BASE[0] if to_pad else slot0)
        assert np.isnan(tg[1]).all()  # SURVEY: no queue target
    # outside the ring but 8 m from the head: the head gives way, holding where it is
    pos = np.array([np.add(slot0, [0.3, 0.2]), [8.0, ring + 1.0]])
    assert np.linalg.norm(pos[1]) > ring
    tg, _ = queue_targets(mode, st, pos, BASE, p)
    np.testing.assert_allclose(tg[0], pos[0])
    # a head already on its way in (within half the ring) goes on whatever enters the zone
    pos = np.array([[0.0, 0.4 * ring], [3.0, -3.0]])
    tg, pad = queue_targets(mode, st, pos, BASE, p)
    assert pad[0] and np.allclose(tg[0], BASE[0])


def test_roundabout_target_and_hold() -> None:
    """A drone that joins the queue on the far side of its slot goes round the approach
    circle (half a slot spacing further, towards decreasing bearings), and holds still while
    another drone (not of its queue) is within the ring's radius of it."""
    p = BatteryParams()
    r_app = float(approach_radius_m(p, 0))
    mode = np.array([L, Q], dtype=np.int8)  # the pad is busy: the newcomer's slot is slot 0
    st = _state(2, [0, 0], [np.inf, 5.0])
    south = np.array([0.0, -r_app])  # bearing 180°
    tg, pad = queue_targets(mode, st, np.array([[0.0, 0.0], south]), BASE, p)
    b = np.deg2rad(180.0 - 0.5 * p.slot_spacing_deg)
    np.testing.assert_allclose(tg[1], r_app * np.array([np.sin(b), np.cos(b)]), atol=1e-9)
    assert not pad[1]
    # next to its slot's bearing (within one spacing past it): straight to the slot
    near = r_app * np.array([np.sin(np.deg2rad(50.0)), np.cos(np.deg2rad(50.0))])
    tg, _ = queue_targets(mode, st, np.array([[0.0, 0.0], near]), BASE, p)
    np.testing.assert_allclose(tg[1], [0.0, p.queue_ring_m], atol=1e-9)
    # a SURVEY drone inside the approach circle: the one going round waits where it is
    mode3 = np.array([S, Q], dtype=np.int8)
    st3 = _state(2, [-1, 0], [np.inf, 5.0])
    tg, _ = queue_targets(mode3, st3, np.array([[5.0, -15.0], south]), BASE, p)
    np.testing.assert_allclose(tg[1], south)
    # ... and goes on once it is further than the ring's radius from it
    tg, _ = queue_targets(mode3, st3, np.array([[5.0, 5.0], south]), BASE, p)
    np.testing.assert_allclose(tg[1], r_app * np.array([np.sin(b), np.cos(b)]), atol=1e-9)


def test_newcomer_never_crosses_the_landing_zone() -> None:
    """A drone returning from the south to a base whose slot 0 is in the north flies round
    (the old chord went over the pad) and settles in its slot."""
    from swarmcity.battery import battery_step
    from swarmcity.control import approach_velocity
    from swarmcity.models import hold, make_vehicle
    from swarmcity.params import VehicleParams

    p = BatteryParams()
    dt = 0.1
    model = make_vehicle(VehicleParams(model="PM"), 2, np.random.default_rng(0))
    vs = model.init_state(np.array([[0.0, 0.0], [0.0, -100.0]]), dt)
    mode = np.array([L, Mode.RETURN], dtype=np.int8)
    st = BatteryState(
        np.array([0.5, 0.5]), np.array([0, 0]), np.full(2, np.inf), np.array([1e9, 0.0])
    )  # fmt: skip  (drone 0 stays on the pad)
    closest = np.inf
    t = 0.0
    for _ in range(int(120 / dt)):
        tg, _ = queue_targets(mode, st, vs.pos_m, BASE, p)
        cmd = np.nan_to_num(approach_velocity(vs.pos_m, np.nan_to_num(tg), 5.0, 5.0))
        vs = hold(model.step(vs, cmd, dt), mode == L)
        t += dt
        up = battery_step(mode, st, vs.pos_m, np.zeros(2), np.zeros(2), t, dt, BASE, 5.0, p)
        mode, st = up.mode, up.state
        if mode[1] == Q:
            closest = min(closest, float(np.linalg.norm(vs.pos_m[1])))
    assert mode[1] == Q
    assert closest > p.queue_ring_m - 1.0  # never inside the ring
    np.testing.assert_allclose(vs.pos_m[1], [0.0, p.queue_ring_m], atol=0.5)


def test_force_balances_the_carrot_outside_r_s_m() -> None:
    """With α_c = 3 the push-back of a head-on pair equals V_n at ρ0(1 − 1/sqrt(α_c)) (3.38 m
    at the defaults): a drone whose carrot points at a neighbour stops short of R_s."""
    ap = AvoidanceParams()
    v_n = 5.0
    rho0 = ap.rho0_factor * ap.r_s_m
    r_eq = rho0 * (1.0 - 1.0 / np.sqrt(ap.alpha_c))
    assert r_eq > 3.0
    p = np.array([[0.0, 0.0], [r_eq, 0.0]])
    v = np.array([[v_n, 0.0], [0.0, 0.0]])  # a flies at V_n straight at b, which hovers
    f, conflict = avoidance_force(p, v, p, v, None, v_n, 0.5, 16.0, ap)
    assert conflict[0, 1]
    assert f[0, 0] == pytest.approx(-v_n, rel=1e-12)  # −n component: straight back


def _tables(n: int) -> tuple[np.ndarray, ...]:
    """Neighbour tables of agents that never heard each other (the radio is down)."""
    return (np.zeros((n, n, 2)), np.zeros((n, n, 2)), np.full((n, n), -np.inf),
            np.zeros((n, n), dtype=np.int8))  # fmt: skip


def test_proximity_sense_works_without_the_radio() -> None:
    """Two drones 5 m apart, closing, with empty neighbour tables: no force without the sense;
    with a 10 m sense, a conflict and forces that push them apart; beyond its range, none."""
    ap_off = AvoidanceParams()
    ap_on = AvoidanceParams(proximity_m=10.0)
    est = np.array([[0.0, 0.0], [5.0, 0.5]])
    err = np.array([[2.0, -1.0], [0.0, 0.0]])  # a's position error: the sense is relative
    pos = est - err
    vel = np.array([[3.0, 0.0], [-3.0, 0.0]])
    mode = np.array([S, S], dtype=np.int8)
    rows = np.arange(2, dtype=np.int64)
    active = np.ones(2, dtype=bool)
    out = {}
    for name, ap in (("off", ap_off), ("on", ap_on)):
        rec = pair_record(ap, 5.0, 0.5, 16.0, t_stale_s=5.0)
        f = np.empty((2, 2, 2))
        c = np.empty((2, 2), dtype=bool)
        nconf = rows_forces(rows, est, vel, active, *_tables(2), 100.0, rec, f, c, pos, mode)
        out[name] = (nconf, f.sum(axis=1))
        gate = np.empty(2, dtype=bool)
        avoid_gate(*_tables(2), est, 100.0, rec, 7.5, gate, pos, mode)
        assert gate.all() == (name == "on")
    assert out["off"][0] == 0 and not out["off"][1].any()
    nconf, f = out["on"]
    assert nconf == 2
    rel = pos[1] - pos[0]
    assert f[0] @ rel < 0 and f[1] @ rel > 0  # each pushed away from the other
    # a sensed neighbour is placed at p̂_a + (p_b − p_a): the same force as a perfect table
    # entry at that point (the radio's view of b shifted by a's own error)
    q = np.array([[est[0], est[0] + rel], [est[1] - rel, est[1]]])
    vb = np.broadcast_to(vel[None], (2, 2, 2))
    f_ref, _ = avoidance_force(est, vel, q, vb, None, 5.0, 0.5, 16.0, ap_on)
    np.testing.assert_allclose(f, f_ref, rtol=1e-12, atol=1e-12)
    # out of range, or the neighbour landed: not sensed
    for pos2, mode2 in ((pos + np.array([[0.0, 0.0], [20.0, 0.0]]), mode),
                        (pos, np.array([S, L], dtype=np.int8))):  # fmt: skip
        rec = pair_record(ap_on, 5.0, 0.5, 16.0, t_stale_s=5.0)
        f = np.empty((2, 2, 2))
        c = np.empty((2, 2), dtype=bool)
        est2 = pos2 + err
        act2 = mode2 == S  # a landed drone does not avoid
        assert rows_forces(rows, est2, vel, act2, *_tables(2), 100.0, rec, f, c, pos2,
                           mode2) == 0  # fmt: skip


def test_a_swarm_cycling_through_one_base_keeps_2_m() -> None:
    """Six drones sharing one base with short batteries (queues, landings and take-offs every
    minute or so), random walk (the strategy with the closest approaches before): over 1200 s
    no pair of airborne drones comes within 2 m at any control tick, and none runs flat in the
    queue. (Before the base geometry and α_c = 3, this run had a pair at 0.91 m.)"""
    from swarmcity.config import from_mapping
    from swarmcity.grid import GridGeometry, SearchGrid
    from swarmcity.params import SwarmParams
    from swarmcity.swarm import Detections, Swarm, World

    geom = GridGeometry((0.0, 0.0), 2.0, (100, 100))
    grid = SearchGrid.build(np.ones((100, 100), bool), geom, 16.0)
    world = World.plain(grid, np.array([[100.0, 100.0]]))
    params = from_mapping(SwarmParams, {"battery": {"endurance_s": 400.0, "exchange_s": 20.0}})
    n = 6
    sw = Swarm(world, params, n, "random", 2)
    iu, ju = np.triu_indices(n, 1)
    closest = np.inf
    for k in range(int(1200 / sw.epoch_s)):
        sw.epoch(k * sw.epoch_s, Detections.empty())
        for _ in range(sw._ticks_per_epoch):
            sw.step()
            air = (sw.mode != L) & (sw.mode != Mode.LOST)
            d = np.linalg.norm(sw.true_xy_m[iu] - sw.true_xy_m[ju], axis=1)
            closest = min(closest, float(np.where(air[iu] & air[ju], d, np.inf).min()))
    events = sw.drain_events()
    exchanges = sum(1 for e in events if e["type"] == "battery_exchange")
    lost = sum(1 for e in events if e["type"] == "lost")
    assert exchanges >= 10 and lost == 0
    assert closest >= 2.0
