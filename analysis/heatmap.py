"""Traffic- and pedestrian-map reconstruction quality (spec metrics.md §3).

All functions are pure over arrays. Grids follow :mod:`swarmcity.grid`: fine arrays (nx, ny),
search-cell arrays (NI, NJ). Positions are world-frame metres; per-instant positions are
:class:`analysis.ragged.Ragged` rows of (n, 2) float64 values.

- :func:`comparison_cells`: search cells with at least 10 % of their area on the task mask.
- :func:`truth_density`: G_c, time-averaged objects per m² of mask.
- :func:`reconstruction`: R_c from the swarm's S2 map (or :func:`rebuild_s2` for baselines).
- :func:`observed_density`: the reference estimator R^obs_c.
- :func:`heat_score`: Spearman Q_heat with its cell count and p-value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from analysis.metrics import footprints
from analysis.ragged import Ragged
from swarmcity.grid import GridGeometry, SearchGrid
from swarmcity.knowledge import suppress
from swarmcity.layers import add_sources
from swarmcity.params import RoadTaskParams

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = [
    "HeatScore",
    "comparison_cells",
    "heat_score",
    "observed_density",
    "rebuild_s2",
    "reconstruction",
    "search_cell_index",
    "truth_density",
]

#: Defaults of the L2 suppression (swarmcity.params.RoadTaskParams: R_cars, Δt_cars) and s_car.
R_CARS_M: float = RoadTaskParams().r_cars_m
DT_CARS_S: float = RoadTaskParams().dt_cars_s
S_CAR = 1.0


def comparison_cells(
    grid: SearchGrid, mask: BoolArray, min_fraction: float = 0.1
) -> tuple[FloatArray, BoolArray]:
    """Mask area per search cell and the comparison cells.

    Args:
        grid: the search grid (fine shape (nx, ny)).
        mask: (nx, ny) bool task mask (M_road or M_ped) on the fine grid; padding is ignored.
        min_fraction: a comparison cell has A_M,c >= min_fraction · l_s².

    Returns:
        (A_M (NI, NJ) m², comparison (NI, NJ) bool).
    """
    m = _pad_to(np.asarray(mask, dtype=bool), grid.fine.shape) & grid.area
    area_m2 = grid.block_sum(m.astype(np.float64)) * grid.dl_m**2
    return area_m2, area_m2 >= min_fraction * grid.cell_m**2 - 1e-9


def _pad_to(a: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    if a.shape == shape:
        return a
    out = np.zeros(shape, dtype=a.dtype)
    out[: a.shape[0], : a.shape[1]] = a[: shape[0], : shape[1]]
    return out


def search_cell_index(grid: SearchGrid, xy_m: FloatArray) -> IntArray:
    """(n,) flat search-cell index (into an (NI, NJ) ravel) of points (n, 2); -1 outside."""
    idx = grid.coarse.index_of(np.asarray(xy_m, dtype=np.float64).reshape(-1, 2))
    ok = grid.coarse.contains_index(idx)
    flat = idx[:, 0] * grid.shape[1] + idx[:, 1]
    return np.where(ok, flat, -1)


def truth_density(
    grid: SearchGrid,
    mask_area_m2: FloatArray,
    t_s: FloatArray,
    positions: Ragged,
    t_from_s: float = 0.0,
    t_to_s: float = math.inf,
) -> FloatArray:
    """G_c: time-average over the instants in [t_from_s, t_to_s] of n_c(t) / A_M,c.

    Args:
        grid: the search grid.
        mask_area_m2: (NI, NJ) A_M,c from :func:`comparison_cells`.
        t_s: (n,) sensing instants, seconds.
        positions: n rows of (k, 2) true object positions, metres.

    Returns:
        (NI, NJ) objects per m² of mask (NaN where A_M,c = 0).
    """
    t = np.asarray(t_s, dtype=np.float64)
    keep = (t >= t_from_s - 1e-9) & (t <= t_to_s + 1e-9)
    n_inst = int(keep.sum())
    sel = positions.select_rows(keep)
    cells = search_cell_index(grid, sel.values)
    counts = np.bincount(cells[cells >= 0], minlength=grid.shape[0] * grid.shape[1])
    counts = counts.reshape(grid.shape).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(mask_area_m2 > 0, counts / max(n_inst, 1) / mask_area_m2, np.nan)


def reconstruction(grid: SearchGrid, s2: FloatArray, mask_area_m2: FloatArray) -> FloatArray:
    """R_c = (sum of S2 over the fine cells of c) / A_M,c, (NI, NJ); NaN where A_M,c = 0."""
    s = grid.block_sum(_pad_to(np.asarray(s2, dtype=np.float64), grid.fine.shape))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(mask_area_m2 > 0, s / mask_area_m2, np.nan)


def rebuild_s2(
    fine: GridGeometry,
    t_s: FloatArray,
    detections_xy: Ragged,
    r_cars_m: float = R_CARS_M,
    dt_cars_s: float = DT_CARS_S,
    s_car: float = S_CAR,
) -> FloatArray:
    """Rebuild the L2 source field S2 (nx, ny) from logged detections (for baselines).

    Each accepted detection at fine cell c* adds s_car/9 to c* and its 8 neighbours; a detection
    at x is rejected if a source was added within ``r_cars_m`` of x in the last ``dt_cars_s``
    seconds (algorithm.md §4.2). Both are the swarm's own functions: the suppression is
    :func:`swarmcity.knowledge.suppress` (a source at exactly ``r_cars_m``, or exactly
    ``dt_cars_s`` old, does not suppress), the stencil :func:`swarmcity.layers.add_sources`.
    Detections are processed in time order, and in logged order within an instant, against one
    history for the whole swarm (a baseline has no radio: one global map).

    Args:
        fine: the fine grid.
        t_s: (n,) sensing instants, seconds.
        detections_xy: n rows of (k, 2) detected object positions, metres.
    """
    s2 = np.zeros(fine.shape)
    hist_t = np.zeros(0)
    hist_xy = np.zeros((0, 2))
    accepted_xy = []
    t = np.asarray(t_s, dtype=np.float64)
    for i in range(detections_xy.n_rows):
        pts = detections_xy.row(i)
        if len(pts) == 0:
            continue
        ti = float(t[i])
        live = hist_t > ti - dt_cars_s  # older sources can never suppress again (t grows)
        hist_t, hist_xy = hist_t[live], hist_xy[live]
        new = np.asarray(pts, dtype=np.float64)[
            suppress(ti, pts, hist_t, hist_xy, dt_cars_s, r_cars_m)
        ]
        if len(new):
            hist_t = np.concatenate([hist_t, np.full(len(new), ti)])
            hist_xy = np.concatenate([hist_xy, new])
            accepted_xy.append(new)
    if not accepted_xy:
        return s2
    cells = fine.index_of(np.concatenate(accepted_xy))
    add_sources(s2, cells, s_car)  # the swarm's own stencil
    return s2


def observed_density(
    grid: SearchGrid,
    mask: BoolArray,
    t_s: FloatArray,
    drone_xy_m: FloatArray,
    sensing: BoolArray,
    footprint_radius_m: float,
    detections_xy: Ragged,
    t_from_s: float = 0.0,
    t_to_s: float = math.inf,
    seen: Ragged | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Reference estimator R^obs_c = Σ_t detected in c / Σ_t observed mask area of c.

    Args:
        grid: the search grid.
        mask: (nx, ny) task mask.
        t_s: (n,) sensing instants, seconds.
        drone_xy_m: (n, N, 2) true drone ground points, metres.
        sensing: (n, N) bool, sensing drones.
        footprint_radius_m: R_f, metres.
        detections_xy: n rows of (k, 2) positions of the distinct objects detected at each
            instant (an object seen by two drones counted once), metres.
        seen: the fine cells seen at each instant, if already computed
            (:func:`analysis.metrics.footprints` of ``drone_xy_m``, ``sensing``).

    Returns:
        (R^obs (NI, NJ) objects per m², NaN where never observed;
         observed mask area (NI, NJ), m² summed over instants).
    """
    m = _pad_to(np.asarray(mask, dtype=bool), grid.fine.shape) & grid.area
    mflat = m.ravel()
    t = np.asarray(t_s, dtype=np.float64)
    keep = (t >= t_from_s - 1e-9) & (t <= t_to_s + 1e-9)
    nx, ny = grid.fine.shape
    if seen is None:
        seen = footprints(grid.fine, drone_xy_m, sensing, footprint_radius_m)
    c = seen.select_rows(keep).values  # unique per instant: a count of instants per cell
    hits = np.bincount(c[mflat[c]], minlength=nx * ny)
    obs_area = grid.block_sum(hits.reshape(nx, ny).astype(np.float64)) * grid.dl_m**2
    sel = detections_xy.select_rows(keep)
    cells = search_cell_index(grid, sel.values)
    det = np.bincount(cells[cells >= 0], minlength=grid.shape[0] * grid.shape[1])
    det = det.reshape(grid.shape).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        r_obs = np.where(obs_area > 0, det / obs_area, np.nan)
    return r_obs, obs_area


@dataclass(frozen=True)
class HeatScore:
    """Spearman rank correlation of a reconstruction with the ground truth.

    Attributes:
        q: Spearman ρ (NaN if fewer than 3 cells or a constant input).
        p_value: two-sided p-value of ρ.
        n_cells: cells compared.
        coverage: n_cells / number of comparison cells (1 for Q_heat; < 1 for Q_heat^obs).
    """

    q: float
    p_value: float
    n_cells: int
    coverage: float = 1.0


def heat_score(r: FloatArray, g: FloatArray, cells: BoolArray) -> HeatScore:
    """Q_heat: Spearman ρ (average ranks for ties) of R and G over ``cells`` where both are finite.

    Args:
        r: (NI, NJ) reconstruction.
        g: (NI, NJ) ground truth.
        cells: (NI, NJ) bool comparison cells.
    """
    cells = np.asarray(cells, dtype=bool)
    ok = cells & np.isfinite(r) & np.isfinite(g)
    n = int(ok.sum())
    n_comp = int(cells.sum())
    coverage = n / n_comp if n_comp else math.nan
    a, b = np.asarray(r)[ok], np.asarray(g)[ok]
    if n < 3 or np.all(a == a[0]) or np.all(b == b[0]):
        return HeatScore(math.nan, math.nan, n, coverage)
    res = stats.spearmanr(a, b)
    return HeatScore(float(res.statistic), float(res.pvalue), n, coverage)


#: Burn-in of the ground-truth density, seconds (metrics.md §3: t_burn = 300 s for objects).
T_BURN_S = 300.0


def truth_burn_in_s(t_s: FloatArray, t_burn_s: float = T_BURN_S) -> float:
    """The burn-in to use for a run sampled at ``t_s``: ``t_burn_s``, or 0 for a run too short
    to have any instants after it (so that a short run still gets a ground-truth map)."""
    t = np.asarray(t_s, dtype=np.float64)
    return t_burn_s if len(t) and t[-1] > 2 * t_burn_s else 0.0
