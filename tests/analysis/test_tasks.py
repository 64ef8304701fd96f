"""Every log kind, from short real runs: report, JSON series, default map, notebook API.

Three runs of 120 s are made once for the module (subprocesses: libsumo allows one simulation
per process): plain-area surveillance (no SUMO), environment and pedestrians (real SUMO). The
traffic task is covered on the one-hour log of ``test_real_log.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import analysis
from analysis.loader import load_log
from analysis.report import compute_report, format_report
from bridge.cli import main as cli_main
from bridge.log import LogReader
from bridge.log import topics as T

ROOT = Path(__file__).resolve().parents[2]
DURATION_S = 120.0


def _run(scenario: str, out: Path, *extra: str) -> Path:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bridge.cli",
            "run",
            str(ROOT / "scenarios" / scenario),
            "--seed",
            "2",
            "--out",
            str(out),
            "--no-progress",
            "--set",
            f"run.duration_s={DURATION_S}",
            "--set",
            "log.decisions=false",
            *extra,
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.fixture(scope="module")
def surv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _run("surveillance.toml", tmp_path_factory.mktemp("surv") / "surv.mcap")


@pytest.fixture(scope="module")
def env(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _run(
        "environment.toml",
        tmp_path_factory.mktemp("env") / "env.mcap",
        "--set",
        "log.truth_env_period_s=30",
        "--set",
        "log.scene_period_s=10",
    )


@pytest.fixture(scope="module")
def ped(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _run(
        "pedestrians.toml",
        tmp_path_factory.mktemp("ped") / "ped.mcap",
        "--set",
        "log.maps_period_s=60",
        "--set",
        "log.scene_period_s=10",
    )


def _cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = cli_main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


# --- plain area --------------------------------------------------------------------------------


def test_plain_area_report_has_the_information_age(surv: Path) -> None:
    d = load_log(surv)
    rep = compute_report(d)
    with LogReader(surv) as r:
        n_states = r.topics()[T.STATE]
        n_drones = len(next(iter(r.read(T.STATE))).drone_id)
    assert rep["run"]["n_instants"] == n_states > 0
    assert rep["run"]["n_drones"] == n_drones == 5
    assert rep["run"]["covered_to_s"] == pytest.approx(DURATION_S)
    a = rep["age"]
    # E(0) = E0: the series starts from the initial ages stored in the log
    assert a["series"]["E"][0] == pytest.approx(rep["run"]["e0"], rel=1e-9)
    assert a["series"]["t_s"][0] == 0.0 and len(a["series"]["E"]) == 12
    assert 0 < a["E_final"] <= 1.5
    # E_mean averages over [5 a_min, T]: undefined for a run shorter than 5 a_min
    assert (a["E_mean"] is None) == (a["t_burn_s"] >= DURATION_S)
    # mean <= p95 <= max of the age distribution at the end
    assert 0 < a["mean_age_over_a_min"] <= a["p95_age_over_a_min"] <= a["max_age_over_a_min"]
    assert rep["operations"]["airborne_fraction"] > 0.5
    text = format_report(rep)
    assert "information age" in text and "η_final (last 600 s)" not in text
    assert "no cars or pedestrians" in text


def test_plain_area_map_defaults_to_the_age_map(
    surv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    png = tmp_path / "age.png"
    code, out, err = _cli(capsys, "map", str(surv), "--out", str(png))
    assert code == 0, err
    assert "information age" in out and png.stat().st_size > 10_000
    code, _out, err = _cli(capsys, "map", str(surv), "--out", str(png), "--kind", "traffic")
    assert code == 2 and "--kind age" in err and "Traceback" not in err


def test_report_json_carries_the_series(surv: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _cli(capsys, "report", "--json", str(surv))
    assert code == 0, err
    rep = json.loads(out)
    assert len(rep["cars"]["series"]["start_s"]) == int(DURATION_S // 30)
    assert len(rep["age"]["series"]["t_s"]) == len(rep["age"]["series"]["E"]) > 0
    # the notebook API gives the same dict
    log = analysis.open_log(surv)
    api = log.report()
    api["run"]["path"] = rep["run"]["path"]
    assert api == rep


def test_notebook_api_arrays(surv: Path) -> None:
    log = analysis.open_log(surv)
    n, nd = len(log.t_s), len(log.drone_ids)
    assert log.drone_xy_m.shape == (n, nd, 2) and log.mode.shape == (n, nd)
    assert log.scenario["run"]["task"] == log.run.task == "surveillance"
    assert np.isfinite(log.drone_xy_m).all()
    det = log.detections()
    assert len({len(v) for v in det.values()}) == 1
    m = log.metrics()
    assert len(m["t_start_s"]) == int(DURATION_S // 30)
    pd = pytest.importorskip("pandas")
    frames = log.to_pandas()
    assert isinstance(frames["states"], pd.DataFrame)
    assert len(frames["states"]) == n * nd
    assert set(frames["states"]["mode"]) <= set(log.run.mode_names)
    assert len(frames["age"]) == len(log.report()["age"]["series"]["E"])


# --- environment and pedestrians (real SUMO) ------------------------------------------------


@pytest.mark.sumo
def test_environment_report_fields_and_age_map(
    env: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rep = compute_report(load_log(env))
    assert rep["run"]["task"] == "environment"
    assert rep["age"]["E_final"] is not None and rep["age"]["series"]["E"]
    f = rep["fields"]
    assert {"temperature", "pollution"} <= set(f)
    assert all(v["n_cells"] > 0 and v["rmse"] is not None for v in f.values())
    png = tmp_path / "env.png"
    code, out, err = _cli(capsys, "map", str(env), "--out", str(png))
    assert code == 0, err
    assert out.startswith(f"wrote {png} (information age")
    code, out, err = _cli(capsys, "map", str(env), "--out", str(png), "--kind", "temperature")
    assert code == 0 and "RMSE" in out, err


@pytest.mark.sumo
def test_pedestrian_report_and_default_map(
    ped: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = load_log(ped)
    rep = compute_report(d)
    p = rep["pedestrians"]
    assert p["mean_present"] > 0 and p["n_windows"] == int(DURATION_S // 30)
    assert len(p["series"]["eta"]) == p["n_windows"]
    # η of each window by hand from the arrays: distinct present / distinct detected of those
    k = d.pedestrians
    w = np.floor(d.t_s / 30.0 + 1e-9).astype(int)
    for j, eta in enumerate(p["series"]["eta"]):
        rows = np.flatnonzero(w == j)
        pres = set(np.concatenate([k.present.row(i) for i in rows]).tolist())
        det = set(np.concatenate([k.detected.row(i) for i in rows]).tolist()) & pres
        assert eta == pytest.approx(len(det) / len(pres))
    png = tmp_path / "ped.png"
    code, out, err = _cli(capsys, "map", str(ped), "--out", str(png))
    assert code == 0, err
    assert out.startswith(f"wrote {png} (pedestrians:")


def test_the_guides_notebook_example_runs(surv: Path, tmp_path: Path) -> None:
    png = tmp_path / "nb.png"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "docs" / "examples" / "notebook.py"), str(surv), str(png)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "E_final" in proc.stdout and png.stat().st_size > 10_000
