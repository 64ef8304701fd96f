"""Tests of analysis.metrics, analysis.operations and swarmcity.efficiency (spec metrics.md §7)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis.metrics import (
    age_efficiency,
    eta_max,
    mask_footprint_fraction,
    window_efficiency,
)
from analysis.operations import battery_swaps, queue_waits_s, separation
from analysis.ragged import Ragged
from swarmcity.ages import a_min_s, initial_ages
from swarmcity.efficiency import WindowEfficiency
from swarmcity.grid import GridGeometry, SearchGrid, footprint_cells
from swarmcity.modes import Mode


# ------------------------------------------------------------------ window efficiency
def test_window_efficiency_by_hand() -> None:
    # T_w = 2 s, instants every 1 s: windows [0,2), [2,4); t=4 starts an incomplete window.
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    present = Ragged.from_rows([[0, 1, 2], [1, 2, 3], [0], [0, 4], [0]])
    detected = Ragged.from_rows([[0], [0, 3], [], [4, 4, 9], [0]])
    s = window_efficiency(t, present, detected, window_s=2.0)
    # W0: present {0,1,2,3}, observed {0,3} -> 0.5; W1: present {0,4}, observed {4} (9 absent).
    assert s.start_s.tolist() == [0.0, 2.0]
    assert s.n_present.tolist() == [4, 2]
    assert s.n_observed.tolist() == [2, 1]
    assert s.eta.tolist() == [0.5, 0.5]
    # With an explicit end the third window counts.
    s3 = window_efficiency(t, present, detected, window_s=2.0, t_end_s=6.0)
    assert s3.eta.tolist() == [0.5, 0.5, 1.0]


def _random_case(rng: np.random.Generator, n: int, n_obj: int) -> tuple:
    t = np.arange(n) * 0.5
    pres, det = [], []
    for _ in range(n):
        p = np.flatnonzero(rng.random(n_obj) < 0.7)
        pres.append(p)
        det.append(p[rng.random(len(p)) < 0.1])
    return t, Ragged.from_rows(pres), Ragged.from_rows(det)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 300), w=st.sampled_from([1.0, 2.5, 30.0]))
def test_online_equals_offline(seed: int, n: int, w: float) -> None:
    rng = np.random.default_rng(seed)
    t, pres, det = _random_case(rng, n, 20)
    off = window_efficiency(t, pres, det, window_s=w)
    acc = WindowEfficiency(window_s=w)
    for i in range(n):
        acc.update(t[i], pres.row(i), det.row(i))
    acc.finish()
    on = acc.series
    np.testing.assert_array_equal(on.start_s, off.start_s)
    np.testing.assert_array_equal(on.n_present, off.n_present)
    np.testing.assert_array_equal(on.n_observed, off.n_observed)


def test_all_observed_is_one_and_no_drones_is_zero() -> None:
    rng = np.random.default_rng(1)
    t, pres, _ = _random_case(rng, 240, 30)
    full = window_efficiency(t, pres, pres)
    assert np.all(full.eta == 1.0)
    none = window_efficiency(t, pres, Ragged.from_rows([[]] * 240))
    assert np.all(none.eta == 0.0)
    assert full.eta_mean(t_burn_s=0.0) == 1.0


def test_eta_final_and_mean_window_selection() -> None:
    t = np.arange(0, 3600, 0.5)
    n = len(t)
    pres = Ragged.from_rows([[0, 1]] * n)
    det = Ragged.from_rows([[0] if ti >= 3000 else [] for ti in t])
    s = window_efficiency(t, pres, det)
    assert len(s.eta) == 120
    assert s.eta_final() == pytest.approx(0.5)
    assert s.eta_mean(300.0) == pytest.approx(0.5 * 20 / 110)


def test_window_efficiency_is_fast() -> None:
    import time

    # One hour of 150 cars at 2 Hz.
    n, n_obj = 7200, 150
    rng = np.random.default_rng(0)
    pres = Ragged(np.arange(n + 1, dtype=np.int64) * n_obj, np.tile(np.arange(n_obj), n))
    k = rng.integers(0, 5, size=n)
    det = Ragged(np.r_[0, np.cumsum(k)], rng.integers(0, n_obj, size=int(k.sum())))
    t0 = time.perf_counter()
    s = window_efficiency(np.arange(n) * 0.5, pres, det)
    assert time.perf_counter() - t0 < 1.0
    assert len(s.eta) == 120


# ------------------------------------------------------------------ bound
def test_eta_max() -> None:
    # metrics.md §2: N=10, R_f=10, T_w=30: 0.21 at 5 m/s for A_M ≈ 158 000 m².
    assert eta_max(10, 10.0, 5.0, 30.0, 158_000.0) == pytest.approx(0.21, abs=0.005)
    assert eta_max(10, 10.0, 10.0, 30.0, 300_000.0) == pytest.approx(0.21, abs=0.005)
    assert eta_max(10, 10.0, 5.0, 30.0, 100.0) == 1.0
    mask = np.ones((100, 100), bool)
    assert mask_footprint_fraction(mask, 2.0, 10.0) == pytest.approx(1.0, abs=0.05)
    road = np.zeros((100, 100), bool)
    road[:, 48:52] = True  # an 8 m wide road: a 20 m footprint is ~half on it
    f = mask_footprint_fraction(road, 2.0, 10.0)
    assert 0.3 < f < 0.6


# ------------------------------------------------------------------ information age
def _grid(nx: int, ny: int, k: int = 8) -> SearchGrid:
    fine = GridGeometry((0.0, 0.0), 2.0, (nx, ny))
    return SearchGrid.build(np.ones((nx, ny), bool), fine, 2.0 * k)


def test_initial_efficiency_is_e0() -> None:
    g = _grid(100, 100)
    amin = a_min_s(float(g.flyable.sum()) * 4.0, 10.0, 5.0, 2)
    ages0 = initial_ages(g, amin, 0.6, np.random.default_rng(3))
    t = np.arange(0, 10, 0.5)
    xy = np.full((len(t), 2, 2), 50.0)
    s = age_efficiency(g.fine, g.flyable, ages0, amin, t, xy, np.ones((len(t), 2), bool), 10.0)
    assert s.efficiency[0] == pytest.approx(0.6, abs=1e-12)


def test_static_swarm_ages_at_one_second_per_second() -> None:
    g = _grid(50, 50)
    ages0 = np.zeros(g.fine.shape)
    t = np.arange(0, 100, 0.5)
    xy = np.full((len(t), 1, 2), 50.0)
    s = age_efficiency(g.fine, g.flyable, ages0, 1.0, t, xy, np.ones((len(t), 1), bool), 10.0)
    n_cells = g.flyable.sum()
    n_fp = len(footprint_cells(g.fine, np.array([[50.0, 50.0]]), 10.0))
    # ā(t) = t · (n_cells - n_fp) / n_cells for t > 0: slope 1 s/s outside the footprint.
    slope = np.diff(s.mean_age_s[1:]) / np.diff(s.t_s[1:])
    np.testing.assert_allclose(slope, (n_cells - n_fp) / n_cells, rtol=1e-9)
    np.testing.assert_allclose(s.max_age_s, s.tail_t_s)


def _lane_path(n_lanes: int, lane_m: float, spacing_m: float) -> np.ndarray:
    """Vertices of a boustrophedon over lanes at y = spacing/2 + i*spacing, x in [0, lane]."""
    pts = []
    for i in range(n_lanes):
        y = spacing_m / 2 + i * spacing_m
        xs = (0.0, lane_m) if i % 2 == 0 else (lane_m, 0.0)
        pts += [(xs[0], y), (xs[1], y)]
    return np.array(pts)


def _along(path: np.ndarray, s_m: np.ndarray) -> np.ndarray:
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cum = np.r_[0.0, np.cumsum(seg)]
    x = np.interp(s_m, cum, path[:, 0])
    y = np.interp(s_m, cum, path[:, 1])
    return np.stack([x, y], axis=-1)


def _sweep_efficiency(closed: bool) -> float:
    n_lanes, lane, r_f, v = 4, 800.0, 10.0, 5.0
    g = _grid(int(lane / 2), int(n_lanes * 2 * r_f / 2))
    area = float(g.flyable.sum()) * 4.0
    amin = a_min_s(area, r_f, v, 1)
    path = _lane_path(n_lanes, lane, 2 * r_f)
    if closed:
        path = np.vstack([path, path[:1]])  # return leg to the start
    else:
        path = np.vstack([path, path[::-1][1:]])  # back and forth
    length = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    t = np.arange(0.0, 8 * length / v, 0.5)
    xy = _along(path, (v * t) % length)[:, None, :]
    ages0 = np.full(g.fine.shape, amin / 0.6)
    s = age_efficiency(g.fine, g.flyable, ages0, amin, t, xy, np.ones((len(t), 1), bool), r_f)
    return s.e_mean(t_burn_s=2 * length / v)


def test_closed_circuit_sweep() -> None:
    # metrics.md §7: E ≈ L_lanes/(L_lanes + L_turns + L_return) = 3200/3320 ≈ 0.96.
    assert _sweep_efficiency(closed=True) == pytest.approx(3200 / 3320, abs=0.02)


def test_back_and_forth_sweep() -> None:
    # metrics.md §7: E → 0.75 (times the small turn loss 3200/3260).
    assert _sweep_efficiency(closed=False) == pytest.approx(0.75 * 3200 / 3260, abs=0.02)


# ------------------------------------------------------------------ operations and safety
def test_battery_and_queue() -> None:
    S, Q, L, T = Mode.SURVEY, Mode.QUEUED, Mode.LANDED, Mode.TAKEOFF
    modes = np.array([[S, L], [Q, L], [Q, T], [L, S], [T, S], [S, Q]], dtype=np.int8)
    assert battery_swaps(modes).tolist() == [1, 0]
    assert sorted(queue_waits_s(modes, 0.5).tolist()) == [0.5, 1.0]


def test_separation() -> None:
    pos = np.array([[[0, 0], [0.5, 0], [10, 0]], [[0, 0], [3, 0], [100, 0]]], dtype=float)
    air = np.array([[True, True, True], [True, True, False]])
    s = separation(pos, air, safety_radius_m=5.0)
    assert s.min_distance_m == 0.5
    assert s.collisions == 1
    assert s.violations == 2
    assert s.min_distance_series_m.tolist() == [0.5, 3.0]
    assert math.isinf(separation(pos[:, :1], air[:, :1], 5.0).min_distance_m)
    # per instant: both instants have a pair under R_s (0.5 m, 3 m), one under 1 m
    assert (s.instants_under_safety, s.instants_under_collision) == (2, 1)
    assert math.isnan(s.time_under_safety_s)  # no sampling interval given
    assert separation(pos, air, 5.0, sample_s=0.5).time_under_safety_s == 1.0


def test_log_separation_ignores_landed_lost_and_unknown() -> None:
    """A log's separation: LANDED, LOST, unknown modes (-1) and NaN positions never count."""
    from analysis.operations import log_separation

    S, L, X = Mode.SURVEY, Mode.LANDED, Mode.LOST
    pos = np.array(
        [
            [[0, 0], [0.2, 0], [50, 0]],  # 0 and 1 under 1 m, both SURVEY
            [[0, 0], [0.2, 0], [2, 0]],  # 1 LANDED, 2 at 2 m (under R_s)
            [[0, 0], [0.1, 0], [np.nan, np.nan]],  # 1 LOST, 2 not logged
            [[0, 0], [0.1, 0], [0.3, 0]],  # mode -1 (not yet known) for 1 and 2
        ],
        dtype=float,
    )
    modes = np.array([[S, S, S], [S, L, S], [S, X, S], [S, -1, -1]], dtype=np.int8)
    s = log_separation(modes, pos, 4.0, 0.5)
    assert s.min_distance_m == pytest.approx(0.2)
    assert (s.instants_under_collision, s.instants_under_safety) == (1, 2)
    assert s.time_under_safety_s == 1.0
    assert math.isinf(s.min_distance_series_m[2]) and math.isinf(s.min_distance_series_m[3])
