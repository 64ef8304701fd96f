"""Configuration of the city: the ``[city]``, ``[traffic]``, ``[pedestrians]`` and ``[environment]``
sections of a scenario file.

Every section is a frozen dataclass declared with :func:`swarmcity.config.param`; the bridge
composes them into its scenario tree. :func:`load_city_settings` loads the four sections alone
(other sections of the mapping are ignored).

The scenario clock (calendar date and time of day at simulated time 0) lives in ``[pedestrians]``
(``date``, ``start_time``); traffic profiles and the environment use the same clock.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from swarmcity.config import Config, from_mapping, param
from swarmcity.errors import ConfigError

#: District names of the built-in layout, in code order (code = index + 1; 0 = outside).
LAYOUT_DISTRICTS: tuple[str, ...] = (
    "centre",
    "residential_north",
    "residential_south",
    "industrial",
    "park",
    "station",
    "airport",
    "stadium",
)


@dataclass(frozen=True)
class CityConfig(Config):
    """``[city]``: which network, where the bases are, where builds are cached."""

    layout: Literal["swarmcity"] = param(
        "swarmcity", choices=("swarmcity",), doc="built-in layout (used when 'net' is empty)"
    )
    size_m: float = param(
        800.0, lo=400.0, hi=3000.0, doc="side of the built-in square layout, metres (scaled)"
    )
    net: str = param("", doc="path of your own SUMO .net.xml (bring-your-own city); '' = layout")
    routes: str = param(
        "", doc="optional SUMO route/trip file of your city; its from/to edges weight the demand"
    )
    bases: tuple[tuple[float, float], ...] = param(
        (),
        doc="charging bases (x, y) in world metres; empty = spec defaults (own nets: the "
        "k-medoids of the road cells), nudged to open ground",
    )
    n_bases: int = param(
        5, lo=1, hi=50, doc="number of bases placed automatically if 'bases' empty"
    )
    base_clearance_m: float = param(
        4.0, lo=0.0, hi=50.0, doc="minimum distance of a base from roads and sidewalks, metres"
    )
    base_reach_m: float = param(
        40.0, lo=1.0, hi=500.0, doc="maximum distance of a base from the street network, metres"
    )
    cell_m: float = param(2.0, lo=0.5, hi=10.0, doc="fine grid cell dl of the rasters, metres")
    area_margin_m: float = param(
        40.0, lo=0.0, hi=500.0, doc="own nets: area = cells within this distance of a street, m"
    )
    cache_dir: str = param(
        "", doc="build cache directory; '' = $SWARMCITY_CACHE or ~/.cache/swarmcity"
    )
    origin_lat_lon: tuple[float, ...] = param(
        (),
        doc="[lat, lon] (degrees, WGS84) of the world origin, for geo topics when the net "
        "has no projection of its own (bridge/log/geo.py); empty = none",
    )

    def validate(self) -> None:
        o = self.origin_lat_lon
        if o and (len(o) != 2 or not (-90 <= o[0] <= 90 and -180 <= o[1] <= 180)):
            raise ConfigError("", "origin_lat_lon", f"expected [lat, lon] in degrees, got {o!r}")
        if self.routes and not self.net:
            raise ConfigError("", "routes", "a route file needs 'net' (your own network) as well")
        for i, b in enumerate(self.bases):
            if len(b) != 2:
                raise ConfigError("", f"bases[{i}]", f"expected (x, y), got {b!r}")
            if not self.net and not all(0.0 <= v <= self.size_m for v in b):
                raise ConfigError(
                    "",
                    f"bases[{i}]",
                    f"expected a point of the {self.size_m:g} m square city "
                    f"(0 <= x, y <= {self.size_m:g}), got {tuple(b)!r}",
                )


@dataclass(frozen=True)
class DistrictWeights(Config):
    """Relative attraction of each district of the built-in layout for car trips (>= 0)."""

    centre: float = param(4.0, lo=0.0, hi=100.0, doc="central district")
    residential_north: float = param(1.5, lo=0.0, hi=100.0, doc="residential neighbourhood N")
    residential_south: float = param(1.5, lo=0.0, hi=100.0, doc="residential neighbourhood S")
    industrial: float = param(2.0, lo=0.0, hi=100.0, doc="industrial estate")
    park: float = param(0.3, lo=0.0, hi=100.0, doc="streets around the park")
    station: float = param(3.0, lo=0.0, hi=100.0, doc="train station")
    airport: float = param(2.0, lo=0.0, hi=100.0, doc="airport")
    stadium: float = param(1.0, lo=0.0, hi=100.0, doc="stadium")

    def as_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in LAYOUT_DISTRICTS}


@dataclass(frozen=True)
class LaneClosure(Config):
    """``[traffic.closure]``: one lane (or all lanes) of an edge closed to cars for a while."""

    enabled: bool = param(False, doc="close a lane during [begin_s, end_s)")
    edge: str = param("", doc="SUMO edge id; '' = the busiest central arterial edge")
    lane: int = param(0, lo=-1, hi=7, doc="lane index to close (0 = rightmost); -1 = all lanes")
    begin_s: float = param(600.0, lo=0.0, doc="closure start, simulated seconds")
    end_s: float = param(2400.0, lo=0.0, doc="closure end, simulated seconds")

    def validate(self) -> None:
        if self.end_s <= self.begin_s:
            raise ConfigError(
                "", "end_s", f"must exceed begin_s = {self.begin_s}, got {self.end_s}"
            )


@dataclass(frozen=True)
class StadiumEvent(Config):
    """``[traffic.stadium_event]``: an event concentrating car trips and walkers at the stadium."""

    enabled: bool = param(False, doc="hold an event at the stadium")
    begin_s: float = param(0.0, lo=0.0, doc="event start, simulated seconds")
    end_s: float = param(3600.0, lo=0.0, doc="event end, simulated seconds")
    factor: float = param(8.0, lo=1.0, hi=1000.0, doc="multiplier of the stadium's attraction")
    extra_pedestrians: int = param(200, lo=0, hi=10000, doc="extra walkers during the event")

    def validate(self) -> None:
        if self.end_s <= self.begin_s:
            raise ConfigError(
                "", "end_s", f"must exceed begin_s = {self.begin_s}, got {self.end_s}"
            )


@dataclass(frozen=True)
class TrafficConfig(Config):
    """``[traffic]``: the cars kept in the city and where they go."""

    cars: int = param(150, lo=0, hi=20000, doc="cars kept in the city for the whole run")
    step_s: float = param(0.5, lo=0.01, hi=5.0, doc="SUMO step length, seconds")
    district_weights: DistrictWeights = param(factory=DistrictWeights)
    time_of_day: bool = param(True, doc="modulate destinations by the scenario clock")
    rush_factor: float = param(
        1.5, lo=0.0, hi=20.0, doc="extra attraction of work places in weekday rush hours"
    )
    min_trip_m: float = param(150.0, lo=0.0, hi=5000.0, doc="minimum straight-line trip length, m")
    closure: LaneClosure = param(factory=LaneClosure)
    stadium_event: StadiumEvent = param(factory=StadiumEvent)


@dataclass(frozen=True)
class PedestrianConfig(Config):
    """``[pedestrians]``: walkers, and the scenario clock shared by the whole city."""

    enabled: bool = param(True, doc="spawn walking persons")
    model: Literal["profile", "fixed"] = param(
        "profile", doc="'profile': count from date and time; 'fixed': always 'count'"
    )
    count: int = param(300, lo=0, hi=20000, doc="walkers: fixed count, or the profile's peak")
    date: str = param("2024-05-15", doc="scenario calendar date, YYYY-MM-DD (weekday matters)")
    start_time: str = param("08:00", doc="time of day at simulated t = 0, HH:MM")

    def validate(self) -> None:
        try:
            _dt.date.fromisoformat(self.date)
        except ValueError:
            raise ConfigError("", "date", f"expected YYYY-MM-DD, got {self.date!r}") from None
        try:
            _dt.time.fromisoformat(self.start_time)
        except ValueError:
            raise ConfigError(
                "", "start_time", f"expected HH:MM, got {self.start_time!r}"
            ) from None

    @property
    def start(self) -> _dt.datetime:
        """Calendar date and time at simulated t = 0."""
        return _dt.datetime.combine(
            _dt.date.fromisoformat(self.date), _dt.time.fromisoformat(self.start_time)
        )


@dataclass(frozen=True)
class EnvironmentConfig(Config):
    """``[environment]``: temperature, humidity and NOx truth fields."""

    annual_mean_c: float = param(15.0, lo=-30.0, hi=40.0, doc="annual mean air temperature, °C")
    seasonal_amplitude_k: float = param(9.0, lo=0.0, hi=30.0, doc="summer-winter half range, K")
    diurnal_amplitude_k: float = param(5.0, lo=0.0, hi=20.0, doc="day-night half range, K")
    centre_dt_k: float = param(2.0, lo=-10.0, hi=10.0, doc="urban heat island of the centre, K")
    industrial_dt_k: float = param(1.0, lo=-10.0, hi=10.0, doc="industrial estate offset, K")
    park_dt_k: float = param(-2.5, lo=-10.0, hi=10.0, doc="park cooling, K")
    road_dt_k: float = param(1.0, lo=-10.0, hi=10.0, doc="extra warming at full road cover, K")
    humidity_mean_pct: float = param(60.0, lo=0.0, hi=100.0, doc="mean relative humidity, %")
    humidity_per_k: float = param(3.0, lo=0.0, hi=20.0, doc="RH drop per K of warming, %/K")
    park_humidity_pct: float = param(6.0, lo=-50.0, hi=50.0, doc="extra RH over the park, %")
    background_nox_ug_m3: float = param(15.0, lo=0.0, hi=1000.0, doc="background NOx, µg/m³")
    industrial_nox_ug_m3: float = param(60.0, lo=0.0, hi=1000.0, doc="industrial NOx, µg/m³")
    centre_nox_ug_m3: float = param(15.0, lo=0.0, hi=1000.0, doc="extra NOx of the centre, µg/m³")
    mixing_height_m: float = param(
        10.0, lo=0.5, hi=1000.0, lo_open=False, doc="height car NOx is mixed into, m"
    )
    car_decay_s: float = param(300.0, lo=1.0, hi=86400.0, doc="e-folding time of car NOx, s")
    smoothing_m: float = param(25.0, lo=0.0, hi=500.0, doc="spatial smoothing of fields, m")
    car_refresh_s: float = param(
        5.0,
        lo=0.0,
        hi=600.0,
        doc="the smoothed car-NOx field is recomputed at most this often, s (0 = every sample);"
        " with car_decay_s = 300 s, 5 s of emissions change it by under 2 %",
    )


@dataclass(frozen=True)
class CitySettings(Config):
    """The four city sections together."""

    city: CityConfig = param(factory=CityConfig)
    traffic: TrafficConfig = param(factory=TrafficConfig)
    pedestrians: PedestrianConfig = param(factory=PedestrianConfig)
    environment: EnvironmentConfig = param(factory=EnvironmentConfig)


SECTIONS: tuple[str, ...] = ("city", "traffic", "pedestrians", "environment")


def load_city_settings(data: Mapping[str, Any], source: str = "") -> CitySettings:
    """Validate the city sections of a scenario mapping (other top-level keys are ignored).

    Raises :class:`ConfigError` naming ``source``, the dotted field and what was expected.
    """
    subset = {k: v for k, v in data.items() if k in SECTIONS}
    return from_mapping(CitySettings, subset, source=source)
