"""Vehicle models PM, A, B, Bn, C (spec §7.3; excerpt §12.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmcity.config import from_mapping
from swarmcity.errors import ConfigError
from swarmcity.models import (
    MODELS,
    TABLE_12_2,
    TABLE_12_4,
    VehicleParams,
    delay_ticks,
    first_order_zoh,
    hold,
    make_vehicle,
    model_a_factor,
    model_a_integral,
)


def test_registry_and_params() -> None:
    assert set(MODELS) >= {"PM", "A", "B", "Bn", "C"}
    with pytest.raises(ConfigError):
        from_mapping(VehicleParams, {"model": "X"})
    assert from_mapping(VehicleParams, {"model": "Bn"}).alpha_max_deg == 25.0


def test_first_order_zoh_is_exact() -> None:
    """Sub-stepping a tick finely gives the same answer as the closed form."""
    x, v = first_order_zoh(np.zeros(2), np.array([1.0, -2.0]), np.array([5.0, 0.0]), 1.7, 0.1)
    xs, vs = np.zeros(2), np.array([1.0, -2.0])
    for _ in range(10000):
        vs_new = vs + (np.array([5.0, 0.0]) - vs) / 1.7 * 1e-5
        xs = xs + 0.5 * (vs + vs_new) * 1e-5
        vs = vs_new
    assert np.allclose(v, vs, atol=1e-6) and np.allclose(x, xs, atol=1e-6)
    # tau = 0: v = w exactly
    x0, v0 = first_order_zoh(np.zeros(2), np.ones(2), np.array([3.0, 4.0]), 0.0, 0.1)
    assert np.allclose(v0, [3.0, 4.0]) and np.allclose(x0, [0.3, 0.4])


def test_pm_tracks_command() -> None:
    m = make_vehicle(VehicleParams(model="PM"), 3, np.random.default_rng(0))
    s = m.init_state(np.zeros((3, 2)), 0.1)
    cmd = np.array([[5.0, 0.0], [0.0, -5.0], [3.0, 4.0]])
    for _ in range(10):
        s = m.step(s, cmd, 0.1)
    assert np.allclose(s.vel_m_s, cmd * (1 - math.exp(-1.0)))
    assert not m.needs_pid


def test_b_delay_and_steady_state() -> None:
    m = make_vehicle(VehicleParams(model="B"), 2, np.random.default_rng(0))
    assert delay_ticks(0.262, 0.1) == 3 and delay_ticks(0.25, 0.1) == 3
    s = m.init_state(np.zeros((2, 2)), 0.1)
    cmd = np.full((2, 2), 0.5)
    for _ in range(3):
        s = m.step(s, cmd, 0.1)
        assert np.all(s.vel_m_s == 0.0)  # still in the FIFO
    for _ in range(400):
        s = m.step(s, cmd, 0.1)
    k = np.array(TABLE_12_2["k_m_s"])
    assert np.allclose(s.vel_m_s, k * math.tan(math.radians(25) * 0.5))
    # initial velocity is held by the pre-filled FIFO
    m1 = make_vehicle(VehicleParams(model="B"), 1, np.random.default_rng(0))
    s = m1.init_state(np.zeros((1, 2)), 0.1, np.array([[4.0, -2.0]]))
    hold_cmd = np.arctan(np.array([[4.0, -2.0]]) / k) / m1.alpha_max_rad
    for _ in range(20):
        s = m1.step(s, hold_cmd, 0.1)
    assert np.allclose(s.vel_m_s, [[4.0, -2.0]])
    s = hold(s, np.array([True]))
    assert not s.vel_m_s.any() and not s.fifo.any()


def test_bn_draws_within_5_percent_and_differ_per_run() -> None:
    k, tp = np.array(TABLE_12_2["k_m_s"]), np.array(TABLE_12_2["tp_s"])
    a = make_vehicle(VehicleParams(model="Bn"), 10, np.random.default_rng(1))
    b = make_vehicle(VehicleParams(model="Bn"), 10, np.random.default_rng(2))
    for m in (a, b):
        assert np.all(np.abs(m.gain_m_s / k - 1) <= 0.05)
        assert np.all(np.abs(m.tp_s / tp - 1) <= 0.05)
        assert m.delay_s == TABLE_12_2["td_s"]
        assert np.array_equal(m.nominal_gain_m_s, k)
    assert not np.allclose(a.gain_m_s, b.gain_m_s)
    one = make_vehicle(
        VehicleParams(model="Bn", per_drone_draws=False), 4, np.random.default_rng(1)
    )
    assert np.all(one.gain_m_s == one.gain_m_s[0])


def test_c_draws_plausible() -> None:
    """Model C draws differ per run and fall within Table 12.4's intervals ~95 % of the time."""
    runs = [make_vehicle(VehicleParams(model="C"), 1, np.random.default_rng(s)) for s in range(400)]
    k = np.array([m.gain_m_s[0] for m in runs])
    tp = np.array([m.tp_s[0] for m in runs])
    assert len({tuple(r) for r in k}) == len(runs)  # differ per run
    c_int = [(3.307, 3.796), (3.539, 4.153)]  # Table 12.4 T_p intervals
    k_int = [(26.71, 33.47), (25.125, 31.44)]  # Table 12.4 k intervals
    for ax in range(2):
        inside_t = np.mean((tp[:, ax] >= c_int[ax][0]) & (tp[:, ax] <= c_int[ax][1]))
        inside_k = np.mean((k[:, ax] >= k_int[ax][0]) & (k[:, ax] <= k_int[ax][1]))
        assert 0.9 <= inside_t <= 0.99
        assert inside_k >= 0.9
        b_mean, _ = TABLE_12_4["b_m_s2"][ax]
        c_mean, _ = TABLE_12_4["c_1_s"][ax]
        assert abs(np.median(k[:, ax]) - b_mean / c_mean) < 0.5
        assert np.all(k[:, ax] > 20) and np.all(k[:, ax] < 40)  # nothing implausible
    assert runs[0].delay_s == 0.25


def test_model_a_profile() -> None:
    """Eq. 12.15: speed dips by |Δψ|/π at t_v/2 and recovers to V_n at t_v; exact distance."""
    m = make_vehicle(VehicleParams(model="A"), 1, np.random.default_rng(0))
    s = m.init_state(np.zeros((1, 2)), 0.1, np.array([[0.0, 5.0]]))  # heading north
    east = np.array([[5.0, 0.0]])
    speeds, dist = [], 0.0
    s = m.step(s, east, 0.1, new_leg=np.array([True]))
    speeds.append(np.linalg.norm(s.vel_m_s))
    x0 = s.pos_m.copy()
    for _ in range(59):
        s = m.step(s, east, 0.1)
        speeds.append(np.linalg.norm(s.vel_m_s))
    assert s.dpsi_rad[0] == pytest.approx(math.pi / 2)
    assert min(speeds) == pytest.approx(5.0 * (1 - 0.5), abs=1e-9)  # 1 − |Δψ|/π at t_v/2
    assert speeds[-1] == pytest.approx(5.0)
    assert np.allclose(s.pos_m[0, 1], 0.0) and s.pos_m[0, 0] > 0
    # distance equals the exact integral of the profile
    dist = s.pos_m[0, 0] - x0[0, 0]
    expect = 5.0 * (
        model_a_integral(0.0, 6.0, math.pi / 2, 5.0) - model_a_integral(0.0, 0.1, math.pi / 2, 5.0)
    )
    assert dist == pytest.approx(expect)
    t = np.linspace(0, 6, 60001)
    f = model_a_factor(t, math.pi / 2, 5.0)
    assert model_a_integral(0.0, 6.0, math.pi / 2, 5.0) == pytest.approx(np.trapezoid(f, t), 1e-6)


def test_pm_one_tick_by_hand() -> None:
    """PM (spec §7.3), τ = 1 s, dt = 0.1 s, from rest towards V_cmd = (5, 0) m/s, exact ZOH:
    a = e^-0.1 = 0.904837; v = 5 (1 − a) = 0.475813 m/s; x = w dt + (v0 − w) τ (1 − a)
    = 0.5 − 0.475813 = 0.024187 m. τ = 0: v = V_cmd at once, x = 0.5 m."""
    m = make_vehicle(VehicleParams(model="PM"), 1, np.random.default_rng(0))
    s = m.step(m.init_state(np.zeros((1, 2)), 0.1), np.array([[5.0, 0.0]]), 0.1)
    np.testing.assert_allclose(s.vel_m_s, [[0.475813, 0.0]], atol=5e-7)
    np.testing.assert_allclose(s.pos_m, [[0.024187, 0.0]], atol=5e-7)
    x, v = first_order_zoh(np.zeros(2), np.zeros(2), np.array([5.0, 0.0]), 0.0, 0.1)
    np.testing.assert_array_equal(v, [5.0, 0.0])
    np.testing.assert_allclose(x, [0.5, 0.0], rtol=1e-15)


def test_b_first_tick_after_the_delay_by_hand() -> None:
    """Model B (Table 12.2): T_d = 0.262 s = 3 ticks; x axis k = 17.03 m/s, T_p = 1.736 s.
    cmd = 0.5: u = tan(0.5·25°) = tan(12.5°) = 0.2216946; on the 4th tick the input arrives
    and v = k u (1 − e^{−0.1/1.736}) = 3.775459·0.0559765 = 0.211337 m/s (y: k = 16.77,
    T_p = 1.709: 3.717818·0.0568353 = 0.211303 m/s; series of e^-x to x³)."""
    m = make_vehicle(VehicleParams(model="B"), 1, np.random.default_rng(0))
    s = m.init_state(np.zeros((1, 2)), 0.1)
    for _ in range(4):
        s = m.step(s, np.full((1, 2), 0.5), 0.1)
    np.testing.assert_allclose(s.vel_m_s, [[0.211337, 0.211303]], atol=3e-6)
