"""``swarmcity sweep`` with real SUMO: local, interrupted + resumed, on a Dask LocalCluster.

Kept short: 2 strategies x 3 seeds x 40 s with 2 drones (each run is its own process).
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bridge.experiments.executors import DaskExecutor, LocalExecutor
from bridge.experiments.plan import load_sweep, plan_sweep
from bridge.experiments.results import METRIC_COLUMNS, log_status, write_results
from bridge.experiments.sweep import run_sweep
from swarmcity.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.sumo


def _sweep_file(tmp: Path, out_dir: Path) -> Path:
    f = tmp / "sweep.toml"
    f.write_text(
        f"""
[sweep]
scenarios  = ["{REPO / "scenarios" / "traffic.toml"}"]
strategies = ["bbsva", "random"]
drones     = [2]
seeds      = [1, 2, 3]
duration_s = 40.0
set        = ["traffic.cars=60"]
out_dir    = "{out_dir}"
"""
    )
    return f


def _table(path: Path) -> list[dict[str, str]]:
    with open(path / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return [
        {k: r[k] for k in ("run_id", "strategy", "seed", "traffic", "status", *METRIC_COLUMNS)}
        for r in rows
    ]


@pytest.fixture(scope="module")
def dask_reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The whole sweep, uninterrupted, on a Dask LocalCluster reached through its address."""
    distributed = pytest.importorskip("distributed")
    tmp = tmp_path_factory.mktemp("dask")
    out = tmp / "out"
    spec = load_sweep(_sweep_file(tmp, out))
    runs = plan_sweep(spec)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with DaskExecutor(cluster.scheduler_address) as ex:
            assert ex.workers == 2
            rows = run_sweep(runs, ex, progress=False)
    write_results(rows, out)
    return out


def test_plan_replays_first_strategy(tmp_path: Path) -> None:
    runs = plan_sweep(load_sweep(_sweep_file(tmp_path, tmp_path / "o")))
    assert len(runs) == 6
    live = [r for r in runs if r.source_id is None]
    assert [r.strategy for r in live] == ["bbsva"] * 3
    for r in runs:
        if r.source_id is not None:
            src = next(s for s in live if s.run_id == r.source_id)
            assert src.seed == r.seed and r.replay_log == src.out
            assert "run.traffic_source=replay" in r.command()


def test_only_plans_the_matching_runs_in_their_places(tmp_path: Path) -> None:
    """``--only`` keeps the matching runs with the ids and paths of the whole plan; a run whose
    traffic source is left out simulates SUMO itself, the others replay the first selected."""
    spec = load_sweep(_sweep_file(tmp_path, tmp_path / "o"))
    whole = {r.run_id: r for r in plan_sweep(spec)}
    part = plan_sweep(spec, None, ["*/random/*/s2", "*/s3"])
    assert [r.run_id for r in part] == [
        "traffic/default/random/n2/s2",
        "traffic/default/bbsva/n2/s3",
        "traffic/default/random/n2/s3",
    ]
    assert all(r.out == whole[r.run_id].out for r in part)
    s2, s3_live, s3 = part
    assert s2.source_id is None and "run.traffic_source=replay" not in s2.command()
    assert s3_live.source_id is None and s3.source_id == s3_live.run_id
    assert plan_sweep(spec, None, ["nothing/*"]) == []


def test_variant_limited_to_strategies_and_scenarios_replays_the_shared_traffic(
    tmp_path: Path,
) -> None:
    traffic, peds = REPO / "scenarios" / "traffic.toml", REPO / "scenarios" / "pedestrians.toml"
    f = tmp_path / "sweep.toml"
    f.write_text(
        f"""
[sweep]
scenarios  = ["{traffic}", "{peds}"]
strategies = ["bbsva", "random"]
drones     = [2]
seeds      = [1, 2]
duration_s = 40.0
out_dir    = "{tmp_path / "o"}"
[[sweep.variants]]
name = "default"
[[sweep.variants]]
name       = "tuned"
strategies = ["bbsva"]
scenarios  = ["{traffic}"]
set        = ["swarm.behaviours.d_r_m=48.0"]
[[sweep.variants]]
name       = "tuned"
strategies = ["bbsva"]
scenarios  = ["{peds}"]
set        = ["swarm.behaviours.d_r_m=30.0"]
"""
    )
    runs = plan_sweep(load_sweep(f))
    tuned = [r for r in runs if r.variant == "tuned"]
    assert len(runs) == 2 * 2 * 2 + 2 * 2 and {r.strategy for r in tuned} == {"bbsva"}
    for r in tuned:
        want = "48.0" if r.scenario_name == "traffic" else "30.0"
        assert f"swarm.behaviours.d_r_m={want}" in r.overrides
        src = next(s for s in runs if s.run_id == r.source_id)  # same traffic as the default
        assert (src.variant, src.strategy, src.seed, src.scenario_name) == (
            "default",
            "bbsva",
            r.seed,
            r.scenario_name,
        )


@pytest.mark.parametrize(
    ("variants", "field"),
    [
        ('[[sweep.variants]]\nname = "a"\nstrategies = ["greedy"]', "sweep.variants[0].strategies"),
        ('[[sweep.variants]]\nname = "a"\nscenarios = ["y.toml"]', "sweep.variants[0].scenarios"),
        ('[[sweep.variants]]\nname = "a"\n' * 2, "sweep.variants[1].name"),
    ],
)
def test_bad_variant_filters_name_the_field(tmp_path: Path, variants: str, field: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(f'[sweep]\nscenarios = ["x.toml"]\nstrategies = ["bbsva"]\n{variants}\n')
    with pytest.raises(ConfigError) as e:
        load_sweep(f)
    assert str(f) in str(e.value) and f"'{field}'" in str(e.value)


def test_dask_sweep_completes(dask_reference: Path) -> None:
    rows = _table(dask_reference)
    assert len(rows) == 6
    assert all(r["status"] == "ok" for r in rows), rows
    assert {r["traffic"] for r in rows if r["strategy"] == "random"} == {"replay"}
    assert all(r["eta_cars_all"] != "" for r in rows)
    assert (dask_reference / "summary.json").is_file()


def test_tables_only_rebuilds_the_same_table_from_the_logs(
    tmp_path: Path, dask_reference: Path
) -> None:
    """``--tables-only`` runs nothing and tabulates the complete logs: the same table."""
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(dask_reference, out)
    for f in ("results.csv", "results.json", "summary.csv", "summary.json"):
        (out / f).unlink()
    left = out / "traffic" / "run.partial-20261218T165954Z.mcap"  # as an interrupted run leaves
    left.parent.mkdir(parents=True, exist_ok=True)
    left.write_bytes(b"\x89MCAP0\r\n")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bridge.cli",
            "sweep",
            str(_sweep_file(tmp_path, out)),
            "--tables-only",
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert proc.returncode == 0, proc.stderr
    assert "6 of 6 runs complete" in proc.stdout
    assert "kept: 1 partial log(s) of interrupted runs" in proc.stdout and str(left) in proc.stdout
    assert _table(out) == _table(dask_reference)


def test_interrupted_sweep_resumes_to_same_table(tmp_path: Path, dask_reference: Path) -> None:
    out = tmp_path / "out"
    sweep = _sweep_file(tmp_path, out)
    cmd = [
        sys.executable,
        "-m",
        "bridge.cli",
        "sweep",
        str(sweep),
        "--workers",
        "2",
        "--no-progress",
    ]
    proc = subprocess.Popen(
        cmd,
        cwd=REPO,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    logs = [Path(r.out) for r in plan_sweep(load_sweep(sweep))]
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if sum(log_status(p) == "completed" for p in logs) >= 2:
                break
            time.sleep(0.3)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its run processes, mid-run
        proc.wait()
    done_before = [p for p in logs if log_status(p) == "completed"]
    assert 2 <= len(done_before) < len(logs), "kill came too late to test resuming"
    assert not (out / "results.csv").exists()

    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert f"({len(done_before)} kept from before)" in res.stdout
    assert _table(out) == _table(dask_reference), "resumed sweep differs from uninterrupted"


def test_local_executor_map_and_failures(tmp_path: Path) -> None:
    with LocalExecutor(2) as ex:
        assert ex.map(abs, [-1, 2, -3]) == [1, 2, 3]
    bad = tmp_path / "s.toml"
    bad.write_text(
        f"""[sweep]
scenarios = ["{REPO / "scenarios" / "traffic.toml"}"]
strategies = ["bbsva"]
seeds = [1]
drones = [1]
duration_s = 20.0
set = ["swarm.radio.period_s=0.25"]
out_dir = "{tmp_path / "o"}"
"""
    )
    with pytest.raises(ConfigError) as e:
        plan_sweep(load_sweep(bad))
    assert "radio.period_s" in str(e.value)


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ('scenarios = ["x.toml"]\nseeds = ["one"]', "sweep.seeds[0]"),
        ('scenarios = ["x.toml"]\nstratgies = ["bbsva"]', "sweep.stratgies"),
        ("seeds = [1]", "sweep.scenarios"),
        ('scenarios = ["x.toml"]\nseeds = [1, 1]', "sweep.seeds"),
        ('scenarios = ["x.toml"]\nset = ["run.seed=3"]', "sweep.set"),
    ],
)
def test_bad_sweep_file_names_file_and_field(tmp_path: Path, body: str, field: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text("[sweep]\n" + body + "\n")
    with pytest.raises(ConfigError) as e:
        load_sweep(f)
    assert str(f) in str(e.value) and f"'{field}'" in str(e.value)


def test_bad_sweep_cli_message(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text('[sweep]\nscenarios = ["nope.toml"]\nstrategies = ["bbsva", "warp"]\n')
    res = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "sweep", str(f)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2
    assert res.stderr.startswith("swarmcity: error: ") and "nope.toml" in res.stderr
    assert "Traceback" not in res.stderr


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_timed_out_run_is_killed_with_its_process_group(tmp_path: Path) -> None:
    """A run that overruns its timeout is stopped with everything it started: it runs in its own
    session (start_new_session, no preexec_fn), and the whole group gets the signal."""
    from bridge.experiments.process import call

    code = (
        "import os, subprocess, sys, time\n"
        "p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(120)'])\n"
        "print(p.pid, os.getpgid(0), os.getsid(0), flush=True)\n"
        "time.sleep(120)\n"
    )
    rc, out, err = call([sys.executable, "-c", code], str(tmp_path), timeout_s=5.0)
    assert rc == -1 and "timed out after 5 s" in err
    grandchild, pgid, sid = (int(x) for x in out.split())
    assert pgid == sid and pgid != os.getpgid(0)  # its own session and group

    def alive(pid: int) -> bool:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            return False
        return state not in ("Z", "X")

    deadline = time.monotonic() + 30
    while alive(grandchild) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not alive(grandchild)
