"""The Swarm orchestrator: drones as one set of arrays (spec algorithm.md §3, §5.3, §6, §7, §10).

Per epoch ``epoch(t_k, detections)``: position errors, compose (quantised) messages with accepted
detection sources, deliver (faults), update neighbour tables, update maps (§5.3), goal-cell
exchange (§8.3: capture, coincident goals), strategy epoch hook.

Per control tick ``step()`` (spec §10), vectorised over the drone arrays:
decisions due (§3.1) -> reference velocity: carrot chasing towards c(g) in SURVEY, towards the
base in RETURN, go-to-point to the ring slot / pad in QUEUED (control.py, §7.1, §9) -> forecast +
virtual force F_A added, |V_cmd| capped (avoidance.py, §8.1-§8.2) -> PID (models B, Bn, C) and
the vehicle model over dt_c (control.drive, models.py, §7.2-§7.3) -> energy, return trigger, base
choice, queue, 60 s exchange, take-off, depletion (battery.battery_step, §9).

Events (``drain_events()``), plain dicts with "t_s", "type", "agent" and:
- "decision": "task", "prev", "goal", "candidates", "chosen", "tie", ["scores", "weights",
  "values"], "reason" ("goal" | "redecide").
- "mode_change": "from", "to" (Mode names), "base" (target base or -1).
- "battery_exchange": "base" (at the end of the exchange, charge back to 1).
- "lost": "reason" ("depleted" | "failure", spec §6.4 agent failure at t_fail).
- "avoidance": onset of a conflict: "partners" (ids), "force_m_s" [fx, fy].
- "goal_exchange": "kind" ("capture" | "take" | "redecide"), "partner" (id or -1), "old_goal",
  "goal" ([I, J]).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarmcity import ticks as _ticks
from swarmcity.ages import a_min_s
from swarmcity.ages import initial_ages as _initial_ages
from swarmcity.avoidance import (
    ExchangeState,
    clear_lists,
    exchange_init,
    horizon_s,
    resolution_radius_m,
)
from swarmcity.battery import (
    BatteryState,
    battery_step,
    initial_battery,
    initial_positions,
    queue_targets,
)
from swarmcity.behaviours import DecisionContext, far_field_offsets
from swarmcity.control import (
    PidState,
    approach_velocity,
    cap_speed,
    carrot_velocity,
    drive,
    pid_init,
    pid_reset,
)
from swarmcity.grid import MOORE, SearchGrid
from swarmcity.knowledge import Knowledge, suppress_recent_nb
from swarmcity.layers import TASKS, build_layers, epoch_update
from swarmcity.models import PointMass, VehicleModel, VehicleState, hold, make_vehicle
from swarmcity.modes import LANDED as _LANDED
from swarmcity.modes import LOST as _LOST
from swarmcity.modes import QUEUED as _QUEUED
from swarmcity.modes import RETURN as _RETURN
from swarmcity.modes import SURVEY as _SURVEY
from swarmcity.modes import Mode, is_sensing
from swarmcity.params import SwarmParams
from swarmcity.radio import (
    MAX_NIBBLE,
    MAX_SOURCES,
    delivery_mask,
    failure_times,
    position_error_init,
    position_error_step,
    quantise_position,
    quantise_velocity,
)
from swarmcity.strategies import make_strategy

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = ["Detections", "Mode", "Swarm", "World"]


@dataclass(frozen=True, eq=False)
class World:
    """Static world of a run: grid, task masks (nx, ny) bool, bases (B, 2) metres."""

    grid: SearchGrid
    road: BoolArray
    ped: BoolArray
    bases_xy_m: FloatArray

    @classmethod
    def plain(cls, grid: SearchGrid, bases_xy_m: FloatArray) -> World:
        """A world without roads or pedestrian areas."""
        z = np.zeros(grid.fine.shape, dtype=bool)
        return cls(grid, z, z.copy(), np.asarray(bases_xy_m, dtype=np.float64).reshape(-1, 2))


@dataclass(frozen=True)
class Detections:
    """Detections of one sensing instant: drone (K,) int64, kind (K,) int8 (0 car, 1 pedestrian),
    rel_xy_m (K, 2) offset of the object from the drone's TRUE ground point, m."""

    drone: IntArray
    kind: NDArray[np.int8]
    rel_xy_m: FloatArray

    @classmethod
    def empty(cls) -> Detections:
        """No detections."""
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int8), np.zeros((0, 2)))


#: Read by swarmcity.strategies only (to be removed with that reader); nothing here reads it.
FAST_PATHS = True

_MODE_NAMES = {int(m): m.name for m in Mode}
_MOORE_C = np.ascontiguousarray(MOORE, dtype=np.int64)  # (8, 2) for the fused kernels
_AIR_ACTIVE = (Mode.SURVEY, Mode.RETURN, Mode.QUEUED)  # modes that fly, avoid and sense


class Swarm:
    """N drones flying strategy ``strategy`` over ``world`` (see module docstring).

    Args:
        world: grid, masks, bases.
        params: the swarm parameter tree.
        n_drones: N.
        strategy: a registered strategy name ("bbsva", "random", "greedy", "evap", "kn-repel",
            "sweep").
        seed: SeedSequence or int; spawns streams (ages, positions, faults-loss, faults-position,
            detections, vehicle-model draws, one decision stream per drone; spec §10).
        tasks: one task for all, or one per drone ("environment", "traffic", "pedestrians").
        initial_age_s: (nx, ny) initial ages a(0), s; None = metrics.md §1 draw from the seed.
    """

    def __init__(
        self,
        world: World,
        params: SwarmParams,
        n_drones: int,
        strategy: str,
        seed: np.random.SeedSequence | int,
        tasks: str | Sequence[str] = "environment",
        initial_age_s: FloatArray | None = None,
    ) -> None:
        self._strategy = make_strategy(strategy)
        params = self._strategy.adjust_params(params)
        self.params = params
        self.world = world
        self.n_drones = n = int(n_drones)
        grid = world.grid
        self.epoch_s = params.epoch_s
        self.control_dt_s = params.motion.control_dt_s
        ratio = self.epoch_s / self.control_dt_s
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError("epoch_s must be a whole multiple of control_dt_s")
        self._ticks_per_epoch = round(ratio)
        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        kids = ss.spawn(6 + n)
        self._rng_ages, self._rng_pos, self._rng_loss, self._rng_err, self._rng_det = (
            np.random.default_rng(k) for k in kids[:5]
        )
        self._rng_model = np.random.default_rng(kids[5])
        self._rng_dec = [np.random.default_rng(k) for k in kids[6:]]
        names = [tasks] * n if isinstance(tasks, str) else list(tasks)
        if len(names) != n or any(t not in TASKS for t in names):
            raise ValueError(f"tasks must be one of {TASKS}, one per drone")
        self.task = np.array([TASKS.index(t) for t in names], dtype=np.int64)
        r_f = params.sensing.footprint_radius_m
        v_n = params.motion.speed_m_s
        area_m2 = float(grid.flyable.sum()) * grid.dl_m**2
        self.a_min_s = a_min_s(area_m2, r_f, v_n, n)
        if initial_age_s is None:
            initial_age_s = _initial_ages(grid, self.a_min_s, params.sensing.e0, self._rng_ages)
        self.initial_age_s = np.asarray(initial_age_s, dtype=np.float64)
        ext = grid.fine.extent_m
        diag = float(np.hypot(ext[1] - ext[0], ext[3] - ext[2]))
        mode = params.knowledge.map_mode
        lossy = params.can_lose_messages(diag)
        if mode == "shared" and lossy:
            raise ValueError("a shared map needs lossless delivery (spec §6.5)")
        shared = mode == "shared" or (mode == "auto" and not lossy)
        layers = build_layers(
            grid,
            world.road,
            world.ped,
            sorted(set(names)),
            params.layers,
            self.epoch_s,
            1 if shared else n,
            self.initial_age_s,
        )
        self.knowledge = Knowledge(n, shared, layers, grid)
        self.n_owners = self.knowledge.n_owners
        # --- drone state arrays (N, ...) ---
        bases = world.bases_xy_m
        # start airborne on the queue ring of base i mod B, slot i div B (spec §9 "start")
        start = initial_positions(n, bases, params.battery)
        self._model: VehicleModel = make_vehicle(params.vehicle, n, self._rng_model)
        self._vs: VehicleState = self._model.init_state(start, self.control_dt_s)
        self._pid: PidState = pid_init(n)
        # staggered initial charge e_i(0) = 1 - 0.5 i/N (spec §9 "start")
        self._bat: BatteryState = initial_battery(n, params.battery)
        self._err_m = position_error_init(n, params.faults, self._rng_err)
        # agent failures (spec §6.4): one more child of the seed, so the other streams keep
        # their values whatever the fault settings
        self.t_fail_s = failure_times(n, params.faults, np.random.default_rng(ss.spawn(1)[0]))
        self.mode = np.full(n, int(Mode.SURVEY), dtype=np.int8)
        self.goal_cell = grid.cell_of(self.est_xy_m).astype(np.int64)
        self.prev_cell = self.goal_cell.copy()
        self.has_prev = np.zeros(n, dtype=bool)
        self.leg_start_m = self.est_xy_m.copy()
        self._new_leg = np.ones(n, dtype=bool)
        self._exch: ExchangeState = exchange_init(n)
        self._in_conflict = np.zeros(n, dtype=bool)
        self._avoid_rows = np.arange(n)  # agents the tick's avoidance runs on (see _avoid_gate)
        self._dpsi = np.zeros(n)  # heading change of this tick's new legs, rad (model_a energy)
        self._no_speed = np.zeros(n)  # read-only |v| for the time model's drain (unused there)
        self.t_s = 0.0
        self._tick = 0
        self._events: list[dict[str, Any]] = []
        self.broadcast_xy_m = quantise_position(self.est_xy_m)
        self.broadcast_sensing = self.sensing.copy()
        self._pending: list[list[list[tuple[float, float]]]] = [[[], []] for _ in range(n)]
        cs = grid.coarse
        centres = cs.centre_of(
            np.stack(np.meshgrid(*map(np.arange, grid.shape), indexing="ij"), -1)
        )
        fi = np.clip(grid.fine.index_of(centres), 0, np.asarray(grid.fine.shape) - 1)
        self._d_inv_cell = grid.d_inv_m[fi[..., 0], fi[..., 1]]
        self._ff = far_field_offsets(params.behaviours.r_ff_m, grid.cell_m)
        # waypoint goals in metres (strategies with uses_waypoints, e.g. the sweep); NaN = the
        # centre of goal_cell
        self.goal_m = np.full((n, 2), np.nan)
        self._waypoints = bool(getattr(self._strategy, "uses_waypoints", False))
        self._init_fast_tick()
        self._strategy.setup(self)
        if self._waypoints:  # first decision at the first tick (the goal is where it stands)
            self.goal_m = self.est_xy_m.copy()

    def _init_fast_tick(self) -> None:
        """Constants and buffers of the fused tick (swarmcity.ticks; see _step_fast)."""
        p = self.params
        n = self.n_drones
        grid = self.world.grid
        self._t_fail_min = float(np.min(self.t_fail_s)) if n else np.inf
        # every PID row holds the reset value (0.0, not -0.0; has_prev False), so that the
        # resets of held agents in _step_fast change nothing and are skipped (PM has no PID;
        # only the full path's drive updates the state)
        pid = self._pid
        self._pid_clear = not (
            pid.has_prev.any()
            or pid.integral.any()
            or pid.v_prev_m_s.any()
            or np.signbit(pid.integral).any()
            or np.signbit(pid.v_prev_m_s).any()
        )
        self._due_buf = np.zeros(n, dtype=bool)
        # is_sensing(mode) of the tick, written by ticks.due_decisions (read within the tick
        # only: _avoid and the held agents; nobody keeps it)
        self._active_buf = np.zeros(n, dtype=bool)
        self._no_rows = np.zeros(0, dtype=np.int64)  # no collision forces (ticks.motion_pm)
        self._zero_force = np.zeros((n, 2))
        ox, oy = (float(v) for v in grid.coarse.origin_m)
        self._tick_consts = (ox, oy, float(grid.cell_m), float(p.behaviours.r_dec_m))
        cx, cy = (float(v) for v in grid.coarse.origin_m)
        self._coarse_consts = (cx, cy, float(grid.coarse.cell_m))  # GridGeometry.centre_of
        self._valid_cells = np.ascontiguousarray(grid.valid, dtype=bool)
        ap = p.avoidance
        kp = p.knowledge
        v_nom = p.motion.speed_m_s
        # the scalar arguments of ticks.rows_forces after t_s (see _pair_forces), per run
        self._pair_consts = (
            float(kp.t_stale_s),
            float(kp.extrapolate_max_s),
            bool(ap.enabled),
            float(resolution_radius_m(ap, v_nom, self.epoch_s)),
            float(ap.r_s_m),
            float(ap.r_s_m**2),
            float(horizon_s(ap, v_nom, grid.cell_m)),
            float(v_nom * ap.alpha_c),
            float(ap.rho0_factor * ap.r_s_m),
            float(ap.mu_c),
        )
        self._fast_tick_ok = (
            not self._waypoints
            and isinstance(self._model, PointMass)
            and p.battery.model == "time"
            and self.world.bases_xy_m.shape[0] > 0
        )
        if not self._fast_tick_ok:
            return
        # ZOH constants computed exactly as models.first_order_zoh does (0-d numpy arrays)
        dt = self.control_dt_s
        tau = np.asarray(self._model.tau_s, dtype=np.float64)
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            a = np.where(tau > 0, np.exp(-dt / np.where(tau > 0, tau, 1.0)), 0.0)
        gain = np.where(tau > 0, tau * (1.0 - a), 0.0)
        v_n = p.motion.speed_m_s
        bp = p.battery
        cp = p.control
        self._zoh_consts = (
            float(v_n),
            float(cp.alpha_t_per_m),
            float(cp.speed_cap * v_n),
            float(dt),
            float(a),
            float(gain),
            float(dt / bp.endurance_s),
            float(bp.reserve_s),
            float(bp.margin),
            float(bp.endurance_s),
        )

    # --- views ---
    @property
    def true_xy_m(self) -> FloatArray:
        """(N, 2) true positions p, m (the vehicle state's array; metrics use it)."""
        return self._vs.pos_m

    @property
    def vel_m_s(self) -> FloatArray:
        """(N, 2) true velocities, m/s (measured without error, spec §6.4)."""
        return self._vs.vel_m_s

    @property
    def charge(self) -> FloatArray:
        """(N,) state of charge e in [0, 1] (spec §9)."""
        return self._bat.charge

    @property
    def target_base(self) -> IntArray:
        """(N,) base each drone is returning to / queued at / landed on, -1 none."""
        return self._bat.target_base

    @property
    def exchanged_next_cell(self) -> IntArray:
        """(N, 2) exchanged_next_cell of the goal exchange (spec §8.3), -1 invalid."""
        return self._exch.exchanged_next_cell

    @property
    def vehicle(self) -> VehicleModel:
        """The vehicle model of the run (spec §7.3)."""
        return self._model

    @property
    def est_xy_m(self) -> FloatArray:
        """(N, 2) position estimates p̂ = p + e, m."""
        return self._vs.pos_m + self._err_m

    @property
    def sensing(self) -> BoolArray:
        """(N,) airborne with sensing on."""
        return is_sensing(self.mode)

    @property
    def strategy_name(self) -> str:
        """Name of the goal selector."""
        return self._strategy.name

    def owner_receiver(self, owner: int) -> int:
        """Agent whose deliveries define map ``owner``."""
        return self.knowledge.receiver_of(owner)

    def maps(self) -> dict[str, FloatArray]:
        """Layer name -> (nx, ny) map (the shared map, or agent 0's)."""
        lay = self.knowledge.layers
        out = {k: v[0] for k, v in lay.phi.items()}
        out.update({k: v[0] for k, v in lay.s2.items()})
        return out

    def drain_events(self) -> list[dict[str, Any]]:
        """Plain event records since the last call (formats: module docstring)."""
        ev, self._events = self._events, []
        return ev

    # --- epoch (spec §10) ---
    def epoch(self, t_s: float, detections: Detections) -> None:
        """Sense, compose, deliver and process the epoch-k messages; update maps (§5.3);
        goal-cell exchange (§8.3)."""
        p = self.params
        self.t_s = float(t_s)
        self._apply_failures()
        self._err_m = position_error_step(self._err_m, p.faults, self.epoch_s, self._rng_err)
        est = self.est_xy_m
        xy_q = quantise_position(est)
        v_q = quantise_velocity(self.vel_m_s)
        sensing = self.sensing
        alive = self.mode != _LOST
        self.broadcast_xy_m, self.broadcast_sensing = xy_q, sensing & alive
        srcs = self._accept_sources(detections, est)
        delivered = delivery_mask(self.true_xy_m, alive, p.faults, self._rng_loss)
        surv = self.mode == _SURVEY
        # next_cell / exchanged_next_cell are invalid outside SURVEY (spec §9 "returning")
        nxt = np.where(surv[:, None], self.goal_cell, -1)
        exch = np.where(surv[:, None], self._exch.exchanged_next_cell, -1)
        kn = self.knowledge
        kn.receive(self.t_s, delivered, xy_q, v_q, nxt, exch, self.mode, self._bat.target_base)
        grid = self.world.grid
        r_f = p.sensing.footprint_radius_m
        f_k: list[IntArray] = []  # per owner: sorted unique flat fine cells of F_k (sparse)
        lay = kn.layers
        sources: dict[str, list[IntArray]] = {name: [] for name in lay.s2}
        for m in range(kn.n_owners):
            rcv = kn.receiver_of(m)
            who = delivered[:, rcv] & self.broadcast_sensing
            f_k.append(footprint_union(grid.fine, xy_q, r_f, who))
            for kind, task in ((0, "traffic"), (1, "pedestrians")):
                name = f"{task}/S2"
                if name in sources:
                    ws = np.flatnonzero(delivered[:, rcv])
                    cells = [srcs[kind][s] for s in ws if len(srcs[kind][s])]
                    sources[name].append(
                        np.concatenate(cells) if cells else np.zeros((0, 2), np.int64)
                    )
        epoch_update(lay, f_k, sources, self.epoch_s)  # also keeps kn.coarse (search-cell means)
        self._avoid_gate(est)
        self._goal_exchange(delivered)
        self._strategy.on_epoch(self, delivered)

    def _avoid_gate(self, est: FloatArray) -> None:
        """Agents that can be in range R_r of a usable neighbour before the next epoch.

        Conservative (exactness): q_b moves at most 2 s·|v_b| from the table position x_b
        (extrapolation cap), p̂_a at most 2·1.5 V_n·T_b within the epoch (the error is held),
        and entries only go stale between epochs. Pairs outside this bound are out of range,
        so they contribute nothing to the forecast or the force (spec §8.1-§8.2); the tick
        then runs the avoidance on this closed subset only (or skips it).
        """
        p = self.params
        kn = self.knowledge
        n = self.n_drones
        if not p.avoidance.enabled or n < 2:
            self._avoid_rows = np.zeros(0, dtype=np.int64)
            return
        v_n = p.motion.speed_m_s
        r_r = resolution_radius_m(p.avoidance, v_n, self.epoch_s)
        ext = p.knowledge.extrapolate_max_s
        rows_mask = np.empty(n, dtype=bool)
        _ticks.avoid_gate(
            kn.nb_xy,
            kn.nb_v,
            kn.nb_t,
            kn.nb_mode,
            np.ascontiguousarray(est, dtype=np.float64),
            float(self.t_s),
            float(p.knowledge.t_stale_s),
            float(r_r),
            float(ext),
            float(2.0 * p.control.speed_cap * v_n * self.epoch_s),
            rows_mask,
        )
        self._avoid_rows = np.flatnonzero(rows_mask)

    def _goal_exchange(self, delivered: BoolArray) -> None:
        """Goal-cell exchange after message processing, SURVEY agents only (spec §8.3)."""
        ap = self.params.avoidance
        if not (ap.enabled and ap.exchange) or self.n_drones < 2:
            return
        if self._waypoints:  # lanes are disjoint strips; swapping cells has no meaning there
            return
        p = self.params
        kn = self.knowledge
        surv = self.mode == _SURVEY
        if not surv.any():  # (no SURVEY agent: surv.sum() < 1)
            return
        est = self.est_xy_m
        r_r = resolution_radius_m(ap, p.motion.speed_m_s, self.epoch_s)
        if _ticks.exchange_idle(
            np.ascontiguousarray(delivered, dtype=bool),
            np.ascontiguousarray(surv),
            np.ascontiguousarray(self.goal_cell, dtype=np.int64),
            np.ascontiguousarray(self._exch.coincide_since_s, dtype=np.float64),
            kn.nb_next,
            kn.nb_xy,
            kn.nb_v,
            kn.nb_t,
            kn.nb_mode,
            np.ascontiguousarray(est, dtype=np.float64),
            float(self.t_s),
            float(p.knowledge.t_stale_s),
            float(p.knowledge.extrapolate_max_s),
            float(r_r),
        ):
            # with no delivered coincident goal and no running T_c timer the coincident-goal
            # rules change nothing; with no SURVEY agent having a usable neighbour within R_r
            # there is no conflict, hence no capture (spec §8.3)
            return
        self._exchange_rules(delivered, surv, est, r_r)

    def _exchange_rules(
        self, delivered: BoolArray, surv: BoolArray, est: FloatArray, r_r: float
    ) -> None:
        """The goal exchange rules (spec §8.3) in the fused kernels (swarmcity.ticks
        ``coincident_rules``, then ``capture_rules`` with this epoch's forecast): goals, lists,
        timers, redecisions and events. delivered (N, N) ``[sender, receiver]``, surv (N,),
        est (N, 2) m, r_r = R_r, m."""
        p = self.params
        ap = p.avoidance
        kp = p.knowledge
        kn = self.knowledge
        grid = self.world.grid
        n = self.n_drones
        q, ok, nxt = kn.neighbours(self.t_s, np.arange(n), kp.t_stale_s, kp.extrapolate_max_s)
        ex = self._exch
        old = self.goal_cell.copy()
        co_goal = np.empty((n, 2), dtype=np.int64)
        took = np.empty(n, dtype=bool)
        first = np.empty(n, dtype=np.int64)
        redecide = np.empty(n, dtype=bool)
        listed = np.empty((n, n), dtype=bool)
        since = np.empty((n, n))
        _ticks.coincident_rules(
            old, nxt, kn.nb_exch, np.ascontiguousarray(delivered, dtype=bool),
            np.ascontiguousarray(ex.exchanged, dtype=bool),
            np.ascontiguousarray(ex.coincide_since_s, dtype=np.float64), surv, float(self.t_s),
            float(ap.t_c_s - 1e-9), co_goal, took, first, redecide, listed, since,
        )  # fmt: skip
        self._exch = ExchangeState(listed, since, ex.exchanged_next_cell)
        for a in np.flatnonzero(took).tolist():
            self._set_goal_from_p(a, co_goal[a], est[a])
            self._emit_exchange(a, "take", int(first[a]), old[a], co_goal[a])
        red = np.flatnonzero(redecide & surv)
        if red.size:
            self._decide(red, centre=grid.cell_of(est[red]), exclude=self.goal_cell[red].copy())
            for a in red:
                self._emit_exchange(int(a), "redecide", -1, old[a], self.goal_cell[a])
        # capture (rules 1-4), with this epoch's forecast
        goal = np.ascontiguousarray(self.goal_cell, dtype=np.int64)
        captured = np.empty(n, dtype=bool)
        partner = np.empty(n, dtype=np.int64)
        cap_goal = np.empty((n, 2), dtype=np.int64)
        listed2 = listed.copy()
        exch_cell = np.array(ex.exchanged_next_cell, dtype=np.int64, order="C")
        ox, oy, cell = self._coarse_consts
        v_n = p.motion.speed_m_s
        n_cap = _ticks.capture_rules(
            np.ascontiguousarray(est, dtype=np.float64),
            np.ascontiguousarray(self.vel_m_s, dtype=np.float64), q, kn.nb_v, ok, goal,
            nxt, surv & ~took & ~redecide, ox, oy, cell,
            float(ap.capture_factor * p.sensing.footprint_radius_m), float(v_n), float(r_r),
            float(ap.r_s_m), float(ap.r_s_m**2), float(horizon_s(ap, v_n, grid.cell_m)),
            captured, partner, cap_goal, listed2, exch_cell,
        )  # fmt: skip
        self._exch = ExchangeState(listed2, since, exch_cell)
        if not n_cap:
            return
        for a in np.flatnonzero(captured).tolist():
            prev_goal = self.goal_cell[a].copy()
            self._set_goal_from_p(a, cap_goal[a], est[a])
            self._emit_exchange(a, "capture", int(partner[a]), prev_goal, cap_goal[a])

    def _set_goal_from_p(self, a: int, goal: IntArray, p_hat: FloatArray) -> None:
        """New goal for agent a with the new leg starting at p̂ (spec §8.3).

        g⁻ ← the old goal (design choice): B3's heading u = c(g) − c(g⁻) then follows the
        partner's former direction, so the two agents swap roles instead of crossing again.
        """
        if np.any(self.goal_cell[a] != goal):
            self.prev_cell[a] = self.goal_cell[a]
            self.has_prev[a] = True
        self.goal_cell[a] = goal
        self.leg_start_m[a] = p_hat
        self._new_leg[a] = True

    def _emit_exchange(self, a: int, kind: str, partner: int, old: IntArray, new: IntArray) -> None:
        self._events.append(
            {
                "t_s": self.t_s,
                "type": "goal_exchange",
                "agent": a,
                "kind": kind,
                "partner": partner,
                "old_goal": [int(x) for x in old],
                "goal": [int(x) for x in new],
            }
        )

    def _accept_sources(self, det: Detections, est: FloatArray) -> list[list[IntArray]]:
        """Per kind, per sender: source fine cells (K, 2) leaving in this epoch's message.

        Spec §4.2, §6.2-§6.3: the sender tests each detection against its suppression list
        (which holds its pending sources too); accepted sources enter the sender's FIFO
        (``_pending[s][kind]``, world positions p̂ + offset, m) and leave in the next
        message(s): at most 15 per kind (4-bit counts) and 29 in all, cars first.
        """
        n = self.n_drones
        out: list[list[IntArray]] = [[np.zeros((0, 2), np.int64)] * n for _ in range(2)]
        grid = self.world.grid
        if len(det.drone):
            self._suppress(det, est)
        for s in range(n):
            car, ped = self._pending[s]
            if not (car or ped) or self.mode[s] == _LOST:
                continue
            n_car = min(MAX_NIBBLE, len(car))
            n_ped = min(MAX_NIBBLE, len(ped), MAX_SOURCES - n_car)
            for kind, fifo, k in ((0, car, n_car), (1, ped, n_ped)):
                if k == 0:
                    continue
                xy = np.array(fifo[:k], dtype=np.float64).reshape(-1, 2)
                del fifo[:k]
                cells = grid.fine.index_of(xy)
                out[kind][s] = cells[grid.fine.contains_index(cells)]
        return out

    def _suppress(self, det: Detections, est: FloatArray) -> None:
        """The suppression part of ``_accept_sources`` (spec §4.2, §6.2): each kind's
        detections grouped by sender with one stable sort (the rows of each sender in their
        order); entries that left the window dropped; a detection is accepted unless a source
        lies within R_cars in the last Δt_cars (``knowledge.suppress_recent_nb``)."""
        kn = self.knowledge
        t_s = self.t_s
        sensing = self.sensing.tolist()  # the modes do not change in this loop
        kinds = det.kind
        drone = det.drone
        rel = det.rel_xy_m
        for kind, task in ((0, self.params.layers.traffic), (1, self.params.layers.pedestrians)):
            idx = np.flatnonzero(kinds == kind)
            if not idx.size:
                continue
            d_k = drone[idx]
            order = np.argsort(d_k, kind="stable")
            idx = idx[order]
            d_sorted = d_k[order].tolist()
            cuts = [0, *(np.flatnonzero(np.diff(d_k[order])) + 1).tolist(), len(d_sorted)]
            window = task.dt_cars_s
            t_min = t_s - window
            r2 = task.r_cars_m * task.r_cars_m
            for g in range(len(cuts) - 1):
                lo, hi = cuts[g], cuts[g + 1]
                s = d_sorted[lo]
                if not sensing[s]:
                    continue
                xy = est[s] + rel[idx[lo:hi]]
                h_t, h_xy = kn.sup_t[s][kind], kn.sup_xy[s][kind]
                if len(h_t) and not h_t[0] > t_min:
                    # drop the entries that have left the window (times only grow, so
                    # suppress would never look at them again)
                    live = h_t > t_min
                    h_t, h_xy = h_t[live], h_xy[live]
                    kn.sup_t[s][kind], kn.sup_xy[s][kind] = h_t, h_xy
                acc = np.zeros(hi - lo, dtype=bool)
                suppress_recent_nb(
                    np.ascontiguousarray(xy, dtype=np.float64),
                    np.ascontiguousarray(h_t, dtype=np.float64),
                    np.ascontiguousarray(h_xy, dtype=np.float64).reshape(-1, 2),
                    t_min,
                    r2,
                    acc,
                )
                if not acc.any():
                    continue
                xy = xy[acc]
                kn.sup_t[s][kind] = np.concatenate([h_t, np.full(len(xy), t_s)])
                kn.sup_xy[s][kind] = np.concatenate([h_xy, xy])
                self._pending[s][kind].extend(map(tuple, xy.tolist()))

    # --- control tick (spec §10) ---
    def step(self) -> None:
        """Advance all drones one control tick: decisions, tracking, avoidance, vehicle, battery."""
        if self._fast_tick_ok:
            self._step_fast()
        else:
            self._step_full()

    def _step_fast(self) -> bool:
        """The tick in fused kernels (swarmcity.ticks), bit-identical to _step_full.

        Applies when the model is PM and the battery model ``time`` (checked by the caller:
        ``_fast_tick_ok``). The reference velocities of RETURN / QUEUED agents are computed
        here with the numpy functions of the full path; the battery logic runs in full when
        some agent is in a battery mode, starts a return or is depleted. Returns True.
        """
        vs = self._vs
        err = self._err_m
        n = self.n_drones
        ox, oy, cell, r_dec = self._tick_consts
        mode = self.mode
        n_due, n_surv, n_ret, n_que, n_lost = _ticks.due_decisions(
            vs.pos_m, err, self.goal_cell, self.leg_start_m, self.has_prev, mode,
            ox, oy, cell, r_dec, self._due_buf, self._active_buf,
        )  # fmt: skip
        p = self.params
        if n_due:  # (clear_lists and flatnonzero keep no reference to the buffer)
            due_mask = self._due_buf
            self._exch = clear_lists(self._exch, due_mask)
            self._decide(np.flatnonzero(due_mask))
        vref = self._zero_force
        active: BoolArray | None = None
        n_active = n_surv
        # with RETURN but no QUEUED agents, the kernel flies the RETURN carrot towards the
        # base centre itself (queue_targets' RETURN rows; the same float operations)
        ret_carrot = n_que == 0
        if n_surv + n_lost < n:  # (not every agent in SURVEY or LOST; counts of the kernel)
            active = self._active_buf  # is_sensing(mode), the modes that fly, avoid and sense
            n_active = n_surv + n_ret + n_que  # (active.sum())
            if n_que:  # reference velocities of the full path (spec §9)
                est = vs.pos_m + err
                cp = p.control
                v_n = p.motion.speed_m_s
                vref = np.zeros((n, 2))
                targets, _ = queue_targets(mode, self._bat, est, self.world.bases_xy_m, p.battery)
                if n_ret:
                    ret = mode == _RETURN
                    vref[ret] = carrot_velocity(
                        est[ret], self.leg_start_m[ret], targets[ret], v_n, cp.alpha_t_per_m
                    )
                que = mode == _QUEUED
                vref[que] = approach_velocity(est[que], targets[que], v_n, cp.slow_radius_m)
        force_rows = self._no_rows  # the agents with a collision force, and F_A (R, 2)
        force = self._zero_force
        ap = p.avoidance
        if ap.enabled and n > 1 and n_active > 1:
            est = vs.pos_m + err
            if active is None:  # (only SURVEY and LOST agents: mode == SURVEY)
                active = self._active_buf
            rows, f_a = self._avoid(est, active)
            if rows.size >= 2:
                force_rows = np.ascontiguousarray(rows, dtype=np.int64)
                force = f_a
        pos = np.empty((n, 2))
        vel = np.empty((n, 2))
        charge = np.empty(n)
        zc = self._zoh_consts
        flag = _ticks.motion_pm(
            vs.pos_m, vs.vel_m_s, err, self.goal_cell, self.leg_start_m, mode, ret_carrot,
            self._bat.target_base, vref, force_rows, force, ox, oy, cell, zc[0], zc[1], zc[2],
            zc[3], zc[4], zc[5],
            self._bat.charge, zc[6], self.world.bases_xy_m, zc[7], zc[8], zc[9],
            pos, vel, charge,
        )  # fmt: skip
        self._new_leg = np.zeros(n, dtype=bool)
        self._vs = VehicleState(pos, vel, vs.fifo, vs.t_turn_s, vs.dpsi_rad, vs.heading_rad)
        if n_surv < n and not self._pid_clear:  # LANDED / TAKEOFF / LOST: held (PID reset;
            still = (mode != _SURVEY) if active is None else ~active  # a no-op when clear)
            if still.any():
                self._pid = pid_reset(self._pid, still)
        self._tick += 1
        self.t_s += self.control_dt_s
        if flag:
            self._battery()
        else:
            b = self._bat
            self._bat = BatteryState(charge, b.target_base, b.queue_t_s, b.timer_s)
            self._dpsi = np.zeros(n)
        if self.t_s + 1e-9 >= self._t_fail_min:
            self._apply_failures()
        return True

    def _step_full(self) -> None:
        """The reference numpy tick (spec §10)."""
        p = self.params
        dt = self.control_dt_s
        bases = self.world.bases_xy_m
        v_n = p.motion.speed_m_s
        cp = p.control
        est = self.est_xy_m
        mode = self.mode
        surv = mode == _SURVEY
        c_g = self._goal_xy()
        d = est - c_g
        near = np.hypot(d[:, 0], d[:, 1]) < p.behaviours.r_dec_m
        # passed c(g) along the leg (spec §3.1); the leg starts at c(g-) or where it started
        passed = self.has_prev & (np.sum(d * (c_g - self.leg_start_m), axis=1) > 0)
        due = np.flatnonzero(surv & (near | passed))
        if due.size:
            due_mask = np.zeros(self.n_drones, dtype=bool)
            due_mask[due] = True
            self._exch = clear_lists(self._exch, due_mask)
            self._decide(due)
            c_g = self._goal_xy()
        # reference velocity (spec §7.1, §9)
        v_ref = np.zeros((self.n_drones, 2))
        if surv.any():
            v_ref[surv] = carrot_velocity(
                est[surv], self.leg_start_m[surv], c_g[surv], v_n, cp.alpha_t_per_m
            )
        home = (mode == _RETURN) | (mode == _QUEUED)
        if home.any():
            targets, _ = queue_targets(mode, self._bat, est, bases, p.battery)
            ret = mode == _RETURN
            if ret.any():  # straight leg with path tracking (spec §9 "returning")
                v_ref[ret] = carrot_velocity(
                    est[ret], self.leg_start_m[ret], targets[ret], v_n, cp.alpha_t_per_m
                )
            que = mode == _QUEUED
            if que.any():  # ring slot or pad (design choice: go-to-point with slow-down)
                v_ref[que] = approach_velocity(est[que], targets[que], v_n, cp.slow_radius_m)
        active = is_sensing(mode)  # the modes that fly, avoid and sense (_AIR_ACTIVE)
        # forecast + virtual force (spec §8.1-§8.2)
        ap = p.avoidance
        if ap.enabled and self.n_drones > 1 and active.sum() > 1:
            rows, f_a = self._avoid(est, active)
            if rows.size >= 2:
                v_ref[rows] += f_a
        v_cmd = cap_speed(v_ref, cp.speed_cap * v_n)
        v_cmd[~active] = 0.0
        new_leg = self._new_leg
        self._new_leg = np.zeros(self.n_drones, dtype=bool)
        still = ~active
        pos0 = self._vs.pos_m
        self._vs, self._pid = drive(self._model, self._vs, self._pid, v_cmd, dt, cp, new_leg)
        self._pid_clear = False
        if still.any():  # LANDED / TAKEOFF / LOST are held in place, velocity 0
            pos = np.where(still[:, None], pos0, self._vs.pos_m)
            self._vs = dataclasses.replace(hold(self._vs, still), pos_m=pos)
            self._pid = pid_reset(self._pid, still)
        self._tick += 1
        self.t_s += dt
        self._battery()
        self._apply_failures()

    def _goal_xy(self) -> FloatArray:
        """(N, 2) goal points, m: c(g), or the metre waypoint of a waypoint strategy."""
        c_g = self.world.grid.cell_centre(self.goal_cell)
        if self._waypoints:
            wp = np.isfinite(self.goal_m[:, 0])
            c_g[wp] = self.goal_m[wp]
        return c_g

    def _decide_waypoints(self, agents: IntArray) -> None:
        """Decision round of a waypoint strategy: the next waypoint in metres (spec §13 SWEEP).

        The new leg runs from the reached waypoint to the next one; goal_cell becomes the cell
        holding the waypoint (broadcast next_cell). The decision record keeps its format, with
        that cell as the only candidate.
        """
        grid = self.world.grid
        wp = np.asarray(self._strategy.waypoints(self, agents), dtype=np.float64)
        old_goal = self._goal_xy()
        cells = grid.cell_of(wp)
        for r, a in enumerate(agents):
            a = int(a)
            self._events.append(
                {
                    "t_s": self.t_s,
                    "type": "decision",
                    "agent": a,
                    "task": int(self.task[a]),
                    "prev": self.prev_cell[a].tolist() if self.has_prev[a] else None,
                    "goal": self.goal_cell[a].tolist(),
                    "candidates": [cells[r].tolist()],
                    "chosen": 0,
                    "tie": False,
                    "reason": "goal",
                }
            )
            old_dir = old_goal[a] - self.leg_start_m[a]
            new_dir = wp[r] - old_goal[a]
            self.prev_cell[a] = self.goal_cell[a]
            self.goal_cell[a] = cells[r]
            self.has_prev[a] = True
            self.leg_start_m[a] = old_goal[a]
            self.goal_m[a] = wp[r]
            self._new_leg[a] = True
            if np.any(old_dir != 0) and np.any(new_dir != 0):
                dpsi = np.arctan2(new_dir[0], new_dir[1]) - np.arctan2(old_dir[0], old_dir[1])
                self._dpsi[a] = abs((dpsi + np.pi) % (2 * np.pi) - np.pi)

    def _apply_failures(self) -> None:
        """Agents whose t_fail has come stop broadcasting and leave: mode LOST (spec §6.4)."""
        fail = (self.t_fail_s <= self.t_s + 1e-9) & (self.mode != _LOST)
        if not fail.any():
            return
        for a in np.flatnonzero(fail):
            a = int(a)
            self._events.append(
                {
                    "t_s": self.t_s,
                    "type": "mode_change",
                    "agent": a,
                    "from": _MODE_NAMES[int(self.mode[a])],
                    "to": "LOST",
                    "base": -1,
                }
            )
            self._events.append({"t_s": self.t_s, "type": "lost", "agent": a, "reason": "failure"})
        self.mode = np.where(fail, np.int8(_LOST), self.mode).astype(np.int8)
        self._vs = hold(self._vs, fail)
        self._pid = pid_reset(self._pid, fail)
        self._exch = clear_lists(self._exch, fail)

    def _battery(self) -> None:
        """Energy, return trigger, base choice, queue, exchange, take-off, depletion (spec §9)."""
        p = self.params
        bp = p.battery
        est = self.est_xy_m
        if bp.model == "time":  # the time model draws no speed-dependent energy
            speed = self._no_speed
        else:
            vel = self.vel_m_s
            speed = np.hypot(vel[:, 0], vel[:, 1])
        load = None
        if bp.base_choice == "least_eta":
            load = self.knowledge.base_load(
                self.t_s, p.knowledge.t_stale_s, len(self.world.bases_xy_m)
            )
        up = battery_step(
            self.mode,
            self._bat,
            est,
            speed,
            self._dpsi,
            self.t_s,
            self.control_dt_s,
            self.world.bases_xy_m,
            p.motion.speed_m_s,
            bp,
            load,
        )
        self._dpsi = np.zeros(self.n_drones)
        old = self.mode
        changed = (up.mode != old).nonzero()[0]  # np.flatnonzero of a 1-D mask
        if changed.size:
            exchanged = (old == _LANDED) & (up.mode != _LANDED) & ~up.lost
            base_of = np.where(up.resumed, up.resumed_base, up.state.target_base)
            for a in changed:
                a = int(a)
                self._events.append(
                    {
                        "t_s": self.t_s,
                        "type": "mode_change",
                        "agent": a,
                        "from": _MODE_NAMES[int(old[a])],
                        "to": _MODE_NAMES[int(up.mode[a])],
                        "base": int(base_of[a]),
                    }
                )
                if exchanged[a]:
                    self._events.append(
                        {
                            "t_s": self.t_s,
                            "type": "battery_exchange",
                            "agent": a,
                            "base": int(base_of[a]),
                        }
                    )
                if up.lost[a]:
                    self._events.append(
                        {"t_s": self.t_s, "type": "lost", "agent": a, "reason": "depleted"}
                    )
            stop = up.landed | up.lost
            if stop.any():  # on the pad / lost: velocity and pending inputs to 0 at once
                self._vs = hold(self._vs, stop)
                self._pid = pid_reset(self._pid, stop)
            ret = up.started_return
            if ret.any():  # straight leg from here; no goal exchange while returning
                if self._waypoints:
                    self._strategy.on_return(self, np.flatnonzero(ret), est[ret])
                self.leg_start_m[ret] = est[ret]
                self._new_leg |= ret
                self._exch = clear_lists(self._exch, ret)
            res = up.resumed
            if res.any():  # SURVEY with g = the base's search cell, no g- (spec §9 take-off)
                cells = self.world.grid.cell_of(self.world.bases_xy_m[up.resumed_base[res]])
                self.goal_cell[res] = cells
                self.prev_cell[res] = cells
                self.has_prev[res] = False
                self.leg_start_m[res] = est[res]
                self._new_leg |= res
                self._exch = clear_lists(self._exch, res)
                if self._waypoints:  # back to where the pattern was left (spec §13 SWEEP)
                    wp = self._strategy.on_resume(self, np.flatnonzero(res))
                    if wp is not None:
                        self.goal_m[res] = wp
                        self.goal_cell[res] = self.world.grid.cell_of(wp)
        self.mode = up.mode
        self._bat = up.state

    def _avoid(self, est: FloatArray, active: BoolArray) -> tuple[IntArray, FloatArray]:
        """F_A (R, 2), m/s, for the rows R of the avoidance gate; emit conflict-onset events.

        Runs on the closed subset of agents that can be within R_r this epoch (_avoid_gate);
        returns (rows (R,), F_A); with fewer than 2 rows, F_A is empty and nothing is added.
        """
        rows = self._avoid_rows
        conf = np.zeros(self.n_drones, dtype=bool)
        f_a = np.zeros((0, 2))
        if rows.size >= 2:
            f_a, conflict, n_conf = self._pair_forces(rows, est, active)
            any_conflict = n_conf > 0
            if any_conflict:  # (otherwise conf stays all False and there is no onset)
                busy = conflict.any(axis=1)
                conf[rows] = busy
                onset = np.flatnonzero(busy & ~self._in_conflict[rows]) if busy.any() else ()
                for r in onset:
                    self._events.append(
                        {
                            "t_s": self.t_s,
                            "type": "avoidance",
                            "agent": int(rows[r]),
                            "partners": rows[np.flatnonzero(conflict[r])].tolist(),
                            "force_m_s": [float(f_a[r, 0]), float(f_a[r, 1])],
                        }
                    )
        self._in_conflict = conf
        return rows, f_a

    def _pair_forces(
        self, rows: IntArray, est: FloatArray, active: BoolArray
    ) -> tuple[FloatArray, BoolArray, int]:
        """``avoidance_force`` among the agents ``rows`` (R,) with the neighbour tables of
        ``Knowledge.neighbours``, in the fused kernel (bit-identical): (F_A (R, 2), conflict
        (R, R), number of conflicting pairs). est (N, 2) position estimates, active (N,)
        agents that avoid."""
        kn = self.knowledge
        n = len(rows)
        f = np.empty((n, n, 2))
        conflict = np.empty((n, n), dtype=bool)
        n_conf = _ticks.rows_forces(
            np.ascontiguousarray(rows, dtype=np.int64),
            np.ascontiguousarray(est, dtype=np.float64),
            np.ascontiguousarray(self.vel_m_s, dtype=np.float64),
            np.ascontiguousarray(active, dtype=bool),
            kn.nb_xy,
            kn.nb_v,
            kn.nb_t,
            kn.nb_mode,
            float(self.t_s),
            *self._pair_consts,  # (t_stale, extrapolate_max, ..., mu_c: _init_fast_tick)
            f,
            conflict,
        )
        return f.sum(axis=1), conflict, n_conf  # Eq. 12.39, numpy's summation as the reference

    def _decide(
        self,
        agents: IntArray,
        centre: IntArray | None = None,
        exclude: IntArray | None = None,
    ) -> None:
        """One vectorised decision round for ``agents`` (spec §3).

        Candidates are the valid cells of N8(centre) (default centre = the goal g, spec §3.1);
        ``exclude`` (D, 2) removes a cell (the coincident goal, spec §8.3 rule 2, where the
        centre is the cell of p̂ and the new leg starts at p̂).
        """
        if self._waypoints and centre is None:
            self._decide_waypoints(np.asarray(agents, dtype=np.int64))
            return
        p = self.params
        grid = self.world.grid
        kn = self.knowledge
        redecide = centre is not None
        agents = np.asarray(agents, dtype=np.int64)
        goal = self.goal_cell[agents] if centre is None else np.asarray(centre, np.int64)
        if centre is not None:  # own C-contiguous copy: the commit kernel writes goal_cell
            goal = np.array(goal, dtype=np.int64, order="C")
        cand, valid, c_goal, c_cand, q, ok, nxt = self._decide_inputs(agents, goal, exclude)
        u = np.empty((len(agents), 9))
        rng_dec = self._rng_dec
        for r, a in enumerate(agents.tolist()):  # the same 9 draws per agent, in order
            rng_dec[a].random(out=u[r])
        prev = self.prev_cell[agents]
        has_prev = self.has_prev[agents]
        ctx = DecisionContext(
            agent=agents,
            owner=kn.owner[agents],
            task=self.task[agents],
            goal=goal,
            prev=prev,
            has_prev=np.zeros_like(has_prev) if redecide else has_prev,
            cand=cand,
            valid=valid,
            c_goal_m=c_goal,
            c_cand_m=c_cand,
            nbr_q_m=q,
            nbr_ok=ok,
            nbr_next=nxt,
            coarse=kn.coarse,
            d_inv_cell_m=self._d_inv_cell,
            valid_cells=grid.valid,
            ff_offsets=self._ff,
            u_random=u[:, :8],
            params=p.behaviours,
            layers=p.layers,
        )
        ch = self._strategy.choose(self, ctx, u[:, 8])
        self._decision_records(agents, ctx, ch, has_prev, redecide)
        self._commit(agents, ch.idx, ctx, redecide)

    def _decide_inputs(
        self, agents: IntArray, goal: IntArray, exclude: IntArray | None
    ) -> tuple[IntArray, BoolArray, FloatArray, FloatArray, FloatArray, BoolArray, IntArray]:
        """Candidates (valid cells of N8(goal), spec §3.1) and neighbour tables of a decision
        round (``ticks.decide_prep``, ``Knowledge.neighbours``).

        agents (D,), goal (D, 2) centre cells, exclude (D, 2) or None. Returns cand (D, 8, 2),
        valid (D, 8), c_goal (D, 2) m, c_cand (D, 8, 2) m, q (D, N, 2) m, ok (D, N),
        nxt (D, N, 2).
        """
        d = len(agents)
        kn = self.knowledge
        kp = self.params.knowledge
        cand = np.empty((d, 8, 2), dtype=np.int64)
        valid = np.empty((d, 8), dtype=bool)
        c_goal = np.empty((d, 2))
        c_cand = np.empty((d, 8, 2))
        ox, oy, cell = self._coarse_consts
        goal_c = np.ascontiguousarray(goal, dtype=np.int64)  # (a copy: see _decide)
        if exclude is None:
            excl, has_excl = goal_c, False
        else:
            excl = np.ascontiguousarray(np.asarray(exclude).reshape(d, 2), dtype=np.int64)
            has_excl = True
        _ticks.decide_prep(
            goal_c, excl, has_excl, self._valid_cells, _MOORE_C, ox, oy, cell,
            cand, valid, c_goal, c_cand,
        )  # fmt: skip
        q, ok, nxt = kn.neighbours(self.t_s, agents, kp.t_stale_s, kp.extrapolate_max_s)
        return cand, valid, c_goal, c_cand, q, ok, nxt

    def _commit(
        self, agents: IntArray, idx: IntArray, ctx: DecisionContext, redecide: bool
    ) -> None:
        """Post-choice state updates of ``_decide`` (g⁻ ← g, g ← the chosen cell, the new leg;
        ``ticks.decide_commit``) and the heading change |Δψ| of each turning leg (model_a)."""
        d = len(agents)
        old_dir = np.empty((d, 2))
        new_dir = np.empty((d, 2))
        turn = np.empty(d, dtype=bool)
        ox, oy, cell = self._coarse_consts
        vs = self._vs
        n_set = _ticks.decide_commit(
            agents, np.ascontiguousarray(idx, dtype=np.int64), ctx.goal, ctx.cand, ctx.c_goal_m,
            ctx.c_cand_m, vs.pos_m, self._err_m, redecide, ox, oy, cell, self.goal_cell,
            self.prev_cell, self.has_prev, self.leg_start_m, self._new_leg, old_dir, new_dir,
            turn,
        )  # fmt: skip
        if not n_set:
            return
        for r in np.flatnonzero(turn).tolist():  # scalar arctan2 as before (no SIMD variant)
            od, nd = old_dir[r], new_dir[r]
            dpsi = np.arctan2(nd[0], nd[1]) - np.arctan2(od[0], od[1])
            self._dpsi[agents[r]] = abs((dpsi + np.pi) % (2 * np.pi) - np.pi)

    def _decision_records(
        self,
        agents: IntArray,
        ctx: DecisionContext,
        ch: Any,
        has_prev: BoolArray,
        redecide: bool,
    ) -> None:
        """Append the "decision" event of every row of a round (format: module docstring);
        has_prev (D,) the agents' has_prev before the round.

        Each array is converted to lists once; a row's valid candidates are picked from its
        lists (the same values as ``cand[r][valid[r]].tolist()`` and the like).
        """
        # agents are unique (flatnonzero), so every row reads only its own agent's state and
        # the per-agent values can be gathered once (the same values as the row-wise reads)
        t_s = self.t_s
        reason = "redecide" if redecide else "goal"
        has_scores, has_values = ch.scores is not None, ch.values is not None
        weights = list(self.params.behaviours.weights) if has_scores else None
        task_l = ctx.task.tolist()
        prev_l = ctx.prev.tolist()
        hp_l = has_prev.tolist()
        goal_l = ctx.goal.tolist()
        idx_l = ch.idx.tolist()
        tie_l = ch.tie.tolist()
        valid_l = ctx.valid.tolist()
        cand_l = ctx.cand.tolist()
        scores_l = ch.scores.tolist() if has_scores else None
        values_l = ch.values.tolist() if has_values else None
        events = self._events
        for r, a in enumerate(agents.tolist()):
            vr = valid_l[r]
            full = all(vr)
            cr = cand_l[r]
            rec: dict[str, Any] = {
                "t_s": t_s,
                "type": "decision",
                "agent": a,
                "task": task_l[r],
                "prev": prev_l[r] if hp_l[r] else None,
                "goal": goal_l[r],
                "candidates": cr if full else [c for c, v in zip(cr, vr, strict=True) if v],
                "chosen": idx_l[r],
                "tie": bool(tie_l[r]),
                "reason": reason,
            }
            if has_scores:
                sr = scores_l[r]
                rec["scores"] = (
                    sr if full else [[x for x, v in zip(b, vr, strict=True) if v] for b in sr]
                )
                rec["weights"] = list(weights)
            if has_values:
                vl = values_l[r]
                rec["values"] = vl if full else [x for x, v in zip(vl, vr, strict=True) if v]
            events.append(rec)


#: (id(fine), R_f) -> (fine, the scalar arguments of ticks.footprint_union)
_FOOTPRINT_CONSTS: dict[
    tuple[int, float], tuple[Any, tuple[float, float, float, int, int, int, float]]
] = {}


def footprint_union(fine: Any, points_m: FloatArray, radius_m: float, who: BoolArray) -> IntArray:
    """Sorted unique flat fine cells of the footprints of the drones ``who`` (N,) bool at
    ``points_m`` (N, 2): the fine cells whose centres lie within ``radius_m`` of a point, inside
    the grid (spec §2 footprint stencil, §5.3 F_k; ``ticks.footprint_union``)."""
    key = (id(fine), radius_m)
    hit = _FOOTPRINT_CONSTS.get(key)
    if hit is None or hit[0] is not fine:
        x0, y0 = (float(v) for v in fine.origin_m)
        nx, ny = (int(v) for v in fine.shape)
        r_cells = int(np.ceil(radius_m / fine.cell_m)) + 1
        hit = (fine, (x0, y0, float(fine.cell_m), nx, ny, r_cells, float(radius_m**2)))
        _FOOTPRINT_CONSTS[key] = hit
    return _ticks.footprint_union(
        np.ascontiguousarray(points_m, dtype=np.float64).reshape(-1, 2),
        np.ascontiguousarray(who, dtype=bool),
        *hit[1],
    )
