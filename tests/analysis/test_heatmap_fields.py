"""Tests of analysis.heatmap (metrics.md §3, §7) and analysis.fields."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.fields import field_score, reconstruct_field
from analysis.heatmap import (
    comparison_cells,
    heat_score,
    observed_density,
    rebuild_s2,
    reconstruction,
    truth_density,
)
from analysis.ragged import Ragged
from swarmcity.grid import GridGeometry, SearchGrid


def _grid() -> tuple[SearchGrid, np.ndarray]:
    fine = GridGeometry((0.0, 0.0), 2.0, (80, 80))
    grid = SearchGrid.build(np.ones((80, 80), bool), fine, 16.0)
    road = np.zeros((80, 80), bool)
    road[:, 38:42] = True  # vertical road, 8 m wide
    road[18:22, :] = True  # horizontal road
    return grid, road


def test_comparison_cells() -> None:
    grid, road = _grid()
    area, comp = comparison_cells(grid, road)
    assert area.shape == (10, 10)
    # The vertical road straddles search columns 4 and 5 (2 fine columns each: 2*8*4 m²).
    assert area[0, 4] == pytest.approx(64.0)
    assert area[0, 2] == pytest.approx(0.0)
    assert comp.sum() == 28  # two columns + one row of search cells, sharing two
    assert np.all(area[~comp] < 0.1 * 256)


def test_heat_score_identity_and_monotone() -> None:
    rng = np.random.default_rng(0)
    g = rng.random((10, 10))
    cells = rng.random((10, 10)) < 0.5
    s = heat_score(g, g, cells)
    assert s.q == pytest.approx(1.0)
    assert s.n_cells == int(cells.sum())
    assert heat_score(np.exp(3 * g) + 7, g, cells).q == pytest.approx(1.0)
    assert heat_score(-g, g, cells).q == pytest.approx(-1.0)
    assert math.isnan(heat_score(np.ones((10, 10)), g, cells).q)


def test_heat_score_random_is_near_zero() -> None:
    rng = np.random.default_rng(1)
    qs = [
        heat_score(rng.random((30, 30)), rng.random((30, 30)), np.ones((30, 30), bool)).q
        for _ in range(20)
    ]
    assert abs(np.mean(qs)) < 0.03
    assert np.max(np.abs(qs)) < 0.15


def _traffic(grid: SearchGrid, road: np.ndarray, n_t: int, seed: int) -> tuple:
    """Cars on the road, denser in the upper half of the vertical road."""
    rng = np.random.default_rng(seed)
    cells = np.argwhere(road)
    w = np.where(cells[:, 1] > 40, 5.0, 1.0) * np.where(cells[:, 0] < 30, 2.0, 1.0)
    w /= w.sum()
    rows = []
    for _ in range(n_t):
        pick = cells[rng.choice(len(cells), size=30, p=w)]
        rows.append(grid.fine.centre_of(pick) + rng.uniform(-0.9, 0.9, (30, 2)))
    return np.arange(n_t) * 0.5, Ragged.from_rows(rows, dtype=np.float64, width=2)


def test_truth_density_and_observed_estimator() -> None:
    grid, road = _grid()
    area, comp = comparison_cells(grid, road)
    t, pos = _traffic(grid, road, 400, 2)
    g = truth_density(grid, area, t, pos)
    # Total density integrates back to 30 cars per instant.
    assert np.nansum(g * area) == pytest.approx(30.0)
    # Drones that see everything: R^obs (detections/observed area) equals G on the mask cells.
    xy = np.array([[[x, y] for x in range(8, 160, 16) for y in range(8, 160, 16)]] * len(t), float)
    sens = np.ones(xy.shape[:2], bool)
    r_obs, obs_area = observed_density(grid, road, t, xy, sens, 12.0, pos)
    assert obs_area[comp].min() > 0
    np.testing.assert_allclose(r_obs[comp], g[comp], rtol=1e-9)
    assert heat_score(r_obs, g, comp).q == pytest.approx(1.0)


def test_rebuild_s2_suppression_and_score() -> None:
    fine = GridGeometry((0.0, 0.0), 2.0, (50, 50))
    t = np.array([0.0, 1.0, 20.0])
    det = Ragged.from_rows(
        [[[10, 10], [12, 10], [40, 40]], [[11, 11]], [[10, 10]]], dtype=np.float64, width=2
    )
    s2 = rebuild_s2(fine, t, det, r_cars_m=5.0, dt_cars_s=10.0)
    # Accepted: (10,10)@0, (40,40)@0, (10,10)@20; rejected: (12,10)@0 and (11,11)@1.
    assert s2.sum() == pytest.approx(3.0)
    assert s2[5, 5] == pytest.approx(2 / 9)
    # The swarm's rule at the edges (swarmcity.knowledge.suppress): a source exactly R_cars away,
    # or exactly dt_cars old, does not suppress. Accepted: (10,10)@0, (15,10)@0 (5 m away),
    # (10,10)@10 (the first is 10 s old); rejected: (14,10)@0 (4 m from (10,10)), (14,10)@19.5
    # (4 m from (10,10)@10, 9.5 s old).
    det = Ragged.from_rows(
        [[[10, 10], [15, 10], [14, 10]], [[10, 10]], [[14, 10]]], dtype=np.float64, width=2
    )
    s2 = rebuild_s2(fine, np.array([0.0, 10.0, 19.5]), det, r_cars_m=5.0, dt_cars_s=10.0)
    assert s2.sum() == pytest.approx(3.0)
    # A rebuilt map from dense detections ranks the cells like the truth.
    grid, road = _grid()
    area, comp = comparison_cells(grid, road)
    t, pos = _traffic(grid, road, 2000, 3)
    s2 = rebuild_s2(grid.fine, t, pos, r_cars_m=2.0, dt_cars_s=1.0)
    q = heat_score(reconstruction(grid, s2, area), truth_density(grid, area, t, pos), comp)
    assert q.q > 0.6


def test_field_reconstruction() -> None:
    geom = GridGeometry((0.0, 0.0), 10.0, (40, 30))
    xs, ys = geom.centres()
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    truth = 20 + 0.01 * gx - 0.02 * gy  # linear: reproduced exactly by linear interpolation
    # Perfect sampling: every cell centre sampled.
    est = reconstruct_field(geom, np.stack([gx.ravel(), gy.ravel()], 1), truth.ravel())
    s = field_score(est, truth)
    assert s.rmse == pytest.approx(0.0, abs=1e-9)
    assert s.pearson == pytest.approx(1.0)
    # Sparse samples of a smooth field: small error, high correlation.
    smooth = 20 + 3 * np.sin(gx / 120) * np.cos(gy / 90)
    rng = np.random.default_rng(0)
    pick = rng.choice(gx.size, 150, replace=False)
    pts = np.stack([gx.ravel()[pick], gy.ravel()[pick]], 1)
    est = reconstruct_field(geom, pts, smooth.ravel()[pick])
    s = field_score(est, smooth)
    assert s.rmse < 0.3 * s.truth_std
    assert s.spearman > 0.9
    assert np.isnan(reconstruct_field(geom, np.zeros((0, 2)), np.zeros(0))).all()
