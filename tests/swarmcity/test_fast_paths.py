"""The fused kernels against references computed in the test from the spec's formulas."""

from __future__ import annotations

import numpy as np

from swarmcity.layers import add_sources, build_layers, epoch_update
from swarmcity.params import LayerParams
from swarmcity.pheromone import consume


def test_sparse_epoch_update_equals_dense_masks() -> None:
    """Sparse epoch_update == the dense mask algebra of spec §5.3 written out in the test
    (S^eff = S (1 - H), consumption on E, sources); incremental means exact. At the defaults
    environment/P steps every 3 epochs (D_P = 0.5, spec §5.2) and traffic/L1 and L2 every
    epoch (D_road = D2 = 1): the reference keeps per cell and epoch of the
    step a production weight (0 where held, times c for a consumption at or after it) and
    steps with S * mean weight."""
    from swarmcity.grid import GridGeometry, SearchGrid

    g = SearchGrid.build(np.ones((32, 24), bool), GridGeometry((0.0, 0.0), 2.0, (32, 24)), 8.0)
    road = np.zeros(g.fine.shape, bool)
    road[:, 8:12] = True
    rng = np.random.default_rng(0)
    a0 = rng.uniform(0, 50, g.fine.shape)
    lp = LayerParams()
    dense = build_layers(g, road, road, ["traffic", "environment"], lp, 0.5, 2, a0)
    sparse = build_layers(g, road, road, ["traffic", "environment"], lp, 0.5, 2, a0)
    periods = {d.name: d.period for d in dense.defs}
    assert periods == {"environment/P": 3, "traffic/L1": 1, "traffic/L2": 1}
    weights = {n: np.ones((w, 2, *g.fine.shape)) for n, w in periods.items()}
    f_prev = np.zeros((2, *g.fine.shape), bool)
    for epoch in range(31):
        f = rng.random((2, *g.fine.shape)) < 0.05
        src = {"traffic/S2": [rng.integers(0, 24, (2, 2)), np.zeros((0, 2), np.int64)]}
        # reference: the whole-grid boolean algebra of spec §5.3 (double-buffer kernel)
        held, entry = f_prev & f, f & ~f_prev
        for d in dense.defs:
            w, e = d.period, epoch % d.period + 1
            wt = weights[d.name]
            wt[e - 1][held] = 0.0
            if e == w:
                s = dense.s2[d.s2_name] if d.s2_name is not None else d.source
                d.op(dense.phi[d.name], s * wt.sum(axis=0) / w)
                wt[...] = 1.0
            consume(dense.phi[d.name], entry, d.delta)
            if e < w:
                wt[:e][np.broadcast_to(entry, wt[:e].shape)] *= 1.0 - d.delta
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


def _brute_footprint(fine: object, pts: np.ndarray, r: float) -> np.ndarray:
    """Flat fine cells whose centres lie within r of a point, by testing every cell."""
    xs, ys = fine.centres()
    mask = np.zeros(fine.shape, dtype=bool)
    for px, py in pts:
        if np.isfinite(px) and np.isfinite(py):
            mask |= (xs[:, None] - px) ** 2 + (ys[None, :] - py) ** 2 <= r**2
    return np.flatnonzero(mask)


def test_footprint_kernel_equals_every_cell_tested() -> None:
    """footprints.footprint_rows_kernel (per-row intervals, merged) == the cells whose centres
    lie within R_f of a point, each cell tested (spec §2): overlapping discs, points on cell
    edges, discs cut by the grid border, drones off, non-finite points; one set
    (``footprint_union``) and many sets at once (``grid.footprint_cells_rows``)."""
    from swarmcity.grid import GridGeometry, footprint_cells_rows
    from swarmcity.swarm import footprint_union

    fine = GridGeometry((-3.0, 5.0), 2.0, (60, 45))
    rng = np.random.default_rng(7)
    lo = np.array([-40.0, -30.0])
    hi = np.array([-3.0 + 120.0 + 30.0, 5.0 + 90.0 + 30.0])
    for it in range(300):
        n = int(rng.integers(0, 12))
        if it % 3 == 0:  # clustered
            pts = rng.uniform(0.0, 100.0, 2) + rng.normal(0.0, 8.0, (n, 2))
        elif it % 3 == 1:  # on cell edges and centres
            pts = np.array([-3.0, 5.0]) + np.round(rng.random((n, 2)) * [120.0, 90.0]) / 2.0
        else:
            pts = lo + rng.random((n, 2)) * (hi - lo)
        who = rng.random(n) < 0.8
        r = [10.0, 2.0, 3.0, 9.999, 0.5, 7.0][it % 6]
        got = footprint_union(fine, pts, r, who)
        assert got.dtype == np.int64
        np.testing.assert_array_equal(got, _brute_footprint(fine, pts[who], r))
        if n:
            pts[rng.random(n) < 0.1] = np.nan
        rows = rng.integers(0, 3, n)
        off, cells = footprint_cells_rows(fine, pts, rows, 3, r)
        for k in range(3):
            ref = _brute_footprint(fine, pts[rows == k], r)
            np.testing.assert_array_equal(cells[off[k] : off[k + 1]], ref)


def _record(**over: float | bool) -> np.ndarray:
    from swarmcity import ticks

    fields = dict(
        origin_x_m=-10.0, origin_y_m=-20.0, cell_m=25.0, r_dec_m=5.0, v_n_m_s=5.0,
        alpha_t_per_m=2.0, v_max_m_s=7.5, dt_s=0.1, integrate_pm=True, zoh_a=0.6,
        zoh_gain_s=0.04, fused_battery=True, charge_per_tick=1e-4, reserve_s=60.0,
        one_plus_margin=1.2, endurance_s=1200.0,
    )  # fmt: skip
    fields.update(over)
    return ticks.tick_record(**fields)


def test_motion_tick_return_carrot_equals_vref() -> None:
    """ticks.motion_tick with ``ret_carrot`` (RETURN carrot towards the base in the kernel) ==
    the reference velocities of control.carrot_velocity to battery.queue_targets' targets,
    bit for bit (including the NaN target of a RETURN agent without base)."""
    from swarmcity import ticks
    from swarmcity.battery import BatteryState, queue_targets
    from swarmcity.control import carrot_velocity
    from swarmcity.params import SwarmParams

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
    goal_m = np.full((n, 2), np.nan)
    outs = []
    for ret_carrot, vr in ((False, vref), (True, np.full((n, 2), np.inf))):
        out = (np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2)), np.empty(n))
        flag = ticks.motion_tick(
            pos, vel, err, goal, goal_m, leg, mode, ret_carrot, tb, vr, force_rows, force,
            charge, bases, _record(), *out,
        )  # fmt: skip
        outs.append((flag, *out))
    assert outs[0][0] == outs[1][0]
    for a, b in zip(outs[0][1:], outs[1][1:], strict=True):
        assert a.tobytes() == b.tobytes()


def test_motion_tick_by_hand() -> None:
    """One SURVEY drone on a leg along +x at V_n, PM with τ = 1 s (spec §7.1, §7.3, §9): the
    carrot is V_n along the leg; the ZOH step and the time drain worked out by hand; a held
    (LANDED) drone keeps its place with velocity 0; a model other than PM gets the command
    only; a waypoint replaces the cell centre."""
    import math

    from swarmcity import ticks

    dt, tau = 0.1, 1.0
    a = math.exp(-dt / tau)
    fields = dict(
        origin_x_m=0.0, origin_y_m=0.0, cell_m=10.0, zoh_a=a, zoh_gain_s=tau * (1 - a),
        charge_per_tick=dt / 1000.0, endurance_s=1000.0, reserve_s=0.0, one_plus_margin=1.0,
    )  # fmt: skip
    rec = _record(**fields)
    pos = np.array([[5.0, 5.0], [50.0, 50.0]])
    vel = np.array([[1.0, 0.0], [2.0, 2.0]])
    goal = np.array([[3, 0], [0, 0]], dtype=np.int64)  # centre (35, 5): straight ahead
    leg = np.array([[5.0, 5.0], [0.0, 0.0]])
    mode = np.array([0, 3], dtype=np.int8)  # SURVEY, LANDED
    bases = np.array([[5.0, 5.0]])
    charge = np.array([0.5, 0.5])

    def run(rec: np.ndarray, goal_m: np.ndarray) -> tuple:
        out = (np.empty((2, 2)), np.empty((2, 2)), np.empty((2, 2)), np.empty(2))
        flag = ticks.motion_tick(
            pos, vel, np.zeros((2, 2)), goal, goal_m, leg, mode, True, np.full(2, -1),
            np.zeros((2, 2)), np.zeros(0, np.int64), np.zeros((0, 2)), charge, bases, rec, *out,
        )  # fmt: skip
        return flag, *out

    flag, v_cmd, p_out, v_out, c_out = run(rec, np.full((2, 2), np.nan))
    assert flag == 1  # a LANDED agent: the caller runs the battery logic
    np.testing.assert_allclose(v_cmd, [[5.0, 0.0], [0.0, 0.0]], atol=1e-12)
    # x + w dt + (v - w) tau (1 - a), w + (v - w) a with w = 5, v = 1
    np.testing.assert_allclose(p_out[0], [5.0 + 0.5 - 4.0 * (1 - a), 5.0], rtol=1e-12)
    np.testing.assert_allclose(v_out[0], [5.0 - 4.0 * a, 0.0], rtol=1e-12)
    np.testing.assert_array_equal(p_out[1], pos[1])
    np.testing.assert_array_equal(v_out[1], [0.0, 0.0])
    np.testing.assert_allclose(c_out, [0.5 - 1e-4, 0.5], rtol=1e-12)
    flag, v_cmd2, *_ = run(_record(**fields, integrate_pm=False), np.full((2, 2), np.nan))
    assert flag == 1  # no fused battery
    np.testing.assert_array_equal(v_cmd2, v_cmd)
    wp = np.array([[5.0, 45.0], [np.nan, np.nan]])  # waypoint straight up: V_n along +y
    _, v_cmd3, *_ = run(rec, wp)
    np.testing.assert_allclose(v_cmd3[0], [0.0, 5.0], atol=1e-12)


def test_due_decisions_active_is_sensing() -> None:
    """The ``active`` mask of ticks.due_decisions == modes.is_sensing, for every mode."""
    from swarmcity import ticks
    from swarmcity.modes import is_sensing

    rng = np.random.default_rng(3)
    n = 60
    mode = rng.integers(0, 6, n).astype(np.int8)
    due = np.ones(n, dtype=bool)
    active = rng.random(n) < 0.5
    pos = rng.uniform(0.0, 100.0, (n, 2))
    rec = _record(origin_x_m=0.0, origin_y_m=0.0, cell_m=25.0, r_dec_m=5.0)
    ticks.due_decisions(
        pos, np.zeros((n, 2)), rng.integers(0, 4, (n, 2)), np.full((n, 2), np.nan), pos.copy(),
        rng.random(n) < 0.5, mode, rec, due, active,
    )  # fmt: skip
    assert np.array_equal(active, is_sensing(mode))
    assert not due[mode != 0].any()
