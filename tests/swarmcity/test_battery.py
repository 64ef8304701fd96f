"""Batteries, return to base, queue and exchange (spec §9), with a PM closed-loop harness."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmcity.battery import (
    BatteryParams,
    BatteryState,
    battery_step,
    choose_base,
    drain,
    initial_bases,
    initial_battery,
    needs_return,
    queue_targets,
)
from swarmcity.control import approach_velocity
from swarmcity.models import VehicleParams, hold, make_vehicle
from swarmcity.modes import Mode

BASES = np.array([[200.0, 200.0], [600.0, 200.0], [200.0, 600.0], [600.0, 600.0], [400, 400]])
V_N = 5.0
DT = 0.1


def test_initial_state() -> None:
    st = initial_battery(10, BatteryParams())
    assert np.allclose(st.charge, 1 - 0.5 * np.arange(10) / 10)
    assert np.array_equal(initial_bases(7, 5), [0, 1, 2, 3, 4, 0, 1])


def test_drain_models() -> None:
    p = BatteryParams()
    e = drain(np.ones(3), np.array([True, True, False]), np.zeros(3), np.zeros(3), 1.0, V_N, p)
    assert np.allclose(e, [1 - 1 / 1200, 1 - 1 / 1200, 1.0])
    pa = BatteryParams(model="model_a")
    # hovering costs cruise power; a half turn costs α_Δψ
    e = drain(
        np.ones(2), np.ones(2, bool), np.array([0.0, 10.0]), np.array([0.0, math.pi]), 1.0, V_N, pa
    )
    e_max = 0.1 * V_N * 1200
    assert e[0] == pytest.approx(1 - 0.1 * 5 / e_max)
    assert e[1] == pytest.approx(1 - (0.1 * 10 + 0.3) / e_max)


def test_trigger_formula() -> None:
    p = BatteryParams()
    pos = np.array([[200.0, 300.0]])  # 100 m from base 0
    need_s = 60 + 1.2 * 100 / V_N  # 84 s
    e_at = need_s / 1200 - 1e-12
    assert needs_return(np.array([e_at]), pos, BASES, V_N, p)[0]
    assert not needs_return(np.array([e_at + 1e-6]), pos, BASES, V_N, p)[0]
    assert choose_base(pos, BASES, V_N, p)[0] == 0
    # least_eta: a loaded nearest base loses against a free one a bit further away
    pos2 = np.array([[300.0, 300.0]])  # 141 m from base 0 and from base 4
    pl = BatteryParams(base_choice="least_eta")
    load = np.array([2, 0, 0, 0, 0])
    assert choose_base(pos2 - 1.0, BASES, V_N, pl, load)[0] == 4


def test_low_battery_returns_exchanges_and_rejoins() -> None:
    """One drone surveying with a low battery: reaches the base, LANDED 60 s, back to SURVEY."""
    p = BatteryParams()
    model = make_vehicle(VehicleParams(model="PM"), 1, np.random.default_rng(0))
    vs = model.init_state(np.array([[400.0, 250.0]]), DT)
    mode = np.array([Mode.SURVEY], dtype=np.int8)
    st = BatteryState(np.array([0.08]), np.array([-1]), np.array([np.inf]), np.zeros(1))
    survey_goal = np.array([[400.0, 300.0]])
    log: dict[str, float] = {}
    t = 0.0
    for _ in range(int(400 / DT)):
        targets, _ = queue_targets(mode, st, vs.pos_m, BASES, p)
        flying_home = np.isin(mode, [Mode.RETURN, Mode.QUEUED])
        goal = np.where(flying_home[:, None], targets, survey_goal)
        cmd = approach_velocity(vs.pos_m, goal, V_N, 5.0)
        cmd[mode == Mode.LANDED] = 0.0
        vs = model.step(vs, cmd, DT)
        vs = hold(vs, mode == Mode.LANDED)
        t += DT
        speed = np.linalg.norm(vs.vel_m_s, axis=1)
        up = battery_step(mode, st, vs.pos_m, speed, np.zeros(1), t, DT, BASES, V_N, p)
        for name in ("started_return", "queued", "landed", "resumed", "lost"):
            if getattr(up, name)[0]:
                log.setdefault(name, t)
        if up.resumed[0]:
            log["resumed_base"] = float(up.resumed_base[0])
            log["charge_after"] = float(up.state.charge[0])
            log["pad_dist"] = float(np.linalg.norm(vs.pos_m[0] - BASES[4]))
        if up.landed[0]:
            log["charge_at_landing"] = float(up.state.charge[0])
        mode, st = up.mode, up.state
        if "resumed" in log:
            break
    assert "lost" not in log
    assert log["started_return"] == pytest.approx(DT)  # 0.08·1200 = 96 s < 60 + 1.2·d/V_n
    assert log["landed"] > log["queued"] > log["started_return"]
    assert log["resumed"] - log["landed"] == pytest.approx(60.0, abs=DT + 1e-9)
    assert log["resumed_base"] == 4.0 and log["charge_after"] == 1.0
    assert mode[0] == Mode.SURVEY and st.target_base[0] == -1
    # it never ran flat and stayed on the pad while LANDED
    assert log["charge_at_landing"] > 0.0
    assert log["pad_dist"] <= p.land_radius_m


def test_queue_fifo_one_pad_slots_on_ring() -> None:
    """Three drones at one base: FIFO, one on the pad at a time, others hover 60° apart."""
    p = BatteryParams()
    n = 3
    model = make_vehicle(VehicleParams(model="PM"), n, np.random.default_rng(0))
    start = BASES[4] + np.array([[60.0, 0.0], [0.0, 80.0], [-100.0, 0.0]])
    vs = model.init_state(start, DT)
    mode = np.full(n, Mode.RETURN, dtype=np.int8)
    st = BatteryState(np.full(n, 0.5), np.full(n, 4), np.full(n, np.inf), np.zeros(n))
    t, land_order, slot_checked = 0.0, [], False
    for _ in range(int(400 / DT)):
        targets, _ = queue_targets(mode, st, vs.pos_m, BASES, p)
        # after the exchange a drone flies off (it leaves the landing zone, and the next one
        # may leave its slot for the pad only then)
        away = mode == Mode.SURVEY
        targets[away] = BASES[4] + np.array([200.0, 200.0])
        cmd = approach_velocity(vs.pos_m, targets, V_N, 5.0)
        vs = hold(model.step(vs, cmd, DT), mode == Mode.LANDED)
        t += DT
        up = battery_step(mode, st, vs.pos_m, np.zeros(n), np.zeros(n), t, DT, BASES, V_N, p)
        land_order += list(np.flatnonzero(up.landed))
        assert np.all(up.state.charge[up.resumed] == 1.0)
        mode, st = up.mode, up.state
        assert np.sum((mode == Mode.LANDED) | (mode == Mode.TAKEOFF)) <= 1
        if np.sum(mode == Mode.QUEUED) == 2 and np.sum(mode == Mode.LANDED) == 1 and t > 60:
            waiting = np.flatnonzero(mode == Mode.QUEUED)
            tg, _ = queue_targets(mode, st, vs.pos_m, BASES, p)
            rel = tg[waiting] - BASES[4]
            assert np.allclose(np.linalg.norm(rel, axis=1), 15.0)
            ang = np.degrees(np.arctan2(rel[:, 0], rel[:, 1])) % 360
            assert sorted(np.round(ang)) == [0.0, 60.0]
            slot_checked = True
        if len(land_order) == 3 and np.all(mode == Mode.SURVEY):
            break
    assert land_order == [0, 1, 2]  # first come, first served
    assert slot_checked


def test_depletion_is_lost() -> None:
    p = BatteryParams()
    mode = np.array([Mode.SURVEY, Mode.LANDED], dtype=np.int8)
    st = BatteryState(
        np.array([1e-5, 1e-5]), np.array([-1, 0]), np.full(2, np.inf), np.array([0.0, 30.0])
    )
    up = battery_step(mode, st, BASES[:2], np.zeros(2), np.zeros(2), 1.0, 1.0, BASES, V_N, p)
    assert up.lost[0] and up.mode[0] == Mode.LOST and not up.lost[1]
    assert up.mode[1] == Mode.LANDED and up.state.timer_s[1] == pytest.approx(29.0)


def test_start_positions_on_queue_ring_apart() -> None:
    """Drones start on their base's queue ring, slots 60° apart, never closer than R_s."""
    from _plain import plain_world, small_params

    from swarmcity.avoidance import AvoidanceParams
    from swarmcity.battery import initial_positions
    from swarmcity.swarm import Swarm

    r_s = AvoidanceParams().r_s_m
    p = BatteryParams()
    for n in (10, 30, 40):
        xy = initial_positions(n, BASES, p)
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        assert d.min() >= r_s
        rad = np.linalg.norm(xy - BASES[np.arange(n) % len(BASES)], axis=1)
        assert np.all(rad >= p.queue_ring_m - 1e-9)
    xy = initial_positions(10, BASES, p)
    np.testing.assert_allclose(np.linalg.norm(xy[:5] - BASES[:5], axis=1), p.queue_ring_m)
    w = plain_world(200, 200)
    sw = Swarm(w, small_params(), 10, "bbsva", 0)
    d = np.linalg.norm(sw.true_xy_m[:, None] - sw.true_xy_m[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    assert d.min() >= sw.params.avoidance.r_s_m
