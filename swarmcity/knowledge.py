"""Per-agent knowledge: map copies, neighbour table, detection suppression (spec §6.1-§6.5).

Map copies are stacked over owners (M, nx, ny): M = N per-agent maps (default when faults can
lose messages), or M = 1 shared map, allowed only when every message reaches every live agent,
which makes all copies bit-identical (spec §6.5; tested). Neighbour tables stay per agent.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from swarmcity.forces import neighbour_position, neighbour_usable
from swarmcity.grid import SearchGrid
from swarmcity.layers import LayerSet
from swarmcity.modes import LANDED as _LANDED
from swarmcity.modes import QUEUED as _QUEUED
from swarmcity.modes import RETURN as _RETURN
from swarmcity.modes import TAKEOFF as _TAKEOFF
from swarmcity.modes import Mode

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = ["Knowledge", "neighbour_table", "suppress", "suppress_senders_nb"]


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _suppress_nb(cand: FloatArray, hist: FloatArray, r2: float, acc: BoolArray) -> None:
    """Greedy suppression of candidates (K, 2) against history points (H, 2), metres.

    ``acc`` (K,) is set True for each accepted candidate; accepted ones join the points.
    Per point d² = (x - p)_0² + (x - p)_1² (the operations of ``np.sum((x - p)**2, axis=1)``
    on two columns) and the minimum as the builtin ``min`` takes it (first strictly smaller
    value wins, NaN-aware exactly as the former numpy path), so the result is bit-identical.
    """
    h = hist.shape[0]
    k = cand.shape[0]
    pts = np.empty((h + k, 2))
    for q in range(h):
        pts[q, 0] = hist[q, 0]
        pts[q, 1] = hist[q, 1]
    n_pts = h
    for i in range(k):
        x0 = cand[i, 0]
        x1 = cand[i, 1]
        if n_pts:
            d0 = x0 - pts[0, 0]
            d1 = x1 - pts[0, 1]
            m = d0 * d0 + d1 * d1
            for q in range(1, n_pts):
                d0 = x0 - pts[q, 0]
                d1 = x1 - pts[q, 1]
                v = d0 * d0 + d1 * d1
                if v < m:
                    m = v
            if m < r2:
                continue
        acc[i] = True
        pts[n_pts, 0] = x0
        pts[n_pts, 1] = x1
        n_pts += 1


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def suppress_senders_nb(
    est_xy_m: FloatArray,
    rel_xy_m: FloatArray,
    sender: IntArray,
    sensing: BoolArray,
    h_start: IntArray,
    h_t_s: FloatArray,
    h_xy_m: FloatArray,
    t_s: float,
    t_min_s: float,
    r2: float,
) -> tuple[IntArray, FloatArray, IntArray, FloatArray, FloatArray]:
    """One epoch's suppression of one kind for every sender (spec §4.2, §6.2; :func:`suppress`).

    Detections (D,) grouped by ``sender`` (D,) in ascending order, offsets ``rel_xy_m`` (D, 2)
    from the sender's estimate ``est_xy_m`` (N, 2), m; only ``sensing`` (N,) senders test. The
    history is CSR per agent: agent a's source times and points are rows
    ``h_start[a]:h_start[a+1]`` of ``h_t_s`` (H,) s and ``h_xy_m`` (H, 2) m. A candidate is
    accepted unless a point with time > ``t_min_s`` = t - Δt_cars, or an earlier accepted
    candidate, lies within radius² ``r2``; the float operations of :func:`_suppress_nb`.

    Returns (sender (A,), points (A, 2)) of the accepted candidates in detection order, and the
    new history (start (N+1,), times, points): each agent's points newer than ``t_min_s``
    (older ones can never suppress again, as t only grows), then its accepted ones at ``t_s``.
    """
    n = h_start.shape[0] - 1
    # the kept history: each agent's points newer than t_min_s, in order (CSR by agent)
    k_start = np.zeros(n + 1, dtype=np.int64)
    for s in range(n):
        k_start[s + 1] = k_start[s]
        for q in range(h_start[s], h_start[s + 1]):
            if h_t_s[q] > t_min_s:
                k_start[s + 1] += 1
    k_t, k_xy = np.empty(k_start[n]), np.empty((k_start[n], 2))
    for s in range(n):
        w = k_start[s]
        for q in range(h_start[s], h_start[s + 1]):
            if h_t_s[q] > t_min_s:
                k_t[w], k_xy[w, 0], k_xy[w, 1] = h_t_s[q], h_xy_m[q, 0], h_xy_m[q, 1]
                w += 1
    d = sender.shape[0]
    acc = np.zeros(d, dtype=np.bool_)
    cand = np.empty((d, 2))
    for i in range(d):
        cand[i, 0] = est_xy_m[sender[i], 0] + rel_xy_m[i, 0]
        cand[i, 1] = est_xy_m[sender[i], 1] + rel_xy_m[i, 1]
    lo = 0
    while lo < d:  # each sender's group of detections against its kept history
        s = sender[lo]
        hi = lo + 1
        while hi < d and sender[hi] == s:
            hi += 1
        if sensing[s]:
            _suppress_nb(cand[lo:hi], k_xy[k_start[s] : k_start[s + 1]], r2, acc[lo:hi])
        lo = hi
    n_acc = 0
    for i in range(d):
        if acc[i]:
            n_acc += 1
    out_s, out_xy = np.empty(n_acc, dtype=np.int64), np.empty((n_acc, 2))
    n_new = np.zeros(n + 1, dtype=np.int64)  # accepted per agent, at index agent + 1
    a = 0
    for i in range(d):
        if acc[i]:
            out_s[a], out_xy[a, 0], out_xy[a, 1] = sender[i], cand[i, 0], cand[i, 1]
            n_new[sender[i] + 1] += 1
            a += 1
    new_start = k_start + np.cumsum(n_new)
    new_t, new_xy = np.empty(new_start[n]), np.empty((new_start[n], 2))
    a = 0
    for s in range(n):  # kept points, then the agent's accepted ones at t_s
        w = new_start[s]
        for q in range(k_start[s], k_start[s + 1]):
            new_t[w], new_xy[w, 0], new_xy[w, 1] = k_t[q], k_xy[q, 0], k_xy[q, 1]
            w += 1
        while a < n_acc and out_s[a] == s:
            new_t[w], new_xy[w, 0], new_xy[w, 1] = t_s, out_xy[a, 0], out_xy[a, 1]
            w += 1
            a += 1
    return out_s, out_xy, new_start, new_t, new_xy


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _receive_nb(
    t_s: float,
    delivered: BoolArray,
    xy_m: FloatArray,
    v_m_s: FloatArray,
    next_cell: IntArray,
    exch_cell: IntArray,
    mode: NDArray[np.int8],
    base: IntArray,
    has_base: bool,
    nb_t: FloatArray,
    nb_xy: FloatArray,
    nb_v: FloatArray,
    nb_next: IntArray,
    nb_exch: IntArray,
    nb_mode: NDArray[np.int8],
    nb_base: IntArray,
) -> None:
    """The table writes of :meth:`Knowledge.receive` pair by pair: for every delivered
    message (delivered[s, r]) the row [r, s] of each table takes the sender's values."""
    n = delivered.shape[0]
    for r in range(n):
        for s in range(n):
            if not delivered[s, r]:
                continue
            nb_t[r, s] = t_s
            nb_xy[r, s, 0] = xy_m[s, 0]
            nb_xy[r, s, 1] = xy_m[s, 1]
            nb_v[r, s, 0] = v_m_s[s, 0]
            nb_v[r, s, 1] = v_m_s[s, 1]
            nb_next[r, s, 0] = next_cell[s, 0]
            nb_next[r, s, 1] = next_cell[s, 1]
            nb_exch[r, s, 0] = exch_cell[s, 0]
            nb_exch[r, s, 1] = exch_cell[s, 1]
            nb_mode[r, s] = mode[s]
            if has_base:
                nb_base[r, s] = base[s]


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def neighbour_table(
    nb_xy: FloatArray,
    nb_v: FloatArray,
    nb_t: FloatArray,
    nb_mode: NDArray[np.int8],
    nb_next: IntArray,
    agents: IntArray,
    t_s: float,
    t_stale: float,
    extrap: float,
    q: FloatArray,
    ok: BoolArray,
    nxt: IntArray,
) -> None:
    """The neighbour tables of ``agents`` (D,) at ``t_s`` into buffers (spec §6.2): q (D, N, 2)
    = x_b + v_b min(t - t_b, extrap) (0 where not finite: never heard), ok (D, N) fresh
    (t - t_b <= T_stale), airborne (not LANDED / LOST) and not self, nxt (D, N, 2) next cells."""
    n = nb_t.shape[1]
    for r in range(agents.shape[0]):
        a = agents[r]
        for b in range(n):
            q[r, b, 0], q[r, b, 1] = neighbour_position(nb_xy, nb_v, nb_t, a, b, t_s, extrap)
            ok[r, b] = neighbour_usable(nb_t, nb_mode, a, b, t_s, t_stale)
            nxt[r, b, 0] = nb_next[a, b, 0]
            nxt[r, b, 1] = nb_next[a, b, 1]


def suppress(
    t_s: float,
    cand_xy_m: FloatArray,
    hist_t_s: FloatArray,
    hist_xy_m: FloatArray,
    window_s: float,
    radius_m: float,
) -> BoolArray:
    """(K,) accept mask of candidate sources (spec §4.2; excerpt §10.1.2).

    A candidate at x is rejected if a source was added (history or an earlier accepted
    candidate of this call) within ``radius_m`` of x in the last ``window_s`` seconds.
    Args: candidates (K, 2) and history (H, 2) in metres, history times (H,) in seconds.
    """
    cand = np.asarray(cand_xy_m, dtype=np.float64).reshape(-1, 2)
    acc = np.zeros(len(cand), dtype=bool)
    if not len(cand):
        return acc
    recent = np.asarray(hist_t_s) > t_s - window_s
    hist = np.asarray(hist_xy_m, dtype=np.float64)[recent].reshape(-1, 2)
    _suppress_nb(cand, np.ascontiguousarray(hist), radius_m * radius_m, acc)
    return acc


_NO_BASE = np.zeros(0, dtype=np.int64)  # placeholder base (N,) when receive gets none


class Knowledge:
    """Knowledge of N agents over M map owners.

    Args:
        n: number of agents N.
        shared: one shared map (M = 1) or one per agent (M = N).
        layers: the layer set built with ``n_owners = M``.
        grid: the search grid.
    """

    def __init__(self, n: int, shared: bool, layers: LayerSet, grid: SearchGrid) -> None:
        self.n = n
        self.shared = shared
        self.n_owners = 1 if shared else n
        self.owner = np.zeros(n, np.int64) if shared else np.arange(n, dtype=np.int64)
        self.layers = layers
        self.grid = grid
        self.nb_t = np.full((n, n), -np.inf)  # [receiver, sender] time of last message, s
        self.nb_xy = np.zeros((n, n, 2))
        self.nb_v = np.zeros((n, n, 2))
        self.nb_next = np.full((n, n, 2), -1, dtype=np.int64)
        self.nb_exch = np.full((n, n, 2), -1, dtype=np.int64)
        self.nb_mode = np.full((n, n), int(Mode.LANDED), dtype=np.int8)
        self.nb_base = np.full((n, n), -1, dtype=np.int64)  # target base (-1 none)
        # suppression history per kind (cars, pedestrians), CSR per agent: agent a's source
        # times (s) and points (m) are rows sup_start[kind][a]:sup_start[kind][a + 1]
        self.sup_start: list[IntArray] = [np.zeros(n + 1, np.int64) for _ in range(2)]
        self.sup_t: list[FloatArray] = [np.zeros(0) for _ in range(2)]
        self.sup_xy: list[FloatArray] = [np.zeros((0, 2)) for _ in range(2)]
        self.coarse: dict[str, FloatArray] = layers.coarse  # kept by layers.epoch_update

    def receiver_of(self, owner: int) -> int:
        """An agent whose deliveries define owner ``owner``'s map (agent 0 for the shared map)."""
        return 0 if self.shared else owner

    def receive(
        self,
        t_s: float,
        delivered: BoolArray,
        xy_m: FloatArray,
        v_m_s: FloatArray,
        next_cell: IntArray,
        exch_cell: IntArray,
        mode: IntArray,
        base: IntArray | None = None,
    ) -> None:
        """Store the epoch's delivered messages (delivered[sender, receiver]) in the tables.

        Args:
            t_s: epoch time, s.
            delivered: (N, N) bool [sender, receiver].
            xy_m, v_m_s: (N, 2) quantised broadcast position (m) and velocity (m/s).
            next_cell, exch_cell: (N, 2) int next_cell / exchanged_next_cell (-1 invalid).
            mode: (N,) int8 modes; base: (N,) int target base (-1 none; spec §6.2).
        """
        _receive_nb(
            float(t_s),
            np.ascontiguousarray(delivered, dtype=np.bool_),
            np.ascontiguousarray(xy_m, dtype=np.float64),
            np.ascontiguousarray(v_m_s, dtype=np.float64),
            np.ascontiguousarray(next_cell, dtype=np.int64),
            np.ascontiguousarray(exch_cell, dtype=np.int64),
            np.ascontiguousarray(mode, dtype=np.int8),
            _NO_BASE if base is None else np.ascontiguousarray(base, dtype=np.int64),
            base is not None,
            self.nb_t, self.nb_xy, self.nb_v, self.nb_next, self.nb_exch, self.nb_mode,
            self.nb_base,
        )  # fmt: skip

    def base_load(self, t_s: float, t_stale_s: float, n_bases: int) -> IntArray:
        """(N, B) agents each agent knows (fresh entries, self excluded) to be returning to,
        queued at or landed on each base (spec §9 ``least_eta``)."""
        n = self.n
        m = self.nb_mode
        busy = (m == _RETURN) | (m == _QUEUED) | (m == _LANDED) | (m == _TAKEOFF)
        ok = busy & (t_s - self.nb_t <= t_stale_s) & (self.nb_base >= 0)
        ok[np.arange(n), np.arange(n)] = False
        load = np.zeros((n, n_bases), dtype=np.int64)
        r, s = np.nonzero(ok)
        np.add.at(load, (r, self.nb_base[r, s]), 1)
        return load

    def neighbours(
        self, t_s: float, agents: IntArray, t_stale_s: float, extrap_s: float
    ) -> tuple[FloatArray, BoolArray, IntArray]:
        """Extrapolated positions q (D, N, 2), usable mask (D, N), next cells (D, N, 2).

        q_k = x_k + v_k min(t - t_k, extrap) (spec §6.2); entries older than T_stale dropped;
        only airborne neighbours (SURVEY/RETURN/QUEUED/TAKEOFF), self excluded.
        """
        agents = np.ascontiguousarray(agents, dtype=np.int64)
        d, n = len(agents), self.n
        q = np.empty((d, n, 2))
        ok = np.empty((d, n), dtype=bool)
        nxt = np.empty((d, n, 2), dtype=np.int64)
        neighbour_table(
            self.nb_xy, self.nb_v, self.nb_t, self.nb_mode, self.nb_next, agents, float(t_s),
            float(t_stale_s), float(extrap_s), q, ok, nxt,
        )  # fmt: skip
        return q, ok, nxt

    def refresh_coarse(self) -> None:
        """Recompute the search-cell means Phi (M, NI, NJ) of every layer (spec §4).

        The swarm does not need it per epoch: :func:`swarmcity.layers.epoch_update` keeps the
        means up to date (fused into the FTCS kernel, same summation order).
        """
        self.layers.refresh_coarse()
