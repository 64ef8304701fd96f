"""Information age of the area cells and the ideal age a_min (spec metrics.md §1).

Provenance: excerpt §11.2.3 (Eqs. 4.9-4.10: mean information age normalised by the ideal age;
initial efficiency guess E0 = 0.6). The exact formulas are design choices of metrics.md §1::

    a_c(t) = t - t_last(c)          a_min = A / (4 R_f V_n N)          E(t) = a_min / mean_c a_c(t)

:class:`AgeTracker` keeps ``t_last`` as float64 plus a running sum over the metric cells, so that
``mean_age`` costs O(1) and ``observe`` costs O(footprint cells) per sensing instant.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarmcity.grid import SearchGrid

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = ["AgeTracker", "a_min_s", "initial_ages"]


def a_min_s(area_m2: float, footprint_radius_m: float, speed_m_s: float, n_drones: int) -> float:
    """Ideal mean age a_min = A / (4 R_f V_n N), seconds (metrics.md §1).

    Args:
        area_m2: A, total area of the metric cells, m^2.
        footprint_radius_m: R_f, m.
        speed_m_s: nominal speed V_n, m/s.
        n_drones: nominal number of drones N (landed/queued drones still count).
    """
    if area_m2 < 0 or footprint_radius_m <= 0 or speed_m_s <= 0 or n_drones <= 0:
        raise ValueError("a_min_s needs A >= 0 and R_f, V_n, N > 0")
    return float(area_m2) / (4.0 * footprint_radius_m * speed_m_s * n_drones)


def initial_ages(
    grid: SearchGrid, a_min_s: float, e0: float, rng: np.random.Generator
) -> FloatArray:
    """Initial ages (nx, ny), seconds, with mean exactly a_min/E0 over the metric cells.

    One i.i.d. draw U(0, 2 a_min/E0) per search cell, given to all its fine cells; all draws are
    multiplied by one common factor so that the mean over the metric (flyable) fine cells is exactly
    a_min/E0 (metrics.md §1, excerpt §11.2.3 E0 = 0.6). Cells outside the flyable area get 0.
    """
    if e0 <= 0:
        raise ValueError("e0 must be > 0")
    target = a_min_s / e0
    ni, nj = grid.shape
    draws = rng.uniform(0.0, 2.0 * target, size=(ni, nj))
    fine = np.repeat(np.repeat(draws, grid.k, axis=0), grid.k, axis=1)
    flyable = grid.flyable
    out = np.where(flyable, fine, 0.0)
    n = int(flyable.sum())
    if n == 0:
        return out
    mean = float(out[flyable].mean())
    if mean > 0:
        out *= target / mean
    else:  # degenerate (all draws 0): uniform ages
        out[flyable] = target
    return out


class AgeTracker:
    """Running information ages of the metric cells (metrics.md §1, "fast implementation").

    Args:
        flyable: (nx, ny) bool, the metric cells (area and not no-fly).
        initial_age_s: (nx, ny) float64 ages at ``t0_s``, seconds (values outside ``flyable`` are
            ignored).
        t0_s: time of the initial ages, seconds.
    """

    #: Recompute the running sum exactly after this many observed cells (bounds float drift).
    _RESYNC_CELLS = 50_000_000

    def __init__(self, flyable: BoolArray, initial_age_s: FloatArray, t0_s: float = 0.0) -> None:
        flyable = np.asarray(flyable, dtype=bool)
        ages0 = np.asarray(initial_age_s, dtype=np.float64)
        if ages0.shape != flyable.shape:
            raise ValueError(f"initial ages shape {ages0.shape} != mask shape {flyable.shape}")
        self.shape: tuple[int, int] = (int(flyable.shape[0]), int(flyable.shape[1]))
        self._mask_flat: BoolArray = flyable.ravel().copy()
        self._n = int(self._mask_flat.sum())
        # t_last(c) = t0 - a_c(t0); outside the mask we keep +inf-free zeros (never read).
        self._t_last: FloatArray = np.where(flyable, float(t0_s) - ages0, 0.0).ravel()
        self._sum = float(self._t_last[self._mask_flat].sum())
        self._since_resync = 0
        self._t = float(t0_s)

    @property
    def n_cells(self) -> int:
        """Number of metric cells."""
        return self._n

    @property
    def t_last_s(self) -> FloatArray:
        """(nx, ny) read-only view of the last observation times, seconds (0 outside the mask)."""
        v = self._t_last.reshape(self.shape)
        v.flags.writeable = False
        return v

    def observe(self, t_s: float, cells_flat: IntArray, *, sorted_unique: bool = False) -> None:
        """Mark fine cells (flat indices into an (nx, ny) ravel) as observed at ``t_s``.

        Cells outside the metric mask are ignored; duplicates are allowed unless
        ``sorted_unique`` says the cells are already sorted and unique (then they are used as
        given, the result is the same). Cost O(len(cells)).
        """
        cells = np.asarray(cells_flat, dtype=np.int64).ravel()
        if cells.size:
            if not sorted_unique:
                cells = np.unique(cells)
            cells = cells[self._mask_flat[cells]]
        if cells.size:
            t = float(t_s)
            old = self._t_last[cells]
            self._sum += float(np.sum(t - old))
            self._t_last[cells] = t
            self._since_resync += int(cells.size)
            if self._since_resync >= self._RESYNC_CELLS:
                self._sum = float(self._t_last[self._mask_flat].sum())
                self._since_resync = 0
        self._t = max(self._t, float(t_s))

    def mean_age(self, t_s: float) -> float:
        """Mean age over the metric cells at ``t_s``, seconds: t - mean(t_last). O(1)."""
        if self._n == 0:
            return 0.0
        return float(t_s) - self._sum / self._n

    def ages(self, t_s: float) -> FloatArray:
        """(nx, ny) ages at ``t_s``, seconds; 0 outside the metric mask."""
        out = np.where(self._mask_flat, float(t_s) - self._t_last, 0.0)
        return out.reshape(self.shape)

    def max_age(self, t_s: float) -> float:
        """Maximum age over the metric cells at ``t_s``, seconds. O(cells)."""
        if self._n == 0:
            return 0.0
        return float(t_s) - float(self._t_last[self._mask_flat].min())

    def quantile(self, t_s: float, q: float) -> float:
        """q-quantile (0..1) of the ages over the metric cells at ``t_s``, seconds. O(cells)."""
        if self._n == 0:
            return 0.0
        return float(np.quantile(float(t_s) - self._t_last[self._mask_flat], q))
