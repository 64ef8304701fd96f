"""Goal selectors behind one interface and a registry (spec algorithm.md §3, §13).

A run names its strategy by string: a registered name below, or user code ``file.py:Class`` /
``module:Class`` (:func:`resolve_strategy`; the interface is swarmcity.strategy_api); the swarm
never branches on it. Baselines replace only the goal selector; grids, motion, radio and metrics
stay the same.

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

``random``, ``evap``, ``kn-repel`` and ``sweep`` read no pheromone layer (``uses_layers`` False):
their runs skip the layers' diffusion and consumption and log only the S2 source fields.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from swarmcity.behaviours import BEHAVIOURS, DecisionContext, kappa_by_task
from swarmcity.decision import argmax_ties, fused_kernel, normalise_weights
from swarmcity.errors import ConfigError
from swarmcity.grid import MOORE
from swarmcity.params import BehaviourParams, LayerParams, SwarmParams
from swarmcity.plugins import is_plugin, load_object
from swarmcity.strategy_api import BaseStrategy, Choice, Strategy, missing_members

if TYPE_CHECKING:
    from swarmcity.swarm import Swarm

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "STRATEGIES",
    "BaseStrategy",
    "Choice",
    "Strategy",
    "make_strategy",
    "resolve_strategy",
    "strategy",
]

#: Registry: name -> factory.
STRATEGIES: dict[str, Callable[[], Strategy]] = {}


def strategy(name: str) -> Callable[[type], type]:
    """Class decorator registering a strategy under ``name``."""

    def deco(cls: type) -> type:
        cls.name = name
        STRATEGIES[name] = cls
        return cls

    return deco


def resolve_strategy(spec: str, field: str = "strategy") -> Callable[[], Strategy]:
    """The factory of strategy ``spec``: a registered name, or user code ``file.py:Class`` /
    ``module:Class`` (swarmcity.plugins). ConfigError (exit 2) naming ``field`` otherwise, and
    when the class lacks members of the Strategy interface (swarmcity.strategy_api)."""
    if not is_plugin(spec):
        try:
            return STRATEGIES[spec]
        except KeyError:
            known = ", ".join(sorted(STRATEGIES))
            raise ConfigError(
                "",
                field,
                f"expected one of {known}, or 'file.py:Class' / 'module:Class', got {spec!r}",
            ) from None
    obj = load_object(spec, field)
    if not callable(obj):
        raise ConfigError("", field, f"{spec!r} is not a class (got {type(obj).__name__})")
    missing = missing_members(obj)
    if missing:
        raise ConfigError(
            "",
            field,
            f"{spec!r} does not satisfy the Strategy interface "
            f"(swarmcity.strategy_api): missing {', '.join(missing)}; subclass "
            "swarmcity.strategy_api.BaseStrategy to get neutral defaults",
        )
    return obj  # type: ignore[no-any-return]


def make_strategy(spec: str) -> Strategy:
    """Instantiate strategy ``spec`` (a registered name or ``file.py:Class`` / ``module:Class``)."""
    inst = resolve_strategy(spec)()
    if not getattr(inst, "name", ""):
        inst.name = spec  # type: ignore[misc]
    return inst


_Base = BaseStrategy


@strategy("bbsva")
class BBSvA(_Base):
    """Fused behaviours (spec §3.3): the scorers of ``behaviours`` (None: the public registry
    swarmcity.behaviours.BEHAVIOURS, read at every round), weighted by
    ``params.behaviours.weights`` in registry order, argmax with random ties.

    A variant with a behaviour of its own, without touching the package::

        class MyBBSvA(BBSvA):
            behaviours = {**BEHAVIOURS, "surveillance": my_b1}
    """

    behaviours: Mapping[str, Any] | None = None

    def __init__(self) -> None:
        self._consts: tuple[BehaviourParams, LayerParams, FloatArray, FloatArray] | None = None

    def _weights_kappa(
        self, bp: BehaviourParams, lay: LayerParams
    ) -> tuple[FloatArray, FloatArray]:
        """(normalised weights, kappa (3,)), recomputed only when a params object changes."""
        c = self._consts
        if c is None or c[0] is not bp or c[1] is not lay:
            c = self._consts = (bp, lay, normalise_weights(bp.weights), kappa_by_task(lay))
        return c[2], c[3]

    def choose(self, swarm: Swarm, ctx: DecisionContext, u_tie: FloatArray) -> Choice:
        reg = BEHAVIOURS if self.behaviours is None else self.behaviours
        scorers = tuple(reg.values())
        w, kappa = self._weights_kappa(ctx.params, ctx.layers)
        if len(w) != len(scorers):
            raise ConfigError(
                "", "behaviours.weights",
                f"{len(w)} weights for {len(scorers)} behaviours ({', '.join(reg)})",
            )  # fmt: skip
        scores, values, idx, tie = fused_kernel(scorers)(ctx, w, kappa, u_tie)
        return Choice(idx, scores, values, tie)


@strategy("random")
class RandomWalk(_Base):
    """Uniform among the valid cells of N8(g) (the same as w6 = 1)."""

    uses_layers = False

    def choose(self, swarm: Swarm, ctx: DecisionContext, u_tie: FloatArray) -> Choice:
        v = np.where(ctx.valid, ctx.u_random, -np.inf)
        idx, tie = argmax_ties(v, u_tie)
        return Choice(idx, None, v, tie)


@strategy("greedy")
class Greedy(BBSvA):
    """Conscientious reactive: B1 alone on age-equivalent layers (spec §13), updated every
    epoch (without diffusion there is no stability limit, and a longer step would leave the
    ages up to the step behind)."""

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
        lay = dataclasses.replace(lay, environment=env, max_step_epochs=1, **road)
        w = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        beh = dataclasses.replace(params.behaviours, weights=w)
        return dataclasses.replace(params, layers=lay, behaviours=beh)


class _Marked(_Base):
    """EVAP marker per search cell and map owner (spec §13, after [CH07])."""

    uses_layers = False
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
    uses_layers = False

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
