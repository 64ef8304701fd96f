"""The swarm's epoch (spec algorithm.md §5.3, §6.2-§6.4, §10): position errors, the quantised
messages with their accepted detection sources, delivery, neighbour tables, the map update,
the avoidance gate. Part of :class:`swarmcity.swarm.Swarm` (state in ``Swarm.__init__``)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarmcity.footprints import footprint_union
from swarmcity.forces import avoid_gate
from swarmcity.knowledge import suppress_senders_nb
from swarmcity.layers import epoch_update
from swarmcity.modes import LOST as _LOST
from swarmcity.modes import SURVEY as _SURVEY
from swarmcity.radio import (
    MAX_NIBBLE,
    MAX_SOURCES,
    delivery_mask,
    position_error_step,
    quantise_position,
    quantise_velocity,
)
from swarmcity.world import Detections

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]


class SwarmEpoch:
    """Epoch of :class:`swarmcity.swarm.Swarm`: sense, compose, deliver, update the maps."""

    def epoch(self, t_s: float, detections: Detections) -> None:
        """Sense, compose, deliver and process the epoch-k messages; update maps (§5.3);
        goal-cell exchange (§8.3)."""
        p = self.params
        self.t_s = float(t_s)
        self._apply_failures()
        self._err_m = position_error_step(self._err_m, p.faults, self.epoch_s, self._rng_err)
        est = self.est_xy_m
        xy_q = quantise_position(est, self.pos_step_m)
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
        # owners that received the same drones' footprints share one union (one array object,
        # which epoch_update also reuses per distinct input): with lossless radio every owner.
        # A strategy that reads no layer has none (build_layers ``diffusing``): no union needed.
        unions: dict[bytes, IntArray] = {}
        no_cells = np.zeros(0, dtype=np.int64)
        for m in range(kn.n_owners):
            rcv = kn.receiver_of(m)
            if not lay.defs:
                f_k.append(no_cells)
            else:
                who = delivered[:, rcv] & self.broadcast_sensing
                key = np.packbits(who).tobytes()
                if (cells_k := unions.get(key)) is None:
                    cells_k = unions[key] = footprint_union(grid.fine, xy_q, r_f, who)
                f_k.append(cells_k)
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
        rows_mask = np.empty(n, dtype=bool)
        avoid_gate(
            kn.nb_xy, kn.nb_v, kn.nb_t, kn.nb_mode, np.ascontiguousarray(est, dtype=np.float64),
            float(self.t_s), self._pair_rec,
            float(2.0 * p.control.speed_cap * v_n * self.epoch_s), rows_mask,
            np.ascontiguousarray(self.true_xy_m, dtype=np.float64), self.mode,
        )  # fmt: skip
        self._avoid_rows = np.flatnonzero(rows_mask)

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
        """The suppression part of ``_accept_sources`` (spec §4.2, §6.2): per kind, the
        detections grouped by sender with one stable sort (each sender's rows in their order);
        a detection is accepted unless a source lies within R_cars in the last Δt_cars
        (``knowledge.suppress_senders_nb``, every sender in one call); accepted sources join
        the sender's FIFO."""
        kn = self.knowledge
        sensing = np.ascontiguousarray(self.sensing, dtype=np.bool_)
        est = np.ascontiguousarray(est, dtype=np.float64)
        for kind, task in ((0, self.params.layers.traffic), (1, self.params.layers.pedestrians)):
            idx = np.flatnonzero(det.kind == kind)
            if not idx.size:
                continue
            d_k = det.drone[idx]
            order = np.argsort(d_k, kind="stable")
            rows = idx[order]
            acc_s, acc_xy, kn.sup_start[kind], kn.sup_t[kind], kn.sup_xy[kind] = (
                suppress_senders_nb(
                    est,
                    np.ascontiguousarray(det.rel_xy_m[rows], dtype=np.float64),
                    np.ascontiguousarray(d_k[order], dtype=np.int64),
                    sensing,
                    kn.sup_start[kind],
                    kn.sup_t[kind],
                    kn.sup_xy[kind],
                    self.t_s,
                    self.t_s - task.dt_cars_s,
                    task.r_cars_m * task.r_cars_m,
                )
            )
            pending = self._pending
            for s, xy in zip(acc_s.tolist(), acc_xy.tolist(), strict=True):
                pending[s][kind].append((xy[0], xy[1]))
