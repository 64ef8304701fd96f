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
- ``sweep``: N vertical strips of search-cell columns, one per drone, flown boustrophedon
  (lanes one search cell apart; see the module note in the report).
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
from swarmcity.params import SwarmParams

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

    def adjust_params(self, params: SwarmParams) -> SwarmParams:
        return params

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


def _fused_choice(ctx: DecisionContext, u_tie: FloatArray) -> Choice:
    """BB-SvA choice by the fused numba kernel (swarmcity.fastscore), bit-identical."""
    d = len(ctx.agent)
    co = ctx.coarse
    scores = np.empty((d, 6, 8))
    values = np.empty((d, 8))
    idx = np.empty(d, dtype=np.int64)
    tie = np.empty(d, dtype=bool)
    lay = ctx.layers
    kappa = np.array([0.0, lay.traffic.kappa, lay.pedestrians.kappa])
    bp = ctx.params
    _fastscore.score_fuse(
        ctx.owner, ctx.task, ctx.goal, ctx.prev, ctx.has_prev, ctx.cand, ctx.valid,
        ctx.c_goal_m, ctx.c_cand_m, np.ascontiguousarray(ctx.nbr_q_m), ctx.nbr_ok,
        np.ascontiguousarray(ctx.nbr_next),
        co.get("environment/P", _DUMMY_MAP), co.get("traffic/L1", _DUMMY_MAP),
        co.get("traffic/L2", _DUMMY_MAP), co.get("pedestrians/L1", _DUMMY_MAP),
        co.get("pedestrians/L2", _DUMMY_MAP), kappa, ctx.d_inv_cell_m, ctx.valid_cells,
        ctx.ff_offsets, np.ascontiguousarray(ctx.u_random), float(bp.d_r_m), int(bp.n_s),
        float(bp.d_b_m), normalise_weights(np.asarray(bp.weights)),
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
    """Boustrophedon over vertical strips of search-cell columns, one strip per drone."""

    def setup(self, swarm: Swarm) -> None:
        ni, _ = swarm.world.grid.shape
        n = swarm.n_drones
        edges = np.linspace(0, ni, n + 1).round().astype(np.int64)
        self.lo = edges[:-1]
        self.hi = np.maximum(edges[1:], self.lo + 1)
        self.dir_j = np.ones(n, dtype=np.int64)

    def choose(self, swarm: Swarm, ctx: DecisionContext, u_tie: FloatArray) -> Choice:
        d = len(ctx.agent)
        nj = swarm.world.grid.shape[1]
        idx = np.full(d, -1, dtype=np.int64)
        for r, a in enumerate(ctx.agent):
            i, j = ctx.goal[r]
            lo, hi = self.lo[a], self.hi[a] - 1
            if i < lo or i > hi:  # go towards the strip
                target = np.array([np.clip(i, lo, hi), j])
            else:
                jn = j + self.dir_j[a]
                if 0 <= jn < nj:
                    target = np.array([i, jn])
                else:
                    self.dir_j[a] *= -1
                    ni_ = i + 1 if i < hi else lo
                    target = np.array([ni_, j])
            delta = np.clip(target - ctx.goal[r], -1, 1)
            match = np.flatnonzero(np.all(MOORE == delta, axis=1))
            if match.size and ctx.valid[r, match[0]]:
                idx[r] = match[0]
            else:
                ok = np.flatnonzero(ctx.valid[r])
                idx[r] = ok[0] if ok.size else -1
        return Choice(idx, None, None, np.zeros(d, dtype=bool))
