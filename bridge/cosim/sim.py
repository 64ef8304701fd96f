"""The co-simulation loop: one documented order per epoch, integer ticks, everything logged.

Order of one epoch ``k`` at ``t_k = k * T_b`` (the bridge owns the clock,
:mod:`bridge.cosim.clock`):

1. **Traffic**: ``frame = traffic.advance(t_k)`` (live SUMO or a replay), then
   :func:`~bridge.log.topics.quantise_frame` so that live and replay give identical frames.
   Car emissions of the frame feed the pollution field over ``[t_k, t_k + T_b)``.
2. **Sense**: footprints of the airborne, sensing drones at their true positions at ``t_k``
   give camera detections (cars, pedestrians) and environment samples at ``t_k``.
3. **Swarm epoch**: ``swarm.epoch(t_k, detections)``: broadcasts of epoch ``k`` are composed,
   delivered (faults applied) and processed; the pheromone maps are updated (integrated from
   ``t_{k-1}`` to ``t_k``, consumed under the footprints, detection sources added).
4. **Metrics and log** at ``t_k``: window efficiencies and information age from truth; every
   topic that is due.
5. **Control ticks**: ``T_b / dt_c`` calls of ``swarm.step()`` move the drones to ``t_{k+1}``
   (decisions due, path tracking, avoidance, control, dynamics, batteries).

Lags: detections at ``t_k`` come from object positions at ``t_k`` and drone positions at ``t_k``;
they enter the maps at ``t_k`` and influence decisions from ``t_k`` onward (the first control
tick after the epoch). Decisions between ``t_k`` and ``t_{k+1}`` read the maps of ``t_k``. The
log's ``/swarm/state`` at ``t_k`` is the state *before* the control ticks of epoch ``k``.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bridge.cosim.clock import Clock
from bridge.cosim.sensors import KIND_CAR, KIND_PEDESTRIAN, camera_hits
from bridge.log import topics as T
from bridge.log.writer import LogWriter
from bridge.traffic.protocol import TrafficFrame, TrafficSource
from swarmcity.ages import AgeTracker
from swarmcity.efficiency import WindowEfficiency
from swarmcity.health import HealthTracker, RunHealth
from swarmcity.modes import Mode
from swarmcity.swarm import Detections, Swarm, World, footprint_union

FloatArray = NDArray[np.float64]

#: Tasks whose score is the window efficiency of an object kind.
WINDOW_TASKS = {"traffic": "cars", "pedestrians": "pedestrians"}


class IdTable:
    """Interns string object ids as dense integers (first seen, first numbered)."""

    def __init__(self) -> None:
        self._ids: dict[str, int] = {}

    def codes(self, ids: tuple[str, ...]) -> NDArray[np.int64]:
        """Integer codes (n,) of ``ids``, adding new ones."""
        table = self._ids
        get = table.get
        codes = [get(i) for i in ids]
        if None in codes:  # new ids: number them in order of first appearance
            for k, i in enumerate(ids):
                if codes[k] is None:
                    codes[k] = table.setdefault(i, len(table))
        return np.array(codes, dtype=np.int64).reshape(-1)


@dataclass
class RunStats:
    """What the run prints at the end."""

    t_s: float = 0.0
    epochs: int = 0
    wall_s: float = 0.0
    detections: dict[str, int] = field(default_factory=lambda: {"car": 0, "pedestrian": 0})
    battery_exchanges: int = 0
    losses: int = 0
    teleports: int = 0
    #: per-object traffic calls that failed (that object skipped; the run went on)
    traffic_object_errors: int = 0
    #: object-frames left out of the truth because SUMO gave no valid position (teleporting)
    traffic_invalid_positions: int = 0
    efficiency: dict[str, float] = field(default_factory=dict)
    #: the figures of the run's warnings (swarmcity.health), filled at the end (None: no swarm)
    health: RunHealth | None = None


@dataclass
class CoSimulation:
    """One run: a clock, a traffic source (or none), a swarm (or none), the environment, a log.

    Attributes:
        clock: tick arithmetic.
        world: the swarm's world (grid, masks, bases).
        swarm: the swarm, or None for ``--drones 0``.
        traffic: a traffic source, or None (plain area).
        environment: the truth fields (``city.environment.Environment``), or None.
        log: the open writer.
        task: the run's task (traffic, pedestrians, environment, surveillance).
        footprint_radius_m: camera footprint R_f, metres.
        p_det: detection probability.
        rng_detect: the detection stream.
        initial_age_s: (nx, ny) initial information ages for the age metric.
        a_min_s: ideal age a_min, seconds (for E = a_min / mean age).
        window_s: window of the window efficiency, seconds.
    """

    clock: Clock
    world: World
    swarm: Swarm | None
    traffic: TrafficSource | None
    environment: Any
    log: LogWriter
    task: str
    footprint_radius_m: float
    p_det: float
    rng_detect: np.random.Generator
    initial_age_s: FloatArray
    a_min_s: float
    window_s: float = 30.0
    stats: RunStats = field(default_factory=RunStats)

    def __post_init__(self) -> None:
        self._ids = {"car": IdTable(), "pedestrian": IdTable()}
        self._windows = {"cars": WindowEfficiency(self.window_s)}
        self._windows["pedestrians"] = WindowEfficiency(self.window_s)
        self._ages = AgeTracker(self.world.grid.flyable, self.initial_age_s)
        self._age_sum = 0.0
        self._age_n = 0
        self._win_age_sum = 0.0
        self._win_age_n = 0
        self._mode_names = tuple(m.name for m in Mode)
        self._task_key: bytes | None = None
        self._task_tuple: tuple[str, ...] = ()
        # Mission time 0 is the source's time when the run starts (live SUMO has already made
        # its first step to insert the cars); frames are re-stamped with mission time, so a
        # replay of this log is indexed by mission time.
        self._traffic_t0_s = float(getattr(self.traffic, "time_s", 0.0) or 0.0)
        sw = self.swarm
        self._health = (
            None
            if sw is None
            else HealthTracker(
                self.world.road, self.world.grid.dl_m, sw.n_drones, self.footprint_radius_m,
                sw.params.motion.speed_m_s,
            )
        )  # fmt: skip

    # ------------------------------------------------------------------ the loop
    def run(self, on_epoch: Callable[[int, float], None] | None = None) -> RunStats:
        """Run every epoch of the mission; ``on_epoch(k, t_s)`` is called after each one."""
        wall0 = time.perf_counter()
        n_epochs = self.clock.n_epochs
        for k in range(n_epochs):
            t_s = self.clock.epoch_time_s(k)
            self._epoch(t_s)
            self.stats.epochs = k + 1
            self.stats.t_s = t_s + self.clock.epoch_s
            self.stats.wall_s = time.perf_counter() - wall0
            if on_epoch is not None:
                on_epoch(k, t_s)
        self._finish(self.clock.epoch_time_s(n_epochs))
        self.stats.wall_s = time.perf_counter() - wall0
        return self.stats

    def _epoch(self, t_s: float) -> None:
        frame = self._traffic(t_s)
        swarm = self.swarm
        if swarm is not None:
            xy = swarm.true_xy_m.copy()
            sensing = swarm.sensing.copy()
        else:
            xy = np.zeros((0, 2))
            sensing = np.zeros(0, dtype=bool)
        cars = camera_hits(
            xy, sensing, frame.vehicle_xy_m, self.footprint_radius_m, self.p_det, self.rng_detect
        )
        peds = camera_hits(
            xy, sensing, frame.person_xy_m, self.footprint_radius_m, self.p_det, self.rng_detect
        )
        if swarm is not None:
            det = Detections(
                drone=np.concatenate([cars.drone, peds.drone]),
                kind=np.concatenate(
                    [
                        np.full(len(cars), KIND_CAR, dtype=np.int8),
                        np.full(len(peds), KIND_PEDESTRIAN, dtype=np.int8),
                    ]
                ),
                rel_xy_m=np.concatenate(
                    [
                        frame.vehicle_xy_m[cars.obj] - xy[cars.drone],
                        frame.person_xy_m[peds.obj] - xy[peds.drone],
                    ]
                ).reshape(-1, 2),
            )
            swarm.epoch(t_s, det)
        self._metrics(t_s, frame, xy, sensing, cars.obj, peds.obj)
        self._log(t_s, frame, xy, sensing, cars, peds)
        if swarm is not None:
            for _ in range(self.clock.ticks_per_epoch):
                swarm.step()
            self._events()

    def _traffic(self, t_s: float) -> TrafficFrame:
        if self.traffic is None:
            return TrafficFrame(t_s=t_s)
        frame = self.traffic.advance(t_s + self._traffic_t0_s)
        frame = T.quantise_frame(dataclasses.replace(frame, t_s=t_s))
        self.stats.teleports += frame.teleports
        self.stats.traffic_object_errors = int(getattr(self.traffic, "object_errors", 0))
        self.stats.traffic_invalid_positions = int(getattr(self.traffic, "invalid_positions", 0))
        if self.environment is not None and frame.n_vehicles:
            self.environment.add_emissions(
                frame.vehicle_xy_m, frame.vehicle_nox_mg_s, self.clock.epoch_s
            )
        return frame

    # ------------------------------------------------------------------ metrics
    def _metrics(
        self,
        t_s: float,
        frame: TrafficFrame,
        xy: FloatArray,
        sensing: NDArray[np.bool_],
        car_obj: NDArray[np.int64],
        ped_obj: NDArray[np.int64],
    ) -> None:
        car_codes = self._ids["car"].codes(frame.vehicle_ids)
        ped_codes = self._ids["pedestrian"].codes(frame.person_ids)
        done_cars = self._windows["cars"].update(t_s, car_codes, np.unique(car_codes[car_obj]))
        self._windows["pedestrians"].update(t_s, ped_codes, np.unique(ped_codes[ped_obj]))
        # the same cells as swarmcity.grid.footprint_cells(fine, xy[sensing], R_f), through the
        # swarm's footprint union (sorted unique flat indices)
        cells = footprint_union(self.world.grid.fine, xy, self.footprint_radius_m, sensing)
        self._ages.observe(t_s, cells, sorted_unique=True)
        if self._health is not None and self.swarm is not None:
            mode = self.swarm.mode
            airborne = (mode != Mode.LANDED) & (mode != Mode.LOST)
            self._health.observe(xy, sensing, airborne, cells, self.clock.epoch_s)
        mean_age = self._ages.mean_age(t_s)
        self._win_age_sum += mean_age
        self._win_age_n += 1
        if t_s >= 5.0 * self.a_min_s:
            self._age_sum += mean_age
            self._age_n += 1
        if len(done_cars.eta):
            self._write_windows(t_s, done_cars)

    def _write_windows(self, t_s: float, done_cars: Any) -> None:
        """One ``/metrics`` record per window that has just closed (cars and pedestrians share
        the window edges, since both are updated at every sensing instant)."""
        peds = self._windows["pedestrians"].series
        ped_eta = dict(zip(np.round(peds.start_s, 6).tolist(), peds.eta.tolist(), strict=True))
        w = self.window_s
        for i in range(len(done_cars.eta)):
            start = float(done_cars.start_s[i])
            k = round(start / w)
            values: dict[str, float | None] = {
                "eta_cars": _f(done_cars.eta[i]),
                "present_cars": float(done_cars.n_present[i]),
                "observed_cars": float(done_cars.n_observed[i]),
                "eta_pedestrians": _f(ped_eta.get(round(start, 6), float("nan"))),
                "max_age_s": self._ages.max_age(t_s),
            }
            if self._win_age_n:
                mean_age = self._win_age_sum / self._win_age_n
                values["mean_age_s"] = mean_age
                values["E"] = self.a_min_s / mean_age if mean_age > 0 else None
            self._win_age_sum = 0.0
            self._win_age_n = 0
            self.log.write_metrics(T.MetricsWindow(t_s, k, start, start + w, values))

    # ------------------------------------------------------------------ logging
    def _log(
        self,
        t_s: float,
        frame: TrafficFrame,
        xy: FloatArray,
        sensing: NDArray[np.bool_],
        cars: Any,
        peds: Any,
    ) -> None:
        log = self.log
        if self.traffic is not None:
            log.write_traffic(frame)
        swarm = self.swarm
        if swarm is None:
            # No swarm (--drones 0): empty state and detections still mark the sensing instants,
            # so the analysis scores the run (at 0) from the log alone.
            log.write_state(_empty_state(t_s))
            log.write_detections(T.Detections.empty(t_s))
            self._log_truth_env(t_s)
            return
        n = swarm.n_drones
        task_names = self._task_names(swarm)
        log.write_state(
            T.SwarmState(
                t_s=t_s,
                drone_id=np.arange(n, dtype=np.int64),
                xy_m=xy,
                est_xy_m=swarm.est_xy_m.copy(),
                v_m_s=swarm.vel_m_s.copy(),
                mode=swarm.mode.astype(np.int64),
                charge=swarm.charge.copy(),
                goal_ij=swarm.goal_cell.astype(np.int64),
                task=task_names,
                sensing=sensing,
            )
        )
        est = swarm.est_xy_m
        drones = np.concatenate([cars.drone, peds.drone])
        true_xy = np.concatenate(
            [frame.vehicle_xy_m[cars.obj], frame.person_xy_m[peds.obj]]
        ).reshape(-1, 2)
        kinds = ("car",) * len(cars) + ("pedestrian",) * len(peds)
        ids = tuple(frame.vehicle_ids[i] for i in cars.obj) + tuple(
            frame.person_ids[i] for i in peds.obj
        )
        types = tuple(frame.vehicle_type[i] for i in cars.obj) + ("person",) * len(peds)
        colours = np.concatenate(
            [frame.vehicle_colour[cars.obj], np.zeros((len(peds), 3), dtype=np.uint8)]
        ).reshape(-1, 3)
        log.write_detections(
            T.Detections(
                t_s=t_s,
                drone=drones.astype(np.int64),
                kind=kinds,
                object_id=ids,
                type=types,
                colour=colours,
                true_xy_m=true_xy,
                mapped_xy_m=est[drones] + (true_xy - xy[drones]) if len(drones) else true_xy,
            )
        )
        self.stats.detections["car"] += len(cars)
        self.stats.detections["pedestrian"] += len(peds)
        env = self.environment
        idx = np.flatnonzero(sensing)
        if env is not None and len(idx) and log.due("env_samples", t_s):
            temp, rh, nox = env.sample(xy[idx, 0], xy[idx, 1], t_s)
            log.write_env_samples(
                T.EnvironmentSamples(
                    t_s=t_s,
                    drone=idx.astype(np.int64),
                    xy_m=xy[idx],
                    temperature_c=np.asarray(temp, dtype=np.float64),
                    humidity_pct=np.asarray(rh, dtype=np.float64),
                    pollution_ug_m3=np.asarray(nox, dtype=np.float64),
                )
            )
        if log.due("maps", t_s):
            log.write_maps(t_s, _map_layers(swarm), self.world.grid.fine)
        self._log_truth_env(t_s)

    def _log_truth_env(self, t_s: float) -> None:
        env = self.environment
        if env is None or not self.log.due("truth_env", t_s):
            return
        fields = {name: env.grid(name, t_s) for name in T.ENV_FIELDS}
        self.log.write_truth_env(t_s, fields, env.geometry)

    def _events(self) -> None:
        assert self.swarm is not None
        for ev in self.swarm.drain_events():
            kind = ev.get("type", "event")
            agent = int(ev.get("agent", -1))
            t_s = float(ev.get("t_s", self.stats.t_s))
            if kind == "decision":
                self._write_decision(ev, t_s, agent)
                continue
            if kind == "battery_exchange":
                self.stats.battery_exchanges += 1
            elif kind == "lost":
                self.stats.losses += 1
            data = {k: v for k, v in ev.items() if k not in ("type", "agent", "t_s")}
            self.log.write_event(T.Event(t_s, kind, agent, data))

    def _write_decision(self, ev: dict[str, Any], t_s: float, agent: int) -> None:
        if not self.log.settings.decisions:
            return
        cand = ev.get("candidates", [])
        c = len(cand)
        scores = ev.get("scores")
        swarm = self.swarm
        assert swarm is not None
        self.log.write_decision_json(
            t_s,
            T.decision_json(
                t_s,
                agent,
                self._task_names(swarm)[agent] if agent >= 0 else "",
                ev.get("prev"),
                list(ev.get("goal", (-1, -1))),
                cand,
                scores if scores is not None else [[0.0] * c for _ in range(6)],
                [float(w) for w in ev.get("weights", [0.0] * 6)],
                ev.get("values", [0.0] * c),
                ev.get("chosen", -1),
                ev.get("tie", False),
            ),
        )

    def _task_names(self, swarm: Swarm) -> tuple[str, ...]:
        """The drones' task names, rebuilt only when ``swarm.task`` changes."""
        key = swarm.task.tobytes()
        if key != self._task_key:
            self._task_tuple, self._task_key = _task_names(swarm), key
        return self._task_tuple

    def _finish(self, t_end_s: float) -> None:
        """Close the last windows, write the final maps and the summary figures."""
        self._windows["pedestrians"].finish(t_end_s)
        tail = self._windows["cars"].finish(t_end_s)
        if len(tail.eta):
            self._write_windows(t_end_s, tail)
        cars = self._windows["cars"].series
        peds = self._windows["pedestrians"].series
        if self.swarm is not None:
            for name, values in self.swarm.maps().items():
                task, layer = name.split("/", 1)
                if layer == "S2":
                    self.log.write_final_map(t_end_s, task, layer, values, self.world.grid.fine)
        eff = self.stats.efficiency
        nan = float("nan")
        for key, series in (("cars", cars), ("pedestrians", peds)):
            has = len(series.eta) > 0
            eff[f"eta_{key}_mean"] = series.eta_mean(300.0) if has else nan
            eff[f"eta_{key}_all"] = series.mean_between(0.0) if has else nan
        # E = a_min / mean age; a mean age of 0 (every cell seen at every instant, e.g. a
        # footprint covering the whole area) leaves E undefined: NaN, as for an empty average
        mean_age = self._age_sum / self._age_n if self._age_n else 0.0
        eff["E_mean"] = self.a_min_s / mean_age if mean_age > 0 else nan
        end_age = self._ages.mean_age(t_end_s)
        eff["E_end"] = self.a_min_s / end_age if end_age > 0 else nan
        eff["a_min_s"] = self.a_min_s
        if self._health is not None:
            teleports = self.stats.teleports if self.traffic is not None else None
            self.stats.health = self._health.health(t_end_s, teleports)
        if self.traffic is not None:  # for the report's teleport warning (swarmcity.health)
            self.log.write_event(
                T.Event(t_end_s, "traffic_summary", -1, {"teleports": int(self.stats.teleports)})
            )


def _empty_state(t_s: float) -> T.SwarmState:
    z = np.zeros(0)
    return T.SwarmState(
        t_s=t_s,
        drone_id=np.zeros(0, dtype=np.int64),
        xy_m=np.zeros((0, 2)),
        est_xy_m=np.zeros((0, 2)),
        v_m_s=np.zeros((0, 2)),
        mode=np.zeros(0, dtype=np.int64),
        charge=z,
        goal_ij=np.zeros((0, 2), dtype=np.int64),
        task=(),
        sensing=np.zeros(0, dtype=bool),
    )


def _f(x: Any) -> float | None:
    v = float(x)
    return None if np.isnan(v) else v


def _task_names(swarm: Swarm) -> tuple[str, ...]:
    from swarmcity.layers import TASKS

    return tuple(TASKS[int(i)] for i in swarm.task)


def _map_layers(swarm: Swarm) -> dict[tuple[str, str], FloatArray]:
    out: dict[tuple[str, str], FloatArray] = {}
    for name, values in swarm.maps().items():
        task, layer = name.split("/", 1)
        out[(task, layer)] = values
    return out
