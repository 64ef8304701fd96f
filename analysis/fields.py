"""Environment-field reconstruction from drone samples (spec metrics.md §8 open point).

The drones sample temperature or pollution at their ground points; :func:`reconstruct_field`
interpolates those samples onto the grid, and :func:`field_score` compares the result with the
truth field (RMSE, Pearson and Spearman correlation over the compared cells).

Method (design choice): samples are first averaged per grid cell (an hour at 2 Hz gives
~70 000 samples, mostly repeats of few cells); the cell means are then interpolated linearly
(``scipy.interpolate.griddata``, Delaunay), cells outside the convex hull of the samples take the
nearest sample, and an optional Gaussian smoothing of ``smooth_m`` metres is applied.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import interpolate, ndimage, spatial, stats

from swarmcity.grid import GridGeometry

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = ["FieldScore", "bin_samples", "field_score", "reconstruct_field"]


def bin_samples(
    geometry: GridGeometry, xy_m: FloatArray, values: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Average samples per grid cell.

    Args:
        geometry: the grid of the field.
        xy_m: (K, 2) sample positions, metres.
        values: (K,) sampled values (any unit).

    Returns:
        (centres (C, 2) metres of the sampled cells, means (C,)); samples outside are dropped.
    """
    xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    v = np.asarray(values, dtype=np.float64).ravel()
    idx = geometry.index_of(xy)
    ok = geometry.contains_index(idx) & np.isfinite(v)
    flat = idx[ok, 0] * geometry.shape[1] + idx[ok, 1]
    cells, inv = np.unique(flat, return_inverse=True)
    sums = np.bincount(inv, weights=v[ok], minlength=len(cells))
    counts = np.bincount(inv, minlength=len(cells))
    ij = np.stack([cells // geometry.shape[1], cells % geometry.shape[1]], axis=1)
    return geometry.centre_of(ij), sums / np.maximum(counts, 1)


_TRI_CACHE: dict[bytes, tuple[Any, Any]] = {}


def _interpolators(pts: FloatArray) -> tuple[Any, Any]:
    """(Delaunay triangulation or None if degenerate, the points for the nearest lookup) of
    the sampled cell centres; the fields sampled at the same cells (temperature, humidity,
    pollution) share one triangulation. What ``griddata`` would build, built once."""
    key = pts.tobytes()
    hit = _TRI_CACHE.get(key)
    if hit is None:
        tri = None
        if len(pts) >= 3:
            try:
                tri = spatial.Delaunay(pts)
            except Exception:  # degenerate (collinear) samples: qhull fails
                tri = None
        hit = (tri, pts)
        _TRI_CACHE.clear()  # one set of points at a time: the cache is for one log's fields
        _TRI_CACHE[key] = hit
    return hit


def reconstruct_field(
    geometry: GridGeometry,
    xy_m: FloatArray,
    values: FloatArray,
    smooth_m: float = 0.0,
) -> FloatArray:
    """Interpolate samples onto the (nx, ny) cells of ``geometry`` (same unit as ``values``).

    Returns NaN everywhere if there is no sample.
    """
    pts, vals = bin_samples(geometry, xy_m, values)
    nx, ny = geometry.shape
    if len(pts) == 0:
        return np.full((nx, ny), np.nan)
    xs, ys = geometry.centres()
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    tri, tree = _interpolators(pts)
    nearest = interpolate.NearestNDInterpolator(tree, vals)((gx, gy))
    if len(pts) >= 3:
        lin = (
            interpolate.LinearNDInterpolator(tri, vals)((gx, gy))
            if tri is not None
            else np.full((nx, ny), np.nan)  # degenerate (collinear) samples: qhull fails
        )
        field = np.where(np.isfinite(lin), lin, nearest)
    else:
        field = nearest
    if smooth_m > 0:
        field = ndimage.gaussian_filter(field, smooth_m / geometry.cell_m, mode="nearest")
    return np.asarray(field, dtype=np.float64)


@dataclass(frozen=True)
class FieldScore:
    """Agreement of a reconstructed field with the truth.

    Attributes:
        rmse: root-mean-square error, in the field's unit.
        pearson: Pearson correlation (NaN for a constant input).
        spearman: Spearman rank correlation (NaN for a constant input).
        n_cells: number of cells compared.
        truth_std: standard deviation of the truth over those cells (scale for the RMSE).
    """

    rmse: float
    pearson: float
    spearman: float
    n_cells: int
    truth_std: float


def field_score(
    estimate: FloatArray, truth: FloatArray, cells: BoolArray | None = None
) -> FieldScore:
    """Compare (nx, ny) ``estimate`` with ``truth`` over ``cells`` (default: all finite cells)."""
    e = np.asarray(estimate, dtype=np.float64)
    t = np.asarray(truth, dtype=np.float64)
    ok = np.isfinite(e) & np.isfinite(t)
    if cells is not None:
        ok &= np.asarray(cells, dtype=bool)
    a, b = e[ok], t[ok]
    n = int(ok.sum())
    if n == 0:
        return FieldScore(math.nan, math.nan, math.nan, 0, math.nan)
    rmse = float(np.sqrt(np.mean((a - b) ** 2)))
    const = n < 3 or np.ptp(a) == 0 or np.ptp(b) == 0
    pear = math.nan if const else float(stats.pearsonr(a, b).statistic)
    spear = math.nan if const else float(stats.spearmanr(a, b).statistic)
    return FieldScore(rmse, pear, spear, n, float(b.std()))
