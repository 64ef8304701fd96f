"""Exact fast paths (sparse masks, gates, battery skip) equal the full path bit for bit."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from _plain import plain_world, small_params

import swarmcity.swarm as swarm_mod
from swarmcity.layers import add_sources, build_layers, epoch_update
from swarmcity.params import LayerParams
from swarmcity.pheromone import consume
from swarmcity.swarm import Detections, Swarm


def _run(fast: bool, monkeypatch: pytest.MonkeyPatch) -> tuple[list[Any], list[Any]]:
    monkeypatch.setattr(swarm_mod, "FAST_PATHS", fast)
    w = plain_world(60, 40)
    road = np.zeros(w.grid.fine.shape, bool)
    road[:, 12:16] = True
    w = type(w)(w.grid, road, road.copy(), w.bases_xy_m)
    p = small_params(battery={"endurance_s": 200.0}, faults={"sigma_pos_m": 0.5})
    sw = Swarm(w, p, 8, "bbsva", 4, ["traffic", "environment"] * 4)
    rng = np.random.default_rng(2)
    snaps: list[Any] = []
    for k in range(420):
        det = Detections(
            rng.integers(0, 8, 3), rng.integers(0, 2, 3).astype(np.int8), rng.normal(0, 3, (3, 2))
        )
        sw.epoch(k * sw.epoch_s, det)
        snaps.append([sw.true_xy_m.copy(), sw.mode.copy(), *(v.copy() for v in sw.maps().values())])
        for _ in range(5):
            sw.step()
    return snaps, sw.drain_events()


def test_fast_paths_equal_full_path(monkeypatch: pytest.MonkeyPatch) -> None:
    fast, ev_fast = _run(True, monkeypatch)
    full, ev_full = _run(False, monkeypatch)
    assert ev_fast == ev_full
    assert any(e["type"] == "battery_exchange" for e in ev_fast)  # the skip was left and resumed
    for a, b in zip(fast, full, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("fast_bookkeeping", [True, False])
def test_sparse_epoch_update_equals_dense_masks(
    fast_bookkeeping: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Sparse epoch_update == the dense mask algebra of spec §5.3; incremental means exact
    (numba bookkeeping kernels and the numpy fallback)."""
    from swarmcity import layers as layers_mod
    from swarmcity.grid import GridGeometry, SearchGrid

    monkeypatch.setattr(layers_mod, "FAST_BOOKKEEPING", fast_bookkeeping)

    g = SearchGrid.build(np.ones((32, 24), bool), GridGeometry((0.0, 0.0), 2.0, (32, 24)), 8.0)
    road = np.zeros(g.fine.shape, bool)
    road[:, 8:12] = True
    rng = np.random.default_rng(0)
    a0 = rng.uniform(0, 50, g.fine.shape)
    lp = LayerParams()
    dense = build_layers(g, road, road, ["traffic", "environment"], lp, 0.5, 2, a0)
    sparse = build_layers(g, road, road, ["traffic", "environment"], lp, 0.5, 2, a0)
    f_prev = np.zeros((2, *g.fine.shape), bool)
    for _ in range(30):
        f = rng.random((2, *g.fine.shape)) < 0.05
        src = {"traffic/S2": [rng.integers(0, 24, (2, 2)), np.zeros((0, 2), np.int64)]}
        # reference: the whole-grid boolean algebra of spec §5.3 (double-buffer kernel)
        not_h, entry = ~(f_prev & f), f & ~f_prev
        for d in dense.defs:
            s = dense.s2[d.s2_name] if d.s2_name is not None else d.source
            d.op(dense.phi[d.name], s * not_h)
            consume(dense.phi[d.name], entry, d.delta)
        for name, cells in src.items():
            for m, c in enumerate(cells):
                add_sources(dense.s2[name][m], c)
        f_prev = f
        epoch_update(sparse, [np.flatnonzero(f[m]) for m in range(2)], src)
    for name in dense.phi:
        np.testing.assert_array_equal(dense.phi[name], sparse.phi[name])
        kept = sparse.coarse[name].copy()
        sparse.refresh_coarse()  # incremental means == recomputed means, bit for bit
        np.testing.assert_array_equal(kept, sparse.coarse[name])
        np.testing.assert_allclose(kept[0], g.block_mean(sparse.phi[name][0]), rtol=1e-12)


@pytest.mark.parametrize("consumption", ["entry", "continuous"])
def test_epoch_update_kernels_equal_numpy(
    consumption: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The numba bookkeeping of epoch_update (split, blocks, S^eff, consumption, sources) ==
    the numpy path bit for bit: partial consumption, forgetting, duplicate and edge sources."""
    import dataclasses

    from swarmcity import layers as layers_mod
    from swarmcity.grid import GridGeometry, SearchGrid

    g = SearchGrid.build(np.ones((32, 24), bool), GridGeometry((0.0, 0.0), 2.0, (32, 24)), 8.0)
    road = np.zeros(g.fine.shape, bool)
    road[:, 8:12] = True
    a0 = np.random.default_rng(1).uniform(0, 50, g.fine.shape)
    lp = LayerParams()
    lp = dataclasses.replace(
        lp,
        consumption=consumption,
        traffic=dataclasses.replace(lp.traffic, delta_l1=0.3, delta_l2=0.0, lambda_s_1_s=0.05),
        environment=dataclasses.replace(lp.environment, delta_p=0.7),
    )
    out = []
    for fast in (True, False):
        monkeypatch.setattr(layers_mod, "FAST_BOOKKEEPING", fast)
        rng = np.random.default_rng(0)
        lay = build_layers(g, road, road, ["traffic", "environment"], lp, 0.5, 2, a0)
        for _ in range(25):
            f = [np.flatnonzero(rng.random(g.fine.shape) < 0.1) for _ in range(2)]
            cells = np.concatenate([rng.integers(0, 24, (4, 2)), [[0, 0], [31, 23], [0, 0]]])
            epoch_update(lay, f, {"traffic/S2": [cells, np.zeros((0, 2), np.int64)]})
        out.append([*lay.phi.values(), *lay.s2.values(), *lay.coarse.values()])
    for x, y in zip(*out, strict=True):
        np.testing.assert_array_equal(x, y)


def test_receive_kernel_equals_numpy() -> None:
    """Knowledge.receive's pair-by-pair kernel == the numpy fancy-index writes."""
    from swarmcity.grid import GridGeometry, SearchGrid
    from swarmcity.knowledge import Knowledge

    g = SearchGrid.build(np.ones((32, 24), bool), GridGeometry((0.0, 0.0), 2.0, (32, 24)), 8.0)
    lay = build_layers(g, np.zeros((32, 24), bool), np.zeros((32, 24), bool), ["environment"],
                       LayerParams(), 0.5, 1, np.zeros((32, 24)))  # fmt: skip
    n = 7
    kns = [Knowledge(n, True, lay, g), Knowledge(n, True, lay, g)]
    kns[1].fast_receive = False
    rng = np.random.default_rng(3)
    for k in range(20):
        args = (
            0.5 * k,
            rng.random((n, n)) < 0.6,
            rng.normal(0, 50, (n, 2)),
            rng.normal(0, 5, (n, 2)),
            rng.integers(-1, 4, (n, 2)),
            rng.integers(-1, 4, (n, 2)),
            rng.integers(0, 6, n).astype(np.int8),
        )
        base = rng.integers(-1, 3, n) if k % 2 else None
        for kn in kns:
            kn.receive(*args, base)
    for name in ("nb_t", "nb_xy", "nb_v", "nb_next", "nb_exch", "nb_mode", "nb_base"):
        np.testing.assert_array_equal(getattr(kns[0], name), getattr(kns[1], name))


def test_footprint_union_kernel_equals_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    """The per-row interval merge of ticks.footprint_union == _footprints + _union_cells:
    overlapping discs, points on cell edges, discs cut by the grid border, drones off."""
    from swarmcity import ticks
    from swarmcity.grid import GridGeometry
    from swarmcity.swarm import footprint_union

    if not ticks.AVAILABLE:
        pytest.skip("numba not installed")
    fine = GridGeometry((-3.0, 5.0), 2.0, (60, 45))
    rng = np.random.default_rng(7)
    lo = np.array([-40.0, -30.0])
    hi = np.array([-3.0 + 120.0 + 30.0, 5.0 + 90.0 + 30.0])
    for it in range(600):
        n = int(rng.integers(0, 12))
        if it % 3 == 0:  # clustered
            pts = rng.uniform(0.0, 100.0, 2) + rng.normal(0.0, 8.0, (n, 2))
        elif it % 3 == 1:  # on cell edges and centres
            pts = np.array([-3.0, 5.0]) + np.round(rng.random((n, 2)) * [120.0, 90.0]) / 2.0
        else:
            pts = lo + rng.random((n, 2)) * (hi - lo)
        who = rng.random(n) < 0.8
        r = [10.0, 2.0, 3.0, 9.999, 0.5, 7.0][it % 6]
        monkeypatch.setattr(swarm_mod, "FAST_PATHS", False)
        ref = footprint_union(fine, pts, r, who)
        monkeypatch.setattr(swarm_mod, "FAST_PATHS", True)
        got = footprint_union(fine, pts, r, who)
        assert got.dtype == np.int64
        np.testing.assert_array_equal(got, ref.astype(np.int64))


def test_exchange_kernels_equal_numpy() -> None:
    """ticks.coincident_rules == avoidance.resolve_coincident and ticks.capture_rules ==
    avoidance_force + capture_goals, on random crowded states (takes, redecisions, captures)."""
    from swarmcity import ticks
    from swarmcity.avoidance import (
        AvoidanceParams,
        ExchangeState,
        avoidance_force,
        capture_goals,
        horizon_s,
        resolution_radius_m,
        resolve_coincident,
    )
    from swarmcity.grid import GridGeometry

    if not ticks.AVAILABLE:
        pytest.skip("numba not installed")
    ap = AvoidanceParams()
    v_n, epoch_s, cell, r_f = 5.0, 0.5, 8.0, 10.0
    coarse = GridGeometry((-4.0, 2.0), cell, (6, 5))
    r_r = resolution_radius_m(ap, v_n, epoch_s)
    h = horizon_s(ap, v_n, cell)
    rng = np.random.default_rng(11)
    n_take = n_red = n_cap = 0
    for it in range(400):
        n = int(rng.integers(2, 9))
        goal = rng.integers(-1, 4, (n, 2))
        nxt = np.where(
            rng.random((n, n, 1)) < 0.5, goal[:, None, :], rng.integers(-1, 4, (n, n, 2))
        )
        nb_exch = rng.integers(-1, 4, (n, n, 2))
        delivered = rng.random((n, n)) < 0.7
        exchanged = rng.random((n, n)) < 0.2
        since = np.where(rng.random((n, n)) < 0.3, rng.choice([0.0, 0.5, 1.5, 2.0], (n, n)), np.nan)
        active = rng.random(n) < 0.8
        t_s = 2.0
        ex = ExchangeState(exchanged, since, rng.integers(-1, 4, (n, 2)))
        co = resolve_coincident(goal, nxt, nb_exch, delivered.T, ex, active, t_s, ap)
        buf = (np.empty((n, 2), np.int64), np.empty(n, bool), np.empty(n, np.int64),
               np.empty(n, bool), np.empty((n, n), bool), np.empty((n, n)))  # fmt: skip
        ticks.coincident_rules(goal, nxt, nb_exch, delivered, exchanged, since, active, t_s,
                               ap.t_c_s - 1e-9, *buf)  # fmt: skip
        g2, took, first, red, listed, since2 = buf
        np.testing.assert_array_equal(g2, co.goal)
        np.testing.assert_array_equal(took, co.took)
        np.testing.assert_array_equal(red, co.redecide)
        np.testing.assert_array_equal(listed, co.state.exchanged)
        np.testing.assert_array_equal(since2, co.state.coincide_since_s)
        np.testing.assert_array_equal(
            first[took], np.argmax(co.state.exchanged & ~exchanged, 1)[took]
        )
        assert (first[~took] == -1).all()
        n_take += int(took.sum())
        n_red += int(red.sum())
        # capture on a crowded state
        est = rng.uniform(0.0, 40.0, (n, 2))
        if it % 4 == 0:
            est[1] = est[0] + rng.normal(0.0, 3.0, 2)
        vel = rng.normal(0.0, 4.0, (n, 2))
        q = est[None, :, :] + rng.normal(0.0, 1.0, (n, n, 2))
        nb_v = vel[None, :, :] + rng.normal(0.0, 1.0, (n, n, 2))
        ok = rng.random((n, n)) < 0.9
        cell_a = coarse.index_of(est)
        goal = cell_a + rng.integers(-1, 2, (n, 2))
        nxt = cell_a[None, :, :] + rng.integers(-1, 2, (n, n, 2))
        active = rng.random(n) < 0.9
        _, fc = avoidance_force(est, vel, q, nb_v, ok, v_n, epoch_s, cell, ap, active)
        ref = capture_goals(est, goal, q, nxt, ok, fc, ex, active, coarse, r_f, v_n, ap)
        captured = np.empty(n, bool)
        partner = np.empty(n, np.int64)
        new_goal = np.empty((n, 2), np.int64)
        listed = exchanged.copy()
        exch_cell = ex.exchanged_next_cell.copy()
        cnt = ticks.capture_rules(
            est, vel, q, nb_v, ok, goal, nxt, active, -4.0, 2.0, cell, ap.capture_factor * r_f,
            v_n, r_r, ap.r_s_m, ap.r_s_m**2, h, captured, partner, new_goal, listed, exch_cell,
        )  # fmt: skip
        assert cnt == int(ref.captured.sum())
        np.testing.assert_array_equal(captured, ref.captured)
        np.testing.assert_array_equal(partner, ref.partner)
        np.testing.assert_array_equal(new_goal, ref.goal)
        np.testing.assert_array_equal(listed, ref.state.exchanged)
        np.testing.assert_array_equal(exch_cell, ref.state.exchanged_next_cell)
        n_cap += cnt
    assert n_take > 20 and n_red > 20 and n_cap > 20, (n_take, n_red, n_cap)


def test_motion_pm_return_carrot_equals_vref() -> None:
    """ticks.motion_pm with ``ret_carrot`` (RETURN carrot towards the base in the kernel) ==
    the reference velocities of control.carrot_velocity to battery.queue_targets' targets,
    bit for bit (including the NaN target of a RETURN agent without base)."""
    from swarmcity import ticks
    from swarmcity.battery import BatteryState, queue_targets
    from swarmcity.control import carrot_velocity
    from swarmcity.params import SwarmParams

    if not ticks.AVAILABLE:
        pytest.skip("numba not available")
    rng = np.random.default_rng(7)
    n = 40
    bases = rng.uniform(-300.0, 300.0, (3, 2))
    pos = rng.uniform(-400.0, 400.0, (n, 2))
    vel = rng.normal(0.0, 3.0, (n, 2))
    err = rng.normal(0.0, 0.5, (n, 2))
    goal = rng.integers(0, 20, (n, 2)).astype(np.int64)
    leg = pos + rng.normal(0.0, 30.0, (n, 2))
    leg[:3] = bases[0]  # degenerate legs (zero leg direction / at the target)
    pos[1] = bases[0] - err[1]
    mode = rng.choice(np.array([0, 1, 3, 5], dtype=np.int8), n)
    mode[:4] = 1
    tb = np.where(mode == 1, rng.integers(0, 3, n), -1).astype(np.int64)
    tb[:3] = 0
    tb[3] = -1
    charge = rng.uniform(0.0, 1.0, n)
    st = BatteryState(charge, tb, np.zeros(n), np.zeros(n))
    bp = SwarmParams().battery
    est = pos + err
    targets, _ = queue_targets(mode, st, est, bases, bp)
    v_n, alpha = 5.0, 2.0
    vref = np.zeros((n, 2))
    ret = mode == 1
    vref[ret] = carrot_velocity(est[ret], leg[ret], targets[ret], v_n, alpha)
    force_rows = np.flatnonzero(rng.random(n) < 0.5).astype(np.int64)
    force = rng.normal(0.0, 2.0, (len(force_rows), 2))
    outs = []
    for ret_carrot, vr in ((False, vref), (True, np.full((n, 2), np.inf))):
        out = (np.empty((n, 2)), np.empty((n, 2)), np.empty(n))
        flag = ticks.motion_pm(
            pos, vel, err, goal, leg, mode, ret_carrot, tb, vr, force_rows, force, -10.0, -20.0,
            25.0, v_n, alpha, 1.5 * v_n, 0.1, 0.6, 0.04, charge, 1e-4, bases, 60.0, 0.2, 1200.0,
            *out,
        )  # fmt: skip
        outs.append((flag, *out))
    assert outs[0][0] == outs[1][0]
    for a, b in zip(outs[0][1:], outs[1][1:], strict=True):
        assert a.tobytes() == b.tobytes()


def test_due_decisions_active_is_sensing() -> None:
    """The ``active`` mask of ticks.due_decisions == modes.is_sensing, for every mode."""
    from swarmcity import ticks
    from swarmcity.modes import is_sensing

    if not ticks.AVAILABLE:
        pytest.skip("numba not available")
    rng = np.random.default_rng(3)
    n = 60
    mode = rng.integers(0, 6, n).astype(np.int8)
    due = np.ones(n, dtype=bool)
    active = rng.random(n) < 0.5
    pos = rng.uniform(0.0, 100.0, (n, 2))
    ticks.due_decisions(
        pos, np.zeros((n, 2)), rng.integers(0, 4, (n, 2)), pos.copy(), rng.random(n) < 0.5,
        mode, 0.0, 0.0, 25.0, 5.0, due, active,
    )  # fmt: skip
    assert np.array_equal(active, is_sensing(mode))
    assert not due[mode != 0].any()
