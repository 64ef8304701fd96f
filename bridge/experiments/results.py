"""What a sweep keeps of each run: its row (plan fields, status, key metrics of its log, cached
beside the log) and the per-group summary (n, mean, sd, 95 % t-interval), written as CSV and JSON.

``python -m bridge.experiments.results metrics LOG`` prints the key metrics of LOG as one JSON line
(the sweep runs it in a fresh process per log).
"""

from __future__ import annotations

import contextlib
import csv
import functools
import json
import math
import sys
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from bridge.experiments.plan import RunSpec
from swarmcity.errors import InputError, SwarmCityError
from swarmcity.files import replace_when_done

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
    # the separation beyond the closest approach (``analysis.operations.log_separation``):
    # sampled instants with a pair under 1 m, time with a pair under R_s
    "instants_under_1m": ("operations", "instants_under_1m"),
    "time_under_r_s_s": ("operations", "time_under_safety_s"),
}
#: Extra columns: means over *all* windows / instants (defined for runs shorter than the burn-in).
#: E(t) at the dissertation's instants t = 100, 200, ..., 600 s (the report's ``age.at_100s``).
E_AT_S = (100, 200, 300, 400, 500, 600)
E_AT_METRICS = tuple(f"E_{t}s" for t in E_AT_S)
EXTRA_METRICS = ("eta_cars_all", "eta_ped_all", "E_all", *E_AT_METRICS)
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
    at = _get(rep, ("age", "at_100s")) or {}
    e_at = dict(zip(at.get("t_mark_s", []), at.get("E", []), strict=True))
    for t, k in zip(E_AT_S, E_AT_METRICS, strict=True):
        out[k] = e_at.get(float(t))
    return out


#: The code a log's metrics are computed by: the analysis, the formulas of the swarm it calls
#: (efficiency, ages, health, ...) and this module (:func:`key_metrics`).
METRICS_CODE = ("analysis", "swarmcity", "bridge/experiments/results.py")


@functools.lru_cache(maxsize=1)
def metrics_code() -> str:
    """Digest of :data:`METRICS_CODE` (:func:`swarmcity.provenance.code_digest`), 16 hex."""
    from swarmcity.provenance import code_digest

    return code_digest(packages=METRICS_CODE)[:16]


def log_metrics(path: str | Path) -> dict[str, Any]:
    """Key metrics of a log, cached in ``LOG.metrics.json``, keyed by the log's size and mtime
    and by the code that computes them (:func:`metrics_code`): after an edit of a metric's
    formula, every log's metrics are computed again."""
    from analysis.loader import load_log
    from analysis.report import compute_report

    p = Path(path)
    st = p.stat()
    stamp = [st.st_size, st.st_mtime_ns, metrics_code()]
    cache = p.with_name(p.name + ".metrics.json")
    if cache.is_file():
        with contextlib.suppress(ValueError, OSError):
            data = json.loads(cache.read_text())
            if data.get("stamp") == stamp and set(METRIC_COLUMNS) <= set(data["metrics"]):
                return dict(data["metrics"])
    metrics = key_metrics(compute_report(load_log(p)))
    with replace_when_done(cache, "w") as fh:
        fh.write(json.dumps({"stamp": stamp, "metrics": metrics}))
    return metrics


def blank_row(run: RunSpec) -> dict[str, Any]:
    """The row of ``run`` before it ran: its plan fields, status ``failed``, no metrics."""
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


def _metrics_main(argv: Sequence[str]) -> int:
    """``python -m bridge.experiments.results metrics LOG``: LOG's key metrics as one JSON line."""
    if len(argv) != 2 or argv[0] != "metrics":
        print("usage: python -m bridge.experiments.results metrics LOG", file=sys.stderr)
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
