"""The scenario: one tree of frozen dataclasses, loaded from TOML and ``--set`` overrides.

A scenario file has the sections ``[run]``, ``[area]`` (plain-area surveillance only), ``[grid]``,
``[city]``, ``[traffic]``, ``[pedestrians]``, ``[environment]``, ``[swarm]`` (the swarm's
parameters, see :class:`swarmcity.params.SwarmParams`) and ``[log]``. Every section and field is
optional; a missing one takes its default. Unknown fields, wrong types and out-of-range values
are errors that name the file, the dotted field and what was expected.

``--set section.field=value`` overrides are applied to the file's tables before validation, so
they are checked exactly like the file; the resolved scenario is written into every log.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from bridge.cosim.clock import Clock
from bridge.log.settings import LogSettings
from city.config import CityConfig, EnvironmentConfig, PedestrianConfig, TrafficConfig
from swarmcity.config import Config, apply_overrides, from_mapping, param, read_toml, to_mapping
from swarmcity.errors import ConfigError
from swarmcity.params import SwarmParams
from swarmcity.strategies import resolve_strategy

TASKS = ("traffic", "pedestrians", "environment", "surveillance")


@dataclass(frozen=True)
class RunSettings(Config):
    """What to run: the task, the mission length, the swarm size, the strategy and the seed."""

    task: Literal["traffic", "pedestrians", "environment", "surveillance"] = param(
        "traffic",
        doc="traffic | pedestrians | environment over the SUMO city; surveillance = plain area",
    )
    duration_s: float = param(
        3600.0, lo=0.0, lo_open=True, hi=30 * 86400.0, doc="mission length, simulated s (<= 30 d)"
    )
    seed: int = param(1, lo=0, hi=2**31 - 1, doc="seed of every random stream and of SUMO")
    drones: int = param(10, lo=0, hi=250, doc="number of drones (0 = the traffic alone)")
    strategy: str = param(
        "bbsva",
        doc="goal selector: bbsva, random, sweep, greedy, evap, kn-repel, or your own "
        "as path/to/file.py:Class or module:Class",
    )
    traffic_source: Literal["live", "replay"] = param(
        "live", doc="live = SUMO through libsumo; replay = the traffic recorded in replay_log"
    )
    replay_log: str = param("", doc="MCAP log whose /truth/traffic is replayed (replay only)")
    out: str = param("out/run.mcap", doc="path of the MCAP log to write")

    def validate(self) -> None:
        resolve_strategy(self.strategy)  # a registered name or file.py:Class / module:Class
        if self.traffic_source == "replay" and not self.replay_log:
            raise ConfigError("", "replay_log", "a replay needs the path of a recorded log")
        if self.task == "surveillance" and self.traffic_source == "replay":
            raise ConfigError("", "traffic_source", "the plain-area task has no traffic to replay")


@dataclass(frozen=True)
class AreaSettings(Config):
    """The plain rectangular area of the ``surveillance`` task (no SUMO, no roads)."""

    width_m: float = param(140.0, lo=0.0, lo_open=True, hi=4000.0, doc="area width (x), m")
    height_m: float = param(70.0, lo=0.0, lo_open=True, hi=4000.0, doc="area height (y), m")
    n_bases: int = param(1, lo=1, hi=50, doc="bases spread along the lower edge")


@dataclass(frozen=True)
class GridSettings(Config):
    """The search grid laid over the fine 2 m grid (spec algorithm.md §2)."""

    search_cell_m: float = param(
        16.0, lo=0.0, lo_open=True, doc="search cell side l_s, m (a whole multiple of dl)"
    )
    fine_cell_m: float = param(
        2.0, lo=0.5, hi=10.0, doc="fine cell dl of the plain area, m (the city uses city.cell_m)"
    )


@dataclass(frozen=True)
class Scenario(Config):
    """The whole resolved configuration of one run."""

    run: RunSettings = param(factory=RunSettings)
    area: AreaSettings = param(factory=AreaSettings)
    grid: GridSettings = param(factory=GridSettings)
    city: CityConfig = param(factory=CityConfig)
    traffic: TrafficConfig = param(factory=TrafficConfig)
    pedestrians: PedestrianConfig = param(factory=PedestrianConfig)
    environment: EnvironmentConfig = param(factory=EnvironmentConfig)
    swarm: SwarmParams = param(factory=SwarmParams)
    log: LogSettings = param(factory=LogSettings)

    def validate(self) -> None:
        """The clock's periods fit together (epoch, control tick, SUMO step, duration)."""
        sw = self.swarm
        Clock(sw.motion.control_dt_s, sw.epoch_s, self.traffic.step_s, self.run.duration_s)

    @property
    def uses_sumo(self) -> bool:
        """Whether the run needs the SUMO city (every task but plain-area surveillance)."""
        return self.run.task != "surveillance"

    def to_mapping(self) -> dict[str, Any]:
        """Plain nested data (for TOML/JSON in the log)."""
        return to_mapping(self)


#: The ``swarmcity run`` options that set a scenario field (dotted field -> flag), so that an
#: error in a value given on the command line blames the flag, not the scenario file.
CLI_FLAGS: dict[str, str] = {
    "run.seed": "--seed",
    "run.duration_s": "--duration",
    "run.drones": "--drones",
    "run.strategy": "--strategy",
    "run.task": "--task",
    "run.out": "--out",
    "city.net": "--net",
    "city.routes": "--routes",
}


def load_scenario(
    path: str | Path | None = None,
    overrides: Iterable[str] = (),
    cli_overrides: Mapping[str, Any] | None = None,
) -> Scenario:
    """Load a scenario from a TOML file (or the defaults), then apply overrides.

    Args:
        path: scenario TOML file, or None for the defaults (a 1-hour traffic run).
        overrides: ``section.field=value`` strings (``--set``).
        cli_overrides: more overrides as a nested mapping (CLI options such as ``--seed``),
            applied last.

    Raises:
        ConfigError: naming where the wrong value came from (the option such as ``--drones -3``,
            the ``--set`` string, or the file), the dotted field and what was expected.
    """
    file_source = str(path) if path is not None else "(defaults)"
    data: dict[str, Any] = read_toml(Path(path)) if path is not None else {}
    overrides = list(overrides)
    # where each dotted field was last set: the file, a --set string, a CLI option
    origin: dict[str, str] = {}
    if overrides:
        data = apply_overrides(data, overrides)
        for item in overrides:
            key = ".".join(p for p in item.split("=", 1)[0].strip().split(".") if p)
            origin[key] = f"--set {item}"
    if cli_overrides:
        data = _merge(data, cli_overrides)
        for key, value in _flatten(cli_overrides):
            flag = CLI_FLAGS.get(key, f"command-line option for {key}")
            origin[key] = f"{flag} {value}"
    try:
        return from_mapping(Scenario, data, source=file_source)
    except ConfigError as exc:
        source = _origin_of(exc.field, origin) or exc.source
        raise ConfigError(source, exc.field, exc.problem) from None


def _flatten(data: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for key, value in data.items():
        dotted = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            out += _flatten(value, dotted)
        else:
            out.append((dotted, value))
    return out


def _origin_of(field: str, origin: Mapping[str, str]) -> str | None:
    """The override that set ``field`` (or the section or list containing it), if any."""
    best_key, best = "", None
    for key, where in origin.items():
        if field == key or field.startswith((key + ".", key + "[")):
            if best is None or len(key) > len(best_key):
                best_key, best = key, where
    return best


def _merge(base: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in extra.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def scenario_toml_text(scenario: Scenario) -> str:
    """The resolved scenario as TOML text (written as an attachment of the log)."""
    return _toml_dump(scenario.to_mapping())


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if v != v:
            return "nan"
        if v in (float("inf"), float("-inf")):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def _toml_dump(data: Mapping[str, Any], prefix: str = "") -> str:
    scalars = [(k, v) for k, v in data.items() if not isinstance(v, Mapping)]
    tables = [(k, v) for k, v in data.items() if isinstance(v, Mapping)]
    lines: list[str] = []
    if prefix and scalars:
        lines.append(f"[{prefix}]")
    lines += [f"{k} = {_toml_value(v)}" for k, v in scalars]
    text = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        sub = _toml_dump(v, f"{prefix}.{k}" if prefix else k)
        text += ("\n" if text else "") + sub
    return text
