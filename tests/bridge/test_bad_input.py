"""Bad input to ``swarmcity run`` gets exit 2 and one clear line naming the flag or field, the
value and what was expected; no traceback, and nothing is written (issue 11, table rows).

The CLI is called in-process (``bridge.cli.main``); runs that need SUMO run in a subprocess
(libsumo allows one simulation per process).
"""

from __future__ import annotations

import dataclasses
import gzip
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from bridge.cli import main
from bridge.cosim.scenario import load_scenario
from swarmcity.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
SURVEILLANCE = str(ROOT / "scenarios" / "surveillance.toml")


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    rc = main(argv)
    err = capsys.readouterr().err
    return rc, err


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--duration", "inf"], ["--duration inf", "run.duration_s", "finite", "inf"]),
        (["--duration", "nan"], ["--duration nan", "run.duration_s", "NaN"]),
        (["--duration", "0.1"], ["--duration 0.1", "run.duration_s", "at least one epoch"]),
        (["--drones", "-3"], ["--drones -3", "run.drones", "[0, 250]", "-3"]),
        (["--seed", "-1"], ["--seed -1", "run.seed", "-1"]),
        (["--strategy", "bogus"], ["--strategy bogus", "run.strategy", "bbsva", "'bogus'"]),
        (
            ["--set", "traffic.step_s=0.3"],
            ["--set traffic.step_s=0.3", "'traffic.step_s'", "swarm.radio.period_s", "0.3"],
        ),
        (
            ["--set", "swarm.sensing.footprint_radius_m=1e6"],
            ["swarm.sensing.footprint_radius_m", "(0.0, 100.0]", "1000000.0"],
        ),
        (
            ["--set", "swarm.motion.speed_m_s=1e6"],
            ["swarm.motion.speed_m_s", "(0.0, 30.0]", "1000000.0"],
        ),
        (
            ["--set", "swarm.battery.endurance_s=inf"],
            ["--set swarm.battery.endurance_s=inf", "swarm.battery.endurance_s", "finite"],
        ),
        (["--set", "swarm.layers.k_delta_1_s=nan"], ["swarm.layers.k_delta_1_s", "NaN"]),
        (["--set", "swarm.avoidance.r_s_m=500"], ["swarm.avoidance.r_s_m", "50.0"]),
        (["--set", "swarm.radio.period_s=60"], ["swarm.radio.period_s", "10.0"]),
        (["--set", "swarm.motion.control_dt_s=0"], ["swarm.motion.control_dt_s", "0.001"]),
        (["--set", "area.width_m=1e400"], ["area.width_m", "finite"]),
        (["--set", "run.drones=99999999999999999999"], ["run.drones", "[0, 250]"]),
        (["--set", "swarm.motion=3"], ["swarm.motion", "a table"]),
    ],
)
def test_bad_value_names_its_origin_field_and_expectation(
    args: list[str], words: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run.mcap"
    rc, err = run_cli(["run", SURVEILLANCE, "--no-progress", "--out", str(out), *args], capsys)
    assert rc == 2, err
    assert err.startswith("swarmcity: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    assert not out.exists()


def test_cli_value_is_not_blamed_on_the_file(capsys: pytest.CaptureFixture[str]) -> None:
    rc, err = run_cli(["run", SURVEILLANCE, "--drones", "-3", "--no-progress"], capsys)
    assert rc == 2 and "surveillance.toml" not in err, err


def test_file_value_is_blamed_on_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[run]\ntask = "surveillance"\ndrones = -3\n')
    with pytest.raises(ConfigError) as info:
        load_scenario(bad, ["swarm.motion.speed_m_s=3"], {"run": {"seed": 2}})
    assert info.value.source == str(bad) and info.value.field == "run.drones"


def test_replaced_config_is_validated_too() -> None:
    """Validation lives in ``__post_init__``: a config made with dataclasses.replace is checked."""
    sc = load_scenario(SURVEILLANCE)
    with pytest.raises(ConfigError, match=r"speed_m_s.*30\.0"):
        dataclasses.replace(sc.swarm.motion, speed_m_s=1e6)
    with pytest.raises(ConfigError, match="finite"):
        dataclasses.replace(sc.swarm.battery, reserve_s=float("inf"))
    with pytest.raises(ConfigError, match="drones"):
        dataclasses.replace(sc.run, drones=-3)
    with pytest.raises(ConfigError, match=r"traffic\.step_s"):
        dataclasses.replace(sc, traffic=dataclasses.replace(sc.traffic, step_s=0.3))
    ok = dataclasses.replace(sc.swarm.motion, speed_m_s=3)
    assert isinstance(ok.speed_m_s, float) and ok.speed_m_s == 3.0
    # inf stays allowed where it means "no limit" (its default)
    assert dataclasses.replace(sc.swarm.faults, r_com_m=float("inf")).r_com_m == float("inf")


def test_inf_is_accepted_where_it_means_no_limit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run.mcap"
    argv = ["run", SURVEILLANCE, "--no-progress", "--duration", "2", "--out", str(out)]
    rc, err = run_cli([*argv, "--set", "swarm.faults.r_com_m=inf"], capsys)
    assert rc == 0, err
    assert out.stat().st_size > 0


# --- networks and route files ---------------------------------------------------------------


@pytest.fixture(scope="module")
def grid_net(tmp_path_factory: pytest.TempPathFactory) -> Path:
    sys.path.insert(0, str(ROOT / "tests" / "city"))
    from test_city import make_netgenerate_net

    return make_netgenerate_net(tmp_path_factory.mktemp("net") / "grid.net.xml")


@pytest.mark.parametrize("name", ["other.rou.xml", "other.rou.xml.gz"])
def test_routes_for_another_network_are_refused_before_the_run(
    name: str,
    grid_net: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Plain and gzipped route files (SUMO reads both) are read and checked against the net."""
    routes = tmp_path / name
    text = (
        '<routes>\n  <trip id="a" depart="0" from="A0A1" to="e_main_1"/>\n'
        '  <route id="r" edges="A0A1 zz_1 zz_2"/>\n</routes>\n'
    )
    routes.write_bytes(gzip.compress(text.encode()) if name.endswith(".gz") else text.encode())
    out = tmp_path / "run.mcap"
    monkeypatch.setenv("SWARMCITY_CACHE", str(tmp_path / "cache"))
    argv = ["run", "--net", str(grid_net), "--routes", str(routes), "--out", str(out)]
    rc, err = run_cli([*argv, "--no-progress", "--duration", "5"], capsys)
    assert rc == 2, err
    assert "city.routes" in err and str(routes) in err, err
    for edge in ("'e_main_1'", "'zz_1'", "'zz_2'"):
        assert edge in err, err
    assert "3 of the 4 edges named in" in err and "Traceback" not in err
    assert not out.exists()


def test_a_route_file_that_is_not_gzip_is_a_clear_error(
    grid_net: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    routes = tmp_path / "plain.rou.xml.gz"
    routes.write_text("<routes/>\n")  # named .gz, but not compressed
    monkeypatch.setenv("SWARMCITY_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "run.mcap"
    argv = ["run", "--net", str(grid_net), "--routes", str(routes), "--out", str(out)]
    rc, err = run_cli([*argv, "--no-progress", "--duration", "5"], capsys)
    assert rc == 2 and "city.routes: cannot read" in err and str(routes) in err, err
    assert "gzip" in err and "Traceback" not in err and not out.exists()


@pytest.mark.sumo
def test_gzipped_network_runs(grid_net: Path, tmp_path: Path) -> None:
    """``--net city.net.xml.gz`` (SUMO reads gzipped nets) is accepted and runs for real."""
    gz = tmp_path / "grid.net.xml.gz"
    with open(grid_net, "rb") as src, gzip.open(gz, "wb") as dst:
        shutil.copyfileobj(src, dst)
    out = tmp_path / "gz.mcap"
    env = {**os.environ, "SWARMCITY_CACHE": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "bridge.cli", "run", "--net", str(gz), "--drones", "2",
           "--duration", "10", "--no-progress", "--out", str(out),
           "--set", "traffic.cars=20", "--set", "pedestrians.enabled=false"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    from bridge.log.reader import LogReader

    reader = LogReader(out)
    frames = list(reader.read("/truth/traffic"))
    assert len(frames) == 20 and max(f.n_vehicles for f in frames) > 0
    reader.close()
