"""Coverage metrics as pure, vectorised functions over arrays (spec metrics.md §1, §2).

No I/O here: :mod:`analysis.loader` turns a log into these arrays. Conventions:

- Per-instant variable-length data (object ids present at each sensing instant, detections, ...)
  is stored CSR-like in a :class:`~analysis.ragged.Ragged`.
- Object ids are non-negative integers (the loader codes SUMO string ids as integers).
- Times are seconds of simulated time (``*_s``), distances metres (``*_m``).

The window efficiency has one implementation, :mod:`swarmcity.efficiency`: the offline
:func:`window_efficiency` (all windows at once) counts with its :func:`window_counts`, the
same core the co-simulation's online :class:`~swarmcity.efficiency.WindowEfficiency` uses.
Operations and safety (§4) are in :mod:`analysis.operations`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from analysis.ragged import Ragged
from swarmcity.ages import AgeTracker
from swarmcity.efficiency import EDGE_EPS_S, WindowSeries, complete_windows, window_counts
from swarmcity.grid import GridGeometry, footprint_cells_rows, footprint_offsets

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "AgeSeries",
    "age_efficiency",
    "eta_max",
    "footprints",
    "mask_footprint_fraction",
    "window_efficiency",
]


# --------------------------------------------------------------------------------------------
# Window efficiency, offline (metrics.md §2)
# --------------------------------------------------------------------------------------------
def window_efficiency(
    t_s: FloatArray,
    present: Ragged,
    detected: Ragged,
    window_s: float = 30.0,
    t_end_s: float | None = None,
) -> WindowSeries:
    """Offline window efficiency over all complete windows W_k = [k T_w, (k+1) T_w).

    Args:
        t_s: (n,) sensing instants, seconds, increasing.
        present: n rows of ids of the objects inside the area at each instant.
        detected: n rows of ids of the objects detected at each instant (duplicates allowed).
        window_s: T_w, seconds.
        t_end_s: end of the covered time; default last instant + the median instant spacing
            (so instants 0, 0.5, ..., 3599.5 cover 3600 s). Windows ending after it are partial
            and dropped, as in :class:`WindowEfficiency`.
    """
    t = np.asarray(t_s, dtype=np.float64)
    if present.n_rows != len(t) or detected.n_rows != len(t):
        raise ValueError("present/detected must have one row per instant")
    if len(t) == 0:
        return WindowSeries(window_s, np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64))
    if t_end_s is None:
        t_end_s = float(t[-1] + (np.median(np.diff(t)) if len(t) > 1 else 0.0))
    k_of_instant = np.floor((t + EDGE_EPS_S) / window_s).astype(np.int64)
    first_k = int(k_of_instant[0])
    n_windows = complete_windows(first_k, t_end_s, window_s)
    kk = k_of_instant - first_k
    n_p, n_o = window_counts(
        kk[present.row_index()],
        present.values,
        kk[detected.row_index()],
        detected.values,
        n_windows,
    )
    starts = (first_k + np.arange(n_windows)) * window_s
    return WindowSeries(window_s, starts.astype(np.float64), n_p, n_o)


# --------------------------------------------------------------------------------------------
# Upper bound (metrics.md §2)
# --------------------------------------------------------------------------------------------
def eta_max(
    n_drones: int,
    footprint_radius_m: float,
    speed_m_s: float,
    window_s: float,
    mask_area_m2: float,
    f_mask: float = 1.0,
) -> float:
    """η_max = min(1, N (2 R_f V_n T_w + π R_f²) / A_M), times ``f_mask`` (f_M) if given."""
    if mask_area_m2 <= 0:
        return math.nan
    swept = 2.0 * footprint_radius_m * speed_m_s * window_s + math.pi * footprint_radius_m**2
    return min(1.0, n_drones * swept / mask_area_m2) * float(f_mask)


def mask_footprint_fraction(mask: BoolArray, cell_m: float, footprint_radius_m: float) -> float:
    """f_M: mean, over the mask cells, of the fraction of a footprint centred there on the mask.

    Args:
        mask: (nx, ny) bool task mask (road or pedestrian) on the fine grid.
        cell_m: fine cell side dl, metres.
        footprint_radius_m: R_f, metres.
    """
    m = np.asarray(mask, dtype=bool)
    if not m.any():
        return math.nan
    off = footprint_offsets(footprint_radius_m, cell_m)
    r = int(np.abs(off).max())
    stencil = np.zeros((2 * r + 1, 2 * r + 1))
    stencil[off[:, 0] + r, off[:, 1] + r] = 1.0
    conv = signal.fftconvolve(m.astype(np.float64), stencil, mode="same")
    return float(np.clip(conv[m] / len(off), 0.0, 1.0).mean())


def footprints(
    geometry: GridGeometry,
    drone_xy_m: FloatArray,
    active: BoolArray,
    footprint_radius_m: float,
    block: int = 512,
) -> Ragged:
    """The fine cells seen at each instant: the union of the footprints of the active drones.

    Args:
        geometry: the fine grid.
        drone_xy_m: (n, N, 2) ground points, metres.
        active: (n, N) bool, drones that sense (positions must be finite where True).
        footprint_radius_m: R_f, metres.
        block: instants per vectorised batch (bounds the memory).

    Returns:
        n rows of sorted unique flat cell indices (the cells of
        :func:`swarmcity.grid.footprint_cells` of each instant's active drones).
    """
    xy = np.asarray(drone_xy_m, dtype=np.float64)
    act = np.asarray(active, dtype=bool)
    n = act.shape[0]
    offs, vals = [np.zeros(1, np.int64)], []
    total = 0
    for a in range(0, n, block):
        sel = act[a : a + block]
        rows, cols = np.nonzero(sel)
        o, v = footprint_cells_rows(
            geometry, xy[a : a + block][rows, cols], rows, sel.shape[0], footprint_radius_m
        )
        offs.append(o[1:] + total)
        vals.append(v)
        total += len(v)
    values = np.concatenate(vals) if vals else np.zeros(0, np.int64)
    return Ragged(np.concatenate(offs), values)


# --------------------------------------------------------------------------------------------
# Information age (metrics.md §1)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AgeSeries:
    """Information-age series over the metric cells.

    Attributes:
        a_min_s: the ideal age a_min, seconds.
        t_s: (m,) sample times, seconds (about every ``sample_s``); the first sample is the
            initial state, before any observation (so E(0) = E0).
        mean_age_s: (m,) ā(t), seconds.
        tail_t_s: (q,) sample times of the tail statistics, seconds.
        max_age_s: (q,) a_max(t), seconds.
        p95_age_s: (q,) 95th-percentile age, seconds.
        final_age_s: (nx, ny) age of every cell at the last instant, seconds (0 outside the
            metric cells); None if there was no instant.
    """

    a_min_s: float
    t_s: FloatArray
    mean_age_s: FloatArray
    tail_t_s: FloatArray
    max_age_s: FloatArray
    p95_age_s: FloatArray
    final_age_s: FloatArray | None = None

    @property
    def efficiency(self) -> FloatArray:
        """(m,) E(t) = a_min / ā(t)."""
        with np.errstate(divide="ignore"):
            return self.a_min_s / self.mean_age_s

    def _ratio_of_means(self, t_from_s: float, t_to_s: float) -> float:
        sel = (self.t_s >= t_from_s - EDGE_EPS_S) & (self.t_s <= t_to_s + EDGE_EPS_S)
        if not sel.any():
            return math.nan
        return self.a_min_s / float(self.mean_age_s[sel].mean())

    @property
    def t_end_s(self) -> float:
        """Time of the last sample, seconds."""
        return float(self.t_s[-1]) if len(self.t_s) else 0.0

    def e_final(self, last_s: float = 600.0) -> float:
        """E_final = a_min / mean of ā over [T − last_s, T] (ratio of means)."""
        return self._ratio_of_means(self.t_end_s - last_s, self.t_end_s)

    def e_mean(self, t_burn_s: float | None = None) -> float:
        """E_mean = a_min / mean of ā over [t_burn, T], t_burn = 5 a_min by default."""
        t_burn = 5.0 * self.a_min_s if t_burn_s is None else t_burn_s
        return self._ratio_of_means(t_burn, self.t_end_s)

    def max_over_a_min(self) -> float:
        """a_max / a_min at the last tail sample."""
        return float(self.max_age_s[-1] / self.a_min_s) if len(self.max_age_s) else math.nan

    def p95_over_a_min(self) -> float:
        """95th-percentile age / a_min at the last tail sample."""
        return float(self.p95_age_s[-1] / self.a_min_s) if len(self.p95_age_s) else math.nan


def age_efficiency(
    geometry: GridGeometry,
    cells: BoolArray,
    initial_age_s: FloatArray,
    a_min_s: float,
    t_s: FloatArray,
    drone_xy_m: FloatArray,
    sensing: BoolArray,
    footprint_radius_m: float,
    sample_s: float = 1.0,
    tail_every_s: float = 10.0,
    seen: Ragged | None = None,
    tail_last_only: bool = False,
) -> AgeSeries:
    """Information age of ``cells`` observed by the footprints of the sensing drones.

    Args:
        geometry: the fine grid (shape (nx, ny)).
        cells: (nx, ny) bool metric cells (flyable area; or a task mask for the road age).
        initial_age_s: (nx, ny) ages at ``t_s[0]``, seconds (swarmcity.ages.initial_ages).
        a_min_s: a_min for these cells, seconds (swarmcity.ages.a_min_s).
        t_s: (n,) sensing instants, seconds.
        drone_xy_m: (n, N, 2) true ground points of the drones, metres.
        sensing: (n, N) bool, airborne with sensing on.
        footprint_radius_m: R_f, metres.
        sample_s: period of the ā samples, seconds (the first instant of each period).
        tail_every_s: period of the max / 95th-percentile samples, seconds (O(cells) each).
        seen: the cells seen at each instant, if already computed (:func:`footprints` of
            ``drone_xy_m``, ``sensing``, ``footprint_radius_m``).
        tail_last_only: take the max / 95th-percentile only at the last tail sample time
            (what a summary reports), not at every one (O(cells) each).
    """
    t = np.asarray(t_s, dtype=np.float64)
    xy = np.asarray(drone_xy_m, dtype=np.float64)
    sens = np.asarray(sensing, dtype=bool)
    if seen is None:
        seen = footprints(geometry, xy, sens, footprint_radius_m)
    tracker = AgeTracker(cells, initial_age_s, float(t[0]) if len(t) else 0.0)
    ts, means = [], []
    tts, maxs, p95s = [], [], []
    if len(t):
        ts.append(float(t[0]))
        means.append(tracker.mean_age(float(t[0])))
    bins = np.floor((t + EDGE_EPS_S) / sample_s).astype(np.int64)
    tail_bins = np.floor((t + EDGE_EPS_S) / tail_every_s).astype(np.int64)
    first_in_bin = np.r_[True, bins[1:] != bins[:-1]] if len(t) else np.zeros(0, bool)
    first_in_tail = np.r_[True, tail_bins[1:] != tail_bins[:-1]] if len(t) else np.zeros(0, bool)
    if tail_last_only and first_in_tail.any():
        last = int(np.flatnonzero(first_in_tail)[-1])
        first_in_tail[:] = False
        first_in_tail[last] = True
    so = seen.offsets
    for i in range(len(t)):
        if so[i + 1] > so[i]:
            tracker.observe(t[i], seen.values[so[i] : so[i + 1]], sorted_unique=True)
        if first_in_bin[i] and i > 0:
            ts.append(float(t[i]))
            means.append(tracker.mean_age(float(t[i])))
        if first_in_tail[i]:
            tts.append(float(t[i]))
            maxs.append(tracker.max_age(float(t[i])))
            p95s.append(tracker.quantile(float(t[i]), 0.95))
    return AgeSeries(
        float(a_min_s),
        np.asarray(ts),
        np.asarray(means),
        np.asarray(tts),
        np.asarray(maxs),
        np.asarray(p95s),
        tracker.ages(float(t[-1])) if len(t) else None,
    )
