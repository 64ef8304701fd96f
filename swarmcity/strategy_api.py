"""The Strategy interface: what the swarm calls on a goal selector (spec algorithm.md §3, §13).

This is the stable contract for strategies written outside the package (``swarmcity run
--strategy my_strategy.py:MyStrategy``, see docs/guide.md "Your own strategy"). The swarm
calls, in this order:

1. ``adjust_params(params)`` once, before anything is built (return the parameters to fly);
2. ``setup(swarm)`` once the swarm exists (allocate per-run state);
3. every map epoch (T_b = 0.5 s), ``on_epoch(swarm, delivered)`` after message processing;
4. at every decision round, ``choose(swarm, ctx, u_tie)`` for the D deciding agents, or, for a
   strategy with ``uses_waypoints``, ``waypoints(swarm, agents)``;
5. ``on_return`` / ``on_resume`` around each battery exchange.

One optional member: ``uses_layers`` (default True, as in :class:`BaseStrategy`). A strategy
whose ``choose`` never reads the task pheromone layers (``ctx.coarse``: P, L1, L2) sets it to
False; the swarm then neither diffuses nor consumes those layers (the costliest map work,
per map owner), and the log holds only the detection source fields S2 (which the metrics
use). ``ctx.coarse`` is then empty.

A strategy is instantiated with no arguments, once per run. :class:`BaseStrategy` gives every
method but ``choose`` a neutral default; subclass it and write ``choose``.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from swarmcity.behaviours import DecisionContext
from swarmcity.params import SwarmParams

if TYPE_CHECKING:  # typing only: the swarm imports the strategies, never the reverse
    from swarmcity.swarm import Swarm

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = ["BaseStrategy", "Choice", "Strategy", "missing_members"]


@dataclasses.dataclass(frozen=True)
class Choice:
    """Result of one vectorised decision round for D agents.

    idx: (D,) chosen candidate index into MOORE, i.e. into ``ctx.cand[r]`` (-1: keep the goal);
    scores: (D, B, 8) behaviour scores or None; values: (D, 8) fused V or None (both are logged
    in the decision records when given); tie: (D,) bool, whether the choice broke a tie.
    """

    idx: IntArray
    scores: FloatArray | None
    values: FloatArray | None
    tie: BoolArray


@runtime_checkable
class Strategy(Protocol):
    """Goal-selector interface (the swarm calls exactly these members)."""

    #: Short name, e.g. "bbsva" (the log records the ``run.strategy`` string given by the user).
    name: str
    #: True for strategies that fly to waypoints in metres instead of search-cell centres
    #: (``waypoints``); the swarm then tracks ``Swarm.goal_m`` and sets ``goal_cell`` to the
    #: cell holding the waypoint (broadcasts, B2 of the others). False for every cell selector.
    uses_waypoints: bool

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
        """Choose among ctx.cand (D, 8, 2) where ctx.valid; u_tie (D,) U(0,1) from each
        agent's decision stream (use it to break ties: ``swarmcity.decision.argmax_ties``)."""
        ...

    def waypoints(self, swarm: Swarm, agents: IntArray) -> FloatArray:
        """Next waypoints (D, 2), m, of the due ``agents`` (D,) (waypoint strategies only)."""
        ...

    def on_return(self, swarm: Swarm, agents: IntArray, p_hat_m: FloatArray) -> None:
        """``agents`` (D,) leave the mission at p̂ (D, 2) m to exchange their battery."""
        ...

    def on_resume(self, swarm: Swarm, agents: IntArray) -> FloatArray | None:
        """Waypoints (D, 2), m, to fly to after take-off, or None (decide from the base cell)."""
        ...


_MEMBERS = (
    "name", "uses_waypoints", "adjust_params", "setup", "on_epoch", "choose", "waypoints",
    "on_return", "on_resume",
)  # fmt: skip


def missing_members(obj: object) -> list[str]:
    """The members of :class:`Strategy` that ``obj`` (a class or an instance) lacks, or whose
    methods are not callable."""
    out = []
    for m in _MEMBERS:
        if not hasattr(obj, m):
            out.append(m)
        elif m not in ("name", "uses_waypoints") and not callable(getattr(obj, m)):
            out.append(m)
    return out


class BaseStrategy:
    """Neutral defaults of every :class:`Strategy` member except ``choose``."""

    name = ""
    uses_waypoints = False
    #: Whether ``choose`` reads the task pheromone layers (module docstring); optional member.
    uses_layers = True

    def adjust_params(self, params: SwarmParams) -> SwarmParams:
        return params

    def setup(self, swarm: Swarm) -> None:
        return None

    def on_epoch(self, swarm: Swarm, delivered: BoolArray) -> None:
        return None

    def choose(self, swarm: Swarm, ctx: DecisionContext, u_tie: FloatArray) -> Choice:
        raise NotImplementedError(f"strategy {type(self).__name__} does not choose cells")

    def waypoints(self, swarm: Swarm, agents: IntArray) -> FloatArray:
        raise NotImplementedError(f"strategy {self.name!r} selects cells, not waypoints")

    def on_return(self, swarm: Swarm, agents: IntArray, p_hat_m: FloatArray) -> None:
        return None

    def on_resume(self, swarm: Swarm, agents: IntArray) -> FloatArray | None:
        return None
