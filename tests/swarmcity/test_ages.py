"""Tests of swarmcity.ages (metrics.md §1)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmcity.ages import AgeTracker, a_min_s, initial_ages
from swarmcity.grid import GridGeometry, SearchGrid


def _grid(nx: int = 20, ny: int = 12, k: int = 2) -> SearchGrid:
    area = np.ones((nx, ny), dtype=bool)
    area[-3:, :] = False
    return SearchGrid.build(area, GridGeometry((0.0, 0.0), 2.0, (nx, ny)), 2.0 * k)


def test_a_min_city_numbers() -> None:
    assert a_min_s(640_000.0, 10.0, 5.0, 10) == pytest.approx(320.0)
    assert a_min_s(640_000.0, 10.0, 10.0, 10) == pytest.approx(160.0)


def test_initial_ages_mean_and_blocks() -> None:
    g = _grid()
    a0 = initial_ages(g, 100.0, 0.6, np.random.default_rng(1))
    assert a0[g.flyable].mean() == pytest.approx(100.0 / 0.6, rel=1e-12)
    assert np.all(a0[~g.flyable] == 0.0)
    # constant over each search cell that is fully inside
    blk = a0[:2, :2]
    assert np.all(blk == blk[0, 0])


def test_tracker_running_sum_matches_direct() -> None:
    g = _grid()
    rng = np.random.default_rng(2)
    a0 = initial_ages(g, 50.0, 0.6, rng)
    tr = AgeTracker(g.flyable, a0, t0_s=0.0)
    assert tr.mean_age(0.0) == pytest.approx(50.0 / 0.6)
    for k in range(1, 200):
        t = 0.5 * k
        cells = rng.integers(0, g.flyable.size, size=15)
        tr.observe(t, np.concatenate([cells, cells[:3]]))
        ages = tr.ages(t)
        assert tr.mean_age(t) == pytest.approx(ages[g.flyable].mean(), rel=1e-9, abs=1e-9)
    assert tr.max_age(t) == pytest.approx(ages[g.flyable].max())
    assert tr.quantile(t, 0.95) == pytest.approx(np.quantile(ages[g.flyable], 0.95))
    assert np.all(ages[~g.flyable] == 0.0)
