"""``swarmcity sweep``: the product of scenarios x variants x strategies x drone counts x seeds.

A sweep file is TOML with one ``[sweep]`` table (validated like a scenario, errors name the file
and the field)::

    [sweep]
    scenarios  = ["scenarios/traffic.toml"]   # base scenario file(s), relative to the cwd
    strategies = ["bbsva", "random"]          # first one records the traffic (see below)
    drones     = [10]
    seeds      = [1, 2, 3]
    duration_s = 600.0                        # optional: overrides run.duration_s
    set        = ["traffic.cars=150"]         # optional: --set overrides for every run
    out_dir    = "out/sweep-demo"             # logs, results.csv/json, summary.csv/json
    replay     = true                         # strategies share the first strategy's traffic

    [[sweep.variants]]                        # optional fault / parameter settings
    name = "nominal"
    set  = []
    [[sweep.variants]]
    name = "loss50"
    set  = ["swarm.faults.p_loss=0.5"]
    [[sweep.variants]]                        # only for some strategies / scenario files
    name       = "tuned"
    strategies = ["bbsva"]
    scenarios  = ["scenarios/traffic.toml"]
    set        = ["swarm.behaviours.d_r_m=48.0"]

**Traffic replay.** Per (scenario, seed, traffic-relevant overrides) the first run in plan order
(first variant, first strategy, first drone count) simulates SUMO live; every other run of that
group replays its log (``--set run.traffic_source=replay --set run.replay_log=...``), so every
strategy, drone count and fault setting sees the same cars. Replayed runs start when their source
has finished.

**One process per run.** :func:`execute_run` starts ``python -m bridge.cli run ... --no-progress``
(libsumo runs one simulation per process), then ``python -m bridge.sweep metrics LOG`` for the key
metrics of :func:`analysis.report.compute_report`. The same function runs on this machine's cores
or on a Dask cluster (:mod:`bridge.executors`).

**Resumable.** A run whose log is complete (``/run/end`` says ``completed``) is not run again (its
metrics are cached beside it in ``LOG.metrics.json``); a missing, truncated or interrupted log is
redone. A failed run is reported with its error and does not stop the sweep.

**Results.** ``results.csv`` / ``results.json`` (one row per run, plan order) and ``summary.csv`` /
``summary.json`` (per scenario/variant/strategy/drones group: n, mean, sd and 95 % t-interval of
every metric) are written into ``out_dir``.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from bridge.executors import Executor
from swarmcity.config import Config, from_mapping, param, read_toml
from swarmcity.errors import ConfigError, InputError, SwarmCityError
from swarmcity.plugins import strategy_label

__all__ = [
    "METRIC_COLUMNS",
    "RunSpec",
    "SweepSpec",
    "SweepVariant",
    "execute_run",
    "key_metrics",
    "load_sweep",
    "log_status",
    "plan_sweep",
    "run_sweep",
    "summarise_rows",
    "write_results",
]

#: Override sections that change the traffic: runs differing in them get their own live source.
TRAFFIC_SECTIONS = (
    "city.",
    "traffic.",
    "pedestrians.",
    "environment.",
    "run.task",
    "run.duration_s",
)
#: Run fields a sweep sets itself; ``set`` lists may not touch them.
RESERVED = (
    "run.seed",
    "run.strategy",
    "run.drones",
    "run.out",
    "run.traffic_source",
    "run.replay_log",
)

#: Columns of the results table taken from a report (name -> path in compute_report's dict).
METRIC_PATHS: dict[str, tuple[str, ...]] = {
    "eta_cars_mean": ("cars", "eta_mean"),
    "eta_cars_final": ("cars", "eta_final"),
    "eta_ped_mean": ("pedestrians", "eta_mean"),
    "eta_ped_final": ("pedestrians", "eta_final"),
    "E_mean": ("age", "E_mean"),
    "E_final": ("age", "E_final"),
    "q_heat_cars": ("cars", "heat", "q_heat"),
    "q_heat_ped": ("pedestrians", "heat", "q_heat"),
    "min_separation_m": ("operations", "min_separation_m"),
    "battery_swaps": ("operations", "battery_swaps"),
    "drones_lost": ("operations", "drones_lost"),
    "detections_cars": ("cars", "detections_total"),
    "eta_max_cars": ("cars", "eta_max"),
    "eta_max_ped": ("pedestrians", "eta_max"),
    "q_heat_obs_cars": ("cars", "heat", "q_heat_obs"),
    "q_heat_obs_ped": ("pedestrians", "heat", "q_heat_obs"),
}
#: Extra columns: means over *all* windows / instants (defined for runs shorter than the burn-in).
EXTRA_METRICS = ("eta_cars_all", "eta_ped_all", "E_all")
METRIC_COLUMNS: tuple[str, ...] = (*METRIC_PATHS, *EXTRA_METRICS)
ROW_COLUMNS: tuple[str, ...] = (
    "run_id",
    "scenario",
    "variant",
    "strategy",
    "drones",
    "seed",
    "traffic",
    "status",
    "reused",
    "wall_s",
    "log",
    "error",
    *METRIC_COLUMNS,
)


# --- the sweep file ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepVariant(Config):
    """One fault / parameter setting: a name, its ``--set`` overrides, and where it applies.

    ``strategies`` and ``scenarios`` restrict the variant to some of the sweep's strategies and
    scenario files (empty: all), e.g. tuned BB-SvA parameters that only BB-SvA reads, tuned for
    one task. Two variants may share a name when their ``scenarios`` lists are disjoint (one
    tuned fragment per task under one label).
    """

    name: str = param("", doc="label of the variant (default: its overrides joined)")
    set: tuple[str, ...] = param((), doc="section.field=value overrides of this variant")
    strategies: tuple[str, ...] = param((), doc="only these strategies run it (empty: all)")
    scenarios: tuple[str, ...] = param((), doc="only these scenario files run it (empty: all)")

    def applies(self, scenario: str, strategy: str) -> bool:
        """Whether this variant runs for ``scenario`` (as listed in the sweep) and ``strategy``."""
        return (not self.strategies or strategy in self.strategies) and (
            not self.scenarios or scenario in self.scenarios
        )


@dataclass(frozen=True)
class SweepSpec(Config):
    """The ``[sweep]`` table of a sweep file."""

    scenarios: tuple[str, ...] = param(doc="base scenario TOML files (relative to the cwd)")
    strategies: tuple[str, ...] = param(("bbsva",), doc="goal selectors; the first records traffic")
    drones: tuple[int, ...] = param((10,), lo=0, hi=250, doc="drone counts")
    seeds: tuple[int, ...] = param((1,), lo=0, hi=2**31 - 1, doc="seeds")
    duration_s: float | None = param(None, lo=0.0, lo_open=True, doc="mission length, s")
    set: tuple[str, ...] = param((), doc="--set overrides applied to every run")
    variants: tuple[SweepVariant, ...] = param((), doc="fault / parameter settings")
    out_dir: str = param("out/sweep", doc="directory of the logs and the results tables")
    replay: bool = param(True, doc="replay the first strategy's traffic to the others")
    timeout_s: float = param(0.0, lo=0.0, doc="wall-time limit of one run, s (0: none)")

    def validate(self) -> None:
        """Non-empty, duplicate-free axes; no reserved overrides."""
        for name in ("scenarios", "strategies", "drones", "seeds"):
            values = getattr(self, name)
            if not values:
                raise ConfigError("", name, "must list at least one value")
            if len(set(values)) != len(values):
                raise ConfigError("", name, f"has duplicates: {list(values)}")
        seen: dict[str, tuple[str, ...]] = {}
        for i, v in enumerate(self.variants):
            for name, values in (("strategies", v.strategies), ("scenarios", v.scenarios)):
                unknown = [x for x in values if x not in getattr(self, name)]
                if unknown:
                    raise ConfigError(
                        "",
                        f"variants[{i}].{name}",
                        f"{unknown} not in the sweep's {name} {list(getattr(self, name))}",
                    )
            vname = v.name or _variant_label(v.set)
            if vname in seen:
                other = seen[vname]
                if not (v.scenarios and other and not set(v.scenarios) & set(other)):
                    raise ConfigError(
                        "",
                        f"variants[{i}].name",
                        f"{vname!r} is used twice; variant names must be unique unless their "
                        "scenarios lists are disjoint",
                    )
            seen[vname] = v.scenarios
        for field, sets in [("set", self.set)] + [
            (f"variants[{i}].set", v.set) for i, v in enumerate(self.variants)
        ]:
            for item in sets:
                key = item.split("=", 1)[0].strip()
                if "=" not in item:
                    raise ConfigError("", field, f"expected section.field=value, got {item!r}")
                if key in RESERVED:
                    raise ConfigError(
                        "", field, f"{key} is set by the sweep itself (use its own list instead)"
                    )


def _variant_label(sets: Sequence[str]) -> str:
    if not sets:
        return "default"
    return re.sub(r"[^A-Za-z0-9._=-]+", "_", ",".join(sets)).replace("=", "-")


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file.

    Raises:
        ConfigError: naming the file and the dotted field (``sweep.seeds[2]``, ...).
    """
    data = read_toml(Path(path))
    extra = sorted(set(data) - {"sweep"})
    if extra:
        raise ConfigError(str(path), extra[0], "unknown table; a sweep file has one [sweep] table")
    if "sweep" not in data:
        raise ConfigError(str(path), "sweep", "missing [sweep] table")
    return from_mapping(SweepSpec, data["sweep"], source=str(path), prefix="sweep")


# --- the plan ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: everything a worker needs (paths absolute, picklable)."""

    run_id: str
    scenario: str  # absolute path of the base scenario file
    scenario_name: str
    variant: str
    strategy: str
    drones: int
    seed: int
    overrides: tuple[str, ...]  # --set overrides (common + variant + duration), no replay ones
    out: str  # absolute path of the log
    cwd: str
    source_id: str | None = None  # run_id whose log this run replays (None: live traffic)
    replay_log: str | None = None
    timeout_s: float = 0.0
    metrics: bool = True  # compute the key metrics (False: just make the log, e.g. a recording)

    def command(self) -> list[str]:
        """The ``swarmcity run`` command line of this run (``sys.executable -m bridge.cli``)."""
        cmd = [
            sys.executable,
            "-m",
            "bridge.cli",
            "run",
            self.scenario,
            "--no-progress",
            "--seed",
            str(self.seed),
            "--strategy",
            self.strategy,
            "--drones",
            str(self.drones),
            "--out",
            self.out,
        ]
        sets = list(self.overrides)
        if self.replay_log:
            sets += ["run.traffic_source=replay", f"run.replay_log={self.replay_log}"]
        for s in sets:
            cmd += ["--set", s]
        return cmd


def plan_sweep(spec: SweepSpec, out_dir: str | Path | None = None) -> list[RunSpec]:
    """Expand the sweep into runs, validating every resolved scenario.

    Order: scenario, variant, seed, strategy, drones (the traffic source of each group first).

    Raises:
        ConfigError: a scenario file or an override is wrong (names the file and the field).
    """
    from bridge.scenario import load_scenario

    cwd = os.getcwd()
    root = Path(out_dir if out_dir is not None else spec.out_dir).resolve()
    variants = spec.variants or (SweepVariant("default", ()),)
    runs: list[RunSpec] = []
    stems: dict[str, int] = {}
    sources: dict[tuple[Any, ...], RunSpec] = {}  # (scenario, seed, traffic overrides) -> live run
    for scen_path in spec.scenarios:
        p = Path(scen_path).resolve()
        if not p.is_file():
            raise ConfigError(str(scen_path), "", "scenario file not found")
        stem = p.stem
        stems[stem] = stems.get(stem, 0) + 1
        if stems[stem] > 1:
            stem = f"{stem}-{stems[stem]}"
        for var in variants:
            vname = var.name or _variant_label(var.set)
            sets = list(spec.set) + list(var.set)
            if spec.duration_s is not None:
                sets.append(f"run.duration_s={spec.duration_s!r}")
            for seed in spec.seeds:
                for strategy in spec.strategies:
                    if not var.applies(scen_path, strategy):
                        continue
                    for n in spec.drones:
                        sc = load_scenario(
                            p, sets, {"run": {"seed": seed, "strategy": strategy, "drones": n}}
                        )
                        label = strategy_label(strategy)  # file-name safe (user code)
                        run_id = f"{stem}/{vname}/{label}/n{n}/s{seed}"
                        out = root / stem / vname / f"{label}-n{n}-s{seed}.mcap"
                        run = RunSpec(
                            run_id,
                            str(p),
                            stem,
                            vname,
                            strategy,
                            n,
                            seed,
                            tuple(sets),
                            str(out),
                            cwd,
                            timeout_s=spec.timeout_s,
                        )
                        if spec.replay and sc.uses_sumo and sc.run.traffic_source == "live":
                            tkey = (
                                seed,
                                *sorted(s for s in sets if s.startswith(TRAFFIC_SECTIONS)),
                            )
                            src = sources.get((stem, *tkey))
                            if src is None:
                                sources[(stem, *tkey)] = run
                            else:
                                run = replace(run, source_id=src.run_id, replay_log=src.out)
                        runs.append(run)
    return runs


# --- one run (executes on a worker) ----------------------------------------------------------


def log_status(path: str | Path) -> str:
    """``completed``, ``missing``, or how the log is broken (``truncated``, ``interrupted``,...)."""
    from bridge.log.reader import LogReader

    p = Path(path)
    if not p.is_file():
        return "missing"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a truncated log is expected here: it is redone
            r = LogReader(p)
        with r:
            if r.truncated:
                return "truncated"
            end = r.run_end
            return "truncated" if end is None else str(end.status)
    except Exception:
        return "unreadable"


def _get(rep: Mapping[str, Any], path: Sequence[str]) -> Any:
    node: Any = rep
    for k in path:
        node = node.get(k) if isinstance(node, Mapping) else None
    return node


def _mean(values: Any) -> float | None:
    vals = [float(v) for v in values or [] if v is not None and math.isfinite(float(v))]
    return sum(vals) / len(vals) if vals else None


def key_metrics(rep: Mapping[str, Any]) -> dict[str, Any]:
    """The results-table columns of one report (None where undefined).

    ``eta_*_all`` are the mean window efficiency over every 30 s window and ``E_all`` the mean
    information-age efficiency over every instant: unlike the report's ``*_mean`` (after a 300 s /
    5 a_min burn-in) they are defined for short runs.
    """
    out: dict[str, Any] = {k: _get(rep, p) for k, p in METRIC_PATHS.items()}
    out["eta_cars_all"] = _mean(_get(rep, ("cars", "series", "eta")))
    out["eta_ped_all"] = _mean(_get(rep, ("pedestrians", "series", "eta")))
    out["E_all"] = _mean(_get(rep, ("age", "series", "E")))
    return out


def log_metrics(path: str | Path) -> dict[str, Any]:
    """Key metrics of a log, cached in ``LOG.metrics.json`` (keyed by the log's size and mtime)."""
    from analysis.loader import load_log
    from analysis.report import compute_report

    p = Path(path)
    st = p.stat()
    stamp = [st.st_size, st.st_mtime_ns]
    cache = p.with_name(p.name + ".metrics.json")
    if cache.is_file():
        with contextlib.suppress(ValueError, OSError):
            data = json.loads(cache.read_text())
            if data.get("stamp") == stamp:
                return dict(data["metrics"])
    metrics = key_metrics(compute_report(load_log(p)))
    tmp = cache.with_name(cache.name + ".tmp")
    tmp.write_text(json.dumps({"stamp": stamp, "metrics": metrics}))
    tmp.replace(cache)
    return metrics


#: Each run is one single-threaded process (parallelism is across runs); set to override.
SINGLE_THREAD_ENV = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMBA_NUM_THREADS",
)
_LIVE: set[subprocess.Popen[bytes]] = set()
_LIVE_LOCK = threading.Lock()

#: Run in front of every run command on Linux (``python -c _GUARD PPID cmd...``): the child asks
#: for SIGTERM when its parent dies (PR_SET_PDEATHSIG, kept across exec), so a run closes its log
#: as interrupted if the sweep is killed. Done in the child instead of a ``preexec_fn``, which
#: Python documents as unsafe with threads (the sweep starts runs from worker threads).
_GUARD = (
    "import ctypes, os, signal, sys\n"
    "ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)\n"
    "if os.getppid() != int(sys.argv[1]):\n"
    "    sys.exit(143)\n"
    "os.execv(sys.argv[2], sys.argv[2:])\n"
)


def _guarded(cmd: list[str]) -> list[str]:
    """``cmd`` behind the die-with-parent guard (Linux only; elsewhere unchanged)."""
    if not sys.platform.startswith("linux") or not cmd or not os.path.isabs(cmd[0]):
        return cmd
    return [sys.executable, "-c", _GUARD, str(os.getpid()), *cmd]


def _kill_group(proc: subprocess.Popen[bytes], sig: int) -> None:
    """Send ``sig`` to the run's process group (the run and anything it started)."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, sig)


def _call(cmd: list[str], cwd: str, timeout_s: float) -> tuple[int, str, str]:
    """Run ``cmd`` in a fresh process in its own session: (return code, stdout, stderr).

    On a timeout the whole process group gets SIGTERM, then SIGKILL after 30 s.
    """
    env = dict(os.environ)
    for var in SINGLE_THREAD_ENV:
        env.setdefault(var, "1")
    proc = subprocess.Popen(
        _guarded(cmd),
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        start_new_session=True,
    )
    with _LIVE_LOCK:
        _LIVE.add(proc)
    try:
        out, err = proc.communicate(timeout=timeout_s if timeout_s > 0 else None)
    except subprocess.TimeoutExpired:
        _kill_group(proc, signal.SIGTERM)
        try:
            out, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            _kill_group(proc, signal.SIGKILL)
            out, err = proc.communicate()
        err = err + f"\ntimed out after {timeout_s:g} s".encode()
        return -1, out.decode(errors="replace"), err.decode(errors="replace")
    except BaseException:  # Ctrl-C or an error in this thread: leave no run behind
        _kill_group(proc, signal.SIGTERM)
        raise
    finally:
        with _LIVE_LOCK:
            _LIVE.discard(proc)
    return proc.returncode, out.decode(errors="replace"), err.decode(errors="replace")


def terminate_children() -> None:
    """Stop every run this process started, with its process group (on Ctrl-C of the sweep)."""
    with _LIVE_LOCK:
        procs = list(_LIVE)
    for p in procs:
        _kill_group(p, signal.SIGTERM)


def _error_tail(stderr: str, rc: int) -> str:
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    for ln in reversed(lines):
        if ln.startswith("swarmcity: error:"):
            return ln.removeprefix("swarmcity: error:").strip()
    tail = " | ".join(lines[-3:]) if lines else ""
    how = f"exit code {rc}"
    if rc < 0:
        with contextlib.suppress(ValueError):
            how = f"killed by signal {signal.Signals(-rc).name}"
    return how + (f": {tail}" if tail else "")


def execute_run(run: RunSpec) -> dict[str, Any]:
    """Run one sweep run in a fresh process (unless its log is complete) and return its row.

    Never raises for a failed run: the row has ``status = "failed"`` and the ``error``.
    """
    t0 = time.perf_counter()
    row: dict[str, Any] = {
        "run_id": run.run_id,
        "scenario": run.scenario_name,
        "variant": run.variant,
        "strategy": run.strategy,
        "drones": run.drones,
        "seed": run.seed,
        "traffic": "replay" if run.replay_log else "live",
        "status": "ok",
        "reused": False,
        "wall_s": 0.0,
        "log": run.out,
        "error": "",
    }
    row.update(dict.fromkeys(METRIC_COLUMNS))
    try:
        if log_status(run.out) == "completed":
            row["reused"] = True
        else:
            Path(run.out).parent.mkdir(parents=True, exist_ok=True)
            rc, _, err = _call(run.command(), run.cwd, run.timeout_s)
            if rc != 0:
                return _failed(row, _error_tail(err, rc), t0)
            status = log_status(run.out)
            if status != "completed":
                return _failed(row, f"the run exited but its log is {status}", t0)
        if not run.metrics:
            row["wall_s"] = round(time.perf_counter() - t0, 3)
            return row
        cmd = [sys.executable, "-m", "bridge.sweep", "metrics", run.out]
        rc, out, err = _call(cmd, run.cwd, 0.0)
        if rc != 0:
            return _failed(row, "metrics: " + _error_tail(err, rc), t0)
        row.update(json.loads(out.strip().splitlines()[-1]))
    except Exception as exc:
        return _failed(row, f"{type(exc).__name__}: {exc}", t0)
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    return row


def completed_rows(runs: Sequence[RunSpec]) -> list[dict[str, Any]]:
    """Rows of the runs whose logs are complete, with their cached (or computed) metrics; runs
    not done yet are left out. Runs nothing: for a table of a sweep still in progress."""
    rows = []
    for run in runs:
        if log_status(run.out) != "completed":
            continue
        row = _blank_row(run)
        row.update(dict.fromkeys(METRIC_COLUMNS), status="ok", reused=True)
        if run.metrics:
            row.update(log_metrics(run.out))
        rows.append(row)
    return rows


def _failed(row: dict[str, Any], error: str, t0: float) -> dict[str, Any]:
    row["status"] = "failed"
    row["error"] = error
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    return row


# --- the sweep --------------------------------------------------------------------------------


def run_sweep(
    runs: Sequence[RunSpec],
    executor: Executor,
    *,
    progress: bool = True,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Execute the plan: live sources first, each replay as soon as its source is done.

    Returns one row per run, in plan order. Failed runs (and replays of a failed source) are rows
    with ``status = "failed"``; the sweep goes on.
    """
    from tqdm import tqdm

    by_id = {r.run_id: r for r in runs}
    waiting: dict[str, list[RunSpec]] = {}
    rows: dict[str, dict[str, Any]] = {}
    handles: dict[int, str] = {}

    def submit(r: RunSpec) -> None:
        handles[id(executor.submit(execute_run, r))] = r.run_id

    for r in runs:
        if r.source_id is None:
            submit(r)
        else:
            waiting.setdefault(r.source_id, []).append(r)
    bar = tqdm(
        total=len(runs),
        unit="run",
        desc="sweep",
        file=sys.stderr,
        dynamic_ncols=True,
        disable=not progress,
    )
    failed = 0

    def finish(row: dict[str, Any]) -> None:
        nonlocal failed
        rows[row["run_id"]] = row
        if row["status"] != "ok":
            failed += 1
            bar.write(f"sweep: run {row['run_id']} failed: {row['error']}", file=sys.stderr)
        bar.set_postfix_str(
            f"done {len(rows) - failed}, failed {failed}, remaining {len(runs) - len(rows)}",
            refresh=False,
        )
        bar.update(1)
        if on_row is not None:
            on_row(row)

    try:
        while executor.pending():
            h, res, exc = executor.next_done()
            run_id = handles.pop(id(h))
            row = (
                res
                if exc is None
                else _failed(
                    _blank_row(by_id[run_id]),
                    f"worker: {type(exc).__name__}: {exc}",
                    time.perf_counter(),
                )
            )
            finish(row)
            for dep in waiting.pop(run_id, []):
                if row["status"] == "ok":
                    submit(dep)
                else:
                    finish(
                        _failed(
                            _blank_row(dep),
                            f"its traffic source {run_id} failed",
                            time.perf_counter(),
                        )
                    )
    except BaseException:
        terminate_children()
        raise
    finally:
        bar.close()
    return [rows[r.run_id] for r in runs if r.run_id in rows]


def _blank_row(run: RunSpec) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(ROW_COLUMNS)
    row.update(
        run_id=run.run_id,
        scenario=run.scenario_name,
        variant=run.variant,
        strategy=run.strategy,
        drones=run.drones,
        seed=run.seed,
        traffic="replay" if run.replay_log else "live",
        status="failed",
        reused=False,
        wall_s=0.0,
        log=run.out,
        error="",
    )
    return row


GROUP_KEYS = ("scenario", "variant", "strategy", "drones")


def summarise_rows(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (scenario, variant, strategy, drones): n, mean, sd and 95 % t-interval of each metric.

    Failed runs are left out (their count is in ``n_failed``); a metric undefined in a run (None)
    is left out of that metric only.
    """
    from analysis.compare import t_interval

    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in GROUP_KEYS), []).append(r)
    out: list[dict[str, Any]] = []
    for key, rs in groups.items():
        ok = [r for r in rs if r["status"] == "ok"]
        g: dict[str, Any] = dict(zip(GROUP_KEYS, key, strict=True))
        g["n_runs"] = len(ok)
        g["n_failed"] = len(rs) - len(ok)
        g["seeds"] = [r["seed"] for r in ok]
        for m in METRIC_COLUMNS:
            vals = [float(r[m]) for r in ok if r.get(m) is not None]
            mean, sd, lo, hi = t_interval(vals)
            g[m] = {
                "n": len(vals),
                "mean": _clean(mean),
                "sd": _clean(sd),
                "ci95": [_clean(lo), _clean(hi)],
            }
        out.append(g)
    return out


def _clean(v: float) -> float | None:
    return v if v is not None and math.isfinite(v) else None


def write_results(rows: Sequence[Mapping[str, Any]], out_dir: str | Path) -> dict[str, Path]:
    """Write results.csv/json and summary.csv/json into ``out_dir``; return their paths."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    paths = {k: d / f"{k}" for k in ("results.csv", "results.json", "summary.csv", "summary.json")}
    _atomic(paths["results.json"], json.dumps(list(rows), indent=1))
    _write_csv(paths["results.csv"], ROW_COLUMNS, rows)
    summary = summarise_rows(rows)
    _atomic(paths["summary.json"], json.dumps(summary, indent=1))
    cols = [*GROUP_KEYS, "n_runs", "n_failed"]
    for m in METRIC_COLUMNS:
        cols += [f"{m}_mean", f"{m}_sd", f"{m}_ci95_lo", f"{m}_ci95_hi"]
    flat = []
    for g in summary:
        f = {k: g[k] for k in (*GROUP_KEYS, "n_runs", "n_failed")}
        for m in METRIC_COLUMNS:
            f[f"{m}_mean"], f[f"{m}_sd"] = g[m]["mean"], g[m]["sd"]
            f[f"{m}_ci95_lo"], f[f"{m}_ci95_hi"] = g[m]["ci95"]
        flat.append(f)
    _write_csv(paths["summary.csv"], cols, flat)
    return paths


def _write_csv(path: Path, cols: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(cols), extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})
    tmp.replace(path)


def _atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def rows_as_dicts(runs: Sequence[RunSpec]) -> list[dict[str, Any]]:
    """The plan as plain dicts (``--dry-run``)."""
    return [asdict(r) for r in runs]


def _metrics_main(argv: Sequence[str]) -> int:
    """``python -m bridge.sweep metrics LOG``: print the key metrics of LOG as one JSON line."""
    if len(argv) != 2 or argv[0] != "metrics":
        print("usage: python -m bridge.sweep metrics LOG", file=sys.stderr)
        return 2
    try:
        if not Path(argv[1]).is_file():
            raise InputError(f"{argv[1]}: no such log")
        print(json.dumps(log_metrics(argv[1])))
    except SwarmCityError as exc:
        print(f"swarmcity: error: {exc}", file=sys.stderr)
        return exc.exit_code
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(_metrics_main(sys.argv[1:]))
