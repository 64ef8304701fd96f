"""Collision avoidance (spec §8; excerpt §12.4): forecast, force, goal exchange, closed loop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from _pairs import avoidance_force, capture_goals, resolve_coincident

from swarmcity import ticks
from swarmcity.avoidance import (
    AvoidanceParams,
    CaptureResult,
    ExchangeState,
    clear_lists,
    exchange_init,
    horizon_s,
    resolution_radius_m,
)
from swarmcity.control import ControlParams, cap_speed, carrot_velocity, drive, pid_init
from swarmcity.forces import closest_approach
from swarmcity.grid import MOORE, GridGeometry
from swarmcity.models import VehicleParams, make_vehicle

V_N, T_B, L_S, R_F, DT = 5.0, 0.5, 16.0, 10.0, 0.1
COARSE = GridGeometry((0.0, 0.0), L_S, (12, 6))


def test_radii() -> None:
    p = AvoidanceParams()
    assert resolution_radius_m(p, V_N, T_B) == pytest.approx(16.5)  # default k_r = 5
    spec = dataclasses.replace(p, k_r=2.5)
    assert resolution_radius_m(spec, V_N, T_B) == pytest.approx(10.25)  # spec Eq. 12.30 reading
    assert horizon_s(p, V_N, L_S) == pytest.approx(3.2)


def test_forecast_cases() -> None:
    p = np.array([[0.0, 0.0]] * 4)
    v = np.array([[5.0, 0.0]] * 4)
    q = np.array([[10.0, 0.0], [9.0, 3.0], [8.0, 5.0], [-8.0, 0.0]])
    vb = np.array([[-5.0, 0.0], [-5.0, 0.0], [-5.0, 0.0], [0.0, 0.0]])
    # one pair per row: agent i vs neighbour i (shape (N, N, 2) with only the diagonal used)
    qq = np.broadcast_to(q[:, None, :], (4, 4, 2)).copy()
    vv = np.broadcast_to(vb[:, None, :], (4, 4, 2)).copy()
    known = np.zeros((4, 4), bool)
    known[0, 1] = known[1, 2] = known[2, 3] = known[3, 0] = True
    # remap: agent a sees the row-a neighbour data in column known
    for a, b in [(0, 1), (1, 2), (2, 3), (3, 0)]:
        qq[a, b], vv[a, b] = q[a], vb[a]
    spec = AvoidanceParams(k_r=2.5)  # R_r = 10.25 m, t_h = l_s/V_n = 3.2 s
    _, conflict = avoidance_force(p, v, qq, vv, known, V_N, T_B, L_S, spec)
    assert conflict[0, 1] and conflict[1, 2]
    assert not conflict[2, 3]  # passes at 5 m
    assert not conflict[3, 0]  # separating (neighbour behind)
    assert conflict.sum() == 2 and not conflict.diagonal().any()
    # the numbers of Eqs. 12.31-12.35 by hand: r = q - p, V = v_a - v_b = (10, 0), R_s = 4
    dist, d_min, t_col = closest_approach(10.0, 0.0, 10.0, 0.0, 4.0, 16.0)
    assert (dist, d_min) == (10.0, 0.0) and t_col == pytest.approx((10 - 4) / 10)
    dist, d_min, t_col = closest_approach(9.0, 3.0, 10.0, 0.0, 4.0, 16.0)  # s = 9
    assert d_min == pytest.approx(3.0) and t_col == pytest.approx((9 - np.sqrt(7)) / 10)
    _, d_min, t_col = closest_approach(8.0, 5.0, 10.0, 0.0, 4.0, 16.0)
    assert d_min == pytest.approx(5.0) and t_col == np.inf  # never within R_s
    _, d_min, t_col = closest_approach(-8.0, 0.0, 5.0, 0.0, 4.0, 16.0)
    assert d_min == np.inf and t_col == np.inf  # separating
    assert closest_approach(3.0, 0.0, 0.0, 0.0, 4.0, 16.0)[2] == 0.0  # inside R_s


def test_force_antisymmetric_and_sideways() -> None:
    pos = np.array([[0.0, 0.0], [6.0, 0.0]])
    vel = np.array([[5.0, 0.0], [-5.0, 0.0]])
    p = AvoidanceParams()
    fa, conflict = avoidance_force(pos, vel, pos, vel, None, V_N, T_B, L_S, p)
    assert conflict[0, 1] and conflict[1, 0]
    assert np.allclose(fa[0], -fa[1])  # F_B = −F_A
    mag = V_N * p.alpha_c * (1 - 6 / 8) ** 2  # Eq. 12.36 with ρ0 = 8 m
    assert np.allclose(fa[0], mag * np.array([-1.0, 1.0]))  # back and to the left (sign(0)=+1)
    off, _ = avoidance_force(pos, vel, pos, vel, None, V_N, T_B, L_S, AvoidanceParams(False))
    assert not off.any()
    # no force beyond ρ0 = 8 m even in conflict
    far = np.array([[0.0, 0.0], [9.0, 0.0]])
    f_far, c_far = avoidance_force(far, vel, far, vel, None, V_N, T_B, L_S, p)
    assert c_far[0, 1] and not f_far.any()


def _closed_loop(
    model_name: str,
    enabled: bool,
    seed: int = 0,
    t_end_s: float = 20.0,
    exchange: bool = True,
    lateral_m: float = 0.0,
    b_start_m: float = 112.0,
    k_r: float | None = None,
) -> float:
    """Two drones flying head-on along a row of search cells; returns the minimum distance.

    Self-contained harness of the whole §8 loop: epoch snapshots (2 Hz) with extrapolation,
    carrot tracking (Eq. 12.28), forecast + virtual force, capture and coincident rules at
    epochs, cap 1.5 V_n, PID + vehicle model at 10 Hz. The goals of the two drones never
    coincide (b_start_m = 112 or 100-116); k_r None = the AvoidanceParams default (5, R_r =
    16.5 m): with the spec's k_r = 2.5 (R_r = 10.25 m) the capture comes too late for models
    B/Bn (see report_head_on).
    """
    ap = AvoidanceParams(enabled=enabled, exchange=exchange)
    if k_r is not None:
        ap = dataclasses.replace(ap, k_r=k_r)
    cp = ControlParams()
    model = make_vehicle(VehicleParams(model=model_name), 2, np.random.default_rng(seed))
    goal = np.array([[2, 2], [6, 2]])
    step = np.array([1, -1])  # direction along I
    w1 = np.array([[24.0, 40.0], [b_start_m, 40.0 + lateral_m]])
    vs = model.init_state(w1, DT, np.array([[V_N, 0.0], [-V_N, 0.0]]))
    pid = pid_init(2)
    ex = exchange_init(2)
    snap_p, snap_v, snap_t, snap_g, snap_e = vs.pos_m, vs.vel_m_s, 0.0, goal, ex.exchanged_next_cell
    d_min = np.inf
    for k in range(int(t_end_s / DT)):
        t = k * DT
        epoch = k % round(T_B / DT) == 0
        if epoch:
            snap_p, snap_v, snap_t = vs.pos_m.copy(), vs.vel_m_s.copy(), t
            snap_g, snap_e = goal.copy(), ex.exchanged_next_cell.copy()
        q = snap_p + snap_v * min(t - snap_t, 2.0)
        fa, _ = avoidance_force(vs.pos_m, vs.vel_m_s, q, snap_v, None, V_N, T_B, L_S, ap)
        if epoch and enabled and exchange:
            co = resolve_coincident(
                goal, snap_g, snap_e, np.ones((2, 2), bool), ex, np.ones(2, bool), t, ap
            )
            moved = co.took | co.redecide
            w1 = np.where(moved[:, None], vs.pos_m, w1)
            goal, ex = co.goal, co.state
            cap = capture_goals(
                vs.pos_m, vs.vel_m_s, goal, q, snap_v, snap_g, None, ex, np.ones(2, bool),
                COARSE, R_F, V_N, T_B, ap,
            )  # fmt: skip
            changed = cap.captured | co.took
            cell = COARSE.index_of(vs.pos_m)
            new_dir = np.sign(cap.goal[:, 0] - cell[:, 0])
            step = np.where(changed, np.where(new_dir != 0, new_dir, -step), step)
            w1 = np.where(cap.captured[:, None], vs.pos_m, w1)
            goal, ex = cap.goal, cap.state
        c_g = COARSE.centre_of(goal)
        reached = (np.linalg.norm(vs.pos_m - c_g, axis=1) < 0.3 * L_S) | (
            np.sum((vs.pos_m - c_g) * (c_g - w1), axis=1) > 0
        )
        if reached.any():
            w1 = np.where(reached[:, None], c_g, w1)
            goal = np.where(reached[:, None], goal + np.stack([step, 0 * step], 1), goal)
            ex = clear_lists(ex, reached)
        v_c = carrot_velocity(vs.pos_m, w1, COARSE.centre_of(goal), V_N, cp.alpha_t_per_m)
        vs, pid = drive(model, vs, pid, cap_speed(v_c + fa, cp.speed_cap * V_N), DT, cp)
        d_min = min(d_min, float(np.linalg.norm(vs.pos_m[0] - vs.pos_m[1])))
    return d_min


@pytest.mark.parametrize("model_name", ["PM", "B", "Bn"])
def test_head_on_avoidance_keeps_safety_radius(model_name: str) -> None:
    r_s = AvoidanceParams().r_s_m
    on = _closed_loop(model_name, True)
    off = _closed_loop(model_name, False)
    assert on >= r_s, f"{model_name}: min distance {on:.2f} m with avoidance"
    assert off < r_s, f"{model_name}: min distance {off:.2f} m without avoidance"


def test_head_on_offsets_and_seeds() -> None:
    for seed in range(2):
        for lateral in (0.0, 1.0, -2.0):
            for b_start in (100.0, 104.0, 108.0, 112.0):
                d = _closed_loop("Bn", True, seed=seed, lateral_m=lateral, b_start_m=b_start)
                assert d >= 4.0, (seed, lateral, b_start, d)


def test_capture_swaps_goals_once() -> None:
    pos = np.array([[28.0, 40.0], [36.0, 40.0]])  # cells (1, 2) and (2, 2), 8 m apart
    vel = np.array([[5.0, 0.0], [-5.0, 0.0]])
    goal = np.array([[3, 2], [0, 2]])
    ap = AvoidanceParams()
    ex = exchange_init(2)

    def capture(goal: np.ndarray, ex: ExchangeState, active: np.ndarray) -> CaptureResult:
        return capture_goals(
            pos, vel, goal, pos, vel, goal, None, ex, active, COARSE, R_F, V_N, T_B, ap
        )

    cap = capture(goal, ex, np.ones(2, bool))
    # A's goal (3,2) is not adjacent to... B's cell (2,2): adjacent, saving positive
    assert cap.captured.all()
    assert np.array_equal(cap.goal, goal[::-1])
    assert np.array_equal(cap.state.exchanged_next_cell, goal)
    assert cap.state.exchanged[0, 1] and cap.state.exchanged[1, 0]
    # already in the list: no second capture
    again = capture(cap.goal, cap.state, np.ones(2, bool))
    assert not again.captured.any()
    # inactive (e.g. RETURN) agents never capture
    none = capture(goal, ex, np.zeros(2, bool))
    assert not none.captured.any()


def test_coincident_takes_exchanged_cell() -> None:
    """A captured B's goal; B sees the coincidence and takes A's exchanged_next_cell."""
    goal = np.array([[4, 2], [4, 2]])  # A (0) already took (4, 2); B (1) still heads there
    exch = np.array([[5, 2], [-1, -1]])
    ex = exchange_init(2)
    co = resolve_coincident(
        goal, goal, exch, np.ones((2, 2), bool), ex, np.ones(2, bool), 0.0, AvoidanceParams()
    )
    assert co.took[1] and not co.took[0]
    assert np.array_equal(co.goal[1], [5, 2]) and np.array_equal(co.goal[0], [4, 2])
    assert co.state.exchanged[1, 0]


def test_coincident_goals_resolve_within_t_c() -> None:
    """Same goal, no exchanged cell: the higher id decides again after T_c, the lower keeps."""
    ap = AvoidanceParams()
    goal = np.array([[4, 2], [4, 2], [1, 1]])
    exch = np.full((3, 2), -1)
    ex = exchange_init(3)
    received = np.ones((3, 3), bool)
    resolved_at = None
    for k in range(10):
        t = 10.0 + k * T_B
        co = resolve_coincident(goal, goal, exch, received, ex, np.ones(3, bool), t, ap)
        assert not co.redecide[0] and not co.redecide[2]  # lower id keeps its goal
        ex = co.state
        if co.redecide[1]:
            resolved_at = t - 10.0
            # the candidates of the new decision: N8(cell of p̂ = (4, 2)) without g (spec §8.3)
            cells = np.empty((1, 8, 2), np.int64)
            ok = np.empty((1, 8), bool)
            moore = np.ascontiguousarray(MOORE, dtype=np.int64)
            ticks.decide_prep(
                np.array([[4, 2]]), goal[1:2].astype(np.int64), True, np.ones((12, 6), bool),
                moore, 0.0, 0.0, L_S, cells, ok, np.empty((1, 2)), np.empty((1, 8, 2)),
            )  # fmt: skip
            assert ok[0].sum() == 8 and not any(np.array_equal(c, goal[1]) for c in cells[0])
            choice = cells[0][0]
            goal = goal.copy()
            goal[1] = choice
            ex = clear_lists(ex, co.redecide)
            break
    assert resolved_at is not None and resolved_at <= ap.t_c_s + 1e-9
    co = resolve_coincident(goal, goal, exch, received, ex, np.ones(3, bool), 20.0, ap)
    assert not co.redecide.any() and np.isnan(co.state.coincide_since_s).all()


def test_lost_message_keeps_timer_and_cleared_when_seen_apart() -> None:
    ap = AvoidanceParams()
    goal = np.array([[4, 2], [4, 2]])
    exch = np.full((2, 2), -1)
    ex = exchange_init(2)
    co = resolve_coincident(goal, goal, exch, np.ones((2, 2), bool), ex, np.ones(2, bool), 0.0, ap)
    assert co.state.coincide_since_s[1, 0] == 0.0
    lost = np.eye(2, dtype=bool)
    co = resolve_coincident(goal, goal, exch, lost, co.state, np.ones(2, bool), 0.5, ap)
    assert co.state.coincide_since_s[1, 0] == 0.0
    other = np.array([[4, 2], [3, 3]])
    co = resolve_coincident(
        other, other, exch, np.ones((2, 2), bool), co.state, np.ones(2, bool), 1.0, ap
    )
    assert np.isnan(co.state.coincide_since_s[1, 0]) and not co.redecide.any()


def report_head_on() -> dict[str, float]:
    """Measured minimum distances (m), for the record (not a test)."""
    out = {}
    for m in ("PM", "B", "Bn"):
        out[f"{m} full"] = _closed_loop(m, True)
        out[f"{m} force only"] = _closed_loop(m, True, exchange=False)
        out[f"{m} off"] = _closed_loop(m, False)
        out[f"{m} full, same goal cell"] = _closed_loop(m, True, b_start_m=120.0)
        out[f"{m} full, spec default k_r=2.5"] = _closed_loop(m, True, k_r=2.5)
    return out
