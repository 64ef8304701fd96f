"""Composition root of one run: scenario -> city, world, swarm, traffic, log -> CoSimulation.

Randomness comes from one seed: ``SeedSequence(run.seed)`` spawns the streams of the swarm
(which spawns its own per purpose), the camera's detections, the traffic demand and the initial
information ages; SUMO gets ``--seed run.seed``.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bridge.cosim import live as live_view
from bridge.cosim.clock import Clock
from bridge.cosim.live import LiveOptions
from bridge.cosim.scenario import Scenario, scenario_toml_text
from bridge.cosim.sim import CoSimulation, RunStats
from bridge.log import topics as T
from bridge.log.geo import geo_frame_for, log_writer, street_codes
from bridge.log.output import OUT_FIELD, LogOutput
from bridge.log.replay import ReplaySource
from bridge.log.writer import (
    LogWriter,
    RunInterrupted,
    check_interrupt,
    interrupt_signals,
    software_versions,
)
from bridge.traffic.protocol import TrafficSource
from swarmcity.ages import a_min_s, initial_ages
from swarmcity.errors import ConfigError, InputError, LogWriteError, SwarmCityError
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
        return open_replay(scenario)
    from bridge.traffic.live import LiveSumo

    return LiveSumo(
        city,
        seed=scenario.run.seed,
        step_s=scenario.traffic.step_s,
        rng=streams.demand,
        pedestrians=scenario.run.task == "pedestrians" or scenario.pedestrians.enabled,
    )


def open_replay(scenario: Scenario, clock: Clock | None = None) -> ReplaySource:
    """Open ``run.replay_log`` for a replay and check what can be checked before the city is
    built: the file is a readable SwarmCity log with ``/truth/traffic`` at the run's step and,
    given the run's ``clock``, frames up to its last instant. Errors name ``run.replay_log``."""
    path = scenario.run.replay_log
    if Path(path).is_dir():
        raise InputError(f"{REPLAY_FIELD}: {path} is a directory; expected a SwarmCity MCAP log")
    try:
        src = ReplaySource(path, step_s=scenario.traffic.step_s)
    except SwarmCityError as exc:
        raise InputError(f"{REPLAY_FIELD}: {exc}") from None
    if clock is not None:
        try:
            last_s = clock.epoch_time_s(max(clock.n_epochs - 1, 0))
            src.check_covers(last_s, clock.duration_s)
        except SwarmCityError as exc:
            src.close()
            raise InputError(f"{REPLAY_FIELD}: {exc}") from None
    return src


REPLAY_FIELD = "run.replay_log"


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


def _same_file(a: str | Path, b: str | Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return Path(a).expanduser().resolve() == Path(b).expanduser().resolve()


def check_output(scenario: Scenario) -> LogOutput:
    """The run's :class:`LogOutput` after every check that needs no writing: ``run.out`` is a
    file path in a place that exists or can be created, and is not the replayed log."""
    output = LogOutput(scenario.run.out)
    run = scenario.run
    if scenario.uses_sumo and run.traffic_source == "replay" and run.replay_log:
        for mine in (output.out, output.partial):
            if _same_file(mine, run.replay_log):
                raise InputError(
                    f"{OUT_FIELD} and {REPLAY_FIELD} are the same file ({run.replay_log}): the "
                    "run would replace the traffic it replays; write the replay to another --out"
                )
    return output


def run_scenario(
    scenario: Scenario,
    *,
    progress: bool = True,
    handle_signals: bool = True,
    live: LiveOptions | None = None,
) -> RunResult:
    """Run one scenario to completion (or until interrupted) and write its log.

    Everything that can be checked is checked before the first byte is written: ``run.out``
    (a file path, writable, not locked by another run, not the replay log) and
    ``run.replay_log`` (readable, long enough, recorded on this city). If set-up fails, nothing
    is written and an existing ``run.out`` is left as it was. Once the run has started, the log
    is finished properly whatever happens (see :class:`~bridge.log.writer.LogWriter`) and then
    renamed onto ``run.out``: on Ctrl-C/SIGTERM ``/run/end`` says ``interrupted`` and the
    :class:`~bridge.log.writer.RunInterrupted` propagates, with a note saying where the log
    is; on a SUMO abort or any other error it says ``error`` and the exception propagates. A
    failed write (disk full) keeps the partial file and raises one
    :class:`~swarmcity.errors.LogWriteError`.
    ``live``: serve the run to Foxglove and/or pace it (``--live``, ``--realtime``,
    :mod:`bridge.cosim.live`).
    """
    with interrupt_signals(handle_signals):
        try:
            return _run_scenario(scenario, progress, handle_signals, live)
        except KeyboardInterrupt as exc:
            if isinstance(exc, RunInterrupted):
                raise
            raise RunInterrupted("SIGINT") from None


def _run_scenario(
    scenario: Scenario, progress: bool, handle_signals: bool, live: LiveOptions | None
) -> RunResult:
    run = scenario.run
    streams = Streams.from_seed(run.seed)
    sw = scenario.swarm
    clock = Clock(sw.motion.control_dt_s, sw.epoch_s, scenario.traffic.step_s, run.duration_s)
    output = check_output(scenario)
    replay = None
    if scenario.uses_sumo and run.traffic_source == "replay":
        replay = open_replay(scenario, clock)
    traffic: TrafficSource | None = replay
    try:
        moved = output.acquire()
    except BaseException:
        if replay is not None:
            replay.close()
        raise
    server = None
    try:
        for aside in moved:
            print(
                f"swarmcity: note: {output.partial} was left by a run that did not finish "
                f"(killed?); kept it as {aside} (swarmcity report reads it up to its last "
                "complete chunk)",
                file=sys.stderr,
            )
        server = live_view.start(live)  # a port in use stops here, before the log is written
        writer, sim = _set_up(scenario, clock, streams, output, replay, handle_signals, server)
        traffic = sim.traffic
        check_interrupt()
    except BaseException as exc:
        if server is not None:
            server.stop()
        output.abandon()
        if traffic is not None:
            traffic.close()
        kept = f"; {output.out} is left as it was" if output.out.exists() else ""
        exc.add_note(f"nothing was recorded{kept}")
        raise
    bar = _progress(run.duration_s, progress)
    try:
        with writer as log:
            assert log is writer
            sim.run(on_epoch=_checked(live_view.epoch_callback(live, bar.update if bar else None)))
    except LogWriteError:
        raise
    except BaseException as exc:
        if writer.final_path is not None:
            status = "interrupted" if isinstance(exc, KeyboardInterrupt) else "error"
            exc.add_note(
                f"the log is finished (status {status}, up to simulated t = {writer.t_s:.1f} s):"
                f" {writer.final_path}"
            )
        raise
    finally:
        if traffic is not None:
            traffic.close()
        if bar is not None:
            bar.close()
        if server is not None:
            server.stop()
    out = writer.final_path or output.out
    return RunResult(out, "completed", sim.stats, out.stat().st_size, writer.message_counts)


def _checked(then: Callable[[int, float], None] | None) -> Callable[[int, float], None]:
    """The epoch callback that first raises a signal held back while numba compiled."""

    def on_epoch(k: int, t_s: float) -> None:
        check_interrupt()
        if then is not None:
            then(k, t_s)

    return on_epoch


def _set_up(
    scenario: Scenario,
    clock: Clock,
    streams: Streams,
    output: LogOutput,
    replay: ReplaySource | None,
    handle_signals: bool,
    server: live_view.LiveServer | None = None,
) -> tuple[LogWriter, CoSimulation]:
    """City, world, swarm, traffic source, an unopened writer on ``output``, the co-simulation."""
    run = scenario.run
    sw = scenario.swarm
    city = None
    environment = None
    digest = ""
    if scenario.uses_sumo:
        city = load_city_for(scenario)
        world, rasters = city_world(scenario, city)
        environment = city.environment
        offset = tuple(float(v) for v in city.offset_m)
        name = Path(str(city.net_file)).name
        digest = str(city.build.digest)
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
    ext = grid.fine.extent_m
    geo = geo_frame_for(scenario, city)
    city_info = T.CityInfo(
        name=name,
        bbox_m=(ext[0], ext[2], ext[1], ext[3]),
        bases_m=tuple((float(x), float(y)) for x, y in world.bases_xy_m),
        grid=grid.fine,
        search_cell_m=grid.cell_m,
        offset_m=offset,  # type: ignore[arg-type]
        net_digest=digest,
        geo=geo.to_mapping() if geo is not None else {},
    )
    if replay is not None:
        try:
            replay.check_city(city_info)
        except SwarmCityError as exc:
            raise InputError(f"{REPLAY_FIELD}: {exc}") from None
    swarm = None
    if n > 0:
        swarm = Swarm(
            world, sw, n, run.strategy, streams.swarm, SWARM_TASK[run.task], initial_age_s=ages0
        )
    rasters = dict(rasters, initial_age_s=ages0)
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
    attachments = [
        T.city_rasters_npz(rasters, grid.fine),
        T.scenario_toml(scenario_toml_text(scenario)),
    ]
    writer = log_writer(
        geo,
        output.out,
        scenario.log,
        info,
        city_info,
        attachments,
        footprint_radius_m=r_f,
        handle_signals=handle_signals,
        output=output,
        mirror=server,
        streets=(street_codes(rasters["road"], rasters["ped"]), grid.fine) if city else None,
    )
    traffic: TrafficSource | None = replay
    if scenario.uses_sumo and traffic is None:
        traffic = open_traffic(scenario, city, streams)
    sim = CoSimulation(
        clock=clock,
        world=world,
        swarm=swarm,
        traffic=traffic,
        environment=environment,
        log=writer,
        task=run.task,
        footprint_radius_m=r_f,
        p_det=sw.faults.p_det,
        rng_detect=streams.detect,
        initial_age_s=ages0,
        a_min_s=a_min,
    )
    return writer, sim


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
