"""Shared helpers for swarm tests: a plain rectangular world."""

from __future__ import annotations

import numpy as np

from swarmcity.config import from_mapping
from swarmcity.grid import GridGeometry, SearchGrid
from swarmcity.params import SwarmParams
from swarmcity.swarm import World


def plain_world(nx: int = 70, ny: int = 35, cell_m: float = 12.0) -> World:
    """140 x 70 m (default) rectangle on a 2 m grid, 5 bases."""
    geom = GridGeometry((0.0, 0.0), 2.0, (nx, ny))
    grid = SearchGrid.build(np.ones((nx, ny), bool), geom, cell_m)
    w, h = nx * 2.0, ny * 2.0
    bases = np.array(
        [
            [0.15 * w, 0.3 * h],
            [0.85 * w, 0.3 * h],
            [0.15 * w, 0.7 * h],
            [0.85 * w, 0.7 * h],
            [0.5 * w, 0.5 * h],
        ]
    )
    return World.plain(grid, bases)


def small_params(**over: dict) -> SwarmParams:
    """Parameters scaled to R_f = 7 m, V_n = 2.5 m/s, l_s = 12 m."""
    data = {
        "motion": {"speed_m_s": 2.5},
        "sensing": {"footprint_radius_m": 7.0},
        "behaviours": {"d_r_m": 24.0, "d_b_m": 12.0, "r_ff_m": 96.0, "r_dec_m": 3.6},
    }
    for k, v in over.items():
        data.setdefault(k, {}).update(v)
    return from_mapping(SwarmParams, data)
