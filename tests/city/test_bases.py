"""Automatic bases on a user's network: k-medoids of the road cells (city/bases.py)."""

from __future__ import annotations

import numpy as np
import pytest

from city.bases import road_medoids
from swarmcity.errors import CityBuildError
from swarmcity.grid import GridGeometry


def _far_from_roads(road: np.ndarray, geom: GridGeometry, bases: np.ndarray) -> float:
    """The largest distance, m, of a road cell to its nearest base."""
    xs, ys = geom.centres()
    ii, jj = np.nonzero(road)
    pts = np.column_stack([xs[ii], ys[jj]])
    return float(np.min(np.linalg.norm(pts[:, None] - bases[None], axis=-1), axis=1).max())


def test_medoids_find_separate_road_clusters() -> None:
    # three separate towns joined by nothing: one base each, on a road cell of that town
    geom = GridGeometry((0.0, 0.0), 2.0, (500, 400))
    road = np.zeros(geom.shape, dtype=bool)
    road[20:60, 30] = True  # town A: a street near the lower-left corner
    road[400:480, 300:303] = True  # town B: far upper right
    road[250, 50:120] = True  # town C: a street along y
    bases = road_medoids(road, geom, 3)
    idx = geom.index_of(bases)
    assert road[idx[:, 0], idx[:, 1]].all()  # medoids are road cells
    towns = sorted(int(i > 300) * 2 + int(100 < i < 300) for i, _ in idx)
    assert towns == [0, 1, 2]
    # no road farther from a base than the half diagonal of the largest town (80 x 3 cells of
    # 2 m: half of 160 m by 6 m, plus one cell for the medoid's place)
    assert _far_from_roads(road, geom, bases) <= np.hypot(80.0, 3.0) + 2.0


def test_medoids_beat_a_lattice_over_the_box() -> None:
    # roads only along the left and bottom edges of a large box: a lattice over the box leaves
    # them far from every base; the medoids stay on them
    geom = GridGeometry((0.0, 0.0), 2.0, (600, 600))
    road = np.zeros(geom.shape, dtype=bool)
    road[:, 5] = True
    road[5, :] = True
    bases = road_medoids(road, geom, 4)
    fx = (np.arange(4) % 2 + 0.5) / 2 * 1200.0
    fy = (np.arange(4) // 2 + 0.5) / 2 * 1200.0
    lattice = np.stack([fx, fy], axis=1)
    assert _far_from_roads(road, geom, bases) < _far_from_roads(road, geom, lattice)
    assert np.all(np.min(bases, axis=1) < 20.0)  # every base sits on one of the two roads


def test_medoids_are_deterministic_and_need_roads() -> None:
    geom = GridGeometry((0.0, 0.0), 2.0, (100, 100))
    rng = np.random.default_rng(0)
    road = rng.random(geom.shape) < 0.05
    assert np.array_equal(road_medoids(road, geom, 5), road_medoids(road, geom, 5))
    assert road_medoids(road, geom, 5).shape == (5, 2)
    with pytest.raises(CityBuildError, match="no road cell"):
        road_medoids(np.zeros(geom.shape, dtype=bool), geom, 2)
