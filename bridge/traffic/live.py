"""Live traffic: SUMO in-process through libsumo (the only module of SwarmCity importing libsumo).

:class:`LiveSumo` starts SUMO on a built :class:`city.model.City`, keeps ``traffic.cars`` cars in
the city (a car that arrives is replaced at once by a new car leaving from where it arrived,
towards a destination drawn from the demand weights; any other shortfall is topped up from
origins drawn from the demand), keeps the walkers at the demand's count model, applies the
events (lane closure), and returns :class:`TrafficFrame` records in the world frame.

libsumo allows one simulation per process: a second :class:`LiveSumo` while one is open raises
:class:`SimulationError` (use one process per run).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from bridge.traffic.protocol import TrafficFrame
from city.demand import CAR_COLOURS, VEHICLE_TYPES
from city.model import City
from swarmcity.errors import SimulationError

_ACTIVE: list[LiveSumo] = []


def _libsumo() -> Any:
    try:
        import libsumo
    except ImportError as exc:  # pragma: no cover - libsumo is a dependency
        raise SimulationError(f"libsumo is not installed: {exc}") from None
    return libsumo


#: SUMO's INVALID_DOUBLE_VALUE (-2^30) is what a position query gives for an object that is not
#: on the network (teleporting, not yet inserted); anything this far out is not a position.
INVALID_POSITION_M = 1e9


def valid_positions(xy_m: np.ndarray) -> np.ndarray:
    """Mask (n,) of the rows of ``xy_m`` (n, 2) that are real positions (finite, not SUMO's
    invalid value)."""
    return np.all(np.isfinite(xy_m) & (np.abs(xy_m) < INVALID_POSITION_M), axis=1)


class LiveSumo:
    """A :class:`~bridge.traffic.protocol.TrafficSource` backed by a live SUMO.

    Args:
        city: the built city (network, demand, frame).
        seed: SUMO's ``--seed`` and the seed of the demand draws when ``rng`` is not given.
        step_s: SUMO step length, seconds; default ``city.settings.traffic.step_s`` (0.5 s).
        rng: numpy Generator for the demand draws (destinations, types, colours, walkers).
        pedestrians: spawn walkers (also needs ``[pedestrians] enabled``).
        extra_args: extra SUMO command-line options.
    """

    def __init__(
        self,
        city: City,
        seed: int = 0,
        step_s: float | None = None,
        rng: np.random.Generator | None = None,
        pedestrians: bool = True,
        extra_args: tuple[str, ...] = (),
    ) -> None:
        if _ACTIVE:
            raise SimulationError(
                "a SUMO simulation is already running in this process (libsumo allows one); "
                "use one process per run"
            )
        self._ls = _libsumo()
        ls = self._ls
        if ls.simulation.isLoaded():
            raise SimulationError(
                "libsumo already has a simulation loaded in this process; use one process per run"
            )
        self.city = city
        self.demand = city.demand
        self.step_s = float(step_s if step_s is not None else city.settings.traffic.step_s)
        self.target_cars = int(city.settings.traffic.cars)
        self.pedestrians = bool(pedestrians) and city.settings.pedestrians.enabled
        self.rng = rng if rng is not None else np.random.default_rng(seed)
        self._offset = np.asarray(city.offset_m, dtype=np.float64)
        self._n_car = 0
        self._n_ped = 0
        self._dest: dict[str, int] = {}  # vehicle id -> destination edge index
        self._pending: dict[str, float] = {}  # added, not yet inserted -> time added, s
        self.max_insert_wait_s = 10.0
        self._vinfo: dict[str, tuple[str, tuple[int, int, int]]] = {}
        self._teleports = 0
        self.teleports_total = 0
        #: per-object libsumo calls that failed (the object was skipped, the run went on)
        self.object_errors = 0
        #: objects left out of a frame because SUMO gave no valid position (teleporting)
        self.invalid_positions = 0
        self._closed = False
        self._closure_state = 0  # 0 before, 1 closed, 2 reopened
        self._closure_allowed: dict[str, list[str]] = {}
        self._types = list(VEHICLE_TYPES)
        shares = np.array([v[4] for v in VEHICLE_TYPES.values()])
        self._type_p = shares / shares.sum()
        self._edge_index = {e: i for i, e in enumerate(self.demand.car_edges)}
        options = [
            ("-n", str(city.net_file)),
            ("-a", str(city.vtypes_file)),
            ("--seed", str(int(seed))),
            ("--step-length", f"{self.step_s:g}"),
            ("--no-step-log", "true"),
            ("--no-warnings", "true"),
            ("--duration-log.disable", "true"),
            ("--time-to-teleport", "300"),
            ("--ignore-route-errors", "true"),
            ("--pedestrian.model", "striping"),
            ("--collision.action", "warn"),
            ("--ignore-junction-blocker", "20"),
            ("--device.emissions.probability", "0"),
        ]
        # an option given in extra_args replaces the default (SUMO refuses one given twice)
        given = {a for a in extra_args if a.startswith("-")}
        cmd = ["sumo"] + [x for o in options if o[0] not in given for x in o] + list(extra_args)
        try:
            ls.start(cmd)
        except Exception as exc:
            raise SimulationError(f"SUMO did not start on {city.net_file}: {exc}") from None
        _ACTIVE.append(self)
        try:
            self._spawn_cars(self.target_cars, 0.0, origins=None, depart_pos="random")
            if self.pedestrians:
                self._spawn_walkers(self.demand.pedestrian_target(0.0), 0.0, random_pos=True)
            self._step()  # insert the first cars so that t = step_s is the first frame
        except SimulationError:
            self.close()
            raise

    # --- spawning ---------------------------------------------------------------------------
    def _spawn_cars(
        self, n: int, t_s: float, origins: np.ndarray | None, depart_pos: str = "random_free"
    ) -> None:
        if n <= 0:
            return
        ls, d = self._ls, self.demand
        o = d.draw_origins(self.rng, t_s, n) if origins is None else np.asarray(origins)
        types = self.rng.choice(len(self._types), size=n, p=self._type_p)
        colours = CAR_COLOURS[self.rng.integers(0, len(CAR_COLOURS), size=n)]
        for k in range(n):
            origin = int(o[k])
            for _attempt in range(6):
                dest = int(d.draw_destinations(self.rng, t_s, d.car_edge_xy_m[origin][None])[0])
                if dest == origin:
                    continue
                vtype = self._types[int(types[k])]
                try:
                    route = ls.simulation.findRoute(
                        d.car_edges[origin], d.car_edges[dest], vType=vtype
                    )
                except ls.TraCIException:
                    continue
                if len(route.edges) >= 2:
                    break
                # unreachable from this origin: try a fresh origin too
                origin = int(d.draw_origins(self.rng, t_s, 1)[0])
            else:
                continue
            vid = f"car{self._n_car}"
            rid = f"r_{vid}"
            self._n_car += 1
            col = tuple(int(c) for c in colours[k])
            try:
                ls.route.add(rid, list(route.edges))
                ls.vehicle.add(
                    vid, rid, typeID=vtype, depart="now", departLane="best",
                    departPos=depart_pos, departSpeed="0",
                )  # fmt: skip
                ls.vehicle.setColor(vid, (*col, 255))
            except ls.TraCIException:
                continue
            self._dest[vid] = dest
            self._pending[vid] = t_s
            self._vinfo[vid] = (vtype, col)  # type: ignore[assignment]

    def _spawn_walkers(self, n: int, t_s: float, random_pos: bool = False) -> None:
        if n <= 0 or not self.demand.ped_edges:
            return
        ls, d = self._ls, self.demand
        o, dst = d.draw_walks(self.rng, t_s, n)
        frac = self.rng.random(n)
        for k in range(n):
            if o[k] == dst[k]:
                continue
            fe, te = d.ped_edges[int(o[k])], d.ped_edges[int(dst[k])]
            try:
                stages = ls.simulation.findIntermodalRoute(fe, te, modes="")
            except ls.TraCIException:
                continue
            if not stages or not stages[0].edges:
                continue
            pid = f"ped{self._n_ped}"
            self._n_ped += 1
            try:
                length = ls.lane.getLength(f"{fe}_0")
                pos = float(frac[k] * length) if random_pos else 0.0
                ls.person.add(pid, fe, pos, depart=-3, typeID="walker")
                for st in stages:
                    ls.person.appendStage(pid, st)
            except ls.TraCIException:
                continue

    # --- stepping ---------------------------------------------------------------------------
    def _step(self) -> None:
        ls = self._ls
        try:
            ls.simulationStep()
            t = ls.simulation.getTime()
            arrived = ls.simulation.getArrivedIDList()
            departed = ls.simulation.getDepartedIDList()
            self._teleports += ls.simulation.getStartingTeleportNumber()
            for vid in departed:
                self._pending.pop(vid, None)
                try:
                    ls.vehicle.subscribe(vid, (ls.VAR_POSITION, ls.VAR_NOXEMISSION))
                except ls.TraCIException:  # gone again, or unknown: skip it, count it
                    self.object_errors += 1
                    self._vinfo.pop(vid, None)
            if self.pedestrians:
                for pid in ls.simulation.getDepartedPersonIDList():
                    try:
                        ls.person.subscribe(pid, (ls.VAR_POSITION,))
                    except ls.TraCIException:
                        self.object_errors += 1
            self._events(t)
            # replace arrivals from where they arrived, then top up any other shortfall
            origins = [self._dest.pop(v) for v in arrived if v in self._dest]
            for v in arrived:
                self._vinfo.pop(v, None)
                self._pending.pop(v, None)
            stale = [v for v, t0 in self._pending.items() if t - t0 > self.max_insert_wait_s]
            for v in stale:  # could not be inserted (edge full): drop and draw elsewhere
                del self._pending[v]
                self._dest.pop(v, None)
                self._vinfo.pop(v, None)
                try:
                    ls.vehicle.remove(v)
                except ls.TraCIException:
                    pass
            need = self.target_cars - ls.vehicle.getIDCount() - len(self._pending)
            if need > 0:
                reuse = origins[:need]
                if reuse:
                    self._spawn_cars(len(reuse), t, origins=np.asarray(reuse))
                self._spawn_cars(need - len(reuse), t, origins=None)
            if self.pedestrians and round(t / self.step_s) % max(1, round(1.0 / self.step_s)) == 0:
                need = self.demand.pedestrian_target(t) - ls.person.getIDCount()
                self._spawn_walkers(need, t)
        except SimulationError:
            raise
        except Exception as exc:
            raise SimulationError(f"SUMO failed at t = {self.time_s:.1f} s: {exc}") from None

    def _events(self, t_s: float) -> None:
        cfg = self.city.settings.traffic.closure
        lanes = self.demand.closure_lanes
        if not cfg.enabled or not lanes:
            return
        ls = self._ls
        if self._closure_state == 0 and t_s >= cfg.begin_s:
            for ln in lanes:
                self._closure_allowed[ln] = list(ls.lane.getAllowed(ln))
                ls.lane.setDisallowed(ln, ["passenger", "delivery"])
            for vid in ls.vehicle.getIDList():
                try:
                    ls.vehicle.rerouteTraveltime(vid)
                except ls.TraCIException:
                    pass
            self._closure_state = 1
        elif self._closure_state == 1 and t_s >= cfg.end_s:
            for ln in lanes:
                ls.lane.setAllowed(ln, self._closure_allowed.get(ln, []))
            self._closure_state = 2

    @property
    def time_s(self) -> float:
        """Current simulated time, seconds."""
        if self._closed:
            return math.nan
        return float(self._ls.simulation.getTime())

    def advance(self, t_s: float) -> TrafficFrame:
        """Step SUMO up to ``t_s`` (seconds, never backwards) and return the frame there."""
        if self._closed:
            raise SimulationError("the SUMO source is closed")
        now = self.time_s
        if t_s < now - 1e-9:
            raise SimulationError(f"cannot go back in time: at {now} s, asked for {t_s} s")
        while self.time_s < t_s - 1e-6:
            self._step()
        return self.frame()

    def frame(self) -> TrafficFrame:
        """The objects at the current time, world frame (vehicles vanished since are skipped)."""
        ls = self._ls
        try:
            vres = ls.vehicle.getAllSubscriptionResults()
            pres = ls.person.getAllSubscriptionResults() if self.pedestrians else {}
            t = float(ls.simulation.getTime())
        except Exception as exc:
            raise SimulationError(f"SUMO failed reading the frame: {exc}") from None
        pos_key, nox_key, vinfo = ls.VAR_POSITION, ls.VAR_NOXEMISSION, self._vinfo
        ids = tuple(v for v, r in vres.items() if v in vinfo and pos_key in r)
        rows = [vres[v] for v in ids]
        xy = np.array([r[pos_key] for r in rows], dtype=np.float64).reshape(-1, 2)
        keep = valid_positions(xy)
        if not keep.all():  # teleporting vehicles: no position, not in the frame
            self.invalid_positions += int((~keep).sum())
            ids = tuple(v for v, k in zip(ids, keep.tolist(), strict=True) if k)
            rows = [r for r, k in zip(rows, keep.tolist(), strict=True) if k]
            xy = xy[keep]
        info = [vinfo[v] for v in ids]
        raw = np.array([float(r.get(nox_key, 0.0)) for r in rows], dtype=np.float64)
        nox = np.where(raw > 0.0, raw, 0.0)  # max(0, nox); NaN -> 0
        colour = np.array([c for _vt, c in info], dtype=np.uint8).reshape(-1, 3)
        vtypes = [vt for vt, _c in info]
        pids = tuple(p for p in pres if ls.VAR_POSITION in pres[p])
        pxy = np.array([pres[p][ls.VAR_POSITION] for p in pids], dtype=np.float64).reshape(-1, 2)
        keep = valid_positions(pxy)
        if not keep.all():
            self.invalid_positions += int((~keep).sum())
            pids = tuple(p for p, k in zip(pids, keep.tolist(), strict=True) if k)
            pxy = pxy[keep]
        tele, self._teleports = self._teleports, 0
        self.teleports_total += tele
        return TrafficFrame(
            t_s=t,
            vehicle_ids=ids,
            vehicle_xy_m=xy - self._offset,
            vehicle_type=tuple(vtypes),
            vehicle_colour=colour,
            vehicle_nox_mg_s=nox,
            person_ids=pids,
            person_xy_m=pxy - self._offset,
            teleports=tele,
        )

    def lane_occupancy(self) -> dict[str, float]:
        """Occupancy (fraction of length covered by vehicles, 0..1) of every car lane, last step."""
        ls = self._ls
        if not hasattr(self, "_car_lanes"):
            self._car_lanes = [
                ln for ln in ls.lane.getIDList()
                if (not ln.startswith(":") and "passenger" in ls.lane.getAllowed(ln))
                or (not ln.startswith(":") and not ls.lane.getAllowed(ln)
                    and "passenger" not in ls.lane.getDisallowed(ln))
            ]  # fmt: skip
        return {ln: float(ls.lane.getLastStepOccupancy(ln)) for ln in self._car_lanes}

    def close(self) -> None:
        """Stop SUMO (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._ls.close()
        except Exception:  # already closed or crashed: nothing left to release
            pass
        finally:
            if self in _ACTIVE:
                _ACTIVE.remove(self)

    def __enter__(self) -> LiveSumo:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
