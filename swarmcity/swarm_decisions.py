"""The swarm's decision rounds (spec algorithm.md §3): candidates, neighbour tables, the
strategy's choice, the new legs and the decision records. Part of :class:`swarmcity.swarm.Swarm`."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarmcity import ticks as _ticks
from swarmcity.behaviours import DecisionContext
from swarmcity.grid import MOORE

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

_MOORE_C = np.ascontiguousarray(MOORE, dtype=np.int64)  # (8, 2) for the fused kernels


class SwarmDecisions:
    """Decision rounds of :class:`swarmcity.swarm.Swarm`."""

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
                # an index into the recorded (valid) candidates, as the record states
                "chosen": idx_l[r] if full or idx_l[r] < 0 else sum(vr[: idx_l[r]]),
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
