"""Footprints of the drones on the fine grid (spec algorithm.md §2 footprint stencil, §5.3 F_k):
the fine cells whose centres lie within R_f of a drone's ground point, inside the grid.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = ["footprint_union", "footprint_union_kernel"]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def footprint_union_kernel(
    pts: FloatArray,
    who: BoolArray,
    x0: float,
    y0: float,
    dl: float,
    nx: int,
    ny: int,
    r_cells: int,
    r2: float,
) -> IntArray:
    """Sorted unique flat indices (ix * ny + iy) of the fine cells whose centres lie within
    sqrt(r2) of the points ``pts`` (N, 2) of the drones in ``who`` (N,) bool.

    Per point the stencil is the (2 r_cells + 1)^2 cells around floor((p - origin) / dl);
    a cell is kept when (x0 + (i + 0.5) dl - px)^2 + (y0 + (j + 0.5) dl - py)^2 <= r2 (the
    float operations of ``GridGeometry.centre_of``) and it lies inside the (nx, ny) grid.

    Per stencil row the kept cells are one interval of j (the centre offset in y is
    non-decreasing in j, so the rounded distance test falls then rises): each row's
    interval is found from both ends of the stencil, the intervals of all points are
    sorted by (row, start) and merged row by row, which gives the cells in flat order
    with no sort of the cells.
    """
    n = pts.shape[0]
    w = 2 * r_cells + 1
    iv_row = np.empty(n * w, dtype=np.int64)
    iv_lo = np.empty(n * w, dtype=np.int64)
    iv_hi = np.empty(n * w, dtype=np.int64)
    k = 0
    for a in range(n):
        if not who[a]:
            continue
        px = pts[a, 0]
        py = pts[a, 1]
        bi = int(np.floor((px - x0) / dl))
        bj = int(np.floor((py - y0) / dl))
        j_lo = max(bj - r_cells, 0)
        j_hi = min(bj + r_cells, ny - 1)
        for di in range(-r_cells, r_cells + 1):
            ci = bi + di
            if ci < 0 or ci >= nx:
                continue
            ddx = (x0 + (float(ci) + 0.5) * dl) - px
            dx2 = ddx * ddx
            lo = j_lo
            while lo <= j_hi:
                ddy = (y0 + (float(lo) + 0.5) * dl) - py
                if dx2 + ddy * ddy <= r2:
                    break
                lo += 1
            if lo > j_hi:
                continue
            hi = j_hi
            while hi > lo:
                ddy = (y0 + (float(hi) + 0.5) * dl) - py
                if dx2 + ddy * ddy <= r2:
                    break
                hi -= 1
            # insertion by (row, lo): the list is short (at most N (2 r_cells + 1))
            m = k
            while m > 0 and (iv_row[m - 1] > ci or (iv_row[m - 1] == ci and iv_lo[m - 1] > lo)):
                iv_row[m] = iv_row[m - 1]
                iv_lo[m] = iv_lo[m - 1]
                iv_hi[m] = iv_hi[m - 1]
                m -= 1
            iv_row[m] = ci
            iv_lo[m] = lo
            iv_hi[m] = hi
            k += 1
    # merge overlapping / adjacent intervals of the same row, in place
    m = 0
    total = 0
    for i in range(k):
        if m > 0 and iv_row[i] == iv_row[m - 1] and iv_lo[i] <= iv_hi[m - 1] + 1:
            if iv_hi[i] > iv_hi[m - 1]:
                total += iv_hi[i] - iv_hi[m - 1]
                iv_hi[m - 1] = iv_hi[i]
            continue
        iv_row[m] = iv_row[i]
        iv_lo[m] = iv_lo[i]
        iv_hi[m] = iv_hi[i]
        total += iv_hi[i] - iv_lo[i] + 1
        m += 1
    out = np.empty(total, dtype=np.int64)
    c = 0
    for i in range(m):
        base = iv_row[i] * ny
        for j in range(iv_lo[i], iv_hi[i] + 1):
            out[c] = base + j
            c += 1
    return out


#: (id(fine), R_f) -> (fine, the scalar arguments of footprint_union_kernel)
_FOOTPRINT_CONSTS: dict[
    tuple[int, float], tuple[Any, tuple[float, float, float, int, int, int, float]]
] = {}


def footprint_union(fine: Any, points_m: FloatArray, radius_m: float, who: BoolArray) -> IntArray:
    """Sorted unique flat fine cells of the footprints of the drones ``who`` (N,) bool at
    ``points_m`` (N, 2): the fine cells whose centres lie within ``radius_m`` of a point, inside
    the grid (spec §2 footprint stencil, §5.3 F_k; ``footprint_union_kernel``)."""
    key = (id(fine), radius_m)
    hit = _FOOTPRINT_CONSTS.get(key)
    if hit is None or hit[0] is not fine:
        x0, y0 = (float(v) for v in fine.origin_m)
        nx, ny = (int(v) for v in fine.shape)
        r_cells = int(np.ceil(radius_m / fine.cell_m)) + 1
        hit = (fine, (x0, y0, float(fine.cell_m), nx, ny, r_cells, float(radius_m**2)))
        _FOOTPRINT_CONSTS[key] = hit
    return footprint_union_kernel(
        np.ascontiguousarray(points_m, dtype=np.float64).reshape(-1, 2),
        np.ascontiguousarray(who, dtype=bool),
        *hit[1],
    )
