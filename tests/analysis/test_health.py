"""The warnings of a run that went wrong (swarmcity/health.py): rules, figures, where they show."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.loader import load_log
from analysis.report import compute_report
from bridge.cli.run import summary_text
from bridge.cosim.runner import RunResult
from bridge.cosim.scenario import load_scenario
from bridge.cosim.sim import RunStats
from swarmcity.health import (
    LOCAL_FRACTION,
    SPREAD_M,
    HealthTracker,
    RunHealth,
    coverable_fraction,
    run_warnings,
)

ROOT = Path(__file__).resolve().parents[2]


def _health(**kw: object) -> RunHealth:
    base: dict[str, object] = {
        "duration_s": 3600.0,
        "road_observed_fraction": 0.8,
        "coverable_fraction": 1.0,
        "drone_spread_m": (200.0, 150.0),
        "drone_sensing_s": (3000.0, 3000.0),
        "speed_m_s": 5.0,
        "min_separation_m": 3.0,
        "pairs_under_1m": 0,
        "teleports": 2,
    }
    base.update(kw)
    return RunHealth(**base)  # type: ignore[arg-type]


def test_a_healthy_run_has_no_warning() -> None:
    assert run_warnings(_health()) == []


def test_each_rule_fires_alone() -> None:
    local = run_warnings(_health(road_observed_fraction=0.078))
    assert len(local) == 1 and "stayed local: 7.8 %" in local[0]
    assert run_warnings(_health(road_observed_fraction=0.45))
    # footprints that could sweep only 20 % of the roads: 11 % observed is then fine ...
    assert run_warnings(_health(road_observed_fraction=0.11, coverable_fraction=0.2)) == []
    # ... but not under half of it
    assert run_warnings(_health(road_observed_fraction=0.09, coverable_fraction=0.2))
    # the rule waits until the drones flew 1.5 km on average (take-off, the first legs)
    short = {"drone_sensing_s": (250.0, 250.0), "duration_s": 300.0}
    assert run_warnings(_health(road_observed_fraction=0.1, **short)) == []
    patch = run_warnings(_health(drone_spread_m=(200.0, 30.0)))
    assert len(patch) == 1 and "1 (30 m)" in patch[0]
    # a drone that flew less than 1.5 km while sensing may stay close (a short or slow run)
    assert run_warnings(_health(drone_spread_m=(200.0, 30.0), drone_sensing_s=(3000, 200))) == []
    near = run_warnings(_health(pairs_under_1m=3, min_separation_m=0.11))
    assert len(near) == 1 and "3 sampled instant(s)" in near[0] and "0.11 m" in near[0]
    tele = run_warnings(_health(teleports=118))
    assert len(tele) == 1 and "118 vehicles (118 per hour)" in tele[0] and "jams" in tele[0]
    # more than a few per hour: 5 in 10 min are allowed, 6 are not
    assert run_warnings(_health(teleports=5, duration_s=600.0)) == []
    assert run_warnings(_health(teleports=6, duration_s=600.0))
    assert run_warnings(_health(teleports=None)) == []


def test_coverable_fraction_by_hand() -> None:
    # 10 drones x 600 s x 2 R_f (20 m) x 5 m/s = 600 000 m² against 1.2 km² of road
    assert coverable_fraction(6000.0, 10.0, 5.0, 1.2e6) == 0.5
    assert coverable_fraction(6000.0, 10.0, 5.0, 1e5) == 1.0
    assert math.isnan(coverable_fraction(1.0, 10.0, 5.0, 0.0))


def test_tracker_figures_by_hand() -> None:
    road = np.zeros((10, 10), dtype=bool)
    road[0, :] = True  # 10 road cells of 2 m
    tr = HealthTracker(road, 2.0, 3, 10.0, 5.0)
    cells_a = np.array([0, 1, 2, 55])  # three road cells and one off the road
    # drone 0 at (0, 0) then (6, 8): spread = RMS distance from (3, 4) = 5 m; drone 1 sits 0.5 m
    # from drone 2 (under 1 m) at the first instant; drone 2 is landed at the second
    xy1 = np.array([[0.0, 0.0], [20.0, 0.0], [20.5, 0.0]])
    xy2 = np.array([[6.0, 8.0], [20.0, 0.0], [20.5, 0.0]])
    tr.observe(xy1, np.array([True, True, True]), np.array([True, True, True]), cells_a, 0.5)
    tr.observe(xy2, np.array([True, True, False]), np.array([True, True, False]), cells_a[:1], 0.5)
    h = tr.health(1.0, None)
    assert h.road_observed_fraction == 0.3
    assert h.drone_spread_m[0] == 5.0 and h.drone_spread_m[1] == 0.0
    assert h.drone_sensing_s == (1.0, 1.0, 0.5)
    assert h.min_separation_m == 0.5 and h.pairs_under_1m == 1
    # 2.5 drone-s x 20 m x 5 m/s = 250 m² against 40 m² of road
    assert h.coverable_fraction == 1.0
    assert SPREAD_M > 5.0 and LOCAL_FRACTION < 1.0


def test_the_run_summary_prints_the_warnings() -> None:
    scenario = load_scenario(None, [], {})

    def text(h: RunHealth | None) -> str:
        stats = RunStats(t_s=3600.0, wall_s=100.0, health=h)
        return summary_text(RunResult(Path("out/run.mcap"), "completed", stats, 10, {}), scenario)

    bad = text(_health(road_observed_fraction=0.05, pairs_under_1m=2, teleports=118))
    assert "road area observed: 5.0 %" in bad
    assert bad.count("warning: ") == 3
    good = text(_health())
    assert "road area observed: 80.0 %" in good and "warning" not in good
    assert "road area observed" not in text(None)  # no swarm: no figures


@pytest.mark.sumo
def test_a_swarm_confined_by_a_tiny_far_field_is_warned_about(tmp_path: Path) -> None:
    # all the weight on the far field, whose radius holds no cell: every candidate scores 0.5,
    # the drones random-walk around their bases (SwarmCity, 600 s)
    out = tmp_path / "local.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "run", "--duration", "600", "--out", str(out),
         "--no-progress", "--set", "swarm.behaviours.weights=[0, 0, 0, 0, 1, 0]",
         "--set", "swarm.behaviours.r_ff_m=0", "--set", "log.decisions=false",
         "--set", "log.maps_period_s=600", "--set", "log.scene_period_s=10"],
        capture_output=True, text=True, cwd=ROOT, timeout=900,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "warning: drones stayed local" in proc.stdout
    rep = compute_report(load_log(out), age=False)
    h = rep["health"]
    assert h["road_observed_fraction"] < LOCAL_FRACTION * h["coverable_fraction"]
    assert any("drones stayed local" in w for w in rep["warnings"])
    # the summary and the report saw the same figures
    line = next(x for x in proc.stdout.splitlines() if x.startswith("road area observed"))
    assert f"{100 * h['road_observed_fraction']:.1f} %" in line
