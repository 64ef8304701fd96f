"""Demand: where cars and walkers go, how many walkers there are, and the events.

The city describes the demand; the live traffic source (bridge/traffic/live.py) applies it: it
keeps ``traffic.cars`` cars in the city by inserting a new car, with a destination drawn from
:meth:`DemandModel.destination_weights`, whenever one arrives, and keeps
:meth:`DemandModel.pedestrian_target` walkers.

Weights are per edge (E,) and depend on the district of the edge, the scenario clock
(time-of-day profile, weekday or weekend) and the events. All draws take a numpy Generator.
"""

from __future__ import annotations

import datetime as _dt
import gzip
import os
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
from numpy.typing import NDArray

from city.config import PedestrianConfig, TrafficConfig
from swarmcity.errors import InputError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

WORK = ("centre", "industrial", "station", "airport")
HOME = ("residential_north", "residential_south")
LEISURE = ("park", "stadium", "centre")

#: Vehicle types: id -> (vClass, emission class, length m, max speed m/s, share of the fleet).
VEHICLE_TYPES: dict[str, tuple[str, str, float, float, float]] = {
    "car": ("passenger", "HBEFA3/PC_G_EU4", 4.5, 16.0, 0.70),
    "diesel_car": ("passenger", "HBEFA3/PC_D_EU5", 4.6, 16.0, 0.20),
    "van": ("delivery", "HBEFA3/LDV_D_EU5", 5.5, 14.0, 0.10),
}

#: Car colours (RGB) drawn uniformly per vehicle.
CAR_COLOURS = np.array(
    [[200, 30, 30], [30, 60, 200], [240, 240, 240], [20, 20, 20], [130, 130, 130],
     [230, 200, 40], [40, 150, 60], [150, 90, 40]],
    dtype=np.uint8,
)  # fmt: skip


def _bump(h: float, centre_h: float, width_h: float) -> float:
    """Gaussian bump of the hour of day ``h`` around ``centre_h`` (wrapping at 24 h)."""
    d = (h - centre_h + 12.0) % 24.0 - 12.0
    return float(np.exp(-((d / width_h) ** 2)))


@dataclass(frozen=True)
class Clock:
    """The scenario clock: calendar time at simulated t = 0."""

    start: _dt.datetime

    def at(self, t_s: float) -> _dt.datetime:
        return self.start + _dt.timedelta(seconds=float(t_s))

    def hour(self, t_s: float) -> float:
        """Hour of day (0..24) at simulated time ``t_s``."""
        d = self.at(t_s)
        return d.hour + d.minute / 60.0 + d.second / 3600.0

    def weekend(self, t_s: float) -> bool:
        return self.at(t_s).weekday() >= 5

    def day_of_year(self, t_s: float) -> float:
        d = self.at(t_s)
        return d.timetuple().tm_yday + self.hour(t_s) / 24.0


def car_profile(names: tuple[str, ...], hour: float, weekend: bool, rush: float) -> FloatArray:
    """Time-of-day multiplier (D,) of the car attraction of districts ``names``."""
    out = np.ones(len(names))
    for i, n in enumerate(names):
        if weekend:
            if n in LEISURE:
                out[i] = 1.0 + rush * _bump(hour, 15.0, 3.0)
            elif n == "industrial":
                out[i] = 0.3
        else:
            if n in WORK:
                out[i] = 1.0 + rush * _bump(hour, 8.0, 1.5)
            if n in HOME:
                out[i] = 1.0 + rush * _bump(hour, 17.5, 1.5)
    return out


def pedestrian_fraction(hour: float, weekend: bool) -> float:
    """Walkers as a fraction of the profile's peak at ``hour`` (0..24).

    Weekdays: commuter peaks (8:30, 17:30) at 70 %, lunch 50 %; weekends: a broad afternoon
    peak at 100 % around 15:00. Nights fall to 5-10 %.
    """
    if weekend:
        return 0.1 + 0.9 * _bump(hour, 15.0, 3.5)
    return 0.05 + 0.65 * max(
        _bump(hour, 8.5, 1.3), 0.7 * _bump(hour, 13.0, 1.2), _bump(hour, 17.5, 1.5)
    )


def pedestrian_weights(names: tuple[str, ...], hour: float, weekend: bool) -> FloatArray:
    """Attraction (D,) of districts for walkers: work places on weekday mornings, leisure else."""
    morning = (not weekend) and 6.0 <= hour < 12.0
    table = (
        {"centre": 4.0, "industrial": 2.0, "station": 3.0, "airport": 1.5}
        if morning
        else {"park": 5.0, "stadium": 3.0, "centre": 3.0}
    )
    return np.array([table.get(n, 0.3) for n in names])


@dataclass(frozen=True, eq=False)
class DemandModel:
    """Per-edge demand for cars and walkers.

    Attributes:
        district_names: names of district codes (index = code).
        car_edges: (E,) ids of edges cars may start and end on.
        car_edge_xy_m: (E, 2) edge midpoints, world metres.
        car_edge_district: (E,) district code of each car edge.
        car_edge_weight: (E,) static extra weight (e.g. from the user's route file), >= 0.
        ped_edges: (P,) ids of edges with a pedestrian lane (sidewalks, footpaths).
        ped_edge_xy_m: (P, 2) midpoints, metres.
        ped_edge_district: (P,) district codes.
        district_weight: (D,) car attraction per district code (code 0 weight 0 unless no other).
        traffic: the [traffic] section; pedestrians: the [pedestrians] section.
        clock: the scenario clock.
        closure_lane: SUMO lane id closed by the lane-closure event ('' = none; all lanes of
            ``closure_edge`` when lane == -1).
        closure_edge: edge of the closure.
    """

    district_names: tuple[str, ...]
    car_edges: tuple[str, ...]
    car_edge_xy_m: FloatArray
    car_edge_district: IntArray
    car_edge_weight: FloatArray
    ped_edges: tuple[str, ...]
    ped_edge_xy_m: FloatArray
    ped_edge_district: IntArray
    district_weight: FloatArray
    traffic: TrafficConfig
    pedestrians: PedestrianConfig
    clock: Clock
    closure_edge: str = ""
    closure_lanes: tuple[str, ...] = ()

    def _district_factor(self, t_s: float) -> FloatArray:
        names = self.district_names
        w = self.district_weight.copy()
        if self.traffic.time_of_day:
            w = w * car_profile(
                names, self.clock.hour(t_s), self.clock.weekend(t_s), self.traffic.rush_factor
            )
        ev = self.traffic.stadium_event
        if ev.enabled and ev.begin_s <= t_s < ev.end_s and "stadium" in names:
            w[names.index("stadium")] *= ev.factor
        return w

    def destination_weights(self, t_s: float) -> FloatArray:
        """Probabilities (E,) of each car edge being the next destination at time ``t_s``."""
        w = self._district_factor(t_s)[self.car_edge_district] * self.car_edge_weight
        if w.sum() <= 0:
            w = np.ones(len(self.car_edges))
        return w / w.sum()

    def origin_weights(self, t_s: float) -> FloatArray:
        """Probabilities (E,) of car origins: homes in the morning, work places in the evening."""
        names = self.district_names
        w = np.ones(len(names))
        if self.clock.weekend(t_s) or self.clock.hour(t_s) >= 12.0:
            w = np.array([2.0 if n in WORK else 1.0 for n in names])
        else:
            w = np.array([3.0 if n in HOME else 1.0 for n in names])
        e = w[self.car_edge_district] * self.car_edge_weight
        return e / e.sum()

    def draw_destinations(
        self, rng: np.random.Generator, t_s: float, from_xy_m: FloatArray
    ) -> IntArray:
        """Destination edge indices (n,) for trips starting at ``from_xy_m`` (n, 2).

        Destinations closer than ``traffic.min_trip_m`` get 2 % of their weight.
        """
        p = self.destination_weights(t_s)
        src = np.asarray(from_xy_m, dtype=np.float64).reshape(-1, 2)
        d2 = np.sum((self.car_edge_xy_m[None, :, :] - src[:, None, :]) ** 2, axis=-1)
        w = p[None, :] * np.where(d2 < self.traffic.min_trip_m**2, 0.02, 1.0)
        cdf = np.cumsum(w, axis=1)
        u = rng.random(len(src)) * cdf[:, -1]
        return np.minimum(
            np.array([np.searchsorted(c, x, side="right") for c, x in zip(cdf, u, strict=True)]),
            len(self.car_edges) - 1,
        ).astype(np.int64)

    def draw_origins(self, rng: np.random.Generator, t_s: float, n: int) -> IntArray:
        """Origin edge indices (n,) drawn from :meth:`origin_weights`."""
        return rng.choice(len(self.car_edges), size=n, p=self.origin_weights(t_s))

    # --- pedestrians -----------------------------------------------------------------------
    def pedestrian_target(self, t_s: float) -> int:
        """Walkers that should be in the city at ``t_s`` (count model of [pedestrians])."""
        cfg = self.pedestrians
        if not cfg.enabled or not self.ped_edges:
            return 0
        if cfg.model == "fixed":
            n = float(cfg.count)
        else:
            n = cfg.count * pedestrian_fraction(self.clock.hour(t_s), self.clock.weekend(t_s))
        ev = self.traffic.stadium_event
        if ev.enabled and ev.begin_s <= t_s < ev.end_s:
            n += ev.extra_pedestrians
        return round(n)

    def pedestrian_destination_weights(self, t_s: float) -> FloatArray:
        """Probabilities (P,) of each pedestrian edge being a walker's destination."""
        w = pedestrian_weights(self.district_names, self.clock.hour(t_s), self.clock.weekend(t_s))
        ev = self.traffic.stadium_event
        if ev.enabled and ev.begin_s <= t_s < ev.end_s and "stadium" in self.district_names:
            w[self.district_names.index("stadium")] *= ev.factor
        e = w[self.ped_edge_district]
        return e / e.sum()

    def draw_walks(self, rng: np.random.Generator, t_s: float, n: int) -> tuple[IntArray, IntArray]:
        """(origin, destination) pedestrian edge indices (n,), origins uniform over sidewalks."""
        o = rng.integers(0, len(self.ped_edges), size=n)
        d = rng.choice(len(self.ped_edges), size=n, p=self.pedestrian_destination_weights(t_s))
        return o.astype(np.int64), d.astype(np.int64)


def parse_route_file(path: Path) -> ET.Element:
    """The root element of a user's SUMO route/trip file (``.rou.xml``, or gzipped ``.gz`` as
    SUMO reads it too).

    Raises:
        InputError: naming ``city.routes`` and the file when it is missing, unreadable, not gzip
            although named ``.gz``, or not XML.
    """
    if not path.is_file():
        raise InputError(f"city.routes: route file {path} not found")
    try:
        if path.suffix == ".gz":
            with gzip.open(path, "rb") as fh:
                return ET.parse(fh).getroot()
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise InputError(f"city.routes: {path} is not valid XML: {exc}") from None
    except (OSError, EOFError) as exc:  # gzip.BadGzipFile is an OSError
        raise InputError(f"city.routes: cannot read {path}: {exc}") from None


def route_file_weights(path: Path, edges: tuple[str, ...]) -> FloatArray:
    """Weights (E,) of ``edges`` from a user route/trip file: 1 + how often each edge is a trip's
    origin or destination (``from``/``to`` of trips and flows, first/last edge of routes).

    Raises:
        InputError: naming ``city.routes`` and the file when no trip, flow or route of it ends
            on one of ``edges`` (the car edges): the file would change nothing.
    """
    root = parse_route_file(path)
    index = {e: i for i, e in enumerate(edges)}
    w = np.ones(len(edges))
    n_trips = 0
    for el in root.iter():
        ends: list[str] = []
        if el.tag in ("trip", "flow"):
            ends = [el.get("from", ""), el.get("to", "")]
        elif el.tag == "route" and el.get("edges"):
            es = el.get("edges", "").split()
            ends = [es[0], es[-1]]
        n_trips += el.tag in ("trip", "flow", "route")
        for e in ends:
            if e in index:
                w[index[e]] += 1.0
    if not (w > 1.0).any():
        raise InputError(
            f"city.routes: no trip, flow or route of {path} starts or ends on a car edge of the "
            f"network ({n_trips} found; trips that only name stops give none), so it would not "
            "change the demand; give a file of car trips or routes, or leave city.routes out"
        )
    return w


def write_vtypes(path: Path) -> Path:
    """Write the vehicle-type additional file (vTypes of :data:`VEHICLE_TYPES`).

    The file sits in the shared build cache, where other runs may be reading it: it is written
    only when its content differs, beside it first and then renamed over it in one step (a
    reader never sees a half-written file).
    """
    lines = ["<additional>"]
    for tid, (vclass, emission, length, vmax, _share) in VEHICLE_TYPES.items():
        lines.append(
            f'    <vType id="{tid}" vClass="{vclass}" emissionClass="{emission}" '
            f'length="{length}" maxSpeed="{vmax}" sigma="0.5"/>'
        )
    lines.append('    <vType id="walker" vClass="pedestrian" speed="1.3"/>')
    lines.append("</additional>")
    text = "\n".join(lines) + "\n"
    try:
        if path.read_text() == text:
            return path
    except OSError:
        pass
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path
