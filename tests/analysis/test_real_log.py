"""Analysis of a log written by a real run: one simulated hour of traffic with real SUMO.

The run is made once per session in a subprocess (libsumo: one simulation per process), with
the pheromone snapshots and the scene thinned out to keep the file small; everything the
metrics need (truth, detections, states, the final S2 map) is logged at its default rate.
"""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from analysis.heatmap import comparison_cells, heat_score, reconstruction, truth_density
from analysis.loader import load_log
from analysis.report import compute_report
from bridge.log import LogReader
from bridge.log import topics as T

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def hour_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("real") / "traffic-1h.mcap"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bridge.cli",
            "run",
            str(ROOT / "scenarios" / "traffic.toml"),
            "--seed",
            "3",
            "--out",
            str(out),
            "--no-progress",
            "--set",
            "log.maps_period_s=600",
            "--set",
            "log.scene_period_s=5",
            "--set",
            "log.decisions=false",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=1200,
    )
    assert proc.returncode == 0, proc.stderr
    return out


def test_heat_map_of_an_hour_is_clearly_better_than_a_random_map(hour_log: Path) -> None:
    data = load_log(hour_log)
    rep = compute_report(data)
    q = rep["cars"]["heat"]["q_heat"]
    assert q is not None and q > 0.3
    # the same score for a random map over the same comparison cells
    grid = data.grid()
    area, comp = comparison_cells(grid, data.mask("road"))
    g = truth_density(grid, area, data.t_s, data.cars.present_xy_m, 300.0)
    s2 = np.asarray(data.final_maps["traffic/S2"].values, dtype=np.float64)
    r = reconstruction(grid, s2, area)
    assert heat_score(r, g, comp).q == pytest.approx(q)
    rng = np.random.default_rng(0)
    random_q = [
        heat_score(rng.permutation(r.ravel()).reshape(r.shape), g, comp).q for _ in range(5)
    ]
    assert max(random_q) < q - 0.2


def test_offline_window_efficiency_equals_the_runs_own_numbers(hour_log: Path) -> None:
    data = load_log(hour_log)
    rep = compute_report(data)
    with LogReader(hour_log) as log:
        own = {m.window: m.values["eta_cars"] for m in log.read(T.METRICS)}
    eta_mean_own = np.nanmean([v for k, v in own.items() if k * 30 >= 300 and v is not None])
    assert rep["cars"]["eta_mean"] == pytest.approx(eta_mean_own, abs=1e-12)
    assert len(own) == 120
    assert 0.05 < rep["cars"]["eta_mean"] < 1.0


def test_efficiency_is_above_a_random_walk_on_the_same_traffic(hour_log: Path) -> None:
    """Sanity of the whole chain: BB-SvA sees more of the traffic than a random walk would on
    the same cars (the replay of this very log)."""
    out = hour_log.with_name("random.mcap")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bridge.cli",
            "run",
            str(ROOT / "scenarios" / "traffic.toml"),
            "--seed",
            "3",
            "--strategy",
            "random",
            "--duration",
            "1200",
            "--out",
            str(out),
            "--no-progress",
            "--set",
            "run.traffic_source=replay",
            "--set",
            f"run.replay_log={hour_log}",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=1200,
    )
    assert proc.returncode == 0, proc.stderr
    series = compute_report(load_log(out))["cars"]["series"]
    start = np.asarray(series["start_s"], dtype=float)
    rnd = np.asarray(series["eta"], dtype=float)[(start >= 300) & (start < 1200)]
    with LogReader(hour_log) as log:
        own = np.asarray(
            [m.values["eta_cars"] for m in log.read(T.METRICS) if 300 <= m.t_start_s < 1200],
            dtype=float,
        )
    assert len(own) == len(rnd) == 30
    # paired by window: the same cars are in the city in both runs
    assert own.mean() > rnd.mean()
    assert stats.ttest_rel(own, rnd, alternative="greater").pvalue < 0.01


@pytest.mark.parametrize("fraction", [0.3, 0.6, 0.9])
def test_a_truncated_copy_reads_up_to_its_last_chunk(
    hour_log: Path, tmp_path: Path, fraction: float
) -> None:
    size = hour_log.stat().st_size
    cut = tmp_path / "cut.mcap"
    with open(hour_log, "rb") as src, open(cut, "wb") as dst:
        dst.write(src.read(int(size * fraction)))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with LogReader(cut) as log:
            assert log.truncated
            n_states = log.topics().get(T.STATE, 0)
            last = [s.t_s for s in log.read(T.STATE)]
    assert any("recovered" in str(w.message) for w in caught)
    assert 0 < n_states < 7200
    assert last == sorted(last) and last[-1] < 3600 * min(1.0, fraction + 0.25)


def test_a_file_that_is_not_mcap_is_a_clear_cli_error(tmp_path: Path) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("this is not a log\n")
    proc = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "report", str(bad)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    assert "not an MCAP file" in proc.stderr and str(bad) in proc.stderr
    assert "Traceback" not in proc.stderr


def test_report_and_map_commands_on_the_real_log(hour_log: Path, tmp_path: Path) -> None:
    png = tmp_path / "map.png"
    outs = []
    for args in (
        ["report", "--json", str(hour_log)],
        ["map", str(hour_log), "--out", str(png)],
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "bridge.cli", *args],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        assert proc.returncode == 0, proc.stderr
        outs.append(proc.stdout)
    assert png.stat().st_size > 20_000
    rep = json.loads(outs[0])
    # the JSON carries the η series it summarises: 120 windows of 30 s in an hour
    eta = rep["cars"]["series"]["eta"]
    assert len(eta) == rep["cars"]["n_windows"] == 120
    last = [v for v in eta[-20:] if v is not None]
    assert rep["cars"]["eta_final"] == pytest.approx(sum(last) / len(last))
    assert outs[1].startswith(f"wrote {png} (traffic: truth vs swarm map")  # default: the task
    # the default run spreads, keeps apart and does not jam: no health warning (swarmcity/health.py)
    h = rep["health"]
    assert h["warnings"] == [], h["warnings"]
    assert h["road_observed_fraction"] > 0.5 and h["pairs_under_1m"] == 0
