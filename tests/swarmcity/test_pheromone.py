"""Spec §5.5 identities of the FTCS pheromone scheme (swarmcity.pheromone)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmcity import pheromone as ph
from swarmcity.ages import AgeTracker
from swarmcity.grid import GridGeometry, footprint_cells, footprint_mask


def test_mass_conserved_any_d() -> None:
    rng = np.random.default_rng(0)
    d = rng.uniform(0, 2.0, (30, 24))
    d[rng.random(d.shape) < 0.3] = 0.0
    dx, dy = ph.face_diffusion(d)
    phi = rng.random(d.shape)
    m0 = phi.sum()
    op = ph.FtcsOperator(dx, dy, 2.0, 0.5, None)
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


def test_spike_variance_grows_2_d_dt() -> None:
    n, dl, d, dt = 61, 2.0, 0.7, 0.5
    dx, dy = ph.face_diffusion(np.full((n, n), d))
    phi = np.zeros((n, n))
    phi[30, 30] = 1.0
    x = (np.arange(n) - 30) * dl
    op = ph.FtcsOperator(dx, dy, dl, dt, 1)
    for k in range(1, 11):
        op(phi)
        var_x = float((phi.sum(axis=1) * x**2).sum() / phi.sum())
        var_y = float((phi.sum(axis=0) * x**2).sum() / phi.sum())
        assert var_x == pytest.approx(2 * d * dt * k, rel=1e-10)
        assert var_y == pytest.approx(2 * d * dt * k, rel=1e-10)


def _checkerboard(n: int) -> np.ndarray:
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    return 1.0 + 0.01 * (-1.0) ** (i + j)


def test_stable_at_limit_grows_above() -> None:
    n, dl, d = 20, 2.0, 1.3
    dx, dy = ph.face_diffusion(np.full((n, n), d))
    lim = dl**2 / (4 * d)
    assert ph.stable_dt_s(d, dl) == pytest.approx(lim)
    phi = _checkerboard(n)
    op = ph.FtcsOperator(dx, dy, dl, lim, 1)
    for _ in range(100):
        op(phi)
    assert phi.min() >= 0
    amp0 = 0.01
    phi = _checkerboard(n)
    with pytest.raises(ph.StabilityError):
        ph.FtcsOperator(dx, dy, dl, 1.05 * lim, 1)
    op = ph.FtcsOperator(dx, dy, dl, 1.05 * lim, 1, check=False)
    for _ in range(100):
        op(phi)
    amp = 0.5 * (phi.max() - phi.min())
    assert amp > 10 * amp0  # grows
    # sub-stepping rule keeps it stable
    nsub = ph.n_substeps(1.05 * lim, d, dl)
    assert nsub >= 2
    phi = _checkerboard(n)
    op = ph.FtcsOperator(dx, dy, dl, 1.05 * lim, None)
    for _ in range(100):
        op(phi)
    assert 0.5 * (phi.max() - phi.min()) < amp0


def test_n_substeps_rule() -> None:
    assert ph.n_substeps(0.5, 0.5, 2.0) == 1
    assert ph.n_substeps(0.5, 5.0, 2.0) == 3  # 0.5*5/0.9 = 2.78
    assert ph.n_substeps(0.5, 5.0, 2.0, 0.1) == 3


def test_road_channel() -> None:
    n = 40
    road = np.zeros((n, n), dtype=bool)
    road[:, 18:22] = True
    road[10:14, :] = True
    d = np.where(road, 1.0, 0.0)
    src = np.where(road, 1.0, 0.3)
    dx, dy = ph.face_diffusion(d)
    phi = np.where(road, 5.0, 0.0)
    phi[20, 20] = 100.0
    op = ph.FtcsOperator(dx, dy, 2.0, 0.5, None)
    for k in range(1, 101):
        op(phi, src)
        # off-road cells hold exactly what their own source produced
        assert np.allclose(phi[~road], 0.3 * 0.5 * k, rtol=0, atol=1e-12)


def test_age_identity_d0() -> None:
    """D = 0, rho = 0, delta = 1, phi(0) = S a(0): phi_c(t_k) = S a_c(t_k) (spec §5.5)."""
    geom = GridGeometry((0.0, 0.0), 2.0, (30, 20))
    rng = np.random.default_rng(3)
    s = 1.0
    a0 = rng.uniform(0, 50, geom.shape)
    flyable = np.ones(geom.shape, dtype=bool)
    tracker = AgeTracker(flyable, a0, 0.0)
    phi = s * a0.copy()
    dx, dy = ph.face_diffusion(np.zeros(geom.shape))
    op = ph.FtcsOperator(dx, dy, 2.0, 0.5, None)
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


def test_ftcs_one_and_two_steps_by_hand() -> None:
    """Spec §5.1 on a 3 x 3 grid, worked on paper.

    D = 1 m²/s everywhere, dl = 2 m, dt = 0.5 s: every inner face has D dt/dl² = 0.125, the
    edge faces 0 (Neumann). A unit spike in the centre, zeros elsewhere.
    Step 1: centre 1 + 0.125·4·(0 − 1) = 0.5; each edge neighbour 0 + 0.125·(1 − 0) = 0.125;
    corners 0 (no face to the centre). Mass 0.5 + 4·0.125 = 1.
    Step 2: centre 0.5 + 0.125·4·(0.125 − 0.5) = 0.3125; edge (0, 1): 0.125 + 0.125·[(0.5 −
    0.125) + 2·(0 − 0.125)] = 0.140625; corner (0, 0): 0.125·(0.125 + 0.125) = 0.03125.
    Mass 0.3125 + 4·0.140625 + 4·0.03125 = 1. All binary fractions: exact.
    """
    dx, dy = ph.face_diffusion(np.ones((3, 3)))
    phi = np.zeros((3, 3))
    phi[1, 1] = 1.0
    ph.FtcsOperator(dx, dy, 2.0, 0.5, 1)(phi)
    np.testing.assert_array_equal(phi, [[0.0, 0.125, 0.0], [0.125, 0.5, 0.125], [0.0, 0.125, 0.0]])
    ph.FtcsOperator(dx, dy, 2.0, 0.5, 1)(phi)
    e, c = 0.140625, 0.03125
    np.testing.assert_array_equal(phi, [[c, e, c], [e, 0.3125, e], [c, e, c]])
    # the same two steps as one call of n_sub = 2 over 1 s
    phi2 = np.zeros((3, 3))
    phi2[1, 1] = 1.0
    ph.FtcsOperator(dx, dy, 2.0, 1.0, 2)(phi2)
    np.testing.assert_array_equal(phi2, phi)


def test_ftcs_source_evaporation_and_harmonic_face_by_hand() -> None:
    """S^eff and ρ (spec §5.1): φ' = φ + diffusion + dt (S − ρ φ); the face D is the harmonic
    mean 2ab/(a + b) (Eq. 12.9), 0 next to a D = 0 cell.

    Two cells, D = (1, 3): face 2·1·3/4 = 1.5, coefficient 1.5·0.5/4 = 0.1875; φ = (1, 0):
    φ0' = 1 − 0.1875 = 0.8125, φ1' = 0.1875. A third cell with D = 0 next to them gets
    nothing. With S = (2, 0, 0) and ρ = 0.1 (ρ dt = 0.05): φ0' = 0.8125 + 0.5·2 − 0.05·1 =
    1.7625, φ1' = 0.1875 − 0.05·0 = 0.1875.
    """
    dx, dy = ph.face_diffusion(np.array([[1.0], [3.0], [0.0]]))
    assert dx[1, 0] == 1.5 and dx[2, 0] == 0.0 and not dy.any()
    phi = np.array([[1.0], [0.0], [4.0]])
    ph.FtcsOperator(dx, dy, 2.0, 0.5, 1)(phi)
    np.testing.assert_array_equal(phi, [[0.8125], [0.1875], [4.0]])
    phi = np.array([[1.0], [0.0], [0.0]])
    src = np.array([[2.0], [0.0], [0.0]])
    ph.FtcsOperator(dx, dy, 2.0, 0.5, 1, rho_1_s=0.1)(phi, src)
    np.testing.assert_allclose(phi, [[1.7625], [0.1875], [0.0]], rtol=0, atol=1e-15)


def test_ftcs_cell_is_the_formula() -> None:
    """ftcs_cell, the one statement of the stencil: p + Σ faces + (S dt − ρ dt p)."""
    # p = 1, neighbours e, w, n, s = 2, 0, 3, 1; faces 0.1, 0.2, 0.05, 0.25; S = 4, dt = 0.5,
    # ρ dt = 0.1: 1 + [0.1·1 − 0.2·1 + 0.05·2 − 0.25·0] + (2 − 0.1) = 1 + 0 + 1.9 = 2.9
    got = ph.ftcs_cell(1.0, 2.0, 0.0, 3.0, 1.0, 0.1, 0.2, 0.05, 0.25, 4.0, 0.5, 0.1)
    assert got == pytest.approx(2.9, rel=1e-15)


def test_consume_partial() -> None:
    phi = np.full((4, 4), 2.0)
    m = np.zeros((4, 4), dtype=bool)
    m[1, 1] = True
    ph.consume(phi, m, 0.25)
    assert phi[1, 1] == 1.5 and phi[0, 0] == 2.0


def test_ftcs_flushes_values_below_the_floor() -> None:
    """A result smaller in size than PHI_FLOOR = 1e-300 is 0 (ftcs_cell); above it unchanged.
    A point source spreading along a 1000 x 4 strip for 450 steps leaves no subnormal number
    (without the floor the cells 341-450 cells out would hold them: the front after t steps is
    about (D dt/dl^2)^t = 0.125^t, below 2.2e-308 from t = 341 on)."""
    from swarmcity.pheromone import PHI_FLOOR, FtcsOperator, face_diffusion, ftcs_cell

    assert PHI_FLOOR == 1e-300
    assert ftcs_cell(1e-305, 0, 0, 0, 0, 0, 0, 0, 0, 0.0, 0.5, 0.0) == 0.0
    assert ftcs_cell(-1e-305, 0, 0, 0, 0, 0, 0, 0, 0, 0.0, 0.5, 0.0) == 0.0
    assert ftcs_cell(2e-300, 0, 0, 0, 0, 0, 0, 0, 0, 0.0, 0.5, 0.0) == 2e-300
    dx, dy = face_diffusion(np.full((1000, 4), 1.0))
    op = FtcsOperator(dx, dy, 2.0, 0.5)
    phi = np.zeros((1000, 4))
    phi[500, :] = 1.0
    for _ in range(450):
        op(phi)
    tiny = np.finfo(np.float64).tiny  # smallest normal number, 2.2e-308
    assert not np.any((phi != 0) & (np.abs(phi) < tiny))
    reach = np.flatnonzero(phi[:, 0] > 0)
    assert 500 - reach[0] > 300  # the spread went far out, down to 1e-300
    assert phi[reach[0], 0] < 1e-290
    assert phi.sum() == pytest.approx(4.0, rel=1e-12)  # mass kept (the flushed part is < 1e-290)


def test_spans_by_hand() -> None:
    """FtcsOperator.spans: per row the columns of the cells with a non-zero face or a cell the
    caller marks. D on a 4 x 5 grid (faces are harmonic means: 0 next to a D = 0 cell):
    row 0: D = 1 at columns 1, 2 -> the face between them is non-zero: span [1, 3);
    row 1: D = 1 at column 4 only, but row 0's column 4 is 0 and row 2's too: no face: empty;
    row 2: D = 1 at 0 and 1: [0, 2); row 3: nothing, but column 3 is marked: [3, 4)."""
    d = np.zeros((4, 5))
    d[0, 1:3] = 1.0
    d[1, 4] = 1.0
    d[2, 0:2] = 1.0
    op = ph.FtcsOperator(*ph.face_diffusion(d), 2.0, 0.5, 1)
    marked = np.zeros((4, 5), dtype=bool)
    marked[3, 3] = True
    sp = op.spans(marked)
    assert sp[0].tolist() == [1, 3] and sp[2].tolist() == [0, 2] and sp[3].tolist() == [3, 4]
    assert sp[1, 0] >= sp[1, 1]  # empty
    full = op.spans(np.ones((4, 5), dtype=bool))
    assert full.tolist() == [[0, 5]] * 4


def test_ftcs_over_spans_equals_every_cell() -> None:
    """A map over an irregular area (a disc and a strip; D, phi and S are 0 outside it), 1 and
    3 sub-steps with evaporation and the fused means: computing each row only over its span
    gives exactly what computing every cell gives, while the spans leave out over half the
    cells. A value put outside the spans is not computed (the contract of spans()): it
    neither decays nor spreads."""
    rng = np.random.default_rng(3)
    nx, ny, k = 96, 80, 8
    yy, xx = np.mgrid[:nx, :ny]
    area = ((xx - 30) ** 2 + (yy - 40) ** 2 < 20**2) | ((yy > 70) & (yy < 76) & (xx > 20))
    d = np.where(area, rng.uniform(0.3, 1.0, (nx, ny)), 0.0)
    phi0 = np.where(area, rng.random((nx, ny)), 0.0)
    src = np.where(area & (rng.random((nx, ny)) < 0.05), 2.0, 0.0)
    for n_sub in (1, 3):
        op = ph.FtcsOperator(*ph.face_diffusion(d), 2.0, 0.6 * n_sub, n_sub, rho_1_s=0.02)
        sp = op.spans(area)
        assert (sp[:, 1] - sp[:, 0]).clip(0).sum() < 0.5 * nx * ny
        every, cut = phi0.copy(), phi0.copy()
        m_every, m_cut = np.zeros((nx // k, ny // k)), np.zeros((nx // k, ny // k))
        for _ in range(4):
            op.advance(every, src, k, m_every)
            op.advance(cut, src, k, m_cut, sp)
        assert np.array_equal(cut, every) and np.array_equal(m_cut, m_every)
        assert not np.array_equal(cut, phi0)
    outside = phi0.copy()
    outside[5, 75] = 1.0  # not in the area, not in a span
    op.advance(outside, src, 0, None, sp)
    assert outside[5, 75] == 1.0


def test_stack_with_source_overrides_equals_each_map_alone() -> None:
    """FtcsOperator.advance on a stack of three maps over one shared source, with map 1
    overriding the source at some cells (the per-agent maps' held cells, swarmcity.ftcs),
    equals stepping each map alone with that map's whole source array, bit for bit, means
    included; the shared source is left as it was."""
    from swarmcity.pheromone import FtcsOperator, face_diffusion

    rng = np.random.default_rng(4)
    nx, ny, k = 40, 32, 8
    d = rng.uniform(0.2, 1.0, (nx, ny))
    op = FtcsOperator(*face_diffusion(d), 2.0, 2.0, None, 0.01)
    assert op.n_sub > 1
    phi = rng.random((3, nx, ny))
    src = rng.random((nx, ny))
    cells = np.sort(rng.choice(nx * ny, 50, replace=False))
    vals = rng.random(50) * 0.1
    ovr = (np.array([0, 0, 50, 50]), cells, vals)
    stack, means = phi.copy(), np.zeros((3, nx // k, ny // k))
    src_before = src.copy()
    op.advance(stack, src[None], k, means, None, ovr)
    assert np.array_equal(src, src_before)
    for m in range(3):
        alone, m_alone = phi[m].copy(), np.zeros((nx // k, ny // k))
        s_m = src.copy()
        if m == 1:
            s_m.reshape(-1)[cells] = vals
        op.advance(alone, s_m, k, m_alone)
        assert np.array_equal(stack[m], alone), m
        assert np.array_equal(means[m], m_alone), m
    assert not np.array_equal(stack[0], stack[2])
