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
from scipy.spatial.distance import cdist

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


def road_medoids(road: BoolArray, geom: GridGeometry, n: int, max_points: int = 2000) -> FloatArray:
    """(n, 2) world metres: the k-medoids of the road cells of ``road`` (nx, ny) on ``geom``,
    by Euclidean road-cell distance.

    The road cells are thinned to at most ``max_points`` on a regular stride (deterministic);
    the start is the farthest-point traversal from the road cell nearest the roads' centroid,
    then Voronoi assignment and per-cluster medoid update (the member with the least summed
    distance to its cluster) alternate until the medoids stop moving (at most 50 rounds).
    Raises :class:`CityBuildError` when there is no road cell.
    """
    ii, jj = np.nonzero(np.asarray(road, dtype=bool))
    if len(ii) == 0:
        raise CityBuildError("the network has no road cell to place the bases on; give city.bases")
    xs, ys = geom.centres()
    pts = np.column_stack([xs[ii], ys[jj]])
    stride = max(1, int(np.ceil(len(pts) / max_points)))
    pts = pts[::stride]
    n = int(min(n, len(pts)))
    # farthest-point start: deterministic, spreads the seeds over the whole road network
    first = int(np.argmin(np.sum((pts - pts.mean(axis=0)) ** 2, axis=1)))
    med = [first]
    d_near = cdist(pts, pts[first : first + 1])[:, 0]
    while len(med) < n:
        nxt = int(np.argmax(d_near))
        med.append(nxt)
        d_near = np.minimum(d_near, cdist(pts, pts[nxt : nxt + 1])[:, 0])
    medoids = np.asarray(med, dtype=np.int64)
    for _ in range(50):
        lab = np.argmin(cdist(pts, pts[medoids]), axis=1)  # (P,) nearest medoid
        new = medoids.copy()
        for c in range(n):
            members = np.flatnonzero(lab == c)
            if len(members) == 0:
                continue
            q = pts[members]
            cost = cdist(q, q).sum(axis=1)
            new[c] = members[int(np.argmin(cost))]
        if np.array_equal(new, medoids):
            break
        medoids = new
    return pts[medoids].copy()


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
