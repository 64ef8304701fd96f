"""The swarm's control tick (spec algorithm.md §10): decisions due, reference velocities, the
collision force, the vehicle model, energy and the mode logic of §9, failures, and their events.
Part of :class:`swarmcity.swarm.Swarm`."""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from swarmcity import ticks as _ticks
from swarmcity.avoidance import clear_lists
from swarmcity.battery import (
    BatteryState,
    battery_step,
    queue_targets,
)
from swarmcity.control import approach_velocity, carrot_velocity, drive, pid_reset
from swarmcity.forces import rows_forces
from swarmcity.models import VehicleState, hold
from swarmcity.modes import LANDED as _LANDED
from swarmcity.modes import LOST as _LOST
from swarmcity.modes import QUEUED as _QUEUED
from swarmcity.modes import RETURN as _RETURN
from swarmcity.modes import Mode

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

_MODE_NAMES = {int(m): m.name for m in Mode}


class SwarmTick:
    """Control tick of :class:`swarmcity.swarm.Swarm`."""

    def step(self) -> None:
        """Advance all drones one control tick (spec §10): decisions due, reference velocities,
        the collision force, the vehicle model, energy and the mode logic of §9, failures.

        One implementation for every vehicle and battery model: the kernels of
        :mod:`swarmcity.ticks` compute the decision test and the velocity commands; model PM is
        stepped in the kernel (``integrate_pm``), the others by ``control.drive``; with PM and
        the battery model ``time`` the plain drain is taken in the kernel too (``fused_battery``)
        and the full battery logic (:meth:`_battery`) runs only when some agent is in a battery
        mode, starts a return or is depleted; otherwise it runs every tick. The reference
        velocities of QUEUED agents (and then of RETURN agents) come from the numpy functions of
        :mod:`swarmcity.control` and ``battery.queue_targets``.
        """
        vs = self._vs
        err = self._err_m
        n = self.n_drones
        rec = self._tick_rec
        mode = self.mode
        n_due, n_surv, n_ret, n_que = _ticks.due_decisions(
            vs.pos_m, err, self.goal_cell, self.goal_m, self.leg_start_m, self.has_prev, mode,
            rec, self._due_buf, self._active_buf,
        )  # fmt: skip
        p = self.params
        if n_due:  # (clear_lists and flatnonzero keep no reference to the buffer)
            due_mask = self._due_buf
            self._exch = clear_lists(self._exch, due_mask)
            self._decide(np.flatnonzero(due_mask))
        vref = self._zero_force
        active = self._active_buf  # is_sensing(mode), the modes that fly, avoid and sense
        n_active = n_surv + n_ret + n_que  # (active.sum())
        # with RETURN but no QUEUED agents, the kernel flies the RETURN carrot towards the
        # base centre itself (queue_targets' RETURN rows; the same float operations)
        ret_carrot = n_que == 0
        if n_que:  # reference velocities of RETURN / QUEUED agents (spec §9)
            est = vs.pos_m + err
            cp = p.control
            v_n = p.motion.speed_m_s
            vref = np.zeros((n, 2))
            targets, _ = queue_targets(mode, self._bat, est, self.world.bases_xy_m, p.battery)
            if n_ret:  # straight leg with path tracking (spec §9 "returning")
                ret = mode == _RETURN
                vref[ret] = carrot_velocity(
                    est[ret], self.leg_start_m[ret], targets[ret], v_n, cp.alpha_t_per_m
                )
            que = mode == _QUEUED  # ring slot or pad (design choice: go-to-point, slow-down)
            vref[que] = approach_velocity(est[que], targets[que], v_n, cp.slow_radius_m)
        force_rows = self._no_rows  # the agents with a collision force, and F_A (R, 2)
        force = self._zero_force
        if p.avoidance.enabled and n > 1 and n_active > 1:  # forecast + force (spec §8.1-§8.2)
            rows, f_a = self._avoid(vs.pos_m + err, active)
            if rows.size >= 2:
                force_rows = np.ascontiguousarray(rows, dtype=np.int64)
                force = f_a
        v_cmd = np.empty((n, 2))
        pos = np.empty((n, 2))
        vel = np.empty((n, 2))
        charge = np.empty(n)
        flag = _ticks.motion_tick(
            vs.pos_m, vs.vel_m_s, err, self.goal_cell, self.goal_m, self.leg_start_m, mode,
            ret_carrot, self._bat.target_base, vref, force_rows, force, self._bat.charge,
            self.world.bases_xy_m, rec, v_cmd, pos, vel, charge,
        )  # fmt: skip
        new_leg = self._new_leg
        self._new_leg = np.zeros(n, dtype=bool)
        still = None if n_surv == n else ~active  # LANDED / TAKEOFF / LOST: held in place
        if self._pm:
            self._vs = VehicleState(pos, vel, vs.fifo, vs.t_turn_s, vs.dpsi_rad, vs.heading_rad)
        else:
            self._vs, self._pid = drive(
                self._model, vs, self._pid, v_cmd, self.control_dt_s, p.control, new_leg
            )
            self._pid_clear = False
            if still is not None and still.any():  # velocity 0, position kept
                kept = np.where(still[:, None], vs.pos_m, self._vs.pos_m)
                self._vs = dataclasses.replace(hold(self._vs, still), pos_m=kept)
        # PID reset of held agents (a no-op, skipped, while every PID row holds the reset value)
        if still is not None and not self._pid_clear and still.any():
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

    def _goal_xy(self) -> FloatArray:
        """(N, 2) goal points, m: c(g), or the metre waypoint of a waypoint strategy."""
        c_g = self.world.grid.cell_centre(self.goal_cell)
        if self._waypoints:
            wp = np.isfinite(self.goal_m[:, 0])
            c_g[wp] = self.goal_m[wp]
        return c_g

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
        """Forecast and force (``forces.rows_forces``) among the agents ``rows`` (R,) with the
        neighbour tables of ``Knowledge.neighbours``: (F_A (R, 2), conflict
        (R, R), number of conflicting pairs). est (N, 2) position estimates, active (N,)
        agents that avoid."""
        kn = self.knowledge
        n = len(rows)
        f = np.empty((n, n, 2))
        conflict = np.empty((n, n), dtype=bool)
        n_conf = rows_forces(
            np.ascontiguousarray(rows, dtype=np.int64),
            np.ascontiguousarray(est, dtype=np.float64),
            np.ascontiguousarray(self.vel_m_s, dtype=np.float64),
            np.ascontiguousarray(active, dtype=bool),
            kn.nb_xy,
            kn.nb_v,
            kn.nb_t,
            kn.nb_mode,
            float(self.t_s),
            self._pair_rec,
            f,
            conflict,
            np.ascontiguousarray(self._vs.pos_m, dtype=np.float64),
            self.mode,
        )
        return f.sum(axis=1), conflict, n_conf  # Eq. 12.39, numpy's summation as the reference
