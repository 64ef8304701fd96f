"""Rasters of a city on the fine grid (default 2 m): road, pedestrian, district and area masks.

Cores are vectorised numpy: a buffered polyline is rasterised segment by segment on the window
of cells around the segment (distance from cell centres to the segment <= half width), polygons
with ``matplotlib.path.Path.contains_points`` on their bounding window.

Conventions (contracts.md): arrays indexed ``[ix, iy]``, shape ``(nx, ny)``, world frame.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from matplotlib.path import Path as MplPath
from numpy.typing import NDArray

from swarmcity.grid import GridGeometry

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class Raster:
    """A 2-D array on a grid: ``data`` of shape ``geometry.shape`` indexed ``[ix, iy]``."""

    data: NDArray[np.generic]
    geometry: GridGeometry


@dataclass(frozen=True, eq=False)
class CityRasters:
    """The four city rasters (contracts.md "City product").

    Attributes:
        road: bool (nx, ny), car-road cells (lanes allowing passenger cars buffered by half their
            width, plus junction polygons).
        ped: bool (nx, ny), pedestrian cells (sidewalks, crossings, walking areas, footpaths,
            plazas).
        district: int16 (nx, ny), district code per cell; 0 = none; names in ``district_names``.
        area: bool (nx, ny), cells inside the mission area.
        district_names: name of each code, index = code (``district_names[0] == "none"``).
    """

    road: Raster
    ped: Raster
    district: Raster
    area: Raster
    district_names: tuple[str, ...] = field(default=("none",))

    @property
    def geometry(self) -> GridGeometry:
        return self.road.geometry

    def code_of(self, name: str) -> int:
        """District code of ``name`` (KeyError if unknown)."""
        try:
            return self.district_names.index(name)
        except ValueError:
            raise KeyError(f"unknown district {name!r}; known: {self.district_names}") from None


def burn_polyline(
    mask: BoolArray, geom: GridGeometry, pts_m: FloatArray, half_width_m: float
) -> None:
    """Set ``mask`` cells whose centres lie within ``half_width_m`` of the polyline ``pts_m``.

    Args:
        mask: (nx, ny) bool, modified in place.
        geom: grid of ``mask``.
        pts_m: (K, 2) polyline vertices, world metres.
        half_width_m: buffer radius, metres.
    """
    pts = np.asarray(pts_m, dtype=np.float64)
    if len(pts) == 1:
        pts = np.vstack([pts, pts])
    dl = geom.cell_m
    x0, y0 = geom.origin_m
    nx, ny = geom.shape
    r = half_width_m
    for a, b in itertools.pairwise(pts):
        lo = np.floor((np.minimum(a, b) - r - (x0, y0)) / dl).astype(int)
        hi = np.ceil((np.maximum(a, b) + r - (x0, y0)) / dl).astype(int)
        i0, j0 = max(lo[0], 0), max(lo[1], 0)
        i1, j1 = min(hi[0] + 1, nx), min(hi[1] + 1, ny)
        if i0 >= i1 or j0 >= j1:
            continue
        cx = x0 + (np.arange(i0, i1) + 0.5) * dl
        cy = y0 + (np.arange(j0, j1) + 0.5) * dl
        px = cx[:, None] - a[0]
        py = cy[None, :] - a[1]
        d = b - a
        L2 = float(d @ d)
        t = np.clip((px * d[0] + py * d[1]) / L2, 0.0, 1.0) if L2 > 0 else np.zeros_like(px + py)
        dist2 = (px - t * d[0]) ** 2 + (py - t * d[1]) ** 2
        mask[i0:i1, j0:j1] |= dist2 <= r * r


def polygon_cells(geom: GridGeometry, poly_m: FloatArray) -> tuple[slice, slice, BoolArray]:
    """Cells whose centres lie inside polygon ``poly_m`` (K, 2): (x slice, y slice, window mask)."""
    poly = np.asarray(poly_m, dtype=np.float64)
    dl = geom.cell_m
    x0, y0 = geom.origin_m
    nx, ny = geom.shape
    i0 = max(int(np.floor((poly[:, 0].min() - x0) / dl)), 0)
    i1 = min(int(np.ceil((poly[:, 0].max() - x0) / dl)) + 1, nx)
    j0 = max(int(np.floor((poly[:, 1].min() - y0) / dl)), 0)
    j1 = min(int(np.ceil((poly[:, 1].max() - y0) / dl)) + 1, ny)
    if i0 >= i1 or j0 >= j1 or len(poly) < 3:
        return slice(0, 0), slice(0, 0), np.zeros((0, 0), dtype=bool)
    cx = x0 + (np.arange(i0, i1) + 0.5) * dl
    cy = y0 + (np.arange(j0, j1) + 0.5) * dl
    gx, gy = np.meshgrid(cx, cy, indexing="ij")
    inside = MplPath(poly).contains_points(np.column_stack([gx.ravel(), gy.ravel()]))
    return slice(i0, i1), slice(j0, j1), inside.reshape(gx.shape)


def burn_polygon(mask: BoolArray, geom: GridGeometry, poly_m: FloatArray) -> None:
    """Set ``mask`` cells (in place) whose centres lie inside the polygon ``poly_m`` (K, 2)."""
    sx, sy, win = polygon_cells(geom, poly_m)
    if win.size:
        mask[sx, sy] |= win


def district_raster(
    geom: GridGeometry, districts: Sequence[tuple[str, FloatArray]]
) -> tuple[NDArray[np.int16], tuple[str, ...]]:
    """District codes (nx, ny) int16 from named polygons; later polygons win overlaps."""
    codes = np.zeros(geom.shape, dtype=np.int16)
    names = ["none"]
    for name, poly in districts:
        names.append(name)
        sx, sy, win = polygon_cells(geom, poly)
        if win.size:
            view = codes[sx, sy]
            view[win] = len(names) - 1
    return codes, tuple(names)


@dataclass(frozen=True)
class LaneShape:
    """A lane as the rasteriser needs it: world-frame shape (K, 2), width (m), and its role."""

    shape_m: FloatArray
    width_m: float
    car: bool
    ped: bool
    area: bool = False  # walking area: the shape is a polygon


def net_lane_shapes(net: object, offset_m: tuple[float, float]) -> list[LaneShape]:
    """Lane shapes of a sumolib network (read with internal and pedestrian edges), world frame."""
    off = np.asarray(offset_m, dtype=np.float64)
    out: list[LaneShape] = []
    for edge in net.getEdges(withInternal=True):  # type: ignore[attr-defined]
        func = edge.getFunction()
        for lane in edge.getLanes():
            shape = np.asarray(lane.getShape(), dtype=np.float64)[:, :2] - off
            width = float(lane.getWidth())
            car = lane.allows("passenger") and func in ("", "internal")
            ped_only = lane.allows("pedestrian") and not lane.allows("passenger")
            if func == "walkingarea":
                out.append(LaneShape(shape, width, False, True, area=True))
            elif func == "crossing" or (ped_only and func in ("", "internal")):
                out.append(LaneShape(shape, width, False, True))
            elif car:
                out.append(LaneShape(shape, width, True, False))
    return out


def rasterise_city(
    geom: GridGeometry,
    lanes: Iterable[LaneShape],
    junctions_m: Iterable[FloatArray],
    districts: Sequence[tuple[str, FloatArray]],
    plazas_m: Iterable[FloatArray] = (),
    area: BoolArray | None = None,
) -> CityRasters:
    """Rasterise lanes, junction polygons, plazas and districts onto ``geom``.

    Args:
        geom: the fine grid.
        lanes: lane shapes in world metres.
        junctions_m: junction polygons (K, 2) in world metres (car junctions).
        districts: (name, polygon) pairs; code i+1 for the i-th.
        plazas_m: pedestrian plaza polygons.
        area: (nx, ny) mission-area mask; None = the whole grid.
    """
    road = np.zeros(geom.shape, dtype=bool)
    ped = np.zeros(geom.shape, dtype=bool)
    for ln in lanes:
        if ln.area:
            burn_polygon(ped, geom, ln.shape_m)
        elif ln.car:
            burn_polyline(road, geom, ln.shape_m, 0.5 * ln.width_m)
        elif ln.ped:
            burn_polyline(ped, geom, ln.shape_m, 0.5 * ln.width_m)
    for poly in junctions_m:
        burn_polygon(road, geom, poly)
    for poly in plazas_m:
        burn_polygon(ped, geom, poly)
    codes, names = district_raster(geom, districts)
    area_mask = np.ones(geom.shape, dtype=bool) if area is None else np.asarray(area, bool)
    return CityRasters(
        road=Raster(road, geom),
        ped=Raster(ped, geom),
        district=Raster(codes, geom),
        area=Raster(area_mask, geom),
        district_names=names,
    )
