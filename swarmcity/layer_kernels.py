"""The sparse numba kernels of the layer update (:func:`swarmcity.layers.epoch_update`): the
split of a union footprint against the previous one, the held cells' source overrides of a
windowed step, consumption with the search-cell means of the touched blocks, detection sources.

Cells are flat fine-cell indices i * ny + j (sorted, unique where stated); maps (nx, ny) or
stacks (M, nx, ny) float64; search-cell blocks are k x k fine cells (spec §2).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from swarmcity.pheromone import _block_means_nb, widen_span

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _split_blocks_nb(
    fk: IntArray,
    prev: IntArray,
    entry: bool,
    ny: int,
    k: int,
    n_blocks_j: int,
    n_blocks: int,
    h: IntArray,
    touched: IntArray,
    bi: IntArray,
    bj: IntArray,
) -> tuple[int, int, int]:
    """One merge pass of the sorted unique flat cells ``fk`` (F_k) and ``prev`` (F_{k-1}):
    h = fk & prev and touched = fk & ~prev (``entry``) or fk, both sorted, and the distinct
    search-cell blocks (bi, bj) of the touched cells, in order of first appearance (block
    (I, J) holds fine cells [kI, kI+k) x [kJ, kJ+k), spec §2). Writes the buffers
    (each at least len(fk) long); returns (len h, len touched, number of blocks).
    """
    mark = np.zeros(n_blocks, dtype=np.bool_)
    n_prev = prev.shape[0]
    j = 0
    nh = 0
    nt = 0
    nb = 0
    for i in range(fk.shape[0]):
        c = fk[i]
        while j < n_prev and prev[j] < c:
            j += 1
        inside = j < n_prev and prev[j] == c
        if inside:
            h[nh] = c
            nh += 1
            if entry:
                continue
        touched[nt] = c
        nt += 1
        b = (c // ny) // k * n_blocks_j + (c % ny) // k
        if not mark[b]:
            mark[b] = True
            bi[nb] = b // n_blocks_j
            bj[nb] = b % n_blocks_j
            nb += 1
    return nh, nt, nb


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _window_source_nb(
    flat: FloatArray,
    cells: IntArray,
    starts: IntArray,
    lo: IntArray,
    hi: IntArray,
    c: FloatArray,
    period: int,
    slot: IntArray,
) -> tuple[IntArray, FloatArray]:
    """The step's S^eff where it differs from the source ``flat`` (nx*ny): each named cell's
    source times its mean production weight over the step (see :func:`_step`); event ``e``
    multiplies the weights of epochs lo[e]..hi[e]-1 of cells[starts[e]:starts[e+1]] by c[e].
    Returns the distinct cells, sorted, and their S^eff (the kernel's source overrides,
    :mod:`swarmcity.ftcs`); ``slot`` (nx*ny, all -1) is scratch and is left all -1."""
    weights = np.ones((cells.shape[0], period))
    idx = np.empty(cells.shape[0], dtype=np.int64)
    n = 0
    for ev in range(starts.shape[0] - 1):
        for t in range(starts[ev], starts[ev + 1]):
            cell = cells[t]
            s = slot[cell]
            if s < 0:
                s = n
                slot[cell] = n
                idx[n] = cell
                n += 1
            for j in range(lo[ev], hi[ev]):
                weights[s, j] *= c[ev]
    val = np.empty(n)
    for s in range(n):
        total = 0.0
        for j in range(period):
            total += weights[s, j]
        cell = idx[s]
        slot[cell] = -1
        val[s] = flat[cell] * (total / period)
    order = np.argsort(idx[:n])
    return idx[:n][order], val[order]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _consume_nb(flat: FloatArray, idx: IntArray, zero: bool, factor: float) -> None:
    """flat[idx] = 0 (``zero``) or flat[idx] *= factor (idx unique)."""
    for i in range(idx.shape[0]):
        if zero:
            flat[idx[i]] = 0.0
        else:
            flat[idx[i]] *= factor


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _add_sources_nb(
    s2: FloatArray, cells: IntArray, stencil: IntArray, v: float, spans: IntArray
) -> None:
    """s2[c + o] += v for each cell c of ``cells`` (K, 2), then each offset o of
    ``stencil`` (9, 2), inside the grid: the order of ``np.add.at`` in :func:`add_sources`.
    ``spans`` (nx, 2), or (0, 2) for none: the FTCS row spans of the layer that S2 feeds,
    widened to every cell written (:func:`~swarmcity.pheromone.widen_span`)."""
    nx = s2.shape[0]
    ny = s2.shape[1]
    widen = spans.shape[0] > 0
    for r in range(cells.shape[0]):
        for o in range(stencil.shape[0]):
            i = cells[r, 0] + stencil[o, 0]
            j = cells[r, 1] + stencil[o, 1]
            if i >= 0 and i < nx and j >= 0 and j < ny:
                s2[i, j] += v
                if widen:
                    widen_span(spans, i, j)


def _concat_splits(
    per_owner: list[tuple[IntArray, IntArray, IntArray, IntArray]],
) -> tuple[IntArray, IntArray, IntArray, IntArray, IntArray, IntArray]:
    """The owners' touched cells and blocks for :func:`_consume_owners_nb`: each distinct split
    once, concatenated: (which (M,), t_start (U+1,), touched, b_start (U+1,), bi, bj)."""
    index: dict[int, int] = {}
    uniq: list[tuple[IntArray, IntArray, IntArray, IntArray]] = []
    which = np.empty(len(per_owner), dtype=np.int64)
    for m, sp in enumerate(per_owner):
        if (u := index.get(id(sp))) is None:
            u = index[id(sp)] = len(uniq)
            uniq.append(sp)
        which[m] = u
    t_start = np.zeros(len(uniq) + 1, dtype=np.int64)
    b_start = np.zeros(len(uniq) + 1, dtype=np.int64)
    np.cumsum([u[1].shape[0] for u in uniq], out=t_start[1:])
    np.cumsum([u[2].shape[0] for u in uniq], out=b_start[1:])
    return (
        which,
        t_start,
        np.concatenate([u[1] for u in uniq]),
        b_start,
        np.concatenate([u[2] for u in uniq]),
        np.concatenate([u[3] for u in uniq]),
    )


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _consume_owners_nb(
    phis: FloatArray,
    k: int,
    coarse: FloatArray,
    which: IntArray,
    t_start: IntArray,
    touched: IntArray,
    b_start: IntArray,
    bi: IntArray,
    bj: IntArray,
    zero: bool,
    factor: float,
) -> None:
    """Consume every owner's touched cells of its (nx, ny) map ``phis[m]`` (:func:`_consume_nb`)
    and recompute the means ``coarse[m]`` of their blocks (``block_means``' kernel); owner m's
    cells and blocks are split ``which[m]`` of the concatenation (:func:`_concat_splits`)."""
    for m in range(phis.shape[0]):
        u = which[m]
        if t_start[u] == t_start[u + 1]:
            continue
        _consume_nb(phis[m].reshape(-1), touched[t_start[u] : t_start[u + 1]], zero, factor)
        _block_means_nb(
            phis[m], k, coarse[m], bi[b_start[u] : b_start[u + 1]], bj[b_start[u] : b_start[u + 1]]
        )
