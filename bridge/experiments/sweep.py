"""``swarmcity sweep``: the product of scenarios x variants x strategies x drone counts x seeds.

The sweep file (its TOML format, with an example) and the plan are in
:mod:`bridge.experiments.plan`, the rows and the summary in
:mod:`bridge.experiments.results`, the child processes in :mod:`bridge.experiments.process`.

**Traffic replay.** Per (scenario, seed, traffic-relevant overrides) the first run in plan order
(first variant, first strategy, first drone count) simulates SUMO live; every other run of that
group replays its log (``--set run.traffic_source=replay --set run.replay_log=...``), so every
strategy, drone count and fault setting sees the same cars. Replayed runs start when their source
has finished.

**One process per run.** :func:`execute_run` starts ``python -m bridge.cli run ... --no-progress``
(libsumo runs one simulation per process), then ``python -m bridge.experiments.results metrics
LOG`` for the key metrics of :func:`analysis.report.compute_report`. The same function runs on
this machine's cores or on a Dask cluster (:mod:`bridge.experiments.executors`).

**Resumable.** A run whose log is complete (``/run/end`` says ``completed``) is not run again (its
metrics are cached beside it in ``LOG.metrics.json``, computed again when the code that computes
them has changed); a missing, truncated or interrupted log is redone. A failed run is reported
with its error and does not stop the sweep.

**Results.** ``results.csv`` / ``results.json`` (one row per run, plan order) and ``summary.csv`` /
``summary.json`` (per scenario/variant/strategy/drones group: n, mean, sd and 95 % t-interval of
every metric) are written into ``out_dir``.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from bridge.experiments.executors import Executor
from bridge.experiments.plan import RunSpec
from bridge.experiments.process import call, error_tail, terminate_children
from bridge.experiments.results import METRIC_COLUMNS, blank_row, log_metrics, log_status


def execute_run(run: RunSpec) -> dict[str, Any]:
    """Run one sweep run in a fresh process (unless its log is complete) and return its row.

    Never raises for a failed run: the row has ``status = "failed"`` and the ``error``.
    """
    t0 = time.perf_counter()
    row = blank_row(run)
    row["status"] = "ok"
    try:
        if log_status(run.out) == "completed":
            row["reused"] = True
        else:
            Path(run.out).parent.mkdir(parents=True, exist_ok=True)
            rc, _, err = call(run.command(), run.cwd, run.timeout_s)
            if rc != 0:
                return _failed(row, error_tail(err, rc), t0)
            status = log_status(run.out)
            if status != "completed":
                return _failed(row, f"the run exited but its log is {status}", t0)
        if not run.metrics:
            row["wall_s"] = round(time.perf_counter() - t0, 3)
            return row
        cmd = [sys.executable, "-m", "bridge.experiments.results", "metrics", run.out]
        rc, out, err = call(cmd, run.cwd, 0.0)
        if rc != 0:
            return _failed(row, "metrics: " + error_tail(err, rc), t0)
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
        row = blank_row(run)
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
                    blank_row(by_id[run_id]),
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
                            blank_row(dep),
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
