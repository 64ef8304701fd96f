"""Vehicle models PM, A, B, Bn, C (spec algorithm.md §7.3; excerpt §12.2), vectorised over drones.

Every model integrates exactly over a control tick with the input held constant (zero-order
hold); first-order models use the closed form, model A integrates its cosine speed profile in
closed form too. Delays are a FIFO of inputs at the control tick, T_d rounded to whole ticks
(half up): 0.262 s and 0.25 s both give 3 ticks at dt = 0.1 s (spec §7.3, design choice).

Public API (N drones, arrays float64):

``VehicleParams``: frozen config: ``model`` ("PM", "A", "B", "Bn", "C"), ``tau_pm_s`` (1 s),
    ``alpha_max_deg`` (25°), ``t_v_s`` (model A, 5 s), ``noise`` (Bn, ±5 %),
    ``per_drone_draws`` (Bn/C parameters drawn per drone, else one draw per run for all).
``VehicleState``: frozen record: ``pos_m`` (N, 2), ``vel_m_s`` (N, 2), ``fifo`` (D, N, 2)
    delayed commands (oldest first; D = 0 without delay), ``t_turn_s`` (N,) time since the last
    heading change and ``dpsi_rad`` (N,) its size, ``heading_rad`` (N,) current heading ψ
    (clockwise from +y; model A).
``make_vehicle(params, n, rng) -> VehicleModel``: builds the registered model (``MODELS`` dict;
    ``register_model(name)`` decorator adds one), drawing per-run parameters from ``rng``.
``VehicleModel`` (protocol; the one small object at the edge):
    ``name: str``; ``needs_pid: bool`` (True for B, Bn, C: the input is the attitude command in
    [-1, 1] per axis; False for PM, A: the input is the velocity command V_cmd in m/s);
    ``nominal_gain_m_s: (2,)`` k_p of the *nominal* model (for the PID feed-forward; the drawn
    gains are in ``gain_m_s``); ``alpha_max_rad: float``;
    ``init_state(positions_m, dt_s, velocities_m_s=None) -> VehicleState`` (FIFO filled with
    the input that holds the initial velocity);
    ``step(state, cmd, dt_s, new_leg=None) -> VehicleState`` (``new_leg`` (N,) bool marks a
    heading change for model A, Eq. 12.15; ignored by the others).
``hold(state, mask) -> VehicleState``: velocities and pending inputs of masked drones set to 0
    (landed drones), positions kept.
Pure numerics: ``first_order_zoh(pos, vel, target_vel, tau_s, dt_s) -> (pos, vel)``,
    ``model_a_factor(t_s, dpsi_rad, t_v_s) -> factor``, ``model_a_integral(t0_s, dt_s, dpsi_rad,
    t_v_s) -> ∫ factor dt``, ``delay_ticks(delay_s, dt_s) -> int``, ``heading_rad(v) -> ψ``.
Constants: ``TABLE_12_2`` (model B), ``TABLE_12_4`` (model C: mean, 95 % half-width).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal, Protocol

import numba
import numpy as np
from numpy.typing import NDArray

from swarmcity.config import Config, param

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Model B, Parrot Bebop (excerpt Table 12.2): k_x, k_y m/s; T_px, T_py s; T_d s.
TABLE_12_2 = {"k_m_s": (17.03, 16.77), "tp_s": (1.736, 1.709), "td_s": 0.262}
#: Model C, Bebop 2 at low speed (excerpt Table 12.4): (mean, 95 % half-width).
TABLE_12_4 = {
    "b_m_s2": ((8.447, 0.3696), (7.336, 0.2356)),
    "c_1_s": ((0.2829, 0.01947), (0.2617, 0.0209)),
    "td_s": 0.25,
}


@dataclass(frozen=True)
class VehicleParams(Config):
    """Vehicle model choice and its free parameters (spec §7.2-§7.3)."""

    model: Literal["PM", "A", "B", "Bn", "C"] = param(
        "PM", choices=("PM", "A", "B", "Bn", "C"), doc="vehicle model"
    )
    tau_pm_s: float = param(1.0, lo=0.0, doc="PM time constant τ_pm, s (0: v = V_cmd)")
    alpha_max_deg: float = param(25.0, lo=0.0, lo_open=True, hi=89.0, doc="α_max, degrees")
    t_v_s: float = param(5.0, lo=0.0, lo_open=True, doc="model A speed recovery time t_v, s")
    noise: float = param(0.05, lo=0.0, hi=0.5, doc="model Bn: parameters scaled by U(1±noise)")
    per_drone_draws: bool = param(True, doc="Bn/C: draw parameters per drone (else per run)")


@dataclass(frozen=True)
class VehicleState:
    """State of all drones' vehicles (arrays, see the module docstring for shapes)."""

    pos_m: FloatArray
    vel_m_s: FloatArray
    fifo: FloatArray = field(default_factory=lambda: np.zeros((0, 0, 2)))
    t_turn_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    dpsi_rad: FloatArray = field(default_factory=lambda: np.zeros(0))
    heading_rad: FloatArray = field(default_factory=lambda: np.zeros(0))


class VehicleModel(Protocol):
    """What the swarm calls; see the module docstring."""

    name: str
    needs_pid: bool
    nominal_gain_m_s: FloatArray
    alpha_max_rad: float

    def init_state(
        self, positions_m: FloatArray, dt_s: float, velocities_m_s: FloatArray | None = None
    ) -> VehicleState: ...

    def step(
        self, state: VehicleState, cmd: FloatArray, dt_s: float, new_leg: BoolArray | None = None
    ) -> VehicleState: ...


# --- pure numerics ----------------------------------------------------------------------------
def zoh_coefficients(tau_s: FloatArray, dt_s: float) -> tuple[FloatArray, FloatArray]:
    """(a, gain) of the exact ZOH step over dt_s: a = e^(−dt/τ), gain = τ(1 − a); both 0 for
    τ = 0 (v = w over the whole tick). Any shape."""
    tau = np.asarray(tau_s, dtype=np.float64)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        a = np.where(tau > 0, np.exp(-dt_s / np.where(tau > 0, tau, 1.0)), 0.0)
    return a, np.where(tau > 0, tau * (1.0 - a), 0.0)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def zoh_step(
    x: float, v: float, w: float, dt_s: float, a: float, gain_s: float
) -> tuple[float, float]:
    """Exact ZOH step of τ·dv/dt = w − v, dx/dt = v over dt_s with w held, for one axis:
    (x + w·dt + (v − w)·gain, w + (v − w)·a), coefficients of :func:`zoh_coefficients`."""
    dv = v - w
    return x + w * dt_s + dv * gain_s, w + dv * a


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _zoh_all(
    x: FloatArray, v: FloatArray, w: FloatArray, dt_s: float, a: FloatArray, gain: FloatArray,
    x_out: FloatArray, v_out: FloatArray,
) -> None:  # fmt: skip
    for i in range(x.shape[0]):
        x_out[i], v_out[i] = zoh_step(x[i], v[i], w[i], dt_s, a[i], gain[i])


def first_order_zoh(
    pos_m: FloatArray, vel_m_s: FloatArray, target_m_s: FloatArray, tau_s: FloatArray, dt_s: float
) -> tuple[FloatArray, FloatArray]:
    """:func:`zoh_step` of every element (any shapes that broadcast): (pos, vel); ``tau_s``
    broadcasts against ``vel_m_s``; τ = 0 gives v = w over the whole tick."""
    a, gain = zoh_coefficients(tau_s, dt_s)
    arrs = np.broadcast_arrays(
        *(np.asarray(z, dtype=np.float64) for z in (pos_m, vel_m_s, target_m_s, a, gain))
    )
    shape = arrs[0].shape
    flat = [np.ascontiguousarray(z).reshape(-1) for z in arrs]
    x_out = np.empty(shape)
    v_out = np.empty(shape)
    _zoh_all(flat[0], flat[1], flat[2], float(dt_s), flat[3], flat[4], x_out.reshape(-1),
             v_out.reshape(-1))  # fmt: skip
    return x_out, v_out


def delay_ticks(delay_s: float, dt_s: float) -> int:
    """Delay in whole control ticks, rounded half up."""
    return math.floor(delay_s / dt_s + 0.5 + 1e-9)


def heading_rad(v: FloatArray) -> FloatArray:
    """Heading ψ (...,) of vectors (..., 2), clockwise from +y: v ∝ (sin ψ, cos ψ) (Eq. 12.13)."""
    v = np.asarray(v, dtype=np.float64)
    return np.arctan2(v[..., 0], v[..., 1])


def wrap_angle(a: FloatArray) -> FloatArray:
    """Angles wrapped to [-π, π)."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def model_a_factor(t_s: FloatArray, dpsi_rad: FloatArray, t_v_s: float) -> FloatArray:
    """v/V_n of excerpt Eq. 12.15: 1 + |Δψ|/2π·(cos(2π t/t_v) − 1) for t ≤ t_v, else 1."""
    t = np.asarray(t_s, dtype=np.float64)
    a = np.abs(dpsi_rad) / (2 * math.pi)
    f = 1.0 + a * (np.cos(2 * math.pi * t / t_v_s) - 1.0)
    return np.where(t <= t_v_s, f, 1.0)


def model_a_integral(
    t0_s: FloatArray, dt_s: float, dpsi_rad: FloatArray, t_v_s: float
) -> FloatArray:
    """∫ model_a_factor over [t0, t0 + dt] (s), exact (closed form, clipped at t_v)."""
    t0 = np.asarray(t0_s, dtype=np.float64)
    a = np.abs(dpsi_rad) / (2 * math.pi)
    lo = np.minimum(t0, t_v_s)
    hi = np.minimum(t0 + dt_s, t_v_s)
    w = 2 * math.pi / t_v_s
    cos_part = (np.sin(w * hi) - np.sin(w * lo)) / w - (hi - lo)
    return dt_s + a * cos_part


# --- models -----------------------------------------------------------------------------------
MODELS: dict[str, Callable[[VehicleParams, int, np.random.Generator], VehicleModel]] = {}


def register_model(
    name: str,
) -> Callable[
    [Callable[[VehicleParams, int, np.random.Generator], VehicleModel]],
    Callable[[VehicleParams, int, np.random.Generator], VehicleModel],
]:
    """Decorator: register a factory ``(params, n, rng) -> VehicleModel`` under ``name``."""

    def deco(
        fn: Callable[[VehicleParams, int, np.random.Generator], VehicleModel],
    ) -> Callable[[VehicleParams, int, np.random.Generator], VehicleModel]:
        MODELS[name] = fn
        return fn

    return deco


def make_vehicle(params: VehicleParams, n: int, rng: np.random.Generator) -> VehicleModel:
    """The registered model ``params.model`` for n drones, per-run draws from ``rng``."""
    try:
        factory = MODELS[params.model]
    except KeyError:
        known = sorted(MODELS)
        raise ValueError(f"unknown vehicle model {params.model!r}; known: {known}") from None
    return factory(params, n, rng)


def _base_state(positions_m: FloatArray, velocities_m_s: FloatArray | None) -> VehicleState:
    p = np.array(positions_m, dtype=np.float64).reshape(-1, 2)
    v = np.zeros_like(p) if velocities_m_s is None else np.array(velocities_m_s, dtype=np.float64)
    n = len(p)
    return VehicleState(
        pos_m=p,
        vel_m_s=v,
        fifo=np.zeros((0, n, 2)),
        t_turn_s=np.full(n, np.inf),
        dpsi_rad=np.zeros(n),
        heading_rad=np.where(np.any(v != 0, axis=1), heading_rad(v), 0.0),
    )


class _NoDelay:
    """Models without an input delay: the state is just positions and velocities."""

    def init_state(
        self, positions_m: FloatArray, dt_s: float, velocities_m_s: FloatArray | None = None
    ) -> VehicleState:
        """Initial state at positions (N, 2) m, velocities (N, 2) m/s (default 0)."""
        return _base_state(positions_m, velocities_m_s)


@dataclass(frozen=True)
class PointMass(_NoDelay):
    """PM: dv/dt = (V_cmd − v)/τ_pm (spec §7.3, design choice); input V_cmd (N, 2) m/s."""

    tau_s: float
    name: str = "PM"
    needs_pid: bool = False
    nominal_gain_m_s: FloatArray = field(default_factory=lambda: np.ones(2))
    alpha_max_rad: float = math.radians(25.0)

    def step(
        self, state: VehicleState, cmd: FloatArray, dt_s: float, new_leg: BoolArray | None = None
    ) -> VehicleState:
        """One exact ZOH tick with velocity command ``cmd`` (N, 2) m/s."""
        pos, vel = first_order_zoh(state.pos_m, state.vel_m_s, cmd, self.tau_s, dt_s)
        return replace(state, pos_m=pos, vel_m_s=vel)


@dataclass(frozen=True)
class GenericA(_NoDelay):
    """Model A (excerpt §12.2.1, Eqs. 12.13-12.15): velocity along the commanded heading.

    Speed = |V_cmd|·model_a_factor(t − t_d, Δψ): with |V_cmd| = V_n this is Eq. 12.15; the
    scaling by |V_cmd| (collision force, cap 1.5 V_n) is a design choice. ``new_leg`` registers a
    heading change: Δψ = wrap(ψ_cmd − ψ), t_d = the start of this tick.
    """

    t_v_s: float
    name: str = "A"
    needs_pid: bool = False
    nominal_gain_m_s: FloatArray = field(default_factory=lambda: np.ones(2))
    alpha_max_rad: float = math.radians(25.0)

    def step(
        self, state: VehicleState, cmd: FloatArray, dt_s: float, new_leg: BoolArray | None = None
    ) -> VehicleState:
        """One exact tick with velocity command ``cmd`` (N, 2) m/s; ``new_leg`` (N,) bool."""
        cmd = np.asarray(cmd, dtype=np.float64)
        speed = np.linalg.norm(cmd, axis=1)
        moving = speed > 0
        psi_cmd = np.where(moving, heading_rad(cmd), state.heading_rad)
        t_turn, dpsi = state.t_turn_s, state.dpsi_rad
        if new_leg is not None:
            turn = np.asarray(new_leg, dtype=bool) & moving
            dpsi = np.where(turn, wrap_angle(psi_cmd - state.heading_rad), dpsi)
            t_turn = np.where(turn, 0.0, t_turn)
        unit = np.stack([np.sin(psi_cmd), np.cos(psi_cmd)], axis=1)
        dist = speed * model_a_integral(t_turn, dt_s, dpsi, self.t_v_s)
        t_new = t_turn + dt_s
        vel = (speed * model_a_factor(t_new, dpsi, self.t_v_s))[:, None] * unit
        return replace(
            state,
            pos_m=state.pos_m + dist[:, None] * unit,
            vel_m_s=vel,
            t_turn_s=t_new,
            dpsi_rad=dpsi,
            heading_rad=psi_cmd,
        )


@dataclass(frozen=True)
class FirstOrderDelay:
    """Models B, Bn, C (excerpt §12.2.2-12.2.4): T_p·dv/dt = k_p·u(t − T_d) − v per axis.

    u = tan(α_max·cmd) (Eq. 12.21 with signs normalised: a positive command accelerates along
    the positive axis, spec §7.3). ``gain_m_s`` and ``tp_s`` (N, 2) are this run's (drawn)
    parameters; ``nominal_gain_m_s`` (2,) the nominal ones the controller's feed-forward uses.
    """

    name: str
    gain_m_s: FloatArray
    tp_s: FloatArray
    delay_s: float
    alpha_max_rad: float
    nominal_gain_m_s: FloatArray
    needs_pid: bool = True

    def init_state(
        self, positions_m: FloatArray, dt_s: float, velocities_m_s: FloatArray | None = None
    ) -> VehicleState:
        """Initial state; the FIFO holds the command that keeps the initial velocity steady."""
        s = _base_state(positions_m, velocities_m_s)
        hold_cmd = np.arctan(s.vel_m_s / self.gain_m_s) / self.alpha_max_rad
        d = delay_ticks(self.delay_s, dt_s)
        return replace(s, fifo=np.repeat(hold_cmd[None], d, axis=0))

    def step(
        self, state: VehicleState, cmd: FloatArray, dt_s: float, new_leg: BoolArray | None = None
    ) -> VehicleState:
        """One exact ZOH tick with attitude commands ``cmd`` (N, 2) in [-1, 1] (clipped)."""
        cmd = np.clip(np.asarray(cmd, dtype=np.float64), -1.0, 1.0)
        if len(state.fifo):
            applied = state.fifo[0]
            fifo = np.concatenate([state.fifo[1:], cmd[None]], axis=0)
        else:
            applied, fifo = cmd, state.fifo
        target = self.gain_m_s * np.tan(self.alpha_max_rad * applied)
        pos, vel = first_order_zoh(state.pos_m, state.vel_m_s, target, self.tp_s, dt_s)
        return replace(state, pos_m=pos, vel_m_s=vel, fifo=fifo)


def hold(state: VehicleState, mask: BoolArray) -> VehicleState:
    """State with velocity and pending inputs of drones in ``mask`` (N,) set to 0 (landed)."""
    m = np.asarray(mask, dtype=bool)
    vel = np.where(m[:, None], 0.0, state.vel_m_s)
    fifo = np.where(m[None, :, None], 0.0, state.fifo) if len(state.fifo) else state.fifo
    return replace(state, vel_m_s=vel, fifo=fifo)


def _draw_shape(params: VehicleParams, n: int) -> tuple[int, int]:
    return (n, 2) if params.per_drone_draws else (1, 2)


@register_model("PM")
def _make_pm(params: VehicleParams, n: int, rng: np.random.Generator) -> VehicleModel:
    return PointMass(tau_s=params.tau_pm_s, alpha_max_rad=math.radians(params.alpha_max_deg))


@register_model("A")
def _make_a(params: VehicleParams, n: int, rng: np.random.Generator) -> VehicleModel:
    return GenericA(t_v_s=params.t_v_s, alpha_max_rad=math.radians(params.alpha_max_deg))


def _b_nominal() -> tuple[FloatArray, FloatArray]:
    return np.array(TABLE_12_2["k_m_s"]), np.array(TABLE_12_2["tp_s"])


@register_model("B")
def _make_b(params: VehicleParams, n: int, rng: np.random.Generator) -> VehicleModel:
    k, tp = _b_nominal()
    return FirstOrderDelay(
        name="B",
        gain_m_s=np.broadcast_to(k, (n, 2)).copy(),
        tp_s=np.broadcast_to(tp, (n, 2)).copy(),
        delay_s=float(TABLE_12_2["td_s"]),
        alpha_max_rad=math.radians(params.alpha_max_deg),
        nominal_gain_m_s=k,
    )


@register_model("Bn")
def _make_bn(params: VehicleParams, n: int, rng: np.random.Generator) -> VehicleModel:
    """B with k and T_p scaled by U(1 − noise, 1 + noise), T_d kept (excerpt §12.2.3)."""
    k, tp = _b_nominal()
    shape = _draw_shape(params, n)
    sk = rng.uniform(1 - params.noise, 1 + params.noise, shape)
    st = rng.uniform(1 - params.noise, 1 + params.noise, shape)
    return FirstOrderDelay(
        name="Bn",
        gain_m_s=np.broadcast_to(k * sk, (n, 2)).copy(),
        tp_s=np.broadcast_to(tp * st, (n, 2)).copy(),
        delay_s=float(TABLE_12_2["td_s"]),
        alpha_max_rad=math.radians(params.alpha_max_deg),
        nominal_gain_m_s=k,
    )


@register_model("C")
def _make_c(params: VehicleParams, n: int, rng: np.random.Generator) -> VehicleModel:
    """Bebop 2: b, c ~ N(mean, (half-width/1.96)²), k_p = b/c, T_p = 1/c (excerpt §12.2.4)."""
    b_tab = np.array(TABLE_12_4["b_m_s2"])  # (2 axes, [mean, hw])
    c_tab = np.array(TABLE_12_4["c_1_s"])
    shape = _draw_shape(params, n)
    b = b_tab[:, 0] + b_tab[:, 1] / 1.96 * rng.standard_normal(shape)
    c = c_tab[:, 0] + c_tab[:, 1] / 1.96 * rng.standard_normal(shape)
    return FirstOrderDelay(
        name="C",
        gain_m_s=np.broadcast_to(b / c, (n, 2)).copy(),
        tp_s=np.broadcast_to(1.0 / c, (n, 2)).copy(),
        delay_s=float(TABLE_12_4["td_s"]),
        alpha_max_rad=math.radians(params.alpha_max_deg),
        nominal_gain_m_s=b_tab[:, 0] / c_tab[:, 0],
    )
