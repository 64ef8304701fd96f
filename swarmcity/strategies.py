"""Goal selectors behind one interface and a registry (spec algorithm.md §3, §13).

A run names its strategy by string (``STRATEGIES[name]()``); the swarm never branches on it.
Baselines replace only the goal selector; grids, motion, radio and metrics stay the same.

- ``bbsva``: fused behaviours B1..B6 (spec §3.3).
- ``random``: uniform among valid candidates (= w6 = 1).
- ``greedy``: highest known age: B1 alone with D = 0, delta = 1, rho = 0, kappa = 0, S_off = 0.
- ``evap``: least-marked candidate; marker +1 under each known airborne agent per epoch, decays
  as exp(-rho_E T_b) ([CH07]).
- ``kn-repel``: heading in 8 directions, straight / +-45 deg chosen with P_x = (T - s_x)/(2T)
  from EVAP markers over the option's cell and the two beyond ([KN06]).
- ``sweep``: N vertical strips of equal width, one per drone, lanes 2·R_f apart, waypoints in
  metres (``uses_waypoints``): closed circuit with an even number of lanes, back and forth
  otherwise; resumes where it left off after a battery exchange.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from swarmcity import fastscore as _fastscore
from swarmcity.behaviours import BEHAVIOURS, DecisionContext, score_all
from swarmcity.decision import argmax_ties, fuse, normalise_weights
from swarmcity.grid import MOORE
from swarmcity.params import BehaviourParams, LayerParams, SwarmParams

if TYPE_CHECKING:
    from swarmcity.swarm import Swarm

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = ["STRATEGIES", "Choice", "Strategy", "make_strategy", "strategy"]


@dataclasses.dataclass(frozen=True)
class Choice:
    """Result of one vectorised decision round for D agents.

    idx: (D,) chosen candidate index into MOORE (-1: none); scores: (D, B, 8) or None;
    values: (D, 8) fused V or None; tie: (D,) bool.
    """

    idx: IntArray
    scores: FloatArray | None
    values: FloatArray | None
    tie: BoolArray


class Strategy(Protocol):
    """Goal-selector interface."""

    name: str

    def adjust_params(self, params: SwarmParams) -> SwarmParams:
        """Parameters the strategy needs (identity for most)."""
        ...

    def setup(self, swarm: Swarm) -> None:
        """Allocate per-run state once the swarm exists."""
        ...

    def on_epoch(self, swarm: Swarm, delivered: BoolArray) -> None:
        """Per-epoch update after message processing; delivered (N, N) [sender, receiver]."""
        ...

    def choose(self, swarm: Swarm, ctx: DecisionContext, u_tie: FloatArray) -> Choice:
        """Choose among ctx.cand; u_tie (D,) U(0,1) from each agent's decision stream."""
        ...

    #: True for strategies that fly to waypoints in metres instead of search-cell centres
    #: (``waypoints``); the swarm then tracks ``Swarm.goal_m`` and sets ``goal_cell`` to the
    #: cell holding the waypoint (broadcasts, B2 of the others). False for every cell selector.
    uses_waypoints: bool

    def waypoints(self, swarm: Swarm, agents: IntArray) -> FloatArray:
        """Next waypoints (D, 2), m, of the due ``agents`` (D,) (waypoint strategies only)."""
        ...

    def on_return(self, swarm: Swarm, agents: IntArray, p_hat_m: FloatArray) -> None:
        """``agents`` (D,) leave the mission at p̂ (D, 2) m to exchange their battery."""
        ...

    def on_resume(self, swarm: Swarm, agents: IntArray) -> FloatArray | None:
        """Waypoints (D, 2), m, to fly to after take-off, or None (decide from the base cell)."""
        ...


#: Registry: name -> factory.
STRATEGIES: dict[str, Callable[[], Strategy]] = {}


def strategy(name: str) -> Callable[[type], type]:
    """Class decorator registering a strategy under ``name``."""

    def deco(cls: type) -> type:
        cls.name = name
        STRATEGIES[name] = cls
        return cls

    return deco


def make_strategy(name: str) -> Strategy:
    """Instantiate a registered strategy; ValueError naming the known ones otherwise."""
    try:
        return STRATEGIES[name]()
    except KeyError:
        raise ValueError(f"unknown strategy {name!r}; known: {', '.join(STRATEGIES)}") from None


class _Base:
    name = ""
    uses_waypoints = False

    def adjust_params(self, params: SwarmParams) -> SwarmParams:
        return params

    def waypoints(self, swarm: Swarm, agents: IntArray) -> FloatArray:
        raise NotImplementedError(f"strategy {self.name!r} selects cells, not waypoints")

    def on_return(self, swarm: Swarm, agents: IntArray, p_hat_m: FloatArray) -> None:
        return None

    def on_resume(self, swarm: Swarm, agents: IntArray) -> FloatArray | None:
        return None

    def setup(self, swarm: Swarm) -> None:
        return None

    def on_epoch(self, swarm: Swarm, delivered: BoolArray) -> None:
        return None


@strategy("bbsva")
class BBSvA(_Base):
    """Fused behaviours (spec §3.3)."""

    def choose(self, swarm: Swarm, ctx: DecisionContext, u_tie: FloatArray) -> Choice:
        from swarmcity import swarm as swarm_mod

        if swarm_mod.FAST_PATHS and _fastscore.AVAILABLE and _default_behaviours():
            return _fused_choice(ctx, u_tie)
        scores = score_all(ctx)
        v = fuse(scores, np.asarray(ctx.params.weights), ctx.valid)
        idx, tie = argmax_ties(v, u_tie)
        return Choice(idx, scores, v, tie)


_DEFAULT_BEHAVIOURS = tuple(BEHAVIOURS.values())
_DUMMY_MAP = np.zeros((1, 1, 1))


def _default_behaviours() -> bool:
    """Whether the registry still holds exactly the six default scorers (fused kernel valid)."""
    return tuple(BEHAVIOURS.values()) == _DEFAULT_BEHAVIOURS and len(_DEFAULT_BEHAVIOURS) == 6


#: The last (behaviour params, layer params, normalised weights (6,), kappa (3,)) of
#: ``_fused_choice``: per-run constants, recomputed only when either params object changes.
_FUSE_CONSTS: list[tuple[BehaviourParams, LayerParams, FloatArray, FloatArray]] = []


def _fuse_consts(bp: BehaviourParams, lay: LayerParams) -> tuple[FloatArray, FloatArray]:
    """(normalised weights (6,), kappa (3,) per task) of the fused kernel for ``bp``, ``lay``.

    The arrays are built as before (``normalise_weights``, ``np.array``) and cached by the
    identity of the (frozen) params objects; the kernel only reads them (they stay writeable:
    a read-only array would be another numba signature).
    """
    if _FUSE_CONSTS:
        c = _FUSE_CONSTS[0]
        if c[0] is bp and c[1] is lay:
            return c[2], c[3]
    w = normalise_weights(np.asarray(bp.weights))
    kappa = np.array([0.0, lay.traffic.kappa, lay.pedestrians.kappa])
    _FUSE_CONSTS[:] = [(bp, lay, w, kappa)]
    return w, kappa


def _fused_choice(ctx: DecisionContext, u_tie: FloatArray) -> Choice:
    """BB-SvA choice by the fused numba kernel (swarmcity.fastscore), bit-identical."""
    d = len(ctx.agent)
    co = ctx.coarse
    scores = np.empty((d, 6, 8))
    values = np.empty((d, 8))
    idx = np.empty(d, dtype=np.int64)
    tie = np.empty(d, dtype=bool)
    bp = ctx.params
    w_norm, kappa = _fuse_consts(bp, ctx.layers)
    _fastscore.score_fuse(
        ctx.owner, ctx.task, ctx.goal, ctx.prev, ctx.has_prev, ctx.cand, ctx.valid,
        ctx.c_goal_m, ctx.c_cand_m, np.ascontiguousarray(ctx.nbr_q_m), ctx.nbr_ok,
        np.ascontiguousarray(ctx.nbr_next),
        co.get("environment/P", _DUMMY_MAP), co.get("traffic/L1", _DUMMY_MAP),
        co.get("traffic/L2", _DUMMY_MAP), co.get("pedestrians/L1", _DUMMY_MAP),
        co.get("pedestrians/L2", _DUMMY_MAP), kappa, ctx.d_inv_cell_m, ctx.valid_cells,
        ctx.ff_offsets, np.ascontiguousarray(ctx.u_random), float(bp.d_r_m), int(bp.n_s),
        float(bp.d_b_m), w_norm,
        np.ascontiguousarray(u_tie, dtype=np.float64), scores, values, idx, tie,
    )  # fmt: skip
    return Choice(idx, scores, values, tie)


@strategy("random")
class RandomWalk(_Base):
    """Uniform among the valid cells of N8(g) (the same as w6 = 1)."""

    def choose(self, swarm: Swarm, ctx: DecisionContext, u_tie: FloatArray) -> Choice:
        v = np.where(ctx.valid, ctx.u_random, -np.inf)
        idx, tie = argmax_ties(v, u_tie)
        return Choice(idx, None, v, tie)


@strategy("greedy")
class Greedy(BBSvA):
    """Conscientious reactive: B1 alone on age-equivalent layers (spec §13)."""

    def adjust_params(self, params: SwarmParams) -> SwarmParams:
        lay = params.layers
        env = dataclasses.replace(lay.environment, d_p_m2_s=0.0, delta_p=1.0, rho_p_1_s=0.0)
        road = {
            k: dataclasses.replace(
                getattr(lay, k),
                d_road_m2_s=0.0,
                d_off_m2_s=0.0,
                delta_l1=1.0,
                kappa=0.0,
                s_off_ratio=0.0,
            )
            for k in ("traffic", "pedestrians")
        }
        lay = dataclasses.replace(lay, environment=env, **road)
        w = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        beh = dataclasses.replace(params.behaviours, weights=w)
        return dataclasses.replace(params, layers=lay, behaviours=beh)


class _Marked(_Base):
    """EVAP marker per search cell and map owner (spec §13, after [CH07])."""

    marker: FloatArray

    def setup(self, swarm: Swarm) -> None:
        self.marker = np.zeros((swarm.n_owners, *swarm.world.grid.shape))
        self.decay = float(np.exp(-swarm.params.baselines.rho_e_1_s * swarm.epoch_s))

    def on_epoch(self, swarm: Swarm, delivered: BoolArray) -> None:
        cells = swarm.world.grid.cell_of(swarm.broadcast_xy_m)  # (N, 2)
        airborne = swarm.broadcast_sensing
        for m in range(swarm.n_owners):
            who = airborne & delivered[:, swarm.owner_receiver(m)]
            np.add.at(self.marker[m], (cells[who, 0], cells[who, 1]), 1.0)
        self.marker *= self.decay

    def marks(self, owner: IntArray, cells: IntArray) -> FloatArray:
        ni, nj = self.marker.shape[1:]
        i = np.clip(cells[..., 0], 0, ni - 1)
        j = np.clip(cells[..., 1], 0, nj - 1)
        return self.marker[owner.reshape(owner.shape + (1,) * (cells.ndim - 2)), i, j]


@strategy("evap")
class Evap(_Marked):
    """Least-marked candidate."""

    def choose(self, swarm: Swarm, ctx: DecisionContext, u_tie: FloatArray) -> Choice:
        v = np.where(ctx.valid, -self.marks(ctx.owner, ctx.cand), -np.inf)
        idx, tie = argmax_ties(v, u_tie)
        return Choice(idx, None, v, tie)


@strategy("kn-repel")
class KnRepel(_Marked):
    """Heading-based repulsion (spec §13, after [KN06])."""

    def setup(self, swarm: Swarm) -> None:
        super().setup(swarm)
        self.heading = np.zeros(swarm.n_drones, dtype=np.int64)  # index into MOORE

    def choose(self, swarm: Swarm, ctx: DecisionContext, u_tie: FloatArray) -> Choice:
        d = len(ctx.agent)
        h = self.heading[ctx.agent]
        opts = np.stack([h, (h + 1) % 8, (h - 1) % 8], axis=1)  # straight, 45 left, 45 right
        step = MOORE[opts]  # (D, 3, 2)
        s = sum(self.marks(ctx.owner, ctx.goal[:, None, :] + k * step) for k in (1, 2, 3))
        rows = np.arange(d)[:, None]
        ok = ctx.valid[rows, opts]
        tot = np.where(ok, s, 0.0).sum(axis=1, keepdims=True)
        n_ok = ok.sum(axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            p = np.where(tot > 0, (tot - s) / (2 * np.where(tot > 0, tot, 1.0)), 1.0 / 3.0)
        p = np.where(ok, p, 0.0)
        ps = p.sum(axis=1, keepdims=True)
        p = np.where(
            ps > 0, p / np.where(ps > 0, ps, 1.0), np.where(ok, 1.0 / np.maximum(n_ok, 1), 0)
        )
        cum = np.cumsum(p, axis=1)
        k = np.minimum((cum < u_tie[:, None]).sum(axis=1), 2)
        idx = opts[np.arange(d), k]
        none = ~ok.any(axis=1)
        if none.any():  # turn 135 degrees (either side, first valid), else any valid
            for r in np.flatnonzero(none):
                for cand in ((h[r] + 3) % 8, (h[r] - 3) % 8, *range(8)):
                    if ctx.valid[r, cand]:
                        idx[r] = cand
                        break
                else:
                    idx[r] = -1
        self.heading[ctx.agent] = np.where(idx >= 0, idx, h)
        return Choice(idx.astype(np.int64), None, None, np.zeros(d, dtype=bool))


@strategy("sweep")
class Sweep(_Base):
    """Lane sweep of spec §13: N vertical strips of equal width, one per drone, lanes 2·R_f apart.

    Strip i spans x in [x0 + i·W/N, x0 + (i+1)·W/N] of the flyable bounding box [x0, x1] x
    [y0, y1] (roads ignored); its L = ceil((W/N)/(2 R_f)) lanes lie at x = strip start + R_f +
    2 R_f·l (the last one clipped to the strip's far edge − R_f) and run edge to edge, y0 to
    y1, alternately up and down (metrics.md §7: 4 lanes of 800 m). With L even the waypoints
    form a closed circuit: after the last lane (which ends at the bottom) the drone flies back
    along the bottom strip edge to the start of lane 0. With L odd it goes back and forth over
    the same waypoint list. Waypoints are metres (``uses_waypoints``); lanes 2 R_f apart do not
    line up with search cells. After a battery exchange the drone first flies back to the point
    where it left the pattern, then continues to the waypoint it was heading for. The goal-cell
    exchange (§8.3) is off for waypoint strategies (strips are disjoint); the force stays.
    """

    uses_waypoints = True

    def setup(self, swarm: Swarm) -> None:
        grid = swarm.world.grid
        fine = grid.fine
        n = swarm.n_drones
        r_f = swarm.params.sensing.footprint_radius_m
        ii, jj = np.nonzero(grid.flyable)
        x0 = fine.origin_m[0] + ii.min() * fine.cell_m
        x1 = fine.origin_m[0] + (ii.max() + 1) * fine.cell_m
        y0 = fine.origin_m[1] + jj.min() * fine.cell_m
        y1 = fine.origin_m[1] + (jj.max() + 1) * fine.cell_m
        width = (x1 - x0) / n
        lo_y, hi_y = y0, y1  # lanes run edge to edge (metrics.md §7: 4 lanes of 800 m)
        self.paths: list[FloatArray] = []
        self.closed = np.zeros(n, dtype=bool)
        for a in range(n):
            s0 = x0 + a * width
            n_lanes = max(1, int(np.ceil(width / (2 * r_f) - 1e-9)))
            xs = np.minimum(s0 + r_f + 2 * r_f * np.arange(n_lanes), s0 + width - r_f)
            xs = np.maximum(xs, s0 + min(r_f, width / 2))
            pts = []
            for lane, x in enumerate(xs):
                ys = (lo_y, hi_y) if lane % 2 == 0 else (hi_y, lo_y)
                pts.extend([(x, ys[0]), (x, ys[1])])
            self.paths.append(np.asarray(pts, dtype=np.float64))
            self.closed[a] = n_lanes % 2 == 0 and n_lanes > 1
        self.index = np.full(n, -1, dtype=np.int64)  # waypoint being flown to (-1 not started)
        self.step_dir = np.ones(n, dtype=np.int64)  # +1 / -1 along the list (back-and-forth)
        self.resume_m = np.full((n, 2), np.nan)  # where the pattern was left for an exchange

    def _advance(self, a: int) -> int:
        path = self.paths[a]
        m = len(path)
        k = int(self.index[a])
        if k < 0:  # first waypoint: the start of lane 0
            return 0
        if m == 1:
            return 0
        if self.closed[a]:
            return (k + 1) % m
        nxt = k + int(self.step_dir[a])
        if nxt < 0 or nxt >= m:
            self.step_dir[a] *= -1
            nxt = k + int(self.step_dir[a])
        return nxt

    def waypoints(self, swarm: Swarm, agents: IntArray) -> FloatArray:
        out = np.empty((len(agents), 2))
        for r, a in enumerate(np.asarray(agents, dtype=np.int64)):
            a = int(a)
            if np.isfinite(self.resume_m[a, 0]):  # back at the exit point: continue
                self.resume_m[a] = np.nan
                out[r] = self.paths[a][max(int(self.index[a]), 0)]
                continue
            self.index[a] = self._advance(a)
            out[r] = self.paths[a][self.index[a]]
        return out

    def on_return(self, swarm: Swarm, agents: IntArray, p_hat_m: FloatArray) -> None:
        self.resume_m[np.asarray(agents, dtype=np.int64)] = p_hat_m

    def on_resume(self, swarm: Swarm, agents: IntArray) -> FloatArray | None:
        a = np.asarray(agents, dtype=np.int64)
        out = self.resume_m[a].copy()
        for r, ag in enumerate(a):  # never left the pattern (started on the ground): waypoint
            if not np.isfinite(out[r, 0]):
                out[r] = self.paths[int(ag)][max(int(self.index[ag]), 0)]
        return out

    def choose(self, swarm: Swarm, ctx: DecisionContext, u_tie: FloatArray) -> Choice:
        """Not used (waypoint strategy); keeps the goal."""
        d = len(ctx.agent)
        return Choice(np.full(d, -1, dtype=np.int64), None, None, np.zeros(d, dtype=bool))
