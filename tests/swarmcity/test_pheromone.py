"""Spec §5.5 identities of the FTCS pheromone scheme (swarmcity.pheromone)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmcity import pheromone as ph
from swarmcity.ages import AgeTracker
from swarmcity.grid import GridGeometry, footprint_cells, footprint_mask

BACKENDS = ["numpy", "numba"] if ph.BACKEND == "numba" else ["numpy"]


@pytest.mark.parametrize("backend", BACKENDS)
def test_mass_conserved_any_d(backend: str) -> None:
    rng = np.random.default_rng(0)
    d = rng.uniform(0, 2.0, (30, 24))
    d[rng.random(d.shape) < 0.3] = 0.0
    dx, dy = ph.face_diffusion(d)
    phi = rng.random(d.shape)
    m0 = phi.sum()
    op = ph.FtcsOperator(dx, dy, 2.0, 0.5, None, backend=backend)
    for _ in range(200):
        op(phi)
    assert phi.sum() == pytest.approx(m0, rel=1e-12)
    assert phi.min() >= 0


def test_face_arrays_shape_and_zero_faces() -> None:
    d = np.ones((5, 4))
    d[2, 1] = 0.0
    dx, dy = ph.face_diffusion(d)
    assert dx.shape == (6, 4) and dy.shape == (5, 5)
    assert np.all(dx[0] == 0) and np.all(dx[-1] == 0) and np.all(dy[:, 0] == 0)
    assert dx[2, 1] == 0 and dx[3, 1] == 0 and dy[2, 1] == 0 and dy[2, 2] == 0
    d2 = np.array([[1.0], [3.0]])
    assert ph.face_diffusion(d2)[0][1, 0] == pytest.approx(1.5)  # 2ab/(a+b)


@pytest.mark.parametrize("backend", BACKENDS)
def test_spike_variance_grows_2_d_dt(backend: str) -> None:
    n, dl, d, dt = 61, 2.0, 0.7, 0.5
    dx, dy = ph.face_diffusion(np.full((n, n), d))
    phi = np.zeros((n, n))
    phi[30, 30] = 1.0
    x = (np.arange(n) - 30) * dl
    op = ph.FtcsOperator(dx, dy, dl, dt, 1, backend=backend)
    for k in range(1, 11):
        op(phi)
        var_x = float((phi.sum(axis=1) * x**2).sum() / phi.sum())
        var_y = float((phi.sum(axis=0) * x**2).sum() / phi.sum())
        assert var_x == pytest.approx(2 * d * dt * k, rel=1e-10)
        assert var_y == pytest.approx(2 * d * dt * k, rel=1e-10)


def _checkerboard(n: int) -> np.ndarray:
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    return 1.0 + 0.01 * (-1.0) ** (i + j)


@pytest.mark.parametrize("backend", BACKENDS)
def test_stable_at_limit_grows_above(backend: str) -> None:
    n, dl, d = 20, 2.0, 1.3
    dx, dy = ph.face_diffusion(np.full((n, n), d))
    lim = dl**2 / (4 * d)
    assert ph.stable_dt_s(d, dl) == pytest.approx(lim)
    phi = _checkerboard(n)
    op = ph.FtcsOperator(dx, dy, dl, lim, 1, backend=backend)
    for _ in range(100):
        op(phi)
    assert phi.min() >= 0
    amp0 = 0.01
    phi = _checkerboard(n)
    with pytest.raises(ph.StabilityError):
        ph.FtcsOperator(dx, dy, dl, 1.05 * lim, 1, backend=backend)
    op = ph.FtcsOperator(dx, dy, dl, 1.05 * lim, 1, check=False, backend=backend)
    for _ in range(100):
        op(phi)
    amp = 0.5 * (phi.max() - phi.min())
    assert amp > 10 * amp0  # grows
    # sub-stepping rule keeps it stable
    nsub = ph.n_substeps(1.05 * lim, d, dl)
    assert nsub >= 2
    phi = _checkerboard(n)
    op = ph.FtcsOperator(dx, dy, dl, 1.05 * lim, None, backend=backend)
    for _ in range(100):
        op(phi)
    assert 0.5 * (phi.max() - phi.min()) < amp0


def test_n_substeps_rule() -> None:
    assert ph.n_substeps(0.5, 0.5, 2.0) == 1
    assert ph.n_substeps(0.5, 5.0, 2.0) == 3  # 0.5*5/0.9 = 2.78
    assert ph.n_substeps(0.5, 5.0, 2.0, 0.1) == 3


@pytest.mark.parametrize("backend", BACKENDS)
def test_road_channel(backend: str) -> None:
    n = 40
    road = np.zeros((n, n), dtype=bool)
    road[:, 18:22] = True
    road[10:14, :] = True
    d = np.where(road, 1.0, 0.0)
    src = np.where(road, 1.0, 0.3)
    dx, dy = ph.face_diffusion(d)
    phi = np.where(road, 5.0, 0.0)
    phi[20, 20] = 100.0
    op = ph.FtcsOperator(dx, dy, 2.0, 0.5, None, backend=backend)
    for k in range(1, 101):
        op(phi, src)
        # off-road cells hold exactly what their own source produced
        assert np.allclose(phi[~road], 0.3 * 0.5 * k, rtol=0, atol=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
def test_age_identity_d0(backend: str) -> None:
    """D = 0, rho = 0, delta = 1, phi(0) = S a(0): phi_c(t_k) = S a_c(t_k) (spec §5.5)."""
    geom = GridGeometry((0.0, 0.0), 2.0, (30, 20))
    rng = np.random.default_rng(3)
    s = 1.0
    a0 = rng.uniform(0, 50, geom.shape)
    flyable = np.ones(geom.shape, dtype=bool)
    tracker = AgeTracker(flyable, a0, 0.0)
    phi = s * a0.copy()
    dx, dy = ph.face_diffusion(np.zeros(geom.shape))
    op = ph.FtcsOperator(dx, dy, 2.0, 0.5, None, backend=backend)
    pts = np.array([[10.0, 10.0], [40.0, 30.0]])
    f_prev = np.zeros(geom.shape, dtype=bool)
    for k in range(1, 120):
        t = 0.5 * k
        pts = np.clip(pts + rng.normal(0, 2.0, pts.shape), 0, 59)
        f_k = footprint_mask(geom, pts, 7.0)
        op(phi, s * (1.0 - (f_prev & f_k)))
        ph.consume(phi, f_k & ~f_prev, 1.0)
        tracker.observe(t, footprint_cells(geom, pts, 7.0))
        f_prev = f_k
        np.testing.assert_allclose(phi, s * tracker.ages(t), rtol=1e-12, atol=1e-9)


def test_backends_equal() -> None:
    if ph.BACKEND != "numba":
        pytest.skip("numba not installed")
    rng = np.random.default_rng(5)
    d = rng.uniform(0, 3.0, (50, 37))
    d[rng.random(d.shape) < 0.2] = 0
    dx, dy = ph.face_diffusion(d)
    src = rng.random(d.shape)
    a = rng.random((2, *d.shape))
    b = a.copy()
    for n_sub in (None, 4, 5):
        ph.integrate(a, dx, dy, 2.0, 0.5, n_sub, src, 0.01, backend="numba")
        ph.integrate(b, dx, dy, 2.0, 0.5, n_sub, src, 0.01, backend="numpy")
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


def test_consume_partial() -> None:
    phi = np.full((4, 4), 2.0)
    m = np.zeros((4, 4), dtype=bool)
    m[1, 1] = True
    ph.consume(phi, m, 0.25)
    assert phi[1, 1] == 1.5 and phi[0, 0] == 2.0


@pytest.mark.skipif(ph.BACKEND != "numba", reason="numba kernels only")
def test_row_chunk_kernel_equals_the_serial_kernel_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    a = rng.random((64, 48))
    cx, cy = rng.random((65, 48)) * 0.2, rng.random((64, 49)) * 0.2
    cx[0] = cx[-1] = 0.0
    cy[:, 0] = cy[:, -1] = 0.0
    src = rng.random((64, 48))
    serial, chunks = a.copy(), a.copy()
    m_serial, m_chunks = np.zeros((8, 6)), np.zeros((8, 6))
    ph._ftcs_inplace_nb(serial, cx, cy, src, 0.5, 0.01, 3, 8, m_serial)
    ph._ftcs_chunks_nb(chunks, cx, cy, src, 0.5, 0.01, 3, 8, m_chunks, np.array([0, 24, 64]))
    assert np.array_equal(serial, chunks) and np.array_equal(m_serial, m_chunks)
