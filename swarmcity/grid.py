"""Grids: the fine discretisation grid, the search grid and footprint stencils.

Conventions (spec algorithm.md §2): world frame x east, y north, metres, origin at the lower-left
corner of the area's bounding box. Fine-grid arrays are indexed ``[ix, iy]`` with shape
``(nx, ny)``; fine cell ``(ix, iy)`` covers ``[x0 + ix*dl, x0 + (ix+1)*dl) x [y0 + iy*dl, ...)``
and has its centre half a cell further. Search cell ``(I, J)`` holds fine cells
``[k*I, k*I + k) x [k*J, k*J + k)`` with ``k = l_s / dl``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numba
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from swarmcity.errors import ConfigError
from swarmcity.footprints import footprint_constants, footprint_rows_kernel

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class GridGeometry:
    """A regular grid of square cells.

    Attributes:
        origin_m: (x0, y0) of the lower-left corner of cell (0, 0), metres.
        cell_m: side of a cell, metres.
        shape: (nx, ny) number of cells along x and y.
    """

    origin_m: tuple[float, float]
    cell_m: float
    shape: tuple[int, int]

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the grid, metres (for ``imshow(extent=...)``)."""
        x0, y0 = self.origin_m
        return (x0, x0 + self.shape[0] * self.cell_m, y0, y0 + self.shape[1] * self.cell_m)

    def centres(self) -> tuple[FloatArray, FloatArray]:
        """Cell-centre coordinates: x of shape (nx,), y of shape (ny,), metres."""
        x0, y0 = self.origin_m
        xs = x0 + (np.arange(self.shape[0]) + 0.5) * self.cell_m
        ys = y0 + (np.arange(self.shape[1]) + 0.5) * self.cell_m
        return xs, ys

    def index_of(self, xy_m: FloatArray) -> IntArray:
        """Cell indices (…, 2) of points (…, 2) in metres; not clipped (may be out of range)."""
        xy = np.asarray(xy_m, dtype=np.float64)
        return np.floor((xy - np.asarray(self.origin_m)) / self.cell_m).astype(np.int64)

    def contains_index(self, idx: IntArray) -> BoolArray:
        """Whether integer indices (…, 2) lie inside the grid."""
        idx = np.asarray(idx)
        return (
            (idx[..., 0] >= 0)
            & (idx[..., 0] < self.shape[0])
            & (idx[..., 1] >= 0)
            & (idx[..., 1] < self.shape[1])
        )

    def centre_of(self, idx: IntArray) -> FloatArray:
        """Centres (…, 2) in metres of integer cell indices (…, 2)."""
        return np.asarray(self.origin_m) + (np.asarray(idx, dtype=np.float64) + 0.5) * self.cell_m


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def centre_1d(i: int, origin_m: float, cell_m: float) -> float:
    """Centre, m, of cell i along one axis: origin + (i + 0.5)·cell (``GridGeometry.centre_of``)."""
    return origin_m + (float(i) + 0.5) * cell_m


def footprint_offsets(radius_m: float, cell_m: float) -> IntArray:
    """Integer offsets (K, 2) of the fine cells whose centres lie within ``radius_m`` of a point.

    The point is taken at the centre of fine cell (0, 0); for R_f = 10 m and dl = 2 m this is the
    usual ~78-cell disc stencil. Use :func:`footprint_cells` for exact off-centre footprints.
    """
    r = int(np.ceil(radius_m / cell_m))
    di, dj = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
    keep = (di * cell_m) ** 2 + (dj * cell_m) ** 2 <= radius_m**2 + 1e-9
    return np.stack([di[keep], dj[keep]], axis=1).astype(np.int64)


def footprint_cells(geometry: GridGeometry, points_m: FloatArray, radius_m: float) -> IntArray:
    """Flat indices of the fine cells whose centres lie within ``radius_m`` of any of ``points_m``.

    Args:
        geometry: the fine grid.
        points_m: (M, 2) ground points, metres.
        radius_m: footprint radius R_f, metres.

    Returns:
        Sorted unique flat indices (into ``ravel`` of an (nx, ny) array) of covered cells.
    """
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
    return footprint_cells_rows(geometry, pts, np.zeros(len(pts), np.int64), 1, radius_m)[1]


def footprint_cells_rows(
    geometry: GridGeometry, points_m: FloatArray, rows: IntArray, n_rows: int, radius_m: float
) -> tuple[IntArray, IntArray]:
    """:func:`footprint_cells` of many point sets at once (e.g. the drones of many instants):
    :func:`swarmcity.footprints.footprint_rows_kernel`.

    A fine cell is covered by a point when its centre ``origin + (index + 0.5) * dl`` lies within
    ``radius_m`` of the point (squared distance ``dx*dx + dy*dy <= radius_m**2``).

    Args:
        geometry: the fine grid.
        points_m: (M, 2) ground points, metres (non-finite points cover nothing).
        rows: (M,) set (row) of each point, in [0, n_rows).
        n_rows: number of sets.
        radius_m: footprint radius R_f, metres.

    Returns:
        (offsets (n_rows + 1,), cells): the cells of row r are
        ``cells[offsets[r]:offsets[r+1]]``,
        sorted and unique (flat indices into ``ravel`` of an (nx, ny) array).
    """
    pts = np.ascontiguousarray(np.asarray(points_m, dtype=np.float64).reshape(-1, 2))
    rw = np.ascontiguousarray(np.asarray(rows, dtype=np.int64).reshape(-1))
    return footprint_rows_kernel(
        pts, rw, int(n_rows), *footprint_constants(geometry, float(radius_m))
    )


def footprint_mask(geometry: GridGeometry, points_m: FloatArray, radius_m: float) -> BoolArray:
    """Boolean (nx, ny) mask of the union of footprints of radius ``radius_m`` at ``points_m``."""
    mask = np.zeros(geometry.shape, dtype=bool)
    mask.ravel()[footprint_cells(geometry, points_m, radius_m)] = True
    return mask


@dataclass(frozen=True, eq=False)
class SearchGrid:
    """The fine grid, its masks, and the search cells over it (spec algorithm.md §2).

    Attributes:
        fine: geometry of the fine grid (dl = ``fine.cell_m``), padded to a multiple of ``k``.
        k: fine cells per search-cell side (l_s = k * dl).
        area: (nx, ny) bool, fine cells inside the mission area (padding is False).
        nofly: (nx, ny) bool, fine cells in no-fly zones.
    """

    fine: GridGeometry
    k: int
    area: BoolArray
    nofly: BoolArray

    @classmethod
    def build(
        cls,
        area: BoolArray,
        fine: GridGeometry,
        search_cell_m: float,
        nofly: BoolArray | None = None,
    ) -> SearchGrid:
        """Pad ``area`` (and ``nofly``) with outside cells up to a multiple of the search cell.

        Args:
            area: (nx, ny) bool mask of the mission area on ``fine``.
            fine: the fine grid geometry of ``area``.
            search_cell_m: l_s, a whole multiple of ``fine.cell_m``.
            nofly: optional (nx, ny) no-fly mask.
        """
        ratio = search_cell_m / fine.cell_m
        k = round(ratio)
        if k < 1 or abs(ratio - k) > 1e-9:
            raise ConfigError(
                "", "grid.search_cell_m", f"must be a whole multiple of dl = {fine.cell_m} m"
            )
        area = np.asarray(area, dtype=bool)
        if area.shape != fine.shape:
            raise ValueError(f"area mask shape {area.shape} != grid shape {fine.shape}")
        nofly = np.zeros_like(area) if nofly is None else np.asarray(nofly, dtype=bool)
        nx = -(-fine.shape[0] // k) * k
        ny = -(-fine.shape[1] // k) * k
        pa = np.zeros((nx, ny), dtype=bool)
        pn = np.zeros((nx, ny), dtype=bool)
        pa[: area.shape[0], : area.shape[1]] = area
        pn[: area.shape[0], : area.shape[1]] = nofly
        geom = GridGeometry(fine.origin_m, fine.cell_m, (nx, ny))
        return cls(fine=geom, k=k, area=pa, nofly=pn)

    @property
    def dl_m(self) -> float:
        """Fine cell side, metres."""
        return self.fine.cell_m

    @property
    def cell_m(self) -> float:
        """Search cell side l_s, metres."""
        return self.fine.cell_m * self.k

    @property
    def shape(self) -> tuple[int, int]:
        """(NI, NJ) number of search cells."""
        return (self.fine.shape[0] // self.k, self.fine.shape[1] // self.k)

    @property
    def coarse(self) -> GridGeometry:
        """Geometry of the search grid."""
        return GridGeometry(self.fine.origin_m, self.cell_m, self.shape)

    @cached_property
    def flyable(self) -> BoolArray:
        """(nx, ny) fine cells inside the area and not no-fly: the metric cells."""
        return self.area & ~self.nofly

    @cached_property
    def valid(self) -> BoolArray:
        """(NI, NJ) search cells inside the area with < 50 % of their fine cells no-fly."""
        inside = self.block_mean(self.area.astype(np.float64)) > 0.5
        nf = self.block_mean(self.nofly.astype(np.float64)) < 0.5
        return inside & nf

    @cached_property
    def d_inv_m(self) -> FloatArray:
        """(nx, ny) distance from each fine-cell centre to the nearest cell outside A or in NF."""
        ok = self.flyable
        if ok.all():
            # Nothing outside: distance to the grid edge.
            xs, ys = (np.arange(s) + 0.5 for s in ok.shape)
            dx = np.minimum(xs, ok.shape[0] - xs)[:, None]
            dy = np.minimum(ys, ok.shape[1] - ys)[None, :]
            return np.minimum(dx, dy) * self.dl_m
        padded = np.pad(ok, 1, constant_values=False)
        dist = ndimage.distance_transform_edt(padded)[1:-1, 1:-1]
        return np.asarray(dist, dtype=np.float64) * self.dl_m

    def block_mean(self, field: FloatArray) -> FloatArray:
        """Mean of a fine (nx, ny) field over each search cell: (NI, NJ)."""
        ni, nj = self.shape
        return field.reshape(ni, self.k, nj, self.k).mean(axis=(1, 3))

    def block_sum(self, field: FloatArray) -> FloatArray:
        """Sum of a fine (nx, ny) field over each search cell: (NI, NJ)."""
        ni, nj = self.shape
        return field.reshape(ni, self.k, nj, self.k).sum(axis=(1, 3))

    def cell_centre(self, cells: IntArray) -> FloatArray:
        """Centres (…, 2), metres, of search cells (…, 2)."""
        return self.coarse.centre_of(cells)

    def cell_of(self, xy_m: FloatArray) -> IntArray:
        """Search cell (…, 2) containing points (…, 2), clipped to the grid."""
        idx = self.coarse.index_of(xy_m)
        return np.clip(idx, 0, np.asarray(self.shape) - 1)


#: Moore neighbourhood offsets (8, 2), in a fixed order (E, NE, N, NW, W, SW, S, SE).
MOORE = np.array([[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]])
