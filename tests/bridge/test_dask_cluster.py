"""A sweep on a real Dask cluster: ``dask scheduler`` and two ``dask worker`` processes started
as separate processes (as on a cluster's nodes), driven by ``swarmcity sweep --scheduler``; its
table must equal the same sweep run on this machine's local executor."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from bridge.experiments.results import METRIC_COLUMNS

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.sumo


def _sweep_file(tmp: Path, out_dir: Path) -> Path:
    f = tmp / f"sweep-{out_dir.name}.toml"
    f.write_text(
        f"""
[sweep]
scenarios  = ["{REPO / "scenarios" / "traffic.toml"}"]
strategies = ["bbsva", "random"]
drones     = [2]
seeds      = [1]
duration_s = 20.0
out_dir    = "{out_dir}"
"""
    )
    return f


def _table(out_dir: Path) -> list[dict[str, str]]:
    with open(out_dir / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    keys = ("run_id", "strategy", "seed", "traffic", "status", *METRIC_COLUMNS)
    return sorted(({k: r[k] for k in keys} for r in rows), key=lambda r: r["run_id"])


def _dask(*args: str, log: Path) -> subprocess.Popen[bytes]:
    exe = Path(sys.executable).with_name("dask")
    with open(log, "wb") as fh:
        return subprocess.Popen(
            [str(exe), *args], stdout=fh, stderr=subprocess.STDOUT, start_new_session=True
        )


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[str]:
    """A scheduler and two single-threaded workers, each its own process; yields the address."""
    distributed = pytest.importorskip("distributed")
    if not Path(sys.executable).with_name("dask").exists():
        pytest.skip("the dask command line is not installed beside this Python")
    sched_file = tmp_path / "scheduler.json"
    procs = [
        _dask(
            "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
            "--scheduler-file", str(sched_file), log=tmp_path / "scheduler.log",
        )
    ]  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while not sched_file.exists() or not sched_file.read_text().strip():
            if time.monotonic() > deadline or procs[0].poll() is not None:
                raise AssertionError((tmp_path / "scheduler.log").read_text())
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        for i in range(2):
            procs.append(
                _dask(
                    "worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                    "--name", f"w{i}", "--local-directory", str(tmp_path / f"w{i}"),
                    log=tmp_path / f"worker{i}.log",
                )
            )  # fmt: skip
        with distributed.Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=120)
        yield address
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def test_sweep_on_a_separate_process_cluster_equals_the_local_sweep(
    tmp_path: Path, cluster: str
) -> None:
    remote, local = tmp_path / "remote", tmp_path / "local"
    for out, extra in ((remote, ["--scheduler", cluster]), (local, ["--workers", "2"])):
        proc = subprocess.run(
            [sys.executable, "-m", "bridge.cli", "sweep", str(_sweep_file(tmp_path, out)),
             "--no-progress", *extra],
            cwd=REPO, capture_output=True, text=True, timeout=900,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
    rows = _table(remote)
    assert len(rows) == 2 and all(r["status"] == "ok" for r in rows)
    assert rows == _table(local)
