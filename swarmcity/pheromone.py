"""Pheromone dynamics: finite-volume FTCS diffusion with sources, evaporation and consumption.

Provenance: spec algorithm.md §5.1-§5.3; excerpt §12.1.4 (Eqs. 12.1-12.12). The equation is

    dphi/dt = div(D grad phi) + S - rho*phi,   zero flux at the area boundary and into D = 0 cells

discretised on the fine grid (cell side dl, metres) as in excerpt Eqs. 12.6-12.7, with face
coefficients by the harmonic mean of the two adjacent cells (excerpt Eq. 12.9; using the two
*adjacent* cells is the spec's design-choice reading of the printed i-1/i+1 indices).

Arrays: a layer ``phi`` is (nx, ny) float64 (or a stack (M, nx, ny) of M maps that share D, S);
face arrays ``Dx`` (nx+1, ny) and ``Dy`` (nx, ny+1) in m^2/s with zero boundary faces.

One implementation: the cell update :func:`ftcs_cell` (the formula, in :mod:`swarmcity.ftcs`
with the numba drivers that apply it row by row to a stack of maps, in place, fusing the
search-cell means of the last sub-step). :class:`FtcsOperator` is the entry point.

Work follows the area: the kernel computes each row only over its *span*, the columns of the
cells that can hold pheromone (:meth:`FtcsOperator.spans`): cells with a non-zero face, or a
non-zero value or source. Every other cell has no face to exchange over and nothing to decay,
so the formula leaves it at exactly 0 and skipping it changes nothing. On real cities most of
the bounding box is outside the flyable area (the DRT city: 74 %).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from swarmcity.ftcs import PHI_FLOOR, ftcs_cell, ftcs_stack_nb, ftcs_stack_parallel_nb, row_chunks

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "PHI_FLOOR",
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


class StabilityError(ValueError):
    """A time step above the FTCS positivity limit was requested with checking on."""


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
        self._full = np.zeros((1, self.shape[0], 2), dtype=np.int64)
        self._full[0, :, 1] = self.shape[1]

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
        src = self._zero_src if source_per_s is None else np.asarray(source_per_s, np.float64)
        stack = np.ascontiguousarray(phi if phi.ndim == 3 else phi[None])
        self.advance(stack, np.ascontiguousarray(src if src.ndim == 3 else src[None]))
        if not np.shares_memory(stack, phi):
            phi[...] = stack if phi.ndim == 3 else stack[0]
        return phi

    def advance(
        self,
        phi: FloatArray,
        source_per_s: FloatArray,
        k: int = 0,
        means: FloatArray | None = None,
        spans: NDArray[np.int64] | None = None,
        overrides: tuple[NDArray[np.int64], NDArray[np.int64], FloatArray] | None = None,
    ) -> None:
        """Advance a C-contiguous (nx, ny) map or (M, nx, ny) stack in place by ``duration_s``
        (the hot path: one kernel call steps every map, row by row over the maps).

        ``source_per_s``: (nx, ny) S^eff, or (1 | M, nx, ny) for a stack (shared or per map),
        1/s. With ``k`` > 0 and ``means`` (nx/k, ny/k), or (M, nx/k, ny/k) for a stack, the
        k x k block means (search-cell means Phi, spec §4) of the result are written into
        ``means`` (fused into the last sub-step, summation order of :func:`block_means`).
        ``spans``: the rows' spans (:meth:`spans`), (nx, 2) or (1 | M, nx, 2); None computes
        every cell. ``overrides``: (o_start (M+1,), o_idx, o_val), map m's S^eff at its sorted
        flat cells instead of the source (:mod:`swarmcity.ftcs`); None = none.
        """
        one = phi.ndim == 2
        if self.duration_s <= 0:
            if means is not None and k > 0:
                pairs = zip(phi[None] if one else phi, means[None] if one else means, strict=True)
                for a, mm in pairs:
                    block_means(a, k, mm)
            return
        a3 = phi[None] if one else phi
        s3 = source_per_s[None] if source_per_s.ndim == 2 else source_per_s
        if means is not None and k > 0:
            m3 = means[None] if means.ndim == 2 else means
        else:
            m3 = _NO_MEANS
        sp = self._full if spans is None else (spans[None] if spans.ndim == 2 else spans)
        o_start, o_idx, o_val = overrides if overrides is not None else (
            np.zeros(a3.shape[0] + 1, dtype=np.int64), _NO_CELLS, _NO_VALUES
        )  # fmt: skip
        bounds = row_chunks(
            a3.shape[1], a3.shape[2], k if m3.shape[0] else 0,
            None if spans is None else sp, a3.shape[0],
        )  # fmt: skip
        args = (a3, self.cx, self.cy, s3, self.dt_s, self.lose, self.n_sub, k, m3, sp)
        if bounds is None:
            ftcs_stack_nb(*args, o_start, o_idx, o_val)
        else:
            ftcs_stack_parallel_nb(*args, o_start, o_idx, o_val, bounds)


_NO_MEANS = np.zeros((0, 0, 0))
_NO_CELLS = np.zeros(0, dtype=np.int64)
_NO_VALUES = np.zeros(0)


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
