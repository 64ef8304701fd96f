"""Full Swarm with the body modules wired in: battery return/exchange (spec §9), head-on
avoidance (§8.1-§8.2), coincident goals (§8.3), shared = per-agent with returns (§6.5)."""

from __future__ import annotations

import dataclasses

import numpy as np
from _plain import plain_world, small_params

from swarmcity.avoidance import resolution_radius_m
from swarmcity.config import from_mapping
from swarmcity.modes import Mode
from swarmcity.params import SwarmParams
from swarmcity.swarm import Detections, Swarm


def _tick_epoch(sw: Swarm, k: int) -> None:
    sw.epoch(k * sw.epoch_s, Detections.empty())
    for _ in range(5):
        sw.step()


def _place(sw: Swarm, xy: np.ndarray, goal: np.ndarray, vel: np.ndarray | None = None) -> None:
    """Put the drones at xy (N, 2) flying a leg from xy to ``goal`` (N, 2) cells (test helper)."""
    n = sw.n_drones
    v = np.zeros((n, 2)) if vel is None else vel
    sw._vs = sw.vehicle.init_state(np.asarray(xy, float), sw.control_dt_s, v)
    sw.goal_cell[:] = goal
    sw.prev_cell[:] = sw.world.grid.cell_of(xy)
    sw.has_prev[:] = True
    sw.leg_start_m[:] = sw.est_xy_m


def test_low_battery_returns_exchanges_and_rejoins() -> None:
    w = plain_world()
    p = small_params(battery={"endurance_s": 150.0})
    sw = Swarm(w, p, 1, "bbsva", 3)
    t_end = 400.0
    landed_xy = None
    landed_t = resumed_t = None
    k = 0
    while k * sw.epoch_s < t_end and resumed_t is None:
        _tick_epoch(sw, k)
        k += 1
        if sw.mode[0] == Mode.LANDED:
            assert not sw.sensing[0]
            if landed_xy is None:
                landed_xy = sw.true_xy_m[0].copy()
            np.testing.assert_array_equal(sw.true_xy_m[0], landed_xy)
            assert np.all(sw.vel_m_s[0] == 0)
        for e in sw.drain_events():
            if e["type"] == "mode_change" and e["to"] == "LANDED":
                landed_t = e["t_s"]
            if e["type"] == "battery_exchange":
                base_id = int(np.argmin(np.linalg.norm(w.bases_xy_m - landed_xy, axis=1)))
                assert e["base"] == base_id
                resumed_t = e["t_s"]
    assert landed_t is not None and resumed_t is not None
    assert abs(resumed_t - landed_t - 60.0) <= sw.control_dt_s + 1e-9
    assert sw.mode[0] == Mode.SURVEY and sw.charge[0] == 1.0 and sw.sensing[0]
    base = w.bases_xy_m[base_id]
    assert np.linalg.norm(landed_xy - base) <= p.battery.land_radius_m
    np.testing.assert_array_equal(sw.goal_cell[0], w.grid.cell_of(base))
    assert not sw.has_prev[0]
    # it flies on afterwards
    for j in range(40):
        _tick_epoch(sw, k + j)
    assert sw.mode[0] == Mode.SURVEY and np.linalg.norm(sw.true_xy_m[0] - landed_xy) > 5.0


def test_landed_agent_keeps_receiving_maps() -> None:
    w = plain_world()
    p = small_params(battery={"endurance_s": 150.0}, knowledge={"map_mode": "per_agent"})
    sw = Swarm(w, p, 2, "bbsva", 5)
    k, seen = 0, 0
    while k < 1200 and seen < 5:
        before = sw.knowledge.layers.phi["environment/P"][1].copy()
        _tick_epoch(sw, k)
        k += 1
        if sw.mode[1] == Mode.LANDED and sw.mode[0] != Mode.LANDED:
            f0 = sw.knowledge.layers.f_prev[1]
            assert f0.any()  # agent 0's footprint reached landed agent 1's map
            assert not np.array_equal(before, sw.knowledge.layers.phi["environment/P"][1])
            seen += 1
    assert seen == 5


def _head_on(enabled: bool, model: str, b_start_m: float, lateral_m: float = 0.0) -> float:
    """Two drones flying head-on along a corridor one search cell wide (spec scale: V_n = 5,
    l_s = 16, R_f = 10), deciding cell by cell with B3 (straight) only; min true distance, m.

    Default k_r = 5 (R_r = 16.5 m): with the spec's k_r = 2.5 (R_r = 10.25 m) the capture comes
    too late and the pair gets within 0.2-4 m for several start offsets (models PM and Bn), as
    the body engineer's own harness found (tests/swarmcity/test_avoidance.py).
    """
    w = plain_world(200, 8, 16.0)  # 400 x 16 m
    p = from_mapping(
        SwarmParams,
        {
            "avoidance": {"enabled": enabled},  # default k_r = 5
            "behaviours": {"weights": (0.0, 0.0, 1.0, 0.0, 0.0, 0.0)},
            "vehicle": {"model": model},
        },
    )
    sw = Swarm(w, p, 2, "bbsva", 1)
    y = 8.0
    xy = np.array([[136.0, y], [b_start_m, y + lateral_m]])
    cells = w.grid.cell_of(xy)
    step = np.array([[1, 0], [-1, 0]])
    _place(sw, xy, cells + step, 5.0 * step.astype(float))
    sw.prev_cell[:] = cells - step
    d_min = np.inf
    for k in range(100):
        sw.epoch(k * sw.epoch_s, Detections.empty())
        for _ in range(5):
            sw.step()
            d_min = min(d_min, float(np.linalg.norm(sw.true_xy_m[0] - sw.true_xy_m[1])))
    return d_min


def test_head_on_avoidance_keeps_safety_radius() -> None:
    r_s = SwarmParams().avoidance.r_s_m
    for model in ("PM", "Bn"):
        for b_start in (248.0, 256.0, 262.0, 270.0):
            for lateral in (0.0, 1.0):
                on = _head_on(True, model, b_start, lateral)
                assert on >= r_s, (model, b_start, lateral, on)
        assert _head_on(False, model, 256.0) < r_s


def test_coincident_goals_resolve_within_t_c() -> None:
    w = plain_world(100, 50)  # 200 x 100 m
    p = small_params()
    sw = Swarm(w, p, 2, "bbsva", 2)
    goal = w.grid.cell_of(np.array([100.0, 50.0]))
    xy = np.array([[40.0, 50.0], [160.0, 50.0]])  # far apart: no conflict, no capture
    _place(sw, xy, np.array([goal, goal]))
    assert resolution_radius_m(p.avoidance, 2.5, 0.5) < 60.0
    t_first = None
    for k in range(20):
        _tick_epoch(sw, k)
        if t_first is None:
            t_first = k * sw.epoch_s
        if not np.array_equal(sw.goal_cell[0], sw.goal_cell[1]):
            t_res = k * sw.epoch_s
            break
    else:
        raise AssertionError("coincident goals never resolved")
    assert t_res - t_first <= p.avoidance.t_c_s + 1e-9
    ev = [e for e in sw.drain_events() if e["type"] == "goal_exchange"]
    assert ev and ev[0]["kind"] == "redecide" and ev[0]["agent"] == 1  # the higher id yields
    assert ev[0]["old_goal"] == goal.tolist() and ev[0]["goal"] != goal.tolist()


def _run(sw: Swarm, n_epochs: int) -> list[dict[str, np.ndarray]]:
    snaps = []
    rng = np.random.default_rng(9)
    for k in range(n_epochs):
        d = Detections.empty()
        if k % 3 == 0:
            d = Detections(
                rng.integers(0, sw.n_drones, 4),
                rng.integers(0, 2, 4).astype(np.int8),
                rng.normal(0, 3.0, (4, 2)),
            )
        sw.epoch(k * sw.epoch_s, d)
        snaps.append(
            {
                **{k2: v.copy() for k2, v in sw.maps().items()},
                "xy": sw.true_xy_m.copy(),
                "mode": sw.mode.copy(),
            }
        )
        for _ in range(5):
            sw.step()
    return snaps


def test_shared_equals_per_agent_with_battery_returns() -> None:
    w = plain_world(40, 30)
    road = np.zeros(w.grid.fine.shape, bool)
    road[:, 10:14] = True
    w = dataclasses.replace(w, road=road, ped=road.copy())
    tasks = ["traffic", "pedestrians", "environment", "traffic"]
    over = {"faults": {"sigma_pos_m": 1.0}, "battery": {"endurance_s": 90.0}}
    a = Swarm(w, small_params(knowledge={"map_mode": "shared"}, **over), 4, "bbsva", 11, tasks)
    b = Swarm(w, small_params(knowledge={"map_mode": "per_agent"}, **over), 4, "bbsva", 11, tasks)
    sa, sb = _run(a, 300), _run(b, 300)
    for x, y in zip(sa, sb, strict=True):
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])
    for name, phi in b.knowledge.layers.phi.items():
        for m in range(4):
            np.testing.assert_array_equal(phi[m], a.knowledge.layers.phi[name][0])
    modes = np.array([s["mode"] for s in sa])
    assert (modes == Mode.LANDED).any() and (modes == Mode.RETURN).any()
    ev = [e for e in a.drain_events() if e["type"] == "battery_exchange"]
    assert ev and {"t_s", "type", "agent", "base"} <= set(ev[0])


def test_vehicle_models_selectable() -> None:
    w = plain_world(40, 30)
    for model in ("PM", "A", "B", "Bn", "C"):
        sw = Swarm(w, small_params(vehicle={"model": model}), 3, "bbsva", 4)
        assert sw.vehicle.name == model
        start = sw.true_xy_m.copy()
        for k in range(40):
            _tick_epoch(sw, k)
        assert np.all(np.linalg.norm(sw.true_xy_m - start, axis=1) > 3.0)
        assert np.all(np.linalg.norm(sw.vel_m_s, axis=1) < 1.5 * 2.5 + 0.5)
