"""The FTCS step: the cell formula and the numba drivers that apply it to a stack of maps.

Provenance: spec algorithm.md §5.1-§5.2; excerpt §12.1.4 (Eqs. 12.6-12.7). :func:`ftcs_cell` is
the formula; every FTCS kernel of the package calls it. :class:`swarmcity.pheromone.FtcsOperator`
is the entry point; this module holds what it runs.

Arrays: a stack ``a`` (M, nx, ny) float64 of M maps that share the face coefficients ``cx``
(nx+1, ny) and ``cy`` (nx, ny+1) (D dt/dl^2, zero on the area edge); sources ``src`` (1, nx, ny)
shared by every map or (M, nx, ny), 1/s; row spans (1 or M, nx, 2) int [lo, hi) (the columns a
row computes, :meth:`~swarmcity.pheromone.FtcsOperator.spans`); search-cell means (M, nx/k, ny/k)
or (0, 0, 0) for none.

Per-map source overrides: map m computes with S^eff = ``o_val[q]`` instead of the source at the
flat cells ``o_idx[q]`` (sorted), q in o_start[m]..o_start[m+1]-1, with (M+1,) ``o_start``. That
is how the owners of per-agent maps share one source field while each withholds production in
the cells it held (spec §5.3 S^eff = S (1 - H)): the override is written into the shared source
row just before the map computes that row and restored just after, so each map sees exactly the
source it would see alone.

A stack is stepped in one call, in bands of rows: every map steps the band in turn, so the
band's face and source rows stay in cache while the maps read them, and each map streams a
band at a time (stepping all maps row by row together was slower: 30 interleaved streams
defeat the prefetcher). With 30 per-agent maps that replaces 30 calls from Python with one.
"""

from __future__ import annotations

import os

# The parallel kernel's threads sleep at a barrier instead of spinning (OpenMP's default spins):
# spinning threads cost far more than they save when another process shares the cores. Only
# a default: a user's setting wins. Must be set before the first parallel call.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["PARALLEL_MIN_CELLS", "PHI_FLOOR", "ftcs_cell", "ftcs_stack_nb", "row_chunks"]

#: Concentrations below this are set to 0 by :func:`ftcs_cell`. A spreading front would otherwise
#: leave subnormal numbers (below 2.2e-308) behind it, whose arithmetic is about 5x
#: slower (a 1000 x 1000 step: 12.6 ms normal, 55.5 ms subnormal); 1e-300 of pheromone means
#: nothing next to any value a decision compares.
PHI_FLOOR = 1e-300

#: Stacks with fewer cells than this (all maps together) are stepped on one thread. Below about
#: a million cells (one map of 2 x 2 km at 2 m) a whole run gains nothing from threads (the 800 m
#: city's shared map: 400 x 400), and threads lose much when another process shares the cores
#: (the runs of a sweep are single-threaded processes). 30 per-agent maps of the 800 m city are
#: 4.8 million cells: their step uses every thread.
PARALLEL_MIN_CELLS = 1 << 20


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", inline="always")
def ftcs_cell(
    p: float,
    east: float,
    west: float,
    north: float,
    south: float,
    cx_east: float,
    cx_west: float,
    cy_north: float,
    cy_south: float,
    src: float,
    dt: float,
    lose: float,
) -> float:
    """One FTCS step of one cell (spec §5.1; excerpt Eqs. 12.6-12.7): the formula.

    phi' = phi + [cx_e (phi_e - phi) - cx_w (phi - phi_w) + cy_n (phi_n - phi) - cy_s (phi -
    phi_s)] + (S^eff dt - rho dt phi), where cx_*, cy_* = D_face dt/dl^2 of the four faces
    (harmonic means, Eq. 12.9; 0 on the area edge: Neumann, Eq. 12.11), ``east``/``west`` the
    neighbours along x (i+1, i-1), ``north``/``south`` along y (j+1, j-1), ``src`` S^eff in
    1/s and ``lose`` = rho dt. Every FTCS kernel of the package calls this function. A result
    smaller in size than :data:`PHI_FLOOR` is 0 (no subnormal numbers).
    """
    acc = (
        cx_east * (east - p)
        - cx_west * (p - west)
        + cy_north * (north - p)
        - cy_south * (p - south)
    )
    out = p + acc + (src * dt - lose * p)
    return out if abs(out) >= PHI_FLOOR else 0.0


# Not inline="always": inlined at numba's level (with its array views), the row loop ran 2x
# slower; LLVM still inlines the compiled function where it pays.
@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _ftcs_row(
    a: FloatArray,
    i: int,
    up: FloatArray,
    cur: FloatArray,
    down: FloatArray,
    cx: FloatArray,
    cy: FloatArray,
    src: FloatArray,
    dt: float,
    lose: float,
    lo: int,
    hi: int,
    c_lo: int,
    c_hi: int,
) -> None:
    """Columns lo..hi-1 of row ``i`` of one FTCS step of the (nx, ny) map ``a``, in place:
    ``cur`` (ny + 2) first gets the original row i with ghost cells over columns c_lo..c_hi-1 (which
    must cover lo-1..hi and what the next row reads of it), ``up`` (padded) holds the original
    row i-1, ``down`` (ny) the original row i+1; each cell by :func:`ftcs_cell`. The ghost cells
    equal their neighbour, and the edge faces are 0, so they contribute exactly 0 (zero flux)."""
    ny = a.shape[1]
    dst, orig = cur[c_lo + 1 : c_hi + 1], a[i, c_lo:c_hi]
    for j in range(c_hi - c_lo):
        dst[j] = orig[j]
    cur[0] = a[i, 0]
    cur[ny + 1] = a[i, ny - 1]
    # views from column lo, so the loop counts from 0: a loop over range(lo, hi) pays numba's
    # negative-index check on every access (12x slower)
    n = max(hi - lo, 0)
    lo = min(lo, ny)
    # the new values go straight into row i: its old values are in ``cur``
    c, u, dn, out = cur[lo : hi + 2], up[lo : hi + 2], down[lo:hi], a[i, lo:hi]
    cxi, cxn, cyi, si = cx[i, lo:hi], cx[i + 1, lo:hi], cy[i, lo : hi + 1], src[i, lo:hi]
    for j in range(n):
        out[j] = ftcs_cell(
            c[j + 1], dn[j], u[j + 1], c[j + 2], c[j],
            cxn[j], cxi[j], cyi[j + 1], cyi[j], si[j], dt, lose,
        )  # fmt: skip


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", inline="always")
def _add_row_to_means(a: FloatArray, i: int, k: int, means: FloatArray, bj0: int, nb: int) -> None:
    """Add row ``i`` of ``a`` to the k x k block sums in ``means`` (row-major order), blocks
    bj0..nb-1 (the others hold only zeros of this row: adding them changes no sum).

    Each block adds its k values in column order, so the sums are those of
    :func:`swarmcity.pheromone.block_means`; four blocks at a time, as four independent chains
    of additions (one chain per block is bound by the adder's latency; lanes across blocks
    need strided loads: both about 2.3x slower here).
    """
    mrow = means[i // k]
    ai = a[i]
    b = bj0
    while b + 4 <= nb:
        r0, r1, r2, r3 = ai[b * k :], ai[(b + 1) * k :], ai[(b + 2) * k :], ai[(b + 3) * k :]
        s0, s1, s2, s3 = mrow[b], mrow[b + 1], mrow[b + 2], mrow[b + 3]
        for t in range(k):
            s0 += r0[t]
            s1 += r1[t]
            s2 += r2[t]
            s3 += r3[t]
        mrow[b], mrow[b + 1], mrow[b + 2], mrow[b + 3] = s0, s1, s2, s3
        b += 4
    while b < nb:
        r0, s0 = ai[b * k :], mrow[b]
        for t in range(k):
            s0 += r0[t]
        mrow[b] = s0
        b += 1


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", inline="always")
def _ftcs_rows(
    a: FloatArray,
    lo: int,
    hi: int,
    up0: FloatArray,
    down_last: FloatArray,
    cx: FloatArray,
    cy: FloatArray,
    src: FloatArray,
    dt: float,
    lose: float,
    k: int,
    means: FloatArray,
    last: bool,
    spans: IntArray,
    o_idx: IntArray,
    o_val: FloatArray,
    prev: FloatArray,
    cur: FloatArray,
    keep: FloatArray,
) -> None:
    """Rows lo..hi-1 of one FTCS step of the (nx, ny) map ``a`` in place (:func:`_ftcs_row`
    per row), with the source ``src`` (nx, ny) overridden at the sorted flat cells ``o_idx``.
    ``prev``, ``cur`` (ny + 2) and ``keep`` (ny) are scratch.

    The original values of rows i-1 and i are kept in two ghost-padded row buffers, so no
    second grid and no copy back are needed. ``up0`` (ny + 2, padded): the original row lo-1
    (unused for lo = 0); ``down_last`` (ny): the original row hi (unused for hi = nx). With
    ``last``, each new row is added to the k x k block sums in ``means``. Row i is computed
    over columns spans[i, 0]..spans[i, 1]-1 (empty when spans[i, 0] >= spans[i, 1]).
    """
    nx, ny = a.shape
    q = np.searchsorted(o_idx, lo * ny)
    for i in range(lo, hi):
        up = (up0 if lo > 0 else cur) if i == lo else prev
        down = down_last if (i == hi - 1 and hi < nx) else a[min(i + 1, nx - 1)]
        s_lo, s_hi = spans[i, 0], spans[i, 1]
        # the buffer of row i must hold its values where row i and row i+1 compute (+- 1)
        c_lo, c_hi = s_lo, s_hi
        if i + 1 < hi:
            c_lo, c_hi = min(c_lo, spans[i + 1, 0]), max(c_hi, spans[i + 1, 1])
        p = q
        while q < o_idx.shape[0] and o_idx[q] < (i + 1) * ny:  # the overrides in row i
            j = o_idx[q] - i * ny
            keep[q - p] = src[i, j]
            src[i, j] = o_val[q]
            q += 1
        _ftcs_row(
            a, i, up, cur, down, cx, cy, src, dt, lose, s_lo, s_hi, max(c_lo - 1, 0),
            min(c_hi + 1, ny),
        )  # fmt: skip
        for t in range(p, q):
            src[i, o_idx[t] - i * ny] = keep[t - p]
        if last and s_lo < s_hi:
            _add_row_to_means(a, i, k, means, s_lo // k, min(-(-s_hi // k), ny // k))
        prev, cur = cur, prev


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", inline="always")
def _divide_means(means: FloatArray, k: int) -> None:
    kk = float(k * k)
    for m in range(means.shape[0]):
        for bi in range(means.shape[1]):
            for bj in range(means.shape[2]):
                means[m, bi, bj] = means[m, bi, bj] / kk


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", inline="always")
def _band_rows(n_maps: int, nx: int, ny: int) -> int:
    """Rows per band: the whole map for one map; else about 16 K cells, so that a band of the
    face and source rows (about 400 KB) stays in a core's cache while every map steps it."""
    return nx if n_maps == 1 else max(8, (1 << 14) // ny)


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", inline="always")
def _ftcs_chunk(
    a: FloatArray,
    lo: int,
    hi: int,
    up_halo: FloatArray,
    down_halo: FloatArray,
    cx: FloatArray,
    cy: FloatArray,
    src: FloatArray,
    dt: float,
    lose: float,
    k: int,
    means: FloatArray,
    last: bool,
    spans: IntArray,
    o_start: IntArray,
    o_idx: IntArray,
    o_val: FloatArray,
) -> None:
    """Rows lo..hi-1 of one FTCS step of every map of the stack ``a`` in place, in bands of
    :func:`_band_rows` rows: each band of every map in turn (:func:`_ftcs_rows`).

    ``up_halo`` (M, ny + 2): the original row lo-1 of each map, padded (unused for lo = 0);
    ``down_halo`` (M, ny): the original row hi (unused for hi = nx). Before a map computes a
    band, the band's last row is copied aside: the next band reads its original values.
    """
    n_maps, nx, ny = a.shape
    band = _band_rows(n_maps, nx, ny)
    halo = up_halo.copy()
    nxt = np.empty_like(halo)
    prev, cur, keep = np.zeros(ny + 2), np.zeros(ny + 2), np.empty(ny)
    no_means = np.empty((0, 0))
    b_lo = lo
    while b_lo < hi:
        b_hi = min(b_lo + band, hi)
        for m in range(n_maps):
            am = a[m]
            if b_hi < hi:
                nxt[m, 1 : ny + 1] = am[b_hi - 1]
                nxt[m, 0] = am[b_hi - 1, 0]
                nxt[m, ny + 1] = am[b_hi - 1, ny - 1]
            down = am[b_hi] if b_hi < hi else down_halo[m]
            mm = means[m] if last else no_means
            sm = src[m] if src.shape[0] > 1 else src[0]
            sp = spans[m] if spans.shape[0] > 1 else spans[0]
            oi, ov = o_idx[o_start[m] : o_start[m + 1]], o_val[o_start[m] : o_start[m + 1]]
            _ftcs_rows(
                am, b_lo, b_hi, halo[m], down, cx, cy, sm, dt, lose, k, mm, last, sp, oi, ov,
                prev, cur, keep,
            )  # fmt: skip
        halo, nxt = nxt, halo
        b_lo = b_hi


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def ftcs_stack_nb(
    a: FloatArray,
    cx: FloatArray,
    cy: FloatArray,
    src: FloatArray,
    dt: float,
    lose: float,
    n_steps: int,
    k: int,
    means: FloatArray,
    spans: IntArray,
    o_start: IntArray,
    o_idx: IntArray,
    o_val: FloatArray,
) -> None:
    """n_steps FTCS steps of the stack ``a`` (M, nx, ny) in place, sources (with the per-map
    overrides) and evaporation fused, on one thread, each row over its span. If ``means`` is
    (M, nx/k, ny/k), the last step also writes each map's k x k block means into it (row-major
    summation order, the same as :func:`swarmcity.pheromone.block_means`)."""
    n_maps, nx, ny = a.shape
    do_means = means.shape[0] > 0
    up, down = np.zeros((n_maps, ny + 2)), np.zeros((n_maps, ny))
    for step in range(n_steps):
        last = do_means and step == n_steps - 1
        if last:
            means[:, :, :] = 0.0
        _ftcs_chunk(
            a, 0, nx, up, down, cx, cy, src, dt, lose, k, means, last, spans, o_start, o_idx,
            o_val,
        )  # fmt: skip
    if do_means:
        _divide_means(means, k)


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", parallel=True)
def ftcs_stack_parallel_nb(
    a: FloatArray,
    cx: FloatArray,
    cy: FloatArray,
    src: FloatArray,
    dt: float,
    lose: float,
    n_steps: int,
    k: int,
    means: FloatArray,
    spans: IntArray,
    o_start: IntArray,
    o_idx: IntArray,
    o_val: FloatArray,
    bounds: IntArray,
) -> None:
    """:func:`ftcs_stack_nb` with the rows split into chunks [bounds[c], bounds[c+1]) that
    threads step at once (numba prange). Before each step the original rows next to each
    chunk are copied aside, so every cell sees the same values as on one thread: the result
    is bit for bit that of :func:`ftcs_stack_nb`. Chunk edges are multiples of k. A source
    override is written and restored by the thread that owns its row."""
    n_maps, nx, ny = a.shape
    nch = bounds.shape[0] - 1
    halo_up = np.zeros((nch, n_maps, ny + 2))
    halo_down = np.zeros((nch, n_maps, ny))
    do_means = means.shape[0] > 0
    for step in range(n_steps):
        last = do_means and step == n_steps - 1
        if last:
            means[:, :, :] = 0.0
        for c in range(nch):
            lo, hi = bounds[c], bounds[c + 1]
            for m in range(n_maps):
                if lo > 0:
                    halo_up[c, m, 1 : ny + 1] = a[m, lo - 1]
                    halo_up[c, m, 0] = a[m, lo - 1, 0]
                    halo_up[c, m, ny + 1] = a[m, lo - 1, ny - 1]
                if hi < nx:
                    halo_down[c, m, :] = a[m, hi]
        for c in numba.prange(nch):
            _ftcs_chunk(
                a, bounds[c], bounds[c + 1], halo_up[c], halo_down[c], cx, cy, src, dt, lose,
                k, means, last, spans, o_start, o_idx, o_val,
            )  # fmt: skip
    if do_means:
        _divide_means(means, k)


def row_chunks(
    nx: int, ny: int, k: int, spans: IntArray | None = None, n_maps: int = 1
) -> IntArray | None:
    """Row chunk bounds for :func:`ftcs_stack_parallel_nb`, one per numba thread, edges at whole
    multiples of k (block rows); None (one thread) when there is one thread or the stack of
    ``n_maps`` maps is small (< :data:`PARALLEL_MIN_CELLS` cells in all). With ``spans`` (nx, 2)
    or (S, nx, 2) (summed over S) the chunks hold about equal numbers of computed cells (a
    city's area is not spread evenly over its rows)."""
    unit = max(k, 1)
    units = nx // unit
    if n_maps * nx * ny < PARALLEL_MIN_CELLS or units < 2 or nx % unit:
        return None  # before asking numba for its threads: that costs 26 µs a call
    if (threads := numba.get_num_threads()) < 2:
        return None
    n = min(threads, units)
    if spans is None:
        return np.array([round(c * units / n) * unit for c in range(n + 1)], dtype=np.int64)
    sp = spans.reshape(-1, nx, 2)
    # work of a block row: its computed cells, plus a row's copy (about ny/8 cells' worth)
    width = (np.clip(sp[:, :, 1] - sp[:, :, 0], 0, None) + ny // 8).sum(axis=0)
    cum = np.concatenate([[0], np.cumsum(width.reshape(units, unit).sum(axis=1))])
    cuts = np.searchsorted(cum, cum[-1] * np.arange(1, n) / n)
    edges = np.concatenate([[0], np.clip(cuts, 1, units - 1), [units]]) * unit
    return np.maximum.accumulate(edges).astype(np.int64)
