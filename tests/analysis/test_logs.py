"""End-to-end: small synthetic MCAP logs written with the real LogWriter, read by analysis."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from analysis.loader import load_log
from analysis.report import compute_report, format_report
from bridge.cli import main as cli_main
from bridge.cosim.sensors import camera_hits
from bridge.log import topics as T
from bridge.log.settings import LogSettings
from bridge.log.writer import LogWriter
from bridge.traffic.protocol import TrafficFrame
from swarmcity.efficiency import WindowEfficiency
from swarmcity.grid import GridGeometry
from swarmcity.modes import Mode

SIZE_M, DL = 200.0, 2.0


def _write_log(
    path: Path,
    *,
    seed: int = 0,
    strategy: str = "bbsva",
    duration_s: float = 400.0,
    n_drones: int = 2,
    r_f: float = 10.0,
) -> dict[str, list]:
    """A 200 m city with a cross of roads, cars driving on it, drones flying circles."""
    rng = np.random.default_rng(seed)
    n = int(SIZE_M / DL)
    geo = GridGeometry((0.0, 0.0), DL, (n, n))
    road = np.zeros((n, n), bool)
    road[:, 48:52] = True
    road[48:52, :] = True
    ped = np.zeros((n, n), bool)
    ped[:, 45:47] = True
    area = np.ones((n, n), bool)
    xs, ys = geo.centres()
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    temp = 20 + 0.02 * gx + 3 * np.sin(gy / 50)
    run = T.RunInfo(
        seed=seed,
        strategy=strategy,
        task="traffic",
        duration_s=duration_s,
        scenario={"swarm": {"sensing": {"footprint_radius_m": r_f}, "motion": {"speed_m_s": 5.0}}},
    )
    city = T.CityInfo(
        name="toy",
        bbox_m=(0, 0, SIZE_M, SIZE_M),
        bases_m=((100.0, 100.0),),
        grid=geo,
        search_cell_m=16.0,
    )
    n_cars = 12
    car_pos = rng.uniform(0, SIZE_M, n_cars)
    car_axis = rng.integers(0, 2, n_cars)
    n_p = 4
    online = {"car": WindowEfficiency(30.0), "pedestrian": WindowEfficiency(30.0)}
    self_rep: dict[str, list] = {"car": [], "pedestrian": []}
    s2 = np.zeros((n, n))
    with LogWriter(
        path,
        LogSettings(truth_env_coarsen=1),
        run=run,
        city=city,
        attachments=[T.city_rasters_npz({"road": road, "ped": ped, "area": area}, geo)],
        handle_signals=False,
    ) as log:
        for k in range(int(duration_s / 0.5)):
            t = k * 0.5
            along = (car_pos + 3.0 * t) % SIZE_M
            cxy = np.where(
                car_axis[:, None] == 0,
                np.stack([along, np.full(n_cars, 100.0)], 1),
                np.stack([np.full(n_cars, 100.0), along], 1),
            )
            if k > 200:  # a car leaves the city: ids must stay coded consistently
                cxy, cids = cxy[1:], [f"veh{i}" for i in range(1, n_cars)]
            else:
                cids = [f"veh{i}" for i in range(n_cars)]
            pxy = np.stack([np.full(n_p, 91.0), (np.arange(n_p) * 50 + 0.5 * t) % SIZE_M], 1)
            frame = T.quantise_frame(
                TrafficFrame(
                    t,
                    tuple(cids),
                    cxy,
                    tuple("car" for _ in cids),
                    np.zeros((len(cids), 3), np.uint8),
                    np.zeros(len(cids)),
                    tuple(f"p{i}" for i in range(n_p)),
                    pxy,
                )
            )
            ang = 2 * np.pi * t / 120.0 + np.arange(n_drones) * np.pi
            dxy = np.stack([100 + 60 * np.cos(ang), 100 + 60 * np.sin(ang)], 1)
            mode = np.full(n_drones, Mode.SURVEY, dtype=np.int64)
            if 100 <= t < 130:
                mode[0] = Mode.LANDED
            if t == 130:
                log.write_event(T.Event(t, "battery_exchange", 0, {}))
            sensing = (mode == Mode.SURVEY) | (mode == Mode.RETURN) | (mode == Mode.QUEUED)
            state = T.SwarmState(
                t,
                np.arange(n_drones),
                dxy,
                dxy,
                np.zeros((n_drones, 2)),
                mode,
                np.ones(n_drones),
                np.zeros((n_drones, 2), np.int64),
                tuple("traffic" for _ in range(n_drones)),
                sensing,
            )
            hc = camera_hits(dxy, sensing, frame.vehicle_xy_m, r_f, 1.0, rng)
            hp = camera_hits(dxy, sensing, frame.person_xy_m, r_f, 1.0, rng)
            kinds = ("car",) * len(hc) + ("pedestrian",) * len(hp)
            oid = tuple(frame.vehicle_ids[i] for i in hc.obj) + tuple(
                frame.person_ids[i] for i in hp.obj
            )
            oxy = np.vstack([frame.vehicle_xy_m[hc.obj], frame.person_xy_m[hp.obj]])
            det = T.Detections(
                t,
                np.r_[hc.drone, hp.drone],
                kinds,
                oid,
                ("",) * len(oid),
                np.zeros((len(oid), 3), np.uint8),
                oxy,
                oxy,
            )
            for c in geo.index_of(frame.vehicle_xy_m[hc.obj]):
                s2[c[0], c[1]] += 1.0
            # The bridge's online metric, as it will run it (present = all objects here).
            for kind, ids, hits in (
                ("car", frame.vehicle_ids, hc),
                ("pedestrian", frame.person_ids, hp),
            ):
                done = online[kind].update(
                    t,
                    [int(i[3:]) if kind == "car" else int(i[1:]) for i in ids],
                    [int(ids[i][3:]) if kind == "car" else int(ids[i][1:]) for i in hits.obj],
                )
                for j in range(len(done.eta)):
                    self_rep[kind].append((float(done.start_s[j]), float(done.eta[j])))
                    if kind == "car":
                        log.write_metrics(
                            T.MetricsWindow(
                                t,
                                int(done.start_s[j] // 30),
                                float(done.start_s[j]),
                                float(done.start_s[j] + 30),
                                {"eta_cars": float(done.eta[j])},
                            )
                        )
            log.write_traffic(frame)
            log.write_state(state)
            log.write_detections(det)
            tv = np.interp(dxy[:, 0], xs, temp[:, 50])
            log.write_env_samples(
                T.EnvironmentSamples(
                    t,
                    np.arange(n_drones),
                    dxy,
                    np.where(sensing, tv, np.nan),
                    np.full(n_drones, 50.0),
                    np.full(n_drones, 10.0),
                )
            )
            log.write_truth_env(t, {"temperature": temp}, geo)
        log.write_final_map(duration_s, "traffic", "S2", s2, geo)
    return self_rep


@pytest.fixture(scope="module")
def log_path(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    p = tmp_path_factory.mktemp("logs") / "run.mcap"
    rep = _write_log(p)
    return p, rep


def test_load_and_report(log_path: tuple[Path, dict]) -> None:
    path, self_rep = log_path
    d = load_log(path)
    assert len(d.t_s) == 800
    assert d.n_drones == 2
    assert d.cars.present.row(0).size == 12 and d.cars.present.row(799).size == 11
    rep = compute_report(d)
    # The offline recomputation matches the online accumulator window by window.
    eta = dict(zip(rep["cars"]["series"]["start_s"], rep["cars"]["series"]["eta"], strict=True))
    for start, v in self_rep["car"]:
        assert eta[start] == pytest.approx(v)
    assert rep["self_reported"]["eta_cars"]["max_abs_diff"] == pytest.approx(0.0)
    assert rep["cars"]["n_windows"] == 13
    assert 0.0 < rep["cars"]["eta_mean"] <= 1.0
    assert rep["cars"]["heat"]["map"] == "logged S2"
    assert rep["operations"]["battery_swaps"] == 1
    assert rep["operations"]["battery_exchange_events"] == 1
    assert rep["operations"]["collisions"] == 0
    assert rep["operations"]["min_separation_m"] == pytest.approx(120.0, abs=0.5)
    # two drones 120 m apart: never under R_s, no instant under 1 m
    assert rep["operations"]["instants_under_1m"] == 0
    assert rep["operations"]["time_under_safety_s"] == 0.0
    assert rep["age"]["E_final"] > 0
    assert rep["fields"]["temperature"]["n_cells"] > 0
    text = format_report(rep)
    assert "η_final" in text and "seed=0" in text
    # a kind absent from the ground truth gets no column, and the report says so
    header = next(line for line in text.splitlines() if line.startswith("window efficiency"))
    has_ped = bool(rep["pedestrians"]["mean_present"])
    assert ("pedestrians" in header) == has_ped
    assert ("no pedestrians in this run" in text) == (not has_ped)


def test_cli_report_map_compare(
    log_path: tuple[Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _ = log_path
    assert cli_main(["report", str(path), "--json", "--no-age"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["run"]["strategy"] == "bbsva"
    for kind in ("traffic", "temperature"):
        assert (
            cli_main(["map", str(path), "--out", str(tmp_path / f"{kind}.png"), "--kind", kind])
            == 0
        )
        assert (tmp_path / f"{kind}.png").stat().st_size > 5000
    p2 = tmp_path / "random.mcap"
    _write_log(p2, seed=1, strategy="random", duration_s=120.0)
    assert (
        cli_main(
            [
                "compare",
                str(path),
                str(path),
                str(p2),
                "--by",
                "strategy",
                "--out",
                str(tmp_path / "cmp.png"),
            ]
        )
        == 0
    )
    txt = capsys.readouterr().out
    assert "bbsva" in txt and "random" in txt
    assert (tmp_path / "cmp.png").exists()


def test_truncated_and_bad_logs(
    log_path: tuple[Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _ = log_path
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.warns(UserWarning):
        d = load_log(cut)
    assert 0 < len(d.t_s) <= 800
    assert d.run_end is None
    rep = compute_report(d, age=False)
    assert rep["run"]["status"] == "truncated"
    bad = tmp_path / "bad.mcap"
    bad.write_text("not a log")
    assert cli_main(["report", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "not an MCAP file" in err and "Traceback" not in err
    assert cli_main(["report", str(tmp_path / "missing.mcap")]) == 2
