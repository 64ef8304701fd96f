"""Composition root of one run: scenario -> city, world, swarm, traffic, log -> CoSimulation.

Randomness comes from one seed: ``SeedSequence(run.seed)`` spawns the streams of the swarm
(which spawns its own per purpose), the camera's detections, the traffic demand and the initial
information ages; SUMO gets ``--seed run.seed``.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bridge import live as live_view
from bridge.clock import Clock
from bridge.live import LiveOptions
from bridge.log import topics as T
from bridge.log.geo import geo_frame_for, log_writer, street_codes
from bridge.log.writer import software_versions
from bridge.scenario import Scenario, scenario_toml_text
from bridge.sim import CoSimulation, RunStats
from bridge.traffic.protocol import TrafficSource
from swarmcity.ages import a_min_s, initial_ages
from swarmcity.errors import ConfigError
from swarmcity.grid import GridGeometry, SearchGrid
from swarmcity.modes import Mode
from swarmcity.swarm import Swarm, World

#: Which swarm task each run task flies (the plain area uses plain BB-SvA surveillance).
SWARM_TASK = {
    "traffic": "traffic",
    "pedestrians": "pedestrians",
    "environment": "environment",
    "surveillance": "environment",
}


@dataclass(frozen=True)
class Streams:
    """The run's random streams, all spawned from ``SeedSequence(seed)``."""

    swarm: np.random.SeedSequence
    detect: np.random.Generator
    demand: np.random.Generator
    ages: np.random.Generator

    @classmethod
    def from_seed(cls, seed: int) -> Streams:
        swarm, detect, demand, ages = np.random.SeedSequence(seed).spawn(4)
        return cls(
            swarm,
            np.random.default_rng(detect),
            np.random.default_rng(demand),
            np.random.default_rng(ages),
        )


@dataclass(frozen=True)
class RunResult:
    """What a finished (or interrupted) run leaves behind."""

    out: Path
    status: str
    stats: RunStats
    size_bytes: int
    message_counts: dict[str, int]


def plain_world(scenario: Scenario) -> tuple[World, dict[str, NDArray[Any]]]:
    """The rectangular area of the ``surveillance`` task: no roads, bases along the lower edge."""
    a, g = scenario.area, scenario.grid
    dl = g.fine_cell_m
    shape = (int(np.ceil(a.width_m / dl - 1e-9)), int(np.ceil(a.height_m / dl - 1e-9)))
    fine = GridGeometry((0.0, 0.0), dl, shape)
    xs, ys = fine.centres()
    area = (xs[:, None] < a.width_m) & (ys[None, :] < a.height_m)
    grid = _search_grid(area, fine, g.search_cell_m)
    bx = (np.arange(a.n_bases) + 0.5) * a.width_m / a.n_bases
    bases = np.stack([bx, np.full(a.n_bases, min(a.height_m / 2, 5.0))], axis=1)
    return World.plain(grid, bases), {"area": grid.area}


def _search_grid(area: NDArray[np.bool_], fine: GridGeometry, search_cell_m: float) -> SearchGrid:
    try:
        return SearchGrid.build(area, fine, search_cell_m)
    except ConfigError as exc:
        raise ConfigError("", "grid.search_cell_m", exc.problem) from None


def city_world(scenario: Scenario, city: Any) -> tuple[World, dict[str, NDArray[Any]]]:
    """The swarm's world from a built city: its rasters padded to whole search cells."""
    r = city.rasters
    fine = r.geometry
    grid = _search_grid(r.area.data.astype(bool), fine, scenario.grid.search_cell_m)

    def pad(a: NDArray[Any]) -> NDArray[Any]:
        out = np.zeros(grid.fine.shape, dtype=a.dtype)
        out[: a.shape[0], : a.shape[1]] = a
        return out

    road = pad(r.road.data.astype(bool)) & grid.area
    ped = pad(r.ped.data.astype(bool)) & grid.area
    world = World(grid=grid, road=road, ped=ped, bases_xy_m=np.asarray(city.bases_m, float))
    rasters = {
        "road": road,
        "ped": ped,
        "area": grid.area,
        "district": pad(np.asarray(r.district.data)),
    }
    return world, rasters


def open_traffic(scenario: Scenario, city: Any, streams: Streams) -> TrafficSource:
    """The live SUMO source, or a replay of ``run.replay_log``."""
    if scenario.run.traffic_source == "replay":
        from bridge.traffic.replay import ReplaySource

        return ReplaySource(scenario.run.replay_log, step_s=scenario.traffic.step_s)
    from bridge.traffic.live import LiveSumo

    return LiveSumo(
        city,
        seed=scenario.run.seed,
        step_s=scenario.traffic.step_s,
        rng=streams.demand,
        pedestrians=scenario.run.task == "pedestrians" or scenario.pedestrians.enabled,
    )


def load_city_for(scenario: Scenario) -> Any:
    """Build (or fetch from the cache) the scenario's city."""
    from city.config import CitySettings
    from city.model import load_city

    settings = CitySettings(
        city=scenario.city,
        traffic=scenario.traffic,
        pedestrians=scenario.pedestrians,
        environment=scenario.environment,
    )
    return load_city(settings)


def run_scenario(
    scenario: Scenario,
    *,
    progress: bool = True,
    handle_signals: bool = True,
    live: LiveOptions | None = None,
) -> RunResult:
    """Run one scenario to completion (or until interrupted) and write its log.

    The log is finished properly whatever happens: on Ctrl-C/SIGTERM ``/run/end`` says
    ``interrupted`` and the ``KeyboardInterrupt`` propagates after the file is closed; on a
    SUMO abort or any other error it says ``error`` and the exception propagates.
    ``live``: serve the run to Foxglove and/or pace it (``--live``, ``--realtime``, bridge/live.py).
    """
    run = scenario.run
    streams = Streams.from_seed(run.seed)
    sw = scenario.swarm
    clock = Clock(sw.motion.control_dt_s, sw.epoch_s, scenario.traffic.step_s, run.duration_s)
    city = None
    environment = None
    if scenario.uses_sumo:
        city = load_city_for(scenario)
        world, rasters = city_world(scenario, city)
        environment = city.environment
        offset = tuple(float(v) for v in city.offset_m)
        name = Path(str(city.net_file)).name
    else:
        world, rasters = plain_world(scenario)
        offset = (0.0, 0.0)
        name = f"plain {scenario.area.width_m:g} x {scenario.area.height_m:g} m"
    grid = world.grid
    r_f = sw.sensing.footprint_radius_m
    area_m2 = float(grid.flyable.sum()) * grid.dl_m**2
    n = run.drones
    a_min = a_min_s(area_m2, r_f, sw.motion.speed_m_s, max(n, 1))
    ages0 = initial_ages(grid, a_min, sw.sensing.e0, streams.ages)
    swarm = None
    if n > 0:
        swarm = Swarm(
            world, sw, n, run.strategy, streams.swarm, SWARM_TASK[run.task], initial_age_s=ages0
        )
    out = Path(run.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rasters = dict(rasters, initial_age_s=ages0)
    ext = grid.fine.extent_m
    info = T.RunInfo(
        seed=run.seed,
        strategy=run.strategy,
        task=run.task,
        duration_s=run.duration_s,
        scenario=scenario.to_mapping(),
        software=software_versions(),
        mode_names=tuple(m.name for m in Mode),
        epoch_s=clock.epoch_s,
    )
    city_info = T.CityInfo(
        name=name,
        bbox_m=(ext[0], ext[2], ext[1], ext[3]),
        bases_m=tuple((float(x), float(y)) for x, y in world.bases_xy_m),
        grid=grid.fine,
        search_cell_m=grid.cell_m,
        offset_m=offset,  # type: ignore[arg-type]
    )
    attachments = [
        T.city_rasters_npz(rasters, grid.fine),
        T.scenario_toml(scenario_toml_text(scenario)),
    ]
    traffic: TrafficSource | None = None
    server = live_view.start(live)  # a port in use stops here, before the log is created
    writer = log_writer(
        geo_frame_for(scenario, city),
        out,
        scenario.log,
        info,
        city_info,
        attachments,
        footprint_radius_m=r_f,
        handle_signals=handle_signals,
        mirror=server,
        streets=(street_codes(rasters["road"], rasters["ped"]), grid.fine) if city else None,
    )
    status = "completed"
    sim: CoSimulation | None = None
    bar = _progress(run.duration_s, progress)
    try:
        with writer as log:
            if scenario.uses_sumo:
                traffic = open_traffic(scenario, city, streams)
            sim = CoSimulation(
                clock=clock,
                world=world,
                swarm=swarm,
                traffic=traffic,
                environment=environment,
                log=log,
                task=run.task,
                footprint_radius_m=r_f,
                p_det=sw.faults.p_det,
                rng_detect=streams.detect,
                initial_age_s=ages0,
                a_min_s=a_min,
            )
            sim.run(on_epoch=live_view.epoch_callback(live, bar.update if bar else None))
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    except BaseException:
        status = "error"
        raise
    finally:
        if traffic is not None:
            traffic.close()
        if bar is not None:
            bar.close()
        if server is not None:
            server.stop()
    stats = sim.stats if sim is not None else RunStats()
    return RunResult(out, status, stats, out.stat().st_size, dict(writer.message_counts))


class _Bar:
    """A tqdm bar over simulated seconds, with the real-time factor."""

    def __init__(self, total_s: float) -> None:
        from tqdm import tqdm

        self._bar = tqdm(
            total=round(total_s),
            unit="sim s",
            desc="simulating",
            file=sys.stderr,
            dynamic_ncols=True,
            disable=None,  # no bar when stderr is not a terminal (CI, pipes)
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} s "
            "[{elapsed}<{remaining}{postfix}]",
        )
        self._t0 = time.perf_counter()
        self._done = 0

    def update(self, k: int, t_s: float) -> None:
        now = round(t_s)
        if now - self._done >= 10 or k == 0:
            self._bar.update(now - self._done)
            self._done = now
            wall = time.perf_counter() - self._t0
            self._bar.set_postfix_str(f"{t_s / wall:.0f}x real time" if wall > 0 else "")

    def close(self) -> None:
        self._bar.close()


def _progress(total_s: float, enabled: bool) -> _Bar | None:
    return _Bar(total_s) if enabled else None
