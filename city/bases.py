"""Drone charging bases on open, reachable ground.

Open ground: inside the area, not road, not pedestrian way, not a large building, at least
``clearance_m`` from roads and pedestrian ways. Reachable: within ``reach_m`` of the pedestrian
or road network (staff walk to it to exchange batteries). A nominal base that is not on such a
cell moves to the nearest one; bases keep ``min_separation_m`` apart.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from swarmcity.errors import CityBuildError
from swarmcity.grid import GridGeometry

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def open_ground(
    road: BoolArray,
    ped: BoolArray,
    area: BoolArray,
    blocked: BoolArray,
    cell_m: float,
    clearance_m: float,
    reach_m: float,
) -> BoolArray:
    """(nx, ny) cells where a base may stand (see module docstring)."""
    streets = road | ped
    if streets.any():
        dist_m = ndimage.distance_transform_edt(~streets) * cell_m
    else:
        dist_m = np.full(road.shape, np.inf)
    return area & ~streets & ~blocked & (dist_m >= clearance_m) & (dist_m <= reach_m)


def place_bases(
    nominal_m: FloatArray,
    ok: BoolArray,
    geom: GridGeometry,
    min_separation_m: float = 30.0,
    keep_given: bool = False,
) -> FloatArray:
    """Move each nominal base (B, 2) to the nearest allowed cell centre of ``ok`` (nx, ny).

    A base already on an allowed cell stays where it is. With ``keep_given`` the bases are
    returned unchanged (the user placed them). Raises :class:`CityBuildError` when no cell is
    left.
    """
    nominal = np.asarray(nominal_m, dtype=np.float64).reshape(-1, 2)
    if keep_given:
        return nominal.copy()
    avail = ok.copy()
    xs, ys = geom.centres()
    out = np.zeros_like(nominal)
    for b, p in enumerate(nominal):
        idx = geom.index_of(p)
        if geom.contains_index(idx) and avail[idx[0], idx[1]]:
            out[b] = p
        else:
            cand = np.argwhere(avail)
            if len(cand) == 0:
                raise CityBuildError(
                    f"no open ground left for base {b} near ({p[0]:.0f}, {p[1]:.0f}) m; "
                    "lower city.base_clearance_m or give city.bases"
                )
            cxy = np.column_stack([xs[cand[:, 0]], ys[cand[:, 1]]])
            out[b] = cxy[np.argmin(np.sum((cxy - p) ** 2, axis=1))]
        # keep the next bases away from this one
        dx = xs[:, None] - out[b, 0]
        dy = ys[None, :] - out[b, 1]
        avail &= dx**2 + dy**2 > min_separation_m**2
    return out
