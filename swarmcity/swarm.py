"""The Swarm orchestrator: drones as one set of arrays (spec algorithm.md §3, §5.3, §6, §7, §10).

Per epoch ``epoch(t_k, detections)``: position errors, compose (quantised) messages with accepted
detection sources, deliver (faults), update neighbour tables, update maps (§5.3), strategy epoch
hook. Per control tick ``step()``: decisions due (§3.1), carrot-chasing path tracking (§7.1),
point-mass dynamics integrated exactly over the tick (§7.3 PM), time-model energy (§9).

Integration notes: motion uses a built-in PM model and carrot chasing (models.py/control.py of the
body engineer were not available when this was written); avoidance (§8), battery returns and goal
exchange (§9, §8.3) are not wired yet: every drone stays in SURVEY until its charge is 0 (LOST).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarmcity.ages import a_min_s
from swarmcity.ages import initial_ages as _initial_ages
from swarmcity.behaviours import DecisionContext, far_field_offsets
from swarmcity.grid import MOORE, SearchGrid, footprint_cells
from swarmcity.knowledge import Knowledge, suppress
from swarmcity.layers import TASKS, build_layers, epoch_update
from swarmcity.modes import Mode, is_sensing
from swarmcity.params import SwarmParams
from swarmcity.radio import (
    delivery_mask,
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

_T_END_S = 1200.0  # time-model endurance (spec §9)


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


class Swarm:
    """N drones flying strategy ``strategy`` over ``world`` (see module docstring).

    Args:
        world: grid, masks, bases.
        params: the swarm parameter tree.
        n_drones: N.
        strategy: a registered strategy name ("bbsva", "random", "greedy", "evap", "kn-repel",
            "sweep").
        seed: SeedSequence or int; spawns streams (ages, positions, faults-loss, faults-position,
            detections, one decision stream per drone).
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
        self.true_xy_m = bases[np.arange(n) % len(bases)].astype(np.float64).copy()
        self.vel_m_s = np.zeros((n, 2))
        self._err_m = position_error_init(n, params.faults, self._rng_err)
        self.mode = np.full(n, int(Mode.SURVEY), dtype=np.int8)
        self.charge = 1.0 - 0.5 * np.arange(n) / n
        self.goal_cell = grid.cell_of(self.est_xy_m).astype(np.int64)
        self.prev_cell = self.goal_cell.copy()
        self.has_prev = np.zeros(n, dtype=bool)
        self.leg_start_m = self.est_xy_m.copy()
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
        self._strategy.setup(self)

    # --- views ---
    @property
    def est_xy_m(self) -> FloatArray:
        """(N, 2) position estimates p = p + e, m."""
        return self.true_xy_m + self._err_m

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
        """Plain event records since the last call."""
        ev, self._events = self._events, []
        return ev

    # --- epoch (spec §10) ---
    def epoch(self, t_s: float, detections: Detections) -> None:
        """Sense, compose, deliver and process the epoch-k messages; update maps (§5.3)."""
        p = self.params
        n = self.n_drones
        self.t_s = float(t_s)
        self._err_m = position_error_step(self._err_m, p.faults, self.epoch_s, self._rng_err)
        est = self.est_xy_m
        xy_q = quantise_position(est)
        v_q = quantise_velocity(self.vel_m_s)
        sensing = self.sensing
        alive = self.mode != Mode.LOST
        self.broadcast_xy_m, self.broadcast_sensing = xy_q, sensing & alive
        srcs = self._accept_sources(detections, est)
        delivered = delivery_mask(self.true_xy_m, alive, p.faults, self._rng_loss)
        nxt = np.where((self.mode == Mode.SURVEY)[:, None], self.goal_cell, -1)
        kn = self.knowledge
        kn.receive(self.t_s, delivered, xy_q, v_q, nxt, np.full((n, 2), -1), self.mode)
        grid = self.world.grid
        r_f = p.sensing.footprint_radius_m
        fp = [footprint_cells(grid.fine, xy_q[i : i + 1], r_f) for i in range(n)]
        f_k = np.zeros((kn.n_owners, *grid.fine.shape), dtype=bool)
        lay = kn.layers
        sources: dict[str, list[IntArray]] = {name: [] for name in lay.s2}
        for m in range(kn.n_owners):
            rcv = kn.receiver_of(m)
            who = np.flatnonzero(delivered[:, rcv] & self.broadcast_sensing)
            flat = f_k[m].reshape(-1)
            for s in who:
                flat[fp[s]] = True
            for kind, task in ((0, "traffic"), (1, "pedestrians")):
                name = f"{task}/S2"
                if name in sources:
                    ws = np.flatnonzero(delivered[:, rcv])
                    cells = [srcs[kind][s] for s in ws if len(srcs[kind][s])]
                    sources[name].append(
                        np.concatenate(cells) if cells else np.zeros((0, 2), np.int64)
                    )
        epoch_update(lay, f_k, sources, self.epoch_s)
        kn.refresh_coarse()
        self._strategy.on_epoch(self, delivered)

    def _accept_sources(self, det: Detections, est: FloatArray) -> list[list[IntArray]]:
        """Per kind, per sender: accepted source fine cells (K, 2) (spec §4.2, §6.2)."""
        n = self.n_drones
        out: list[list[IntArray]] = [[np.zeros((0, 2), np.int64)] * n for _ in range(2)]
        if len(det.drone) == 0:
            return out
        grid = self.world.grid
        kn = self.knowledge
        for kind, task in ((0, self.params.layers.traffic), (1, self.params.layers.pedestrians)):
            sel = det.kind == kind
            for s in np.unique(det.drone[sel]):
                if not self.sensing[s]:
                    continue
                rows = sel & (det.drone == s)
                xy = est[s] + det.rel_xy_m[rows]
                acc = suppress(
                    self.t_s,
                    xy,
                    kn.sup_t[s][kind],
                    kn.sup_xy[s][kind],
                    task.dt_cars_s,
                    task.r_cars_m,
                )
                xy = xy[acc][:15]
                kn.sup_t[s][kind] = np.concatenate([kn.sup_t[s][kind], np.full(len(xy), self.t_s)])
                kn.sup_xy[s][kind] = np.concatenate([kn.sup_xy[s][kind], xy])
                cells = grid.fine.index_of(xy)
                out[kind][s] = cells[grid.fine.contains_index(cells)]
        return out

    # --- control tick ---
    def step(self) -> None:
        """Advance all drones one control tick (decisions, path tracking, PM dynamics, energy)."""
        p = self.params
        dt = self.control_dt_s
        grid = self.world.grid
        est = self.est_xy_m
        surv = self.mode == Mode.SURVEY
        c_g = grid.cell_centre(self.goal_cell)
        c_p = grid.cell_centre(self.prev_cell)
        d = est - c_g
        near = np.hypot(d[:, 0], d[:, 1]) < p.behaviours.r_dec_m
        passed = self.has_prev & (np.sum(d * (c_g - c_p), axis=1) > 0)
        due = np.flatnonzero(surv & (near | passed))
        if due.size:
            self._decide(due)
            c_g = grid.cell_centre(self.goal_cell)
        # carrot chasing (spec §7.1, excerpt Eqs. 12.25-12.28)
        v_n = p.motion.speed_m_s
        ra = _unit(c_g - est)
        rw = _unit(c_g - self.leg_start_m)
        rt = ra - rw * np.sum(rw * ra, axis=1, keepdims=True)
        v_cmd = v_n * _unit(ra + p.motion.alpha_t_1_m * rt)
        spd = np.hypot(v_cmd[:, 0], v_cmd[:, 1])[:, None]
        cap = p.motion.v_cap_ratio * v_n
        v_cmd = np.where(spd > cap, v_cmd * cap / np.maximum(spd, 1e-12), v_cmd)
        active = (self.mode != Mode.LOST) & (self.mode != Mode.LANDED)
        v_cmd[~active] = 0.0
        tau = p.motion.tau_pm_s
        if tau <= 0:
            self.true_xy_m += v_cmd * dt
            self.vel_m_s = v_cmd
        else:  # exact ZOH integration of dv/dt = (V_cmd - v)/tau
            a = np.exp(-dt / tau)
            self.true_xy_m += v_cmd * dt + (self.vel_m_s - v_cmd) * tau * (1 - a)
            self.vel_m_s = v_cmd + (self.vel_m_s - v_cmd) * a
        self.charge = np.where(active, self.charge - dt / _T_END_S, self.charge)
        dead = active & (self.charge <= 0)
        for i in np.flatnonzero(dead):
            self._events.append({"t_s": self.t_s, "type": "lost", "agent": int(i)})
        self.mode[dead] = Mode.LOST
        self._tick += 1
        self.t_s += dt

    def _decide(self, agents: IntArray) -> None:
        """One vectorised decision round for ``agents`` (spec §3)."""
        p = self.params
        grid = self.world.grid
        kn = self.knowledge
        goal = self.goal_cell[agents]
        cand = goal[:, None, :] + MOORE[None, :, :]
        ni, nj = grid.shape
        inb = (cand[..., 0] >= 0) & (cand[..., 0] < ni) & (cand[..., 1] >= 0) & (cand[..., 1] < nj)
        valid = inb & grid.valid[np.clip(cand[..., 0], 0, ni - 1), np.clip(cand[..., 1], 0, nj - 1)]
        u = np.stack([self._rng_dec[a].random(9) for a in agents])
        q, ok, nxt = kn.neighbours(
            self.t_s, agents, p.knowledge.t_stale_s, p.knowledge.extrapolate_max_s
        )
        ctx = DecisionContext(
            agent=agents,
            owner=kn.owner[agents],
            task=self.task[agents],
            goal=goal,
            prev=self.prev_cell[agents],
            has_prev=self.has_prev[agents],
            cand=cand,
            valid=valid,
            c_goal_m=grid.cell_centre(goal),
            c_cand_m=grid.cell_centre(cand),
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
        for r, a in enumerate(agents):
            k = int(ch.idx[r])
            rec: dict[str, Any] = {
                "t_s": self.t_s,
                "type": "decision",
                "agent": int(a),
                "task": int(self.task[a]),
                "prev": self.prev_cell[a].tolist() if self.has_prev[a] else None,
                "goal": goal[r].tolist(),
                "candidates": cand[r][valid[r]].tolist(),
                "chosen": k,
                "tie": bool(ch.tie[r]),
            }
            if ch.scores is not None:
                rec["scores"] = ch.scores[r][:, valid[r]].tolist()
                rec["weights"] = list(p.behaviours.weights)
            if ch.values is not None:
                rec["values"] = ch.values[r][valid[r]].tolist()
            self._events.append(rec)
            if k < 0:
                continue
            self.prev_cell[a] = goal[r]
            self.goal_cell[a] = cand[r, k]
            self.has_prev[a] = True
            self.leg_start_m[a] = grid.cell_centre(goal[r])


def _unit(v: FloatArray) -> FloatArray:
    n = np.hypot(v[:, 0], v[:, 1])[:, None]
    return np.where(n > 1e-12, v / np.maximum(n, 1e-12), 0.0)
