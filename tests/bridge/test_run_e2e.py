"""End to end: real SUMO through libsumo, real MCAP logs, read back.

libsumo runs one simulation per process, so every SUMO run here is a ``swarmcity run``
subprocess. The logs are shared by the tests of this module (module-scoped fixtures).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from bridge.log import LogReader
from bridge.log import topics as T
from bridge.log.output import partial_path

pytestmark = pytest.mark.sumo

DURATION_S = 90
DRONES = 6
ROOT = Path(__file__).resolve().parents[2]
TRAFFIC = str(ROOT / "scenarios" / "traffic.toml")


def swarmcity(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run the CLI in a fresh process (one SUMO per process)."""
    proc = subprocess.run(
        [sys.executable, "-m", "bridge.cli", *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"swarmcity {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def mission(out: Path, seed: int = 7, *extra: str) -> Path:
    """A short traffic mission with a few walkers (live SUMO unless ``extra`` says replay)."""
    swarmcity(
        "run",
        TRAFFIC,
        "--duration",
        str(DURATION_S),
        "--drones",
        str(DRONES),
        "--seed",
        str(seed),
        "--out",
        str(out),
        "--no-progress",
        "--set",
        "pedestrians.enabled=true",
        "--set",
        "pedestrians.count=80",
        *extra,
    )
    return out


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("e2e")
    a = mission(d / "a.mcap")
    b = mission(d / "b.mcap")
    replay = mission(
        d / "replay.mcap", 7, "--set", "run.traffic_source=replay", "--set", f"run.replay_log={a}"
    )
    return {"a": a, "b": b, "replay": replay}


def test_log_has_the_expected_topics_and_a_completed_end(logs: dict[str, Path]) -> None:
    with LogReader(logs["a"]) as log:
        topics = log.topics()
        for topic in (T.SCENE, T.STATE, T.DETECTIONS, T.ENV_SAMPLES, T.TRUTH_TRAFFIC, T.METRICS):
            assert topics.get(topic, 0) > 0, topic
        assert any(t.startswith("/maps/traffic/") for t in topics)
        assert log.run_end is not None and log.run_end.status == "completed"
        assert log.run.seed == 7 and log.run.task == "traffic"
        assert topics[T.STATE] == DURATION_S * 2


def test_detections_lie_inside_a_footprint_of_that_instant(logs: dict[str, Path]) -> None:
    with LogReader(logs["a"]) as log:
        states = {round(s.t_s * 2): s for s in log.read(T.STATE)}
        frames = {round(f.t_s * 2): f for f in log.traffic_frames()}
        n_checked = 0
        for det in log.read(T.DETECTIONS):
            if len(det.drone) == 0:
                continue
            k = round(det.t_s * 2)
            state, frame = states[k], frames[k]
            drone_xy = state.xy_m[det.drone]
            assert np.all(np.hypot(*(det.true_xy_m - drone_xy).T) <= 10.0 + 1e-6)
            assert np.all(state.sensing[det.drone])
            # the detected object really is at that position in the ground truth
            pos = {vid: xy for vid, xy in zip(frame.vehicle_ids, frame.vehicle_xy_m, strict=True)}
            pos.update(zip(frame.person_ids, frame.person_xy_m, strict=True))
            for oid, xy in zip(det.object_id, det.true_xy_m, strict=True):
                np.testing.assert_allclose(pos[oid], xy, atol=1e-9)
                n_checked += 1
        assert n_checked > 20


def test_drones_stay_in_the_city_and_never_collide(logs: dict[str, Path]) -> None:
    with LogReader(logs["a"]) as log:
        x0, y0, x1, y1 = log.city.bbox_m
        min_sep = np.inf
        for s in log.read(T.STATE):
            xy = s.xy_m
            assert np.all((xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1))
            d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
            d[np.diag_indices(len(xy))] = np.inf
            min_sep = min(min_sep, float(d.min()))
        assert min_sep > 1.0


def test_same_seed_gives_identical_logs(logs: dict[str, Path]) -> None:
    def content(path: Path) -> list[tuple[str, int, bytes]]:
        with open(path, "rb") as fh:
            return [
                (ch.topic, m.log_time, m.data)
                for _s, ch, m in make_reader(fh).iter_messages(log_time_order=True)
                # wall-clock records: /run/end and the run_start event carry wall times
                if ch.topic != T.RUN_END and not (ch.topic == T.EVENTS and b"run_start" in m.data)
            ]

    a, b = content(logs["a"]), content(logs["b"])
    assert len(a) == len(b) > 1000
    assert a == b


def test_replay_gives_the_swarm_the_same_detections(logs: dict[str, Path]) -> None:
    def dets(path: Path) -> list[tuple[float, tuple[str, ...], list[int]]]:
        with LogReader(path) as log:
            return [(d.t_s, d.object_id, d.drone.tolist()) for d in log.read(T.DETECTIONS)]

    live, replay = dets(logs["a"]), dets(logs["replay"])
    assert sum(len(d[1]) for d in live) > 20
    assert live == replay


def test_sigint_leaves_a_finished_readable_log(tmp_path: Path) -> None:
    out = tmp_path / "interrupted.mcap"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "bridge.cli",
            "run",
            TRAFFIC,
            "--drones",
            "4",
            "--out",
            str(out),
            "--no-progress",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    partial = partial_path(out)  # the log is written beside --out until it is finished
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and proc.poll() is None:
        if partial.exists() and partial.stat().st_size >= 200_000:
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the hour ended before the log reached 200 kB"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    with LogReader(out) as log:
        assert log.run_end is not None and log.run_end.status == "interrupted"
        assert log.topics()[T.STATE] > 10
        assert not log.truncated


def test_bad_scenario_field_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[run]\ndrones = 'ten'\n")
    proc = swarmcity("run", str(bad), check=False)
    assert proc.returncode == 2
    assert "run.drones" in proc.stderr and str(bad) in proc.stderr and "integer" in proc.stderr
    assert "Traceback" not in proc.stderr
    proc = swarmcity("run", "--set", "swarm.motion.speed_m_s=-1", check=False)
    assert proc.returncode == 2 and "swarm.motion.speed_m_s" in proc.stderr


def test_traffic_alone_has_zero_efficiency_and_no_swarm_topics(tmp_path: Path) -> None:
    """``--drones 0``: SUMO and the truth, no detections; the analysis scores it at 0."""
    from analysis.loader import load_log
    from analysis.report import compute_report

    out = tmp_path / "alone.mcap"
    swarmcity(
        "run", TRAFFIC, "--drones", "0", "--duration", "120", "--out", str(out), "--no-progress"
    )
    with LogReader(out) as log:
        topics = log.topics()
        assert topics[T.TRUTH_TRAFFIC] == topics[T.DETECTIONS] == 240
        assert all(len(d.drone) == 0 for d in log.read(T.DETECTIONS))
    rep = compute_report(load_log(out))
    eta = rep["cars"]["series"]["eta"]
    assert len(eta) == 4 and all(e == 0.0 for e in eta)
