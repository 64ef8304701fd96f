"""Carrot chasing and PID velocity control (spec §7.1-§7.2; excerpt Eqs. 12.24-12.28)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmcity.control import (
    ControlParams,
    approach_velocity,
    cap_speed,
    carrot_velocity,
    drive,
    pid_init,
    pid_reset,
    pid_update,
)
from swarmcity.models import VehicleParams, make_vehicle

DT_S = 0.1


def step_response(model_name: str, v_ref_m_s: float, seed: int, t_end_s: float = 30.0):
    """(t (K,), |v| (K, 2)) of a step to (v_ref, -v_ref) from hover, PID + model, dt = 0.1 s."""
    model = make_vehicle(VehicleParams(model=model_name), 1, np.random.default_rng(seed))
    vs = model.init_state(np.zeros((1, 2)), DT_S)
    pid = pid_init(1)
    ref = np.array([[v_ref_m_s, -v_ref_m_s]])
    out = []
    for _ in range(int(t_end_s / DT_S)):
        vs, pid = drive(model, vs, pid, ref, DT_S, ControlParams())
        out.append(np.abs(vs.vel_m_s[0]))
    return DT_S * np.arange(1, len(out) + 1), np.array(out)


def rise_95_s(t: np.ndarray, v: np.ndarray, v_ref: float) -> float:
    return float(max(t[np.argmax(v[:, i] >= 0.95 * v_ref)] for i in range(2)))


def test_step_b_nominal_cruise() -> None:
    t, v = step_response("B", 5.0, 0)
    assert np.all(np.abs(v[-1] / 5.0 - 1) < 0.01)  # within 1 %
    assert v.max() <= 5.0 * 1.01  # no overshoot beyond 1 %
    assert 1.5 <= rise_95_s(t, v, 5.0) <= 2.5  # ~2 s (measured 1.9-2.0 s)


@pytest.mark.parametrize("seed", range(8))
def test_step_bn_cruise(seed: int) -> None:
    t, v = step_response("Bn", 5.0, seed)
    assert np.all(np.abs(v[-1] / 5.0 - 1) < 0.01)
    assert v.max() <= 5.0 * 1.015  # measured worst 1.35 % over 20 draws
    assert 1.5 <= rise_95_s(t, v, 5.0) <= 2.5


@pytest.mark.parametrize("seed", range(8))
def test_step_c_low_speed(seed: int) -> None:
    for v_ref in (1.0, 2.0):
        t, v = step_response("C", v_ref, seed)
        assert np.all(np.abs(v[-1] / v_ref - 1) < 0.01)
        assert v.max() - v_ref <= 0.06  # absolute overshoot, m/s (measured <= 0.05)
        assert rise_95_s(t, v, v_ref) <= 2.5


def test_without_feed_forward_settles_low() -> None:
    """Spec §7.2: Table 12.5 with the clamp alone settles well below the reference."""
    model = make_vehicle(VehicleParams(model="B"), 1, np.random.default_rng(0))
    vs, pid = model.init_state(np.zeros((1, 2)), DT_S), pid_init(1)
    cp = ControlParams(feed_forward=False)
    for _ in range(400):
        vs, pid = drive(model, vs, pid, np.array([[5.0, 5.0]]), DT_S, cp)
    assert 0.6 < vs.vel_m_s[0, 0] / 5.0 < 0.9


def test_pid_integral_clamp_reset_and_clip() -> None:
    cp = ControlParams(feed_forward=False, kd=0.0)
    st = pid_init(2)
    ref = np.array([[0.5, 3.0], [0.0, 0.0]])
    meas = np.zeros((2, 2))
    for _ in range(100):
        cmd, st = pid_update(st, ref, meas, DT_S, cp, np.array([17.0, 17.0]), np.radians(25))
    assert abs(cp.ki * st.integral[0, 0]) == pytest.approx(cp.i_clamp)  # clamped
    assert st.integral[0, 1] == 0.0  # |e| = 3 > 1: reset
    assert cmd[0, 1] == 1.0  # 0.4 * 3 clipped
    assert np.all(np.abs(cmd) <= 1.0)
    st = pid_reset(st, np.array([True, False]))
    assert not st.has_prev[0] and st.integral[0, 0] == 0.0


def test_carrot_tracking() -> None:
    w1 = np.array([[0.0, 0.0]] * 3)
    w2 = np.array([[16.0, 0.0]] * 3)
    p = np.array([[4.0, 0.0], [4.0, 3.0], [16.0, 0.0]])
    v = carrot_velocity(p, w1, w2, 5.0, 2.0)
    assert np.allclose(v[0], [5.0, 0.0])  # on the line: straight at W2
    assert np.linalg.norm(v[1]) == pytest.approx(5.0)
    # pulled harder towards the line than pure pursuit
    pure = 5.0 * (w2[1] - p[1]) / np.linalg.norm(w2[1] - p[1])
    assert v[1, 1] < pure[1] < 0
    assert np.allclose(v[2], 0.0)  # at W2
    # a drone off the line gets back to it faster than with pure pursuit (α_t = 0)
    lateral = []
    for alpha in (2.0, 0.0):
        pos = np.array([[0.0, 5.0]])
        for _ in range(60):
            pos = pos + 0.1 * carrot_velocity(pos, w1[:1], np.array([[100.0, 0.0]]), 5.0, alpha)
        lateral.append(abs(pos[0, 1]))
    assert lateral[0] < 0.5 * lateral[1]


def test_cap_and_approach() -> None:
    v = cap_speed(np.array([[10.0, 0.0], [3.0, 4.0], [0.0, 0.0]]), 7.5)
    assert np.allclose(v, [[7.5, 0.0], [3.0, 4.0], [0.0, 0.0]])
    a = approach_velocity(
        np.array([[0.0, 0.0], [0.0, 0.0]]), np.array([[2.5, 0.0], [50, 0]]), 5.0, 5.0
    )
    assert np.allclose(a, [[2.5, 0.0], [5.0, 0.0]])
