"""The tick loop when the traffic source fails mid-run (a SUMO abort): the log is still whole.

A traffic source that raises :class:`SimulationError` at a given time stands in for SUMO
aborting; the loop, the swarm and the writer are the real ones (plain area, no SUMO needed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bridge.cosim.clock import Clock
from bridge.cosim.runner import plain_world
from bridge.cosim.scenario import load_scenario
from bridge.cosim.sim import CoSimulation
from bridge.log import LogReader, LogWriter
from bridge.log import topics as T
from bridge.traffic.protocol import TrafficFrame
from swarmcity.ages import initial_ages
from swarmcity.errors import SimulationError
from swarmcity.swarm import Swarm


class AbortingTraffic:
    """Two cars driving east until ``abort_s``, then an error like a SUMO abort."""

    step_s = 0.5

    def __init__(self, abort_s: float) -> None:
        self.abort_s = abort_s

    def advance(self, t_s: float) -> TrafficFrame:
        if t_s >= self.abort_s:
            raise SimulationError(f"SUMO aborted at {t_s} s (test)")
        xy = np.array([[5.0 + t_s, 20.0], [60.0, 30.0]])
        return TrafficFrame(
            t_s=t_s,
            vehicle_ids=("a", "b"),
            vehicle_xy_m=xy,
            vehicle_type=("car", "car"),
            vehicle_colour=np.zeros((2, 3), dtype=np.uint8),
            vehicle_nox_mg_s=np.zeros(2),
        )

    def close(self) -> None:
        pass


def test_an_aborting_source_leaves_a_finished_log_that_says_error(tmp_path: Path) -> None:
    sc = load_scenario(
        None,
        ["run.task=surveillance", "run.drones=3", "grid.search_cell_m=12", "run.duration_s=60"],
    )
    world, _ = plain_world(sc)
    rng = np.random.default_rng(0)
    ages = initial_ages(world.grid, 30.0, 0.6, rng)
    swarm = Swarm(world, sc.swarm, 3, "bbsva", 1, "environment", initial_age_s=ages)
    out = tmp_path / "abort.mcap"
    with pytest.raises(SimulationError), LogWriter(out, sc.log, handle_signals=False) as log:
        CoSimulation(
            clock=Clock(0.1, 0.5, 0.5, 60.0),
            world=world,
            swarm=swarm,
            traffic=AbortingTraffic(abort_s=20.0),
            environment=None,
            log=log,
            task="surveillance",
            footprint_radius_m=10.0,
            p_det=1.0,
            rng_detect=rng,
            initial_age_s=ages,
            a_min_s=30.0,
        ).run()
    with LogReader(out) as log:
        assert not log.truncated
        end = log.run_end
        assert end is not None and end.status == "error" and "SUMO aborted" in end.message
        times = [f.t_s for f in log.traffic_frames()]
        assert times[-1] == pytest.approx(19.5) and len(times) == 40
        assert log.topics()[T.STATE] == 40
