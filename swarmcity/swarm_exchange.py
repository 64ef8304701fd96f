"""The swarm's goal-cell exchange after the epoch's messages (spec algorithm.md §8.3; excerpt
§12.4.3): coincident goals and capture, their events. Part of :class:`swarmcity.swarm.Swarm`."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarmcity.avoidance import capture_step, coincident_step
from swarmcity.exchange_rules import exchange_idle
from swarmcity.modes import SURVEY as _SURVEY

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]


class SwarmExchange:
    """Goal exchange of :class:`swarmcity.swarm.Swarm` (SURVEY agents only)."""

    def _goal_exchange(self, delivered: BoolArray) -> None:
        """Goal-cell exchange after message processing, SURVEY agents only (spec §8.3)."""
        ap = self.params.avoidance
        if not (ap.enabled and ap.exchange) or self.n_drones < 2:
            return
        if self._waypoints:  # lanes are disjoint strips; swapping cells has no meaning there
            return
        kn = self.knowledge
        surv = self.mode == _SURVEY
        if not surv.any():  # (no SURVEY agent: surv.sum() < 1)
            return
        est = self.est_xy_m
        if exchange_idle(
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
            self._pair_rec,
        ):
            # with no delivered coincident goal and no running T_c timer the coincident-goal
            # rules change nothing; with no SURVEY agent having a usable neighbour within R_r
            # there is no conflict, hence no capture (spec §8.3)
            return
        self._exchange_rules(delivered, surv, est)

    def _exchange_rules(self, delivered: BoolArray, surv: BoolArray, est: FloatArray) -> None:
        """The goal exchange rules (spec §8.3) in the fused kernels (swarmcity.ticks
        ``coincident_rules``, then ``capture_rules`` with this epoch's forecast): goals, lists,
        timers, redecisions and events. delivered (N, N) ``[sender, receiver]``, surv (N,),
        est (N, 2) m."""
        p = self.params
        ap = p.avoidance
        kp = p.knowledge
        kn = self.knowledge
        grid = self.world.grid
        n = self.n_drones
        q, ok, nxt = kn.neighbours(self.t_s, np.arange(n), kp.t_stale_s, kp.extrapolate_max_s)
        ex = self._exch
        old = self.goal_cell.copy()
        co, first = coincident_step(
            old, nxt, kn.nb_exch, np.ascontiguousarray(delivered, dtype=bool), ex, surv,
            self.t_s, ap,
        )  # fmt: skip
        self._exch = co.state
        for a in np.flatnonzero(co.took).tolist():
            self._set_goal_from_p(a, co.goal[a], est[a])
            self._emit_exchange(a, "take", int(first[a]), old[a], co.goal[a])
        red = np.flatnonzero(co.redecide & surv)
        if red.size:
            self._decide(red, centre=grid.cell_of(est[red]), exclude=self.goal_cell[red].copy())
            for a in red:
                self._emit_exchange(int(a), "redecide", -1, old[a], self.goal_cell[a])
        # capture (rules 1-4), with this epoch's forecast
        cap, n_cap = capture_step(
            np.ascontiguousarray(est, dtype=np.float64),
            np.ascontiguousarray(self.vel_m_s, dtype=np.float64),
            np.ascontiguousarray(self.goal_cell, dtype=np.int64), q, kn.nb_v, nxt, ok,
            self._exch, surv & ~co.took & ~co.redecide, self._pair_rec,
        )  # fmt: skip
        self._exch = cap.state
        if not n_cap:
            return
        for a in np.flatnonzero(cap.captured).tolist():
            prev_goal = self.goal_cell[a].copy()
            self._set_goal_from_p(a, cap.goal[a], est[a])
            self._emit_exchange(a, "capture", int(cap.partner[a]), prev_goal, cap.goal[a])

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
