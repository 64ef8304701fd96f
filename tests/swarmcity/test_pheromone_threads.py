"""The multi-threaded FTCS kernel is the one-thread kernel, bit for bit (spec §5.1)."""

from __future__ import annotations

import os
import subprocess
import sys

import numba

from swarmcity.ftcs import row_chunks as _row_chunks

_CHECK = """
import numba, numpy as np
from swarmcity.ftcs import ftcs_stack_nb, ftcs_stack_parallel_nb
from swarmcity.pheromone import FtcsOperator, face_diffusion
assert numba.get_num_threads() == 2
rng = np.random.default_rng(5)
nx, ny, k = 120, 72, 8
d = rng.uniform(0.1, 1.0, (nx, ny))
d[rng.random((nx, ny)) < 0.2] = 0.0
dx, dy = face_diffusion(d)
op = FtcsOperator(dx, dy, 2.0, 2.4, None, 0.01)
assert op.n_sub == 3
phi = rng.random((nx, ny))
src = rng.random((nx, ny))
# spans: every cell, and rows limited to a band of columns (outside it D, phi and S are 0)
band = np.zeros((nx, ny), dtype=bool)
band[:, 10:50] = True
band[40:60, 0:72] = True
dband = np.where(band, d, 0.0)
op_b = FtcsOperator(*face_diffusion(dband), 2.0, 2.4, None, 0.01)
cases = [(op, phi, src, op.spans()), (op_b, np.where(band, phi, 0.0), np.where(band, src, 0.0),
         op_b.spans(band))]
assert (cases[1][3][:, 1] - cases[1][3][:, 0]).min() < ny  # some rows are cut
for (o, p0, s0, spans), n_chunks in [(c, n) for c in cases for n in (2, 3, 5)]:
    # a stack of three maps over one shared source; map 1 overrides the source in some cells
    one = np.stack([p0, 0.5 * p0, p0[::-1].copy()])
    many = one.copy()
    m_one, m_many = np.zeros((3, nx // k, ny // k)), np.zeros((3, nx // k, ny // k))
    cells = np.flatnonzero(rng.random(nx * ny) < 0.05)
    ovr = (np.array([0, 0, cells.size, cells.size]), cells, rng.random(cells.size))
    src3, sp3 = s0[None].copy(), spans[None]
    args = (o.cx, o.cy, src3, o.dt_s, o.lose, o.n_sub, k)
    ftcs_stack_nb(one, *args, m_one, sp3, *ovr)
    edges = np.linspace(0, nx // k, n_chunks + 1).round().astype(np.int64) * k
    ftcs_stack_parallel_nb(many, *args, m_many, sp3, *ovr, edges)
    assert np.array_equal(many, one), n_chunks
    assert np.array_equal(m_many, m_one), n_chunks
    assert np.array_equal(src3[0], s0)  # the overrides are restored
    assert not np.array_equal(one[0], p0)
print("ok")
"""


def test_threaded_ftcs_equals_one_thread() -> None:
    """Random D (a fifth of the cells 0: walls), sources, evaporation, 3 sub-steps, fused 8 x 8
    means, every cell or rows cut to their spans, a stack of three maps one of which overrides
    the shared source in 5 % of the cells; rows split into 2, 3 and 5 chunks at block
    edges and stepped by numba prange on two threads (a fresh process with
    NUMBA_NUM_THREADS=2, since the suite runs on one): phi and the means equal the one-thread
    kernel exactly."""
    env = {**os.environ, "NUMBA_NUM_THREADS": "2"}
    out = subprocess.run(
        [sys.executable, "-c", _CHECK], env=env, capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip() == "ok"


def test_row_chunks_at_block_edges(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """One chunk per thread, edges at multiples of k; small maps and one thread: no chunks."""
    monkeypatch.setattr(numba, "get_num_threads", lambda: 1)
    assert _row_chunks(1600, 1600, 8) is None
    monkeypatch.setattr(numba, "get_num_threads", lambda: 2)
    assert _row_chunks(1600, 1600, 8).tolist() == [0, 800, 1600]
    assert _row_chunks(1608, 1600, 8).tolist() == [0, 800, 1608]  # 201 blocks: 100 + 101
    assert _row_chunks(400, 400, 8) is None  # < 2^20 cells
    assert _row_chunks(1604, 1600, 8) is None  # not whole blocks


def test_row_chunks_balance_the_computed_cells(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """With spans, chunk edges split the computed cells (plus a row copy each) about evenly:
    a 1600 x 1600 map whose lower 400 rows are full and the rest computes 100 columns per row
    gets its two-thread edge inside the full part, at a block edge."""
    import numpy as np

    monkeypatch.setattr(numba, "get_num_threads", lambda: 2)
    spans = np.zeros((1600, 2), dtype=np.int64)
    spans[:, 1] = 100
    spans[:400, 1] = 1600
    edges = _row_chunks(1600, 1600, 8, spans).tolist()
    # per 8-row block: 8 * (1600 + 200) = 14400 in the full part, 8 * (100 + 200) = 2400
    # after; total 50 * 14400 + 150 * 2400 = 1.08e6, half 5.4e5, first reached after 38
    # blocks (547200): row 304
    assert edges == [0, 304, 1600]
