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

__all__ = ["footprint_constants", "footprint_rows_kernel", "footprint_union"]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def footprint_rows_kernel(
    pts: FloatArray,
    rows: IntArray,
    n_rows: int,
    x0: float,
    y0: float,
    dl: float,
    nx: int,
    ny: int,
    r_cells: int,
    r2: float,
) -> tuple[IntArray, IntArray]:
    """The footprints of point sets: the fine cells whose centres lie within sqrt(r2) of a
    point of ``pts`` (M, 2) in set ``rows[p]`` (M,) in [0, n_rows) (-1 or a non-finite point:
    no footprint). Returns (offsets (n_rows + 1,), cells): the cells of set r are
    ``cells[offsets[r]:offsets[r + 1]]``, sorted unique flat indices ix * ny + iy.

    Per point the stencil is the (2 r_cells + 1)^2 cells around floor((p - origin) / dl);
    a cell is kept when (x0 + (i + 0.5) dl - px)^2 + (y0 + (j + 0.5) dl - py)^2 <= r2 (the
    float operations of ``GridGeometry.centre_of``) and it lies inside the (nx, ny) grid.

    Per stencil row the kept cells are one interval of j (the centre offset in y is
    non-decreasing in j, so the rounded distance test falls then rises): each row's
    interval is found from both ends of the stencil, the intervals of all points are
    sorted by (set, row, start) and merged, which gives the cells in flat order with no
    sort of the cells.
    """
    n = pts.shape[0]
    w = 2 * r_cells + 1
    iv_key = np.empty(n * w, dtype=np.int64)  # (set, grid row, start) as one sort key
    iv_lo = np.empty(n * w, dtype=np.int64)
    iv_hi = np.empty(n * w, dtype=np.int64)
    k = 0
    for a in range(n):
        px = pts[a, 0]
        py = pts[a, 1]
        if rows[a] < 0 or not (np.isfinite(px) and np.isfinite(py)):
            continue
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
            iv_key[k] = (rows[a] * nx + ci) * ny + lo
            iv_lo[k] = lo
            iv_hi[k] = hi
            k += 1
    order = np.argsort(iv_key[:k])
    # merge overlapping / adjacent intervals of the same set and grid row
    offsets = np.zeros(n_rows + 1, dtype=np.int64)
    m_key = np.empty(k, dtype=np.int64)  # set * nx + grid row of each merged interval
    m_lo = np.empty(k, dtype=np.int64)
    m_hi = np.empty(k, dtype=np.int64)
    m = 0
    for q in range(k):
        i = order[q]
        line = iv_key[i] // ny
        if m > 0 and line == m_key[m - 1] and iv_lo[i] <= m_hi[m - 1] + 1:
            if iv_hi[i] > m_hi[m - 1]:
                offsets[line // nx + 1] += iv_hi[i] - m_hi[m - 1]
                m_hi[m - 1] = iv_hi[i]
            continue
        m_key[m] = line
        m_lo[m] = iv_lo[i]
        m_hi[m] = iv_hi[i]
        offsets[line // nx + 1] += iv_hi[i] - iv_lo[i] + 1
        m += 1
    for q in range(n_rows):
        offsets[q + 1] += offsets[q]
    out = np.empty(offsets[n_rows], dtype=np.int64)
    c = 0
    for i in range(m):
        base = (m_key[i] % nx) * ny
        for j in range(m_lo[i], m_hi[i] + 1):
            out[c] = base + j
            c += 1
    return offsets, out


#: (id(fine), R_f) -> (fine, footprint_constants(fine, R_f))
_FOOTPRINT_CONSTS: dict[
    tuple[int, float], tuple[Any, tuple[float, float, float, int, int, int, float]]
] = {}


def footprint_constants(
    fine: Any, radius_m: float
) -> tuple[float, float, float, int, int, int, float]:
    """The scalar arguments of :func:`footprint_rows_kernel` after ``n_rows`` for the grid
    ``fine`` (a ``GridGeometry``) and R_f: origin, cell, shape, stencil half-width, R_f**2."""
    key = (id(fine), radius_m)
    hit = _FOOTPRINT_CONSTS.get(key)
    if hit is None or hit[0] is not fine:
        x0, y0 = (float(v) for v in fine.origin_m)
        nx, ny = (int(v) for v in fine.shape)
        r_cells = int(np.ceil(radius_m / fine.cell_m)) + 1
        hit = (fine, (x0, y0, float(fine.cell_m), nx, ny, r_cells, float(radius_m**2)))
        _FOOTPRINT_CONSTS[key] = hit
    return hit[1]


def footprint_union(fine: Any, points_m: FloatArray, radius_m: float, who: BoolArray) -> IntArray:
    """Sorted unique flat fine cells of the footprints of the drones ``who`` (N,) bool at
    ``points_m`` (N, 2): the fine cells whose centres lie within ``radius_m`` of a point, inside
    the grid (spec §2 footprint stencil, §5.3 F_k; :func:`footprint_rows_kernel`)."""
    rows = np.where(np.asarray(who, dtype=bool).reshape(-1), 0, -1).astype(np.int64)
    return footprint_rows_kernel(
        np.ascontiguousarray(points_m, dtype=np.float64).reshape(-1, 2),
        rows,
        1,
        *footprint_constants(fine, radius_m),
    )[1]
