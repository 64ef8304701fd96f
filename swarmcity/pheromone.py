"""Pheromone dynamics: finite-volume FTCS diffusion with sources, evaporation and consumption.

Provenance: spec algorithm.md §5.1-§5.3; excerpt §12.1.4 (Eqs. 12.1-12.12). The equation is

    dphi/dt = div(D grad phi) + S - rho*phi,   zero flux at the area boundary and into D = 0 cells

discretised on the fine grid (cell side dl, metres) as in excerpt Eqs. 12.6-12.7, with face
coefficients by the harmonic mean of the two adjacent cells (excerpt Eq. 12.9; using the two
*adjacent* cells is the spec's design-choice reading of the printed i-1/i+1 indices).

Arrays: a layer ``phi`` is (nx, ny) float64 (or a stack (M, nx, ny) of M maps that share D, S);
face arrays ``Dx`` (nx+1, ny) and ``Dy`` (nx, ny+1) in m^2/s with zero boundary faces.

One implementation: the cell update :func:`ftcs_cell` (the formula), called row by row by the
in-place numba kernel that also fuses the search-cell means of the last sub-step.

Work follows the area: the kernel computes each row only over its *span*, the columns of the
cells that can hold pheromone (:meth:`FtcsOperator.spans`): cells with a non-zero face, or a
non-zero value or source. Every other cell has no face to exchange over and nothing to decay,
so the formula leaves it at exactly 0 and skipping it changes nothing. On real cities most of
the bounding box is outside the flyable area (the DRT city: 74 %).
"""

from __future__ import annotations

import math
import os

# The parallel kernel's threads sleep at a barrier instead of spinning (OpenMP's default spins):
# spinning threads cost far more than they save when another process shares the cores. Only
# a default: a user's setting wins. Must be set before the first parallel call.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "FtcsOperator",
    "StabilityError",
    "block_means",
    "consume",
    "face_diffusion",
    "ftcs_cell",
    "integrate",
    "max_face",
    "n_substeps",
    "stable_dt_s",
    "step_epochs",
]

#: Safety factor c_s of the sub-step rule (spec §5.2, design choice).
C_S = 0.9

#: Concentrations below this are set to 0 by :func:`ftcs_cell`. A spreading front would otherwise
#: fill the map with subnormal numbers (below 2.2e-308), which the CPU computes 4x or more
#: slower (a 1000 x 1000 step: 12.6 ms normal, 55.5 ms subnormal); 1e-300 of pheromone means
#: nothing next to any value a decision compares.
PHI_FLOOR = 1e-300


class StabilityError(ValueError):
    """A time step above the FTCS positivity limit was requested with checking on."""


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
    row: FloatArray,
    lo: int,
    hi: int,
    c_lo: int,
    c_hi: int,
) -> None:
    """Columns lo..hi-1 of row ``i`` of one FTCS step, in place: ``cur`` (ny + 2) gets the
    original row i with ghost cells over columns c_lo..c_hi-1 (which must cover lo-1..hi and
    what the next row reads of it), ``up`` (padded) holds the original row i-1, ``down``
    (ny) the original row i+1; each cell by :func:`ftcs_cell`. The ghost cells equal their
    neighbour, and the edge faces are 0, so they contribute exactly 0 (zero flux)."""
    ny = a.shape[1]
    dst, orig = cur[c_lo + 1 : c_hi + 1], a[i, c_lo:c_hi]
    for j in range(c_hi - c_lo):
        dst[j] = orig[j]
    cur[0] = a[i, 0]
    cur[ny + 1] = a[i, ny - 1]
    # views from column lo, so the loop counts from 0 (no negative-index checks per access)
    n = max(hi - lo, 0)
    lo = min(lo, ny)
    c, u, dn, out = cur[lo : hi + 2], up[lo : hi + 2], down[lo:hi], row[lo:hi]
    cxi, cxn, cyi, si = cx[i, lo:hi], cx[i + 1, lo:hi], cy[i, lo : hi + 1], src[i, lo:hi]
    for j in range(n):
        out[j] = ftcs_cell(
            c[j + 1], dn[j], u[j + 1], c[j + 2], c[j],
            cxn[j], cxi[j], cyi[j + 1], cyi[j], si[j], dt, lose,
        )  # fmt: skip
    ai = a[i, lo:hi]
    for j in range(n):
        ai[j] = out[j]


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", inline="always")
def _add_row_to_means(a: FloatArray, i: int, k: int, means: FloatArray, bj0: int, nb: int) -> None:
    """Add row ``i`` of ``a`` to the k x k block sums in ``means`` (row-major order), blocks
    bj0..nb-1 (the others hold only zeros of this row: adding them changes no sum).

    Four blocks at a time with one accumulator each (independent add chains instead of
    one chain of k adds per block); each block's additions keep their order, so the sums
    are those of :func:`_block_means_nb`.
    """
    mrow = means[i // k, bj0:nb]  # views from block bj0, so that indices count from 0
    ai = a[i, bj0 * k : nb * k]
    nbl = nb - bj0
    bj = 0
    while bj + 4 <= nbl:
        o = bj * k
        s0, s1, s2, s3 = mrow[bj], mrow[bj + 1], mrow[bj + 2], mrow[bj + 3]
        for t in range(k):
            s0 += ai[o + t]
            s1 += ai[o + k + t]
            s2 += ai[o + 2 * k + t]
            s3 += ai[o + 3 * k + t]
        mrow[bj], mrow[bj + 1], mrow[bj + 2], mrow[bj + 3] = s0, s1, s2, s3
        bj += 4
    while bj < nbl:
        s = mrow[bj]
        for jj in range(bj * k, bj * k + k):
            s += ai[jj]
        mrow[bj] = s
        bj += 1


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
    spans: NDArray[np.int64],
) -> None:
    """Rows lo..hi-1 of one FTCS step of ``a`` in place (:func:`_ftcs_row` per row).

    The original values of rows i-1 and i are kept in two ghost-padded row buffers, so no
    second grid and no copy back are needed. ``up0`` (ny + 2, padded): the original row lo-1
    (unused for lo = 0); ``down_last`` (ny): the original row hi (unused for hi = nx). With
    ``last``, each new row is added to the k x k block sums in ``means``. Row i is computed
    over columns spans[i, 0]..spans[i, 1]-1 (:meth:`FtcsOperator.spans`; empty when
    spans[i, 0] >= spans[i, 1]).
    """
    nx, ny = a.shape
    prev = np.zeros(ny + 2)
    cur = np.zeros(ny + 2)
    row = np.empty(ny)
    for i in range(lo, hi):
        up = (up0 if lo > 0 else cur) if i == lo else prev
        down = down_last if (i == hi - 1 and hi < nx) else a[min(i + 1, nx - 1)]
        s_lo, s_hi = spans[i, 0], spans[i, 1]
        # the buffer of row i must hold its values where row i and row i+1 compute (+- 1)
        c_lo, c_hi = s_lo, s_hi
        if i + 1 < hi:
            c_lo, c_hi = min(c_lo, spans[i + 1, 0]), max(c_hi, spans[i + 1, 1])
        _ftcs_row(
            a, i, up, cur, down, cx, cy, src, dt, lose, row, s_lo, s_hi, max(c_lo - 1, 0),
            min(c_hi + 1, ny),
        )  # fmt: skip
        if last and s_lo < s_hi:
            _add_row_to_means(a, i, k, means, s_lo // k, min(-(-s_hi // k), ny // k))
        prev, cur = cur, prev


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", inline="always")
def _divide_means(means: FloatArray, k: int) -> None:
    kk = float(k * k)
    for bi in range(means.shape[0]):
        for bj in range(means.shape[1]):
            means[bi, bj] = means[bi, bj] / kk


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _ftcs_inplace_nb(
    a: FloatArray,
    cx: FloatArray,
    cy: FloatArray,
    src: FloatArray,
    dt: float,
    lose: float,
    n_steps: int,
    k: int,
    means: FloatArray,
    spans: NDArray[np.int64],
) -> None:
    """n_steps FTCS steps of (nx, ny) ``a`` in place, sources and evaporation fused, on one
    thread, each row over its span (``spans`` (nx, 2), :meth:`FtcsOperator.spans`). If
    ``means`` is (nx/k, ny/k), the last step also writes the k x k block means of the result
    into it (row-major summation order, the same as :func:`_block_means_nb`); pass a (0, 0)
    array to skip."""
    nx = a.shape[0]
    do_means = means.shape[0] > 0
    none = np.empty(0)
    for step in range(n_steps):
        last = do_means and step == n_steps - 1
        if last:
            means[:, :] = 0.0
        _ftcs_rows(a, 0, nx, none, none, cx, cy, src, dt, lose, k, means, last, spans)
    if do_means:
        _divide_means(means, k)


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", parallel=True)
def _ftcs_parallel_nb(
    a: FloatArray,
    cx: FloatArray,
    cy: FloatArray,
    src: FloatArray,
    dt: float,
    lose: float,
    n_steps: int,
    k: int,
    means: FloatArray,
    spans: NDArray[np.int64],
    bounds: NDArray[np.int64],
) -> None:
    """:func:`_ftcs_inplace_nb` with the rows split into chunks [bounds[c], bounds[c+1]) that
    threads step at once (numba prange). Before each step the original rows next to each
    chunk are copied aside, so every cell sees the same values as on one thread: the result
    is bit for bit that of :func:`_ftcs_inplace_nb`. Chunk edges are multiples of k."""
    nx, ny = a.shape
    nch = bounds.shape[0] - 1
    halo_up = np.empty((nch, ny + 2))
    halo_down = np.empty((nch, ny))
    do_means = means.shape[0] > 0
    for step in range(n_steps):
        last = do_means and step == n_steps - 1
        if last:
            means[:, :] = 0.0
        for c in range(nch):
            lo, hi = bounds[c], bounds[c + 1]
            if lo > 0:
                halo_up[c, 1 : ny + 1] = a[lo - 1]
                halo_up[c, 0] = a[lo - 1, 0]
                halo_up[c, ny + 1] = a[lo - 1, ny - 1]
            if hi < nx:
                halo_down[c, :] = a[hi]
        for c in numba.prange(nch):
            _ftcs_rows(
                a, bounds[c], bounds[c + 1], halo_up[c], halo_down[c], cx, cy, src, dt, lose,
                k, means, last, spans,
            )  # fmt: skip
    if do_means:
        _divide_means(means, k)


def _row_chunks(
    nx: int, ny: int, k: int, spans: NDArray[np.int64] | None = None
) -> NDArray[np.int64] | None:
    """Row chunk bounds for :func:`_ftcs_parallel_nb`, one per numba thread, edges at whole
    multiples of k (block rows); None (one thread) when there is one thread or the map is
    small (< :data:`PARALLEL_MIN_CELLS` cells). With ``spans`` (nx, 2) the chunks hold
    about equal numbers of computed cells (a city's area is not spread evenly over its rows)."""
    unit = max(k, 1)
    units = nx // unit
    if nx * ny < PARALLEL_MIN_CELLS or units < 2 or nx % unit:
        return None  # before asking numba for its threads: that costs 26 µs a call
    if (threads := numba.get_num_threads()) < 2:
        return None
    n = min(threads, units)
    if spans is None:
        return np.array([round(c * units / n) * unit for c in range(n + 1)], dtype=np.int64)
    # work of a block row: its computed cells, plus a row's copy (about ny/8 cells' worth)
    width = np.clip(spans[:, 1] - spans[:, 0], 0, None) + ny // 8
    cum = np.concatenate([[0], np.cumsum(width.reshape(units, unit).sum(axis=1))])
    cuts = np.searchsorted(cum, cum[-1] * np.arange(1, n) / n)
    edges = np.concatenate([[0], np.clip(cuts, 1, units - 1), [units]]) * unit
    return np.maximum.accumulate(edges).astype(np.int64)


#: Maps with fewer cells than this are stepped on one thread. Below about a million cells (2 x 2
#: km at 2 m) a whole run gains nothing from threads (the 800 m city: 400 x 400), and threads
#: lose much when another process shares the cores.
PARALLEL_MIN_CELLS = 1 << 20


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _block_means_nb(
    a: FloatArray, k: int, means: FloatArray, bi: NDArray[np.int64], bj: NDArray[np.int64]
) -> None:
    """k x k block means of (nx, ny) ``a`` at blocks (bi, bj) into ``means``, row-major."""
    kk = float(k * k)
    for n in range(bi.shape[0]):
        s = 0.0
        for i in range(bi[n] * k, bi[n] * k + k):
            for j in range(bj[n] * k, bj[n] * k + k):
                s += a[i, j]
        means[bi[n], bj[n]] = s / kk


def face_diffusion(d_m2_s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Face diffusion coefficients by the harmonic mean (excerpt Eq. 12.9, spec §5.1).

    Args:
        d_m2_s: (nx, ny) cell diffusion coefficients, m^2/s; 0 in padding / outside the area.

    Returns:
        ``(Dx, Dy)``: (nx+1, ny) and (nx, ny+1) face coefficients, m^2/s. Boundary faces are 0
        (Neumann, excerpt Eq. 12.11); a face is 0 when either adjacent cell has D = 0.
    """
    d = np.asarray(d_m2_s, dtype=np.float64)
    if np.any(d < 0) or not np.all(np.isfinite(d)):
        raise ValueError("diffusion coefficients must be finite and >= 0")
    nx, ny = d.shape
    dx = np.zeros((nx + 1, ny))
    dy = np.zeros((nx, ny + 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        a, b = d[:-1, :], d[1:, :]
        s = a + b
        dx[1:-1, :] = np.where((a > 0) & (b > 0), 2.0 * a * b / np.where(s > 0, s, 1.0), 0.0)
        a, b = d[:, :-1], d[:, 1:]
        s = a + b
        dy[:, 1:-1] = np.where((a > 0) & (b > 0), 2.0 * a * b / np.where(s > 0, s, 1.0), 0.0)
    return dx, dy


def stable_dt_s(d_max_m2_s: float, dl_m: float, rho_1_s: float = 0.0) -> float:
    """Largest FTCS step keeping phi >= 0: 1 / (4 D_max/dl^2 + rho), seconds (spec §5.2).

    Without evaporation this is the source's dt <= dl^2/(4D) (excerpt Eq. 12.10). +inf if there is
    neither diffusion nor evaporation.
    """
    rate = 4.0 * d_max_m2_s / dl_m**2 + rho_1_s
    return math.inf if rate <= 0 else 1.0 / rate


def n_substeps(epoch_s: float, d_max_m2_s: float, dl_m: float, rho_1_s: float = 0.0) -> int:
    """n_sub = max(1, ceil(T_b (4 D_max/dl^2 + rho) / c_s)), c_s = 0.9 (spec §5.2)."""
    rate = 4.0 * d_max_m2_s / dl_m**2 + rho_1_s
    return max(1, math.ceil(epoch_s * rate / C_S - 1e-12))


def step_epochs(
    epoch_s: float, d_max_m2_s: float, dl_m: float, rho_1_s: float = 0.0, cap: int = 1
) -> int:
    """Epochs per FTCS step: the largest whole number w <= ``cap`` with w T_b <= c_s dt_max.

    The source runs the update at the largest stable step, dt = dl^2/(4 D) (excerpt §9.4, Eq.
    12.10), rather than at every epoch; spec §5.2. dt_max = :func:`stable_dt_s` (the same bound
    with evaporation), c_s = 0.9 as for sub-steps: at the bound itself the centre weight of the
    update is 0 and a checkerboard pattern no longer decays (stepping the city's L1, D = 1, at
    1 s instead of 0.5 s cost the traffic window efficiency about 0.015 on seeds 6-9). 1 when
    one epoch is already above c_s dt_max (then :func:`n_substeps` sub-steps the epoch).
    """
    if cap <= 1 or epoch_s <= 0:
        return 1
    limit = stable_dt_s(d_max_m2_s, dl_m, rho_1_s)
    if math.isinf(limit):
        return int(cap)
    return int(min(cap, max(1, math.floor(C_S * limit / epoch_s + 1e-12))))


def max_face(dx: FloatArray, dy: FloatArray) -> float:
    """Largest face coefficient of (Dx, Dy), m^2/s (the D_max of the stability limit)."""
    return float(max(dx.max(initial=0.0), dy.max(initial=0.0)))


class FtcsOperator:
    """Precomputed FTCS integrator of one layer over one epoch (spec §5.1-§5.2).

    Args:
        dx_m2_s, dy_m2_s: face coefficients (nx+1, ny), (nx, ny+1) from :func:`face_diffusion`.
        dl_m: fine cell side, metres.
        duration_s: integration time per call (the epoch T_b), seconds.
        n_sub: number of equal sub-steps, dt = duration/n_sub; None = :func:`n_substeps`.
        rho_1_s: evaporation rate rho, 1/s.
        check: refuse (raise :class:`StabilityError`) when dt exceeds the positivity limit
            1/(4 D_max/dl^2 + rho); ``False`` runs anyway (used to show the instability).
    """

    def __init__(
        self,
        dx_m2_s: FloatArray,
        dy_m2_s: FloatArray,
        dl_m: float,
        duration_s: float,
        n_sub: int | None = None,
        rho_1_s: float = 0.0,
        *,
        check: bool = True,
    ) -> None:
        d_max = max_face(dx_m2_s, dy_m2_s)
        if n_sub is None:
            n_sub = n_substeps(duration_s, d_max, dl_m, rho_1_s)
        if n_sub < 1:
            raise ValueError("n_sub must be >= 1")
        self.n_sub = int(n_sub)
        self.dt_s = duration_s / n_sub
        self.duration_s = float(duration_s)
        limit = stable_dt_s(d_max, dl_m, rho_1_s)
        if check and self.dt_s > limit * (1 + 1e-12):
            raise StabilityError(
                f"FTCS step {self.dt_s:g} s exceeds the stability limit {limit:g} s "
                "(dt <= 1/(4 D_max/dl^2 + rho)); use n_substeps()"
            )
        coef = self.dt_s / dl_m**2
        self.cx = np.ascontiguousarray(dx_m2_s * coef)
        self.cy = np.ascontiguousarray(dy_m2_s * coef)
        self.lose = rho_1_s * self.dt_s
        self.shape = (self.cx.shape[0] - 1, self.cx.shape[1])
        self._zero_src = np.zeros(self.shape)
        self._full = np.zeros((self.shape[0], 2), dtype=np.int64)
        self._full[:, 1] = self.shape[1]

    def spans(self, may_be_nonzero: BoolArray | None = None) -> NDArray[np.int64]:
        """(nx, 2) int column span [lo, hi) of each row that :meth:`advance` computes: the
        cells with a non-zero face and the cells of ``may_be_nonzero`` (nx, ny) bool, where the
        caller may put a non-zero value or source. A row without such cells has lo >= hi.

        Every other cell has four zero faces, value 0 and source 0, so the formula keeps it
        at exactly 0; the caller keeps that promise (or widens the span, :func:`widen_span`)
        for as long as it passes these spans.
        """
        nx, ny = self.shape
        live = (self.cx[:-1] != 0) | (self.cx[1:] != 0) | (self.cy[:, :-1] != 0)
        live |= self.cy[:, 1:] != 0
        if may_be_nonzero is not None:
            live |= np.asarray(may_be_nonzero, dtype=bool)
        out, anyr = np.empty((nx, 2), dtype=np.int64), live.any(axis=1)
        out[:, 0] = np.where(anyr, live.argmax(axis=1), ny)
        out[:, 1] = np.where(anyr, ny - live[:, ::-1].argmax(axis=1), 0)
        return out

    def __call__(self, phi: FloatArray, source_per_s: FloatArray | None = None) -> FloatArray:
        """Advance ``phi`` (nx, ny) or (M, nx, ny) by ``duration_s`` in place; return it.

        ``source_per_s``: S^eff (nx, ny) or (M, nx, ny) in phi units per second; None = 0.
        """
        if self.duration_s <= 0:
            return phi
        stack = phi if phi.ndim == 3 else phi[None]
        src = self._zero_src if source_per_s is None else np.asarray(source_per_s, np.float64)
        src3 = src if src.ndim == 3 else src[None]
        for m in range(stack.shape[0]):
            s_m = np.ascontiguousarray(src3[m if src3.shape[0] > 1 else 0])
            row = stack[m]
            a = row if row.flags.c_contiguous else np.ascontiguousarray(row)
            self.advance(a, s_m)
            if a is not row:
                row[...] = a
        return phi

    def advance(
        self,
        phi: FloatArray,
        source_per_s: FloatArray,
        k: int = 0,
        means: FloatArray | None = None,
        spans: NDArray[np.int64] | None = None,
    ) -> None:
        """Advance one C-contiguous (nx, ny) map in place by ``duration_s`` (the hot path).

        ``source_per_s``: (nx, ny) S^eff, 1/s. With ``k`` > 0 and ``means`` (nx/k, ny/k), the
        k x k block means (search-cell means Phi, spec §4) of the result are written into
        ``means`` (fused into the last sub-step, summation order of :func:`block_means`).
        ``spans``: the rows' spans (:meth:`spans`); None computes every cell.
        """
        if self.duration_s <= 0:
            if means is not None and k > 0:
                block_means(phi, k, means)
            return
        m = means if (means is not None and k > 0) else _NO_MEANS
        sp = self._full if spans is None else spans
        bounds = _row_chunks(phi.shape[0], phi.shape[1], k if m.shape[0] else 0, spans)
        if bounds is None:
            _ftcs_inplace_nb(
                phi, self.cx, self.cy, source_per_s, self.dt_s, self.lose, self.n_sub, k, m, sp
            )
        else:
            _ftcs_parallel_nb(
                phi, self.cx, self.cy, source_per_s, self.dt_s, self.lose, self.n_sub, k, m,
                sp, bounds,
            )  # fmt: skip


_NO_MEANS = np.zeros((0, 0))


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", inline="always")
def widen_span(spans: NDArray[np.int64], i: int, j: int) -> None:
    """Widen the span of row i (``spans`` (nx, 2), :meth:`FtcsOperator.spans`) to column j."""
    if j < spans[i, 0]:
        spans[i, 0] = j
    if j + 1 > spans[i, 1]:
        spans[i, 1] = j + 1


def block_means(
    phi: FloatArray,
    k: int,
    out: FloatArray,
    bi: NDArray[np.int64] | None = None,
    bj: NDArray[np.int64] | None = None,
) -> FloatArray:
    """k x k block means of an (nx, ny) map into ``out`` (nx/k, ny/k), in place; returns out.

    Only blocks (bi, bj) (each (B,) int) when given, else all. Row-major summation order, the
    same as the fused means of the FTCS kernel, so incremental and full recomputation agree
    bit for bit.
    """
    if bi is None or bj is None:
        ni, nj = out.shape
        g = np.meshgrid(np.arange(ni), np.arange(nj), indexing="ij")
        bi, bj = g[0].ravel(), g[1].ravel()
    _block_means_nb(
        phi, k, out, np.ascontiguousarray(bi, np.int64), np.ascontiguousarray(bj, np.int64)
    )
    return out


def integrate(
    phi: FloatArray,
    dx_m2_s: FloatArray,
    dy_m2_s: FloatArray,
    dl_m: float,
    duration_s: float,
    n_sub: int | None = None,
    source_per_s: FloatArray | None = None,
    rho_1_s: float = 0.0,
    *,
    check: bool = True,
) -> FloatArray:
    """One-shot :class:`FtcsOperator` call: integrate ``phi`` in place over ``duration_s``."""
    op = FtcsOperator(dx_m2_s, dy_m2_s, dl_m, duration_s, n_sub, rho_1_s, check=check)
    return op(phi, source_per_s)


def consume(phi: FloatArray, mask: BoolArray, delta: float) -> FloatArray:
    """Consumption on entry: phi <- (1 - delta) phi on ``mask`` (spec §5.3 step 2), in place.

    ``phi`` (nx, ny) or (M, nx, ny); ``mask`` (nx, ny) or (M, nx, ny) bool; delta in [0, 1]
    (delta = 1 resets the cells).
    """
    if delta >= 1.0:
        phi[..., :, :][np.broadcast_to(mask, phi.shape)] = 0.0
    elif delta > 0.0:
        phi[np.broadcast_to(mask, phi.shape)] *= 1.0 - delta
    return phi
