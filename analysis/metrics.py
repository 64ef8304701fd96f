"""Performance metrics as pure, vectorised functions over arrays (spec metrics.md §1, §2, §4).

No I/O here: :mod:`analysis.loader` turns a log into these arrays. Conventions:

- Per-instant variable-length data (object ids present at each sensing instant, detections, ...)
  is stored CSR-like in a :class:`Ragged`: ``values`` of shape (n_total, ...) and ``offsets`` of
  shape (n_instants + 1,), row ``i`` being ``values[offsets[i]:offsets[i+1]]``.
- Object ids are non-negative integers (the loader codes SUMO string ids as integers).
- Times are seconds of simulated time (``*_s``), distances metres (``*_m``).

The window efficiency has one core, :func:`window_counts`, used both by the offline
:func:`window_efficiency` (all windows at once) and by the online :class:`WindowEfficiency`
accumulator that the bridge updates at every sensing instant.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from swarmcity.ages import AgeTracker
from swarmcity.grid import GridGeometry, footprint_cells_rows, footprint_offsets
from swarmcity.modes import Mode

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "AgeSeries",
    "Ragged",
    "SeparationStats",
    "WindowEfficiency",
    "WindowSeries",
    "age_efficiency",
    "battery_swaps",
    "detections_per_drone",
    "eta_max",
    "footprints",
    "mask_footprint_fraction",
    "mode_durations_s",
    "queue_waits_s",
    "separation",
    "window_counts",
    "window_efficiency",
]

#: Relative tolerance on window edges, seconds (sensing instants are multiples of 0.5 s).
_EPS_S = 1e-6


# --------------------------------------------------------------------------------------------
# Ragged (CSR) per-instant data
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Ragged:
    """Variable-length rows: row ``i`` is ``values[offsets[i]:offsets[i + 1]]``.

    Attributes:
        offsets: (n_rows + 1,) int64, non-decreasing, ``offsets[0] == 0``.
        values: (offsets[-1], ...) any dtype (ids: int64; positions: float64 (n, 2)).
    """

    offsets: IntArray
    values: np.ndarray

    @classmethod
    def from_rows(
        cls, rows: Sequence[np.ndarray], dtype: type = np.int64, width: int = 0
    ) -> Ragged:
        """Build from a list of per-row arrays; ``width`` > 0 gives values of shape (n, width)."""
        lengths = np.array([len(r) for r in rows], dtype=np.int64)
        offsets = np.zeros(len(rows) + 1, dtype=np.int64)
        np.cumsum(lengths, out=offsets[1:])
        shape: tuple[int, ...] = (0, width) if width else (0,)
        nonempty = [
            np.asarray(r, dtype=dtype).reshape((-1, width) if width else (-1,)) for r in rows
        ]
        values = np.concatenate(nonempty) if nonempty else np.zeros(shape, dtype=dtype)
        return cls(offsets, values)

    @property
    def n_rows(self) -> int:
        """Number of rows (instants)."""
        return len(self.offsets) - 1

    def row(self, i: int) -> np.ndarray:
        """Values of row ``i``."""
        return self.values[self.offsets[i] : self.offsets[i + 1]]

    def row_index(self) -> IntArray:
        """(n_total,) row index of each value."""
        return np.repeat(np.arange(self.n_rows, dtype=np.int64), np.diff(self.offsets))

    def select_rows(self, keep: BoolArray) -> Ragged:
        """The rows where ``keep`` (n_rows,) is True, in order."""
        keep = np.asarray(keep, dtype=bool)
        lengths = np.diff(self.offsets)[keep]
        offsets = np.zeros(len(lengths) + 1, dtype=np.int64)
        np.cumsum(lengths, out=offsets[1:])
        return Ragged(offsets, self.values[np.repeat(keep, np.diff(self.offsets))])


# --------------------------------------------------------------------------------------------
# Window efficiency (metrics.md §2)
# --------------------------------------------------------------------------------------------
def window_counts(
    present_window: IntArray,
    present_ids: IntArray,
    detected_window: IntArray,
    detected_ids: IntArray,
    n_windows: int,
) -> tuple[IntArray, IntArray]:
    """|P_k| and |O_k| per window: THE core of the window efficiency (offline and online).

    Args:
        present_window: (n_p,) window index (0 .. n_windows-1) of each presence entry.
        present_ids: (n_p,) object id (>= 0) of each presence entry (an object inside the
            area at one sensing instant); duplicates allowed.
        detected_window: (n_d,) window index of each detection entry.
        detected_ids: (n_d,) object id of each detection; duplicates allowed (several drones,
            several instants). A detection of an object not present in the window is ignored.
        n_windows: number of windows K.

    Returns:
        (n_present (K,), n_observed (K,)) int64: distinct objects present at >= 1 instant of
        window k, and distinct objects of those detected at >= 1 instant of window k.
    """
    pw = np.asarray(present_window, dtype=np.int64)
    pid = np.asarray(present_ids, dtype=np.int64)
    dw = np.asarray(detected_window, dtype=np.int64)
    did = np.asarray(detected_ids, dtype=np.int64)
    stride = max(1, int(max(pid.max(initial=-1), did.max(initial=-1))) + 1)
    pkeys = np.unique(pw * stride + pid)
    dkeys = np.unique(dw * stride + did)
    okeys = np.intersect1d(pkeys, dkeys, assume_unique=True)
    n_present = np.bincount(pkeys // stride, minlength=n_windows)[:n_windows]
    n_observed = np.bincount(okeys // stride, minlength=n_windows)[:n_windows]
    return n_present.astype(np.int64), n_observed.astype(np.int64)


@dataclass(frozen=True)
class WindowSeries:
    """Window efficiencies η_k (metrics.md §2).

    Attributes:
        window_s: T_w, seconds.
        start_s: (K,) start k·T_w of each complete window, seconds.
        n_present: (K,) |P_k|.
        n_observed: (K,) |O_k|.
    """

    window_s: float
    start_s: FloatArray
    n_present: IntArray
    n_observed: IntArray

    @property
    def eta(self) -> FloatArray:
        """(K,) η_k = |O_k|/|P_k|; NaN for a window with no object present."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(
                self.n_present > 0, self.n_observed / np.maximum(self.n_present, 1), np.nan
            )

    @property
    def end_s(self) -> float:
        """End of the last complete window, seconds (0 if there is none)."""
        return float(self.start_s[-1] + self.window_s) if len(self.start_s) else 0.0

    def mean_between(self, t_from_s: float, t_to_s: float | None = None) -> float:
        """Mean of η_k over the windows inside [t_from_s, t_to_s] (NaN windows skipped)."""
        t_to = self.end_s if t_to_s is None else t_to_s
        sel = (self.start_s >= t_from_s - _EPS_S) & (self.start_s + self.window_s <= t_to + _EPS_S)
        vals = self.eta[sel]
        vals = vals[~np.isnan(vals)]
        return float(vals.mean()) if len(vals) else math.nan

    def eta_final(self, last_s: float = 600.0, t_end_s: float | None = None) -> float:
        """η_final: mean η_k over the windows in [T − last_s, T], T = ``t_end_s`` or the end."""
        t_end = self.end_s if t_end_s is None else t_end_s
        return self.mean_between(t_end - last_s, t_end)

    def eta_mean(self, t_burn_s: float = 300.0) -> float:
        """η_mean: mean η_k over the windows after ``t_burn_s``."""
        return self.mean_between(t_burn_s)


def _complete_windows(first_k: int, t_end_s: float, window_s: float) -> int:
    """Number of complete windows from window ``first_k`` up to ``t_end_s``."""
    last_complete = math.floor((t_end_s + _EPS_S) / window_s) - 1
    return max(0, last_complete - first_k + 1)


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
    k_of_instant = np.floor((t + _EPS_S) / window_s).astype(np.int64)
    first_k = int(k_of_instant[0])
    n_windows = _complete_windows(first_k, t_end_s, window_s)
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


class WindowEfficiency:
    """Online window efficiency: update at every sensing instant, read the finished windows.

    Uses the same core (:func:`window_counts`) as :func:`window_efficiency`, so the online values
    equal the offline recomputation from the log. Windows are aligned to multiples of T_w.

    Example (bridge)::

        we = WindowEfficiency(window_s=30.0)
        for each sensing instant t:
            done = we.update(t, present_ids, detected_ids)   # newly finished windows
        we.finish(t_end_s=duration)
        we.series.eta_final(), we.series.eta_mean()
    """

    def __init__(self, window_s: float = 30.0) -> None:
        if window_s <= 0:
            raise ValueError("window_s must be > 0")
        self.window_s = float(window_s)
        self._k: int | None = None  # current (unfinished) window
        self._present: list[IntArray] = []
        self._detected: list[IntArray] = []
        self._starts: list[float] = []
        self._n_p: list[int] = []
        self._n_o: list[int] = []
        self._t_last: float | None = None
        self._dt_last = 0.0

    def update(self, t_s: float, present_ids: IntArray, detected_ids: IntArray) -> WindowSeries:
        """Add one sensing instant (time ``t_s``, ids present, ids detected).

        Returns the windows finished by this instant (usually none, sometimes one).
        """
        t = float(t_s)
        if self._t_last is not None:
            if t < self._t_last:
                raise ValueError("sensing instants must not go backwards")
            self._dt_last = t - self._t_last
        self._t_last = t
        k = math.floor((t + _EPS_S) / self.window_s)
        n_before = len(self._starts)
        if self._k is None:
            self._k = k
        elif k > self._k:
            self._close_current()
            for kk in range(self._k + 1, k):  # windows with no instant at all
                self._append(kk, 0, 0)
            self._k = k
        self._present.append(np.asarray(present_ids, dtype=np.int64).ravel())
        self._detected.append(np.asarray(detected_ids, dtype=np.int64).ravel())
        return self._tail(n_before)

    def finish(self, t_end_s: float | None = None) -> WindowSeries:
        """Close the current window if it is complete at ``t_end_s`` (default: last instant plus
        the last instant spacing); a partial window is dropped. Returns the windows closed."""
        n_before = len(self._starts)
        if self._k is not None and self._t_last is not None:
            t_end = self._t_last + self._dt_last if t_end_s is None else float(t_end_s)
            if (self._k + 1) * self.window_s <= t_end + _EPS_S:
                self._close_current()
            self._present, self._detected = [], []
            self._k = None
        return self._tail(n_before)

    @property
    def series(self) -> WindowSeries:
        """All finished windows so far."""
        return self._tail(0)

    def _close_current(self) -> None:
        assert self._k is not None
        pid = np.concatenate(self._present) if self._present else np.zeros(0, np.int64)
        did = np.concatenate(self._detected) if self._detected else np.zeros(0, np.int64)
        n_p, n_o = window_counts(
            np.zeros(len(pid), np.int64), pid, np.zeros(len(did), np.int64), did, 1
        )
        self._append(self._k, int(n_p[0]), int(n_o[0]))
        self._present, self._detected = [], []

    def _append(self, k: int, n_p: int, n_o: int) -> None:
        self._starts.append(k * self.window_s)
        self._n_p.append(n_p)
        self._n_o.append(n_o)

    def _tail(self, i0: int) -> WindowSeries:
        return WindowSeries(
            self.window_s,
            np.asarray(self._starts[i0:], dtype=np.float64),
            np.asarray(self._n_p[i0:], dtype=np.int64),
            np.asarray(self._n_o[i0:], dtype=np.int64),
        )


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
        sel = (self.t_s >= t_from_s - _EPS_S) & (self.t_s <= t_to_s + _EPS_S)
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
    bins = np.floor((t + _EPS_S) / sample_s).astype(np.int64)
    tail_bins = np.floor((t + _EPS_S) / tail_every_s).astype(np.int64)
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


# --------------------------------------------------------------------------------------------
# Operations and safety (metrics.md §4)
# --------------------------------------------------------------------------------------------
def detections_per_drone(detection_drone: IntArray, n_drones: int) -> IntArray:
    """(N,) number of detections made by each drone, from the (K,) drone index of each one."""
    return np.bincount(np.asarray(detection_drone, dtype=np.int64), minlength=n_drones)[:n_drones]


def mode_durations_s(modes: NDArray[np.int8], dt_s: float) -> dict[str, FloatArray]:
    """Time spent in each mode per drone: {mode name: (N,) seconds}, from (n, N) mode samples
    taken every ``dt_s`` seconds (each sample stands for ``dt_s``)."""
    m = np.asarray(modes)
    return {mode.name: (m == mode).sum(axis=0) * float(dt_s) for mode in Mode}


def battery_swaps(modes: NDArray[np.int8]) -> IntArray:
    """(N,) number of battery exchanges: entries into LANDED from another mode, (n, N) samples.

    A drone landed at the first sample is not counted (it has not exchanged yet)."""
    m = np.asarray(modes)
    if len(m) < 2:
        return np.zeros(m.shape[1] if m.ndim == 2 else 0, dtype=np.int64)
    landed = m == Mode.LANDED
    return (landed[1:] & ~landed[:-1]).sum(axis=0).astype(np.int64)


def queue_waits_s(modes: NDArray[np.int8], dt_s: float) -> FloatArray:
    """Durations, seconds, of every complete-or-ongoing QUEUED episode of every drone."""
    q = np.asarray(modes) == Mode.QUEUED
    if q.size == 0:
        return np.zeros(0)
    pad = np.zeros((1, q.shape[1]), dtype=bool)
    d = np.diff(np.vstack([pad, q, pad]).astype(np.int8), axis=0)  # (n+1, N)
    starts = np.argwhere(d.T == 1)
    ends = np.argwhere(d.T == -1)
    # argwhere on the transpose sorts by drone then time: starts and ends pair up in order.
    return (ends[:, 1] - starts[:, 1]) * float(dt_s)


@dataclass(frozen=True)
class SeparationStats:
    """Pairwise separation of the airborne drones (metrics.md §4).

    Attributes:
        min_distance_m: minimum true distance over all airborne pairs and instants (inf if none).
        violations: pair-instants closer than R_s.
        collisions: pair-instants closer than 1 m.
        min_distance_series_m: (n,) minimum distance at each instant (inf with < 2 airborne).
    """

    min_distance_m: float
    violations: int
    collisions: int
    min_distance_series_m: FloatArray


def separation(
    positions_m: FloatArray,
    airborne: BoolArray,
    safety_radius_m: float,
    collision_m: float = 1.0,
    chunk: int = 4096,
) -> SeparationStats:
    """Separation statistics from (n, N, 2 or 3) true positions and (n, N) airborne flags."""
    pos = np.asarray(positions_m, dtype=np.float64)
    air = np.asarray(airborne, dtype=bool)
    n, nd = air.shape
    iu, ju = np.triu_indices(nd, k=1)
    series = np.full(n, np.inf)
    viol = coll = 0
    for a in range(0, n, chunk):
        p = pos[a : a + chunk]
        ok = air[a : a + chunk][:, iu] & air[a : a + chunk][:, ju]
        d = np.linalg.norm(p[:, iu] - p[:, ju], axis=-1)
        d = np.where(ok, d, np.inf)
        if d.shape[1]:
            series[a : a + chunk] = d.min(axis=1)
        viol += int((d < safety_radius_m).sum())
        coll += int((d < collision_m).sum())
    return SeparationStats(float(series.min(initial=np.inf)), viol, coll, series)
