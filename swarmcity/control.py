"""Path tracking (carrot chasing) and PID velocity control, vectorised over drones.

Spec algorithm.md §7.1-§7.2; excerpt §12.3 (Eqs. 12.24-12.28, Table 12.5).

Public API (N drones, arrays float64):

``ControlParams``: frozen config: α_t = 2 1/m, speed cap 1.5 V_n, PID gains K_P 0.4, K_I 0.3,
    K_D 0.05, i_clamp 0.01 (bound on |K_I·∫e|), integral reset when |e| > 1 m/s, feed-forward
    on, hover slow-down radius 5 m.
``carrot_velocity(p_hat_m, w1_m, w2_m, v_nominal_m_s, alpha_t_per_m) -> (N, 2)``: V_c of
    Eqs. 12.25-12.28, r_a = unit(W2 − p̂), r_w = unit(W2 − W1), r_t = r_a − r_w(r_w·r_a),
    V_c = V_n·unit(r_a + α_t·r_t); zero where p̂ = W2; W1 = W2 gives V_n·r_a.
``approach_velocity(p_hat_m, target_m, v_nominal_m_s, slow_radius_m) -> (N, 2)``: go-to-point
    law for hover slots and pads (design choice): V_n·min(1, d/slow_radius)·unit(target − p̂).
``cap_speed(v_m_s, v_max_m_s) -> (N, 2)``: rows longer than v_max scaled down to it (spec
    §7.1: |V_c + F_A| ≤ 1.5 V_n).
``PidState``: frozen record ``integral`` (N, 2) ∫e dt (m), ``v_prev_m_s`` (N, 2) last measured
    velocity, ``has_prev`` (N,) bool.
``pid_init(n) -> PidState``; ``pid_reset(state, mask) -> PidState`` (landed drones).
``pid_update(state, v_ref_m_s, v_meas_m_s, dt_s, params, ff_gain_m_s, alpha_max_rad) ->
    (cmd (N, 2) in [-1, 1], PidState)``: cmd = atan(v_ref/k_p)/α_max + K_P·e + K_I·∫e − K_D·dv/dt
    per axis, with e = v_ref − v, ∫e reset to 0 where |e_i| > 1 m/s then clamped so that
    |K_I·∫e| ≤ i_clamp, dv/dt = (v − v_prev)/dt (0 at the first call), clip to [-1, 1].
``drive(model, vstate, pid, v_cmd_m_s, dt_s, params, new_leg=None) -> (VehicleState, PidState)``:
    one control tick: PID + model step for attitude-commanded models (``model.needs_pid``),
    the velocity command straight into the model otherwise (PM, A).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from swarmcity.config import Config, param
from swarmcity.models import VehicleModel, VehicleState

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class ControlParams(Config):
    """Path tracking and PID parameters (excerpt Table 12.5, Eq. 12.28; spec §7.1-§7.2)."""

    alpha_t_per_m: float = param(2.0, lo=0.0, doc="carrot-chasing α_t, 1/m (Eq. 12.28)")
    speed_cap: float = param(1.5, lo=0.0, lo_open=True, doc="|V_cmd| ≤ speed_cap·V_n")
    kp: float = param(0.4, lo=0.0, doc="K_P x/y (Table 12.5)")
    ki: float = param(0.3, lo=0.0, doc="K_I x/y (Table 12.5)")
    kd: float = param(0.05, lo=0.0, doc="K_D x/y (Table 12.5)")
    i_clamp: float = param(0.01, lo=0.0, doc="bound on |K_I·∫e| (Table 12.5)")
    i_reset_m_s: float = param(1.0, lo=0.0, doc="integral reset when |e| exceeds this, m/s")
    feed_forward: bool = param(True, doc="add atan(v_ref/k_p)/α_max from the nominal model")
    slow_radius_m: float = param(5.0, lo=0.0, lo_open=True, doc="hover approach slow-down, m")


def _unit(v: FloatArray) -> FloatArray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _unit2(x: float, y: float) -> tuple[float, float]:
    """(x, y)/|(x, y)|, (0, 0) for the zero vector."""
    n = math.sqrt(x * x + y * y)
    if n > 0:
        return x / n, y / n
    return 0.0, 0.0


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def carrot(
    px: float, py: float, w1x: float, w1y: float, w2x: float, w2y: float, alpha_t: float,
    v_n: float,
) -> tuple[float, float]:  # fmt: skip
    """Carrot-chasing velocity V_c, m/s, of one drone at p̂ = (px, py) on the leg W1 -> W2, m
    (excerpt Eqs. 12.25-12.28, spec §7.1): r_a = unit(W2 − p̂), r_w = unit(W2 − W1),
    r_t = r_a − r_w(r_w·r_a), V_c = V_n·unit(r_a + α_t·r_t)."""
    rax, ray = _unit2(w2x - px, w2y - py)  # Eq. 12.25
    rwx, rwy = _unit2(w2x - w1x, w2y - w1y)
    dot = rwx * rax + rwy * ray
    rtx = rax - rwx * dot  # Eq. 12.27c
    rty = ray - rwy * dot
    ux, uy = _unit2(rax + alpha_t * rtx, ray + alpha_t * rty)
    return v_n * ux, v_n * uy  # Eq. 12.28


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def cap(vx: float, vy: float, v_max: float) -> tuple[float, float]:
    """(vx, vy) scaled to length v_max if longer (spec §7.1: |V_c + F_A| ≤ 1.5 V_n)."""
    nv = math.sqrt(vx * vx + vy * vy)
    if nv > v_max:
        s = v_max / (nv if nv > 0 else 1.0)
        return vx * s, vy * s
    return vx * 1.0, vy * 1.0


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _carrot_rows(
    p: FloatArray, w1: FloatArray, w2: FloatArray, v_n: float, alpha_t: float, out: FloatArray
) -> None:
    for a in range(p.shape[0]):
        out[a, 0], out[a, 1] = carrot(
            p[a, 0], p[a, 1], w1[a, 0], w1[a, 1], w2[a, 0], w2[a, 1], alpha_t, v_n
        )


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _cap_rows(v: FloatArray, v_max: float, out: FloatArray) -> None:
    for a in range(v.shape[0]):
        out[a, 0], out[a, 1] = cap(v[a, 0], v[a, 1], v_max)


def _rows2(x: FloatArray) -> FloatArray:
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(-1, 2))


def carrot_velocity(
    p_hat_m: FloatArray,
    w1_m: FloatArray,
    w2_m: FloatArray,
    v_nominal_m_s: float,
    alpha_t_per_m: float = 2.0,
) -> FloatArray:
    """Carrot-chasing velocity command V_c (N, 2) m/s (:func:`carrot` per row).

    Args:
        p_hat_m: (N, 2) position estimates p̂.
        w1_m: (N, 2) leg start W1 (c(g⁻), or where the leg started).
        w2_m: (N, 2) leg end W2 = c(g).
    """
    p, w1, w2 = np.broadcast_arrays(
        *(np.asarray(x, dtype=np.float64) for x in (p_hat_m, w1_m, w2_m))
    )
    out = np.empty(p.shape)
    _carrot_rows(
        _rows2(p), _rows2(w1), _rows2(w2), float(v_nominal_m_s), float(alpha_t_per_m),
        out.reshape(-1, 2),
    )  # fmt: skip
    return out


def approach_velocity(
    p_hat_m: FloatArray, target_m: FloatArray, v_nominal_m_s: float, slow_radius_m: float
) -> FloatArray:
    """Go-to-point command (N, 2) m/s: V_n·min(1, d/slow_radius)·unit(target − p̂) (design)."""
    d = np.asarray(target_m, dtype=np.float64) - np.asarray(p_hat_m, dtype=np.float64)
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    return v_nominal_m_s * np.minimum(1.0, dist / slow_radius_m) * _unit(d)


def cap_speed(v_m_s: FloatArray, v_max_m_s: float) -> FloatArray:
    """Rows of v (N, 2) longer than v_max scaled to length v_max (:func:`cap` per row)."""
    v = np.asarray(v_m_s, dtype=np.float64)
    out = np.empty(v.shape)
    _cap_rows(_rows2(v), float(v_max_m_s), out.reshape(-1, 2))
    return out


@dataclass(frozen=True)
class PidState:
    """PID memory per drone and axis: integral (N, 2) m, v_prev_m_s (N, 2), has_prev (N,)."""

    integral: FloatArray
    v_prev_m_s: FloatArray
    has_prev: BoolArray


def pid_init(n: int) -> PidState:
    """Fresh PID state for n drones."""
    return PidState(np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n, dtype=bool))


def pid_reset(state: PidState, mask: BoolArray) -> PidState:
    """State with the drones in ``mask`` (N,) reset (integral 0, no previous measurement)."""
    m = np.asarray(mask, dtype=bool)
    return PidState(
        np.where(m[:, None], 0.0, state.integral),
        np.where(m[:, None], 0.0, state.v_prev_m_s),
        state.has_prev & ~m,
    )


def pid_update(
    state: PidState,
    v_ref_m_s: FloatArray,
    v_meas_m_s: FloatArray,
    dt_s: float,
    params: ControlParams,
    ff_gain_m_s: FloatArray,
    alpha_max_rad: float,
) -> tuple[FloatArray, PidState]:
    """Attitude commands (N, 2) in [-1, 1] and the new state (excerpt Eq. 12.24; spec §7.2).

    Args:
        v_ref_m_s: (N, 2) reference velocity (world = body axes: yaw held at 0).
        v_meas_m_s: (N, 2) measured velocity (no error, spec §6.4).
        ff_gain_m_s: (2,) or (N, 2) nominal steady-state gain k_p of the vehicle model.
        alpha_max_rad: α_max of the vehicle.
    """
    v_ref = np.asarray(v_ref_m_s, dtype=np.float64)
    v = np.asarray(v_meas_m_s, dtype=np.float64)
    e = v_ref - v
    integral = np.where(np.abs(e) > params.i_reset_m_s, 0.0, state.integral + e * dt_s)
    if params.ki > 0:
        lim = params.i_clamp / params.ki
        integral = np.clip(integral, -lim, lim)
    dv = np.where(state.has_prev[:, None], (v - state.v_prev_m_s) / dt_s, 0.0)
    cmd = params.kp * e + params.ki * integral - params.kd * dv
    if params.feed_forward:
        cmd = cmd + np.arctan(v_ref / np.asarray(ff_gain_m_s, dtype=np.float64)) / alpha_max_rad
    cmd = np.clip(cmd, -1.0, 1.0)
    return cmd, PidState(integral, v.copy(), np.ones(len(v), dtype=bool))


def drive(
    model: VehicleModel,
    vstate: VehicleState,
    pid: PidState,
    v_cmd_m_s: FloatArray,
    dt_s: float,
    params: ControlParams,
    new_leg: BoolArray | None = None,
) -> tuple[VehicleState, PidState]:
    """One control tick: velocity command (N, 2) m/s -> (PID ->) vehicle model over dt_s."""
    if model.needs_pid:
        cmd, pid = pid_update(
            pid,
            v_cmd_m_s,
            vstate.vel_m_s,
            dt_s,
            params,
            model.nominal_gain_m_s,
            model.alpha_max_rad,
        )
        return model.step(vstate, cmd, dt_s, new_leg), pid
    return model.step(vstate, v_cmd_m_s, dt_s, new_leg), pid
