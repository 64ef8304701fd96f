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

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarmcity.ages import a_min_s
from swarmcity.ages import initial_ages as _initial_ages
from swarmcity.avoidance import ExchangeState, exchange_init, pair_record
from swarmcity.battery import (
    BatteryState,
    initial_battery,
    initial_positions,
)
from swarmcity.behaviours import far_field_offsets
from swarmcity.control import (
    PidState,
    pid_init,
)
from swarmcity.energy import energy_use_time
from swarmcity.footprints import footprint_union
from swarmcity.grid import MOORE
from swarmcity.knowledge import Knowledge
from swarmcity.layers import TASKS, build_layers
from swarmcity.models import (
    PointMass,
    VehicleModel,
    VehicleState,
    make_vehicle,
    zoh_coefficients,
)
from swarmcity.modes import Mode, is_sensing
from swarmcity.params import SwarmParams
from swarmcity.radio import (
    failure_times,
    position_error_init,
    position_step_m,
    quantise_position,
)
from swarmcity.strategies import make_strategy
from swarmcity.swarm_decisions import SwarmDecisions
from swarmcity.swarm_epoch import SwarmEpoch
from swarmcity.swarm_exchange import SwarmExchange
from swarmcity.swarm_tick import SwarmTick
from swarmcity.ticks import tick_record
from swarmcity.world import Detections, World

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = ["Detections", "Mode", "Swarm", "World", "footprint_union"]


_MODE_NAMES = {int(m): m.name for m in Mode}
_MOORE_C = np.ascontiguousarray(MOORE, dtype=np.int64)  # (8, 2) for the fused kernels


class Swarm(SwarmEpoch, SwarmExchange, SwarmTick, SwarmDecisions):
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
            self.initial_age_s
            if params.knowledge.initial_maps == "truth"
            else np.zeros_like(self.initial_age_s),
            diffusing=bool(getattr(self._strategy, "uses_layers", True)),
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
        #: the area's position step on the radio (spec §6.3), m
        self.pos_step_m = position_step_m(grid.fine)
        self.broadcast_xy_m = quantise_position(self.est_xy_m, self.pos_step_m)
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
        self._init_tick()
        self._strategy.setup(self)
        if self._waypoints:  # first decision at the first tick (the goal is where it stands)
            self.goal_m = self.est_xy_m.copy()

    def _init_tick(self) -> None:
        """Constants and buffers of the control tick (swarmcity.ticks; see SwarmTick.step)."""
        p = self.params
        n = self.n_drones
        grid = self.world.grid
        self._t_fail_min = float(np.min(self.t_fail_s)) if n else np.inf
        # every PID row holds the reset value (0.0, not -0.0; has_prev False), so that the
        # resets of held agents change nothing and are skipped (only drive updates the state)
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
        self._no_rows = np.zeros(0, dtype=np.int64)  # no collision forces (ticks.motion_tick)
        self._zero_force = np.zeros((n, 2))
        cx, cy = (float(v) for v in grid.coarse.origin_m)
        self._coarse_consts = (cx, cy, float(grid.coarse.cell_m))  # GridGeometry.centre_of
        self._valid_cells = np.ascontiguousarray(grid.valid, dtype=bool)
        ap = p.avoidance
        kp = p.knowledge
        v_nom = p.motion.speed_m_s
        # the scalars of the forecast, force and capture kernels (forces.PAIR_RECORD), per run
        self._pair_rec = pair_record(
            ap, v_nom, self.epoch_s, grid.cell_m,
            t_stale_s=kp.t_stale_s, extrapolate_max_s=kp.extrapolate_max_s,
            capture_far_m=ap.capture_factor * p.sensing.footprint_radius_m, origin_m=(cx, cy),
        )  # fmt: skip
        # model PM is stepped in the tick kernel; with the time battery model the plain
        # drain too (swarmcity.ticks.motion_tick)
        self._pm = isinstance(self._model, PointMass)
        dt = self.control_dt_s
        zoh_a, zoh_gain = zoh_coefficients(self._model.tau_s if self._pm else 0.0, dt)
        bp = p.battery
        cp = p.control
        self._tick_rec = tick_record(
            origin_x_m=cx,
            origin_y_m=cy,
            cell_m=float(grid.cell_m),
            r_dec_m=float(p.behaviours.r_dec_m),
            v_n_m_s=float(v_nom),
            alpha_t_per_m=float(cp.alpha_t_per_m),
            v_max_m_s=float(cp.speed_cap * v_nom),
            dt_s=float(dt),
            integrate_pm=self._pm,
            zoh_a=float(zoh_a),
            zoh_gain_s=float(zoh_gain),
            fused_battery=self._pm and bp.model == "time",
            charge_per_tick=float(energy_use_time(dt, bp.endurance_s)),
            reserve_s=float(bp.reserve_s),
            one_plus_margin=1.0 + float(bp.margin),
            endurance_s=float(bp.endurance_s),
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

    # --- control tick (spec §10) ---
