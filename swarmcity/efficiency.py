"""Window efficiency η_k (spec metrics.md §2): the one implementation, used live and offline.

The co-simulation (:mod:`bridge.cosim.sim`) updates a :class:`WindowEfficiency` at every sensing
instant and logs the finished windows to ``/metrics``; the offline analysis
(:func:`analysis.metrics.window_efficiency`) recomputes all windows at once from the log. Both
count with :func:`window_counts`, so the online values equal the offline recomputation.

Windows are W_k = [k T_w, (k + 1) T_w), times in seconds of simulated time; object ids are
non-negative integers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["EDGE_EPS_S", "WindowEfficiency", "WindowSeries", "complete_windows", "window_counts"]

#: Tolerance on window edges, seconds (sensing instants are multiples of 0.5 s).
EDGE_EPS_S = 1e-6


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
        sel = (self.start_s >= t_from_s - EDGE_EPS_S) & (
            self.start_s + self.window_s <= t_to + EDGE_EPS_S
        )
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


def complete_windows(first_k: int, t_end_s: float, window_s: float) -> int:
    """Number of complete windows from window ``first_k`` up to ``t_end_s``."""
    last_complete = math.floor((t_end_s + EDGE_EPS_S) / window_s) - 1
    return max(0, last_complete - first_k + 1)


class WindowEfficiency:
    """Online window efficiency: update at every sensing instant, read the finished windows.

    Uses the same core (:func:`window_counts`) as the offline
    ``analysis.metrics.window_efficiency``, so the online values equal the offline
    recomputation from the log. Windows are aligned to multiples of T_w.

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
        k = math.floor((t + EDGE_EPS_S) / self.window_s)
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
            if (self._k + 1) * self.window_s <= t_end + EDGE_EPS_S:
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
