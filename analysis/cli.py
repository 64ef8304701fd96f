"""Sub-commands of the ``analysis`` package: ``report``, ``map`` and ``compare``.

Errors the user can fix (missing file, not a SwarmCity MCAP log) are
:class:`~swarmcity.errors.SwarmCityError` and are printed by ``bridge.cli`` without a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from swarmcity.errors import InputError

MAP_KINDS = ("traffic", "pedestrians", "age", "temperature", "humidity", "pollution")

#: Default map kind of each task (the map the task is scored by).
DEFAULT_MAP = {
    "traffic": "traffic",
    "pedestrians": "pedestrians",
    "environment": "age",
    "surveillance": "age",
}


#: Bounds of ``--window``, s: shorter windows than a tenth of a second hold no sensing instant
#: (the epoch is 0.5 s by default) and overflow the window count; longer ones than 30 days than
#: any run.
WINDOW_MIN_S, WINDOW_MAX_S = 0.1, 30 * 86400.0


def _window(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(v) and WINDOW_MIN_S <= v <= WINDOW_MAX_S):
        raise argparse.ArgumentTypeError(
            f"{text} s: the window must be a number of seconds in "
            f"[{WINDOW_MIN_S:g}, {WINDOW_MAX_S:g}]"
        )
    return v


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add this package's sub-commands to the ``swarmcity`` parser."""
    p = sub.add_parser(
        "report",
        help="metrics of one or more logs, from their ground truth",
        description="Metrics of each log from its ground truth, detections and drone states: "
        "window efficiency and Q_heat (traffic, pedestrians), information age E (every task), "
        "environment fields, operations. --json prints them with their time series (η per "
        "window, E(t) every 10 s).",
    )
    p.add_argument("logs", nargs="+", metavar="LOG", help="MCAP log file(s)")
    p.add_argument("--json", action="store_true", help="print JSON (with the time series)")
    p.add_argument(
        "--window",
        type=_window,
        default=30.0,
        metavar="S",
        help="window T_w of the window efficiency, s (default 30)",
    )
    p.add_argument("--no-age", action="store_true", help="skip the information age (faster)")
    p.set_defaults(func=_report)

    m = sub.add_parser(
        "map",
        help="draw a measured map (and its truth) over the city",
        description="Draw a map from a log: the swarm's traffic or pedestrian map beside the "
        "truth density, the final information-age map beside the swarm's own pheromone map, "
        "or an environment field reconstructed from the samples beside its truth. The "
        "default kind follows the log's task (traffic -> traffic, pedestrians -> "
        "pedestrians, environment and surveillance -> age).",
    )
    m.add_argument("log", metavar="LOG")
    m.add_argument("--out", required=True, type=Path, help="output image (png, svg, pdf, ...)")
    m.add_argument("--kind", choices=MAP_KINDS, default=None, help="map kind (default: by task)")
    m.add_argument(
        "--lonlat",
        action="store_true",
        help="add longitude/latitude ticks (top and right axes) from the log's geographic "
        "projection: a network converted from OpenStreetMap, or [city] origin_lat_lon",
    )
    m.set_defaults(func=_map)

    c = sub.add_parser(
        "compare",
        help="compare groups of logs: mean and 95 %% t-interval",
        description="Group logs by run keys and print, per group and metric, n, mean, sd and "
        "a 95 %% Student-t interval. Logs are read in parallel (one process per core) and "
        "each log's report is cached (see analysis.summaries), so a second comparison of the "
        "same logs takes seconds. Truncated logs and repeated (group, seed) pairs are left "
        "out with a warning unless --keep-all.",
    )
    c.add_argument("logs", nargs="+", metavar="LOG")
    c.add_argument(
        "--by",
        default="strategy",
        help="comma-separated keys to group by: run keys (strategy, task, n_drones, seed, "
        "status) or any scenario field by leaf name (default strategy)",
    )
    c.add_argument(
        "--metric",
        default=None,
        help="metric to plot (default: by task); one of " + ", ".join(_metric_names()),
    )
    c.add_argument("--out", type=Path, default=None, help="plot file (png, svg, pdf, ...)")
    c.add_argument("--json", action="store_true")
    c.add_argument("--window", type=_window, default=30.0, metavar="S")
    c.add_argument(
        "--keep-all",
        action="store_true",
        help="keep truncated logs and repeated (group, seed) pairs in the statistics",
    )
    c.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")
    c.add_argument("--workers", type=int, default=None, help="worker processes (default: cores)")
    c.set_defaults(func=_compare)

    r = sub.add_parser(
        "results",
        help="write docs/results.md from the results sweeps' summaries",
        description="Write the results page (tables and plots) from the summary.json files of "
        "the sweeps in scenarios/results/ (run them first with swarmcity sweep).",
    )
    sweeps = (
        ("main", "every strategy on every task"),
        ("scaling", "swarm sizes"),
        ("robustness", "BB-SvA under faults"),
        ("robustness-all", "every strategy under the same faults"),
        ("separation", "closest approaches of every strategy"),
        ("ablation", "plain-area ablation S1-S3"),
    )
    for name, what in sweeps:
        r.add_argument(
            f"--{name}",
            type=Path,
            default=Path(f"out/results/{name}"),
            help=f"{what}: the out_dir of scenarios/results/{name}.toml",
        )
    r.add_argument(
        "--bench",
        type=Path,
        default=Path("docs/results/data/bench_scale.json"),
        help="figures of benchmarks/bench_scale.py --json (skipped if missing)",
    )
    r.add_argument("--notes", type=Path, default=None, help="Markdown file appended as notes")
    r.add_argument("--out", type=Path, default=Path("docs/results.md"))
    r.set_defaults(func=_results)


def _metric_names() -> list[str]:
    from analysis.compare import METRICS

    return list(METRICS)


def _load(path: str) -> Any:
    from analysis.loader import load_log

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the loader keeps the reader's warnings in .warnings
        d = load_log(path)
    for w in d.warnings:
        print(f"swarmcity: warning: {path}: {w}", file=sys.stderr)
    return d


def _jsonable(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.generic):
        return _jsonable(o.item())
    return o


def _report(args: argparse.Namespace) -> int:
    from analysis.report import compute_report, format_report

    reps = []
    for path in args.logs:
        rep = compute_report(_load(path), window_s=args.window, age=not args.no_age)
        reps.append(rep)
        if not args.json:
            print(format_report(rep))
            print()
    if args.json:
        print(json.dumps(_jsonable(reps if len(reps) > 1 else reps[0]), indent=2))
    return 0


def _map(args: argparse.Namespace) -> int:
    from analysis import maps
    from analysis.plots import check_output

    check_output(args.out, "--out")
    d = _load(args.log)
    kind = args.kind or DEFAULT_MAP.get(d.run.task, "traffic")
    title = maps.draw_map(d, kind, args.out, log_name=str(args.log), lonlat=args.lonlat)
    print(f"wrote {args.out} ({title})")
    return 0


def _compare(args: argparse.Namespace) -> int:
    from analysis import compare as C
    from analysis import plots
    from analysis.summaries import log_summaries

    if args.metric is not None and args.metric not in C.METRICS:
        raise InputError(
            f"--metric {args.metric!r} is not a metric; choose one of {', '.join(C.METRICS)}"
        )
    by = [b.strip() for b in args.by.split(",") if b.strip()]
    if not by:
        raise InputError(f"--by {args.by!r} names no key; e.g. --by strategy")
    if args.out is not None:
        plots.check_output(args.out, "--out")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers {args.workers}: must be at least 1")
    bar = _progress(len(args.logs))
    try:
        summaries = log_summaries(
            args.logs,
            window_s=args.window,
            workers=args.workers,
            use_cache=not args.no_cache,
            progress=bar,
        )
    finally:
        bar(-1, -1)
    C.check_keys(by, [s.report for s in summaries], [s.scenario for s in summaries])
    for s in summaries:
        for w in s.warnings:
            print(f"swarmcity: warning: {s.path}: {w}", file=sys.stderr)
    kept, notes = C.select_runs(summaries, by, keep_all=args.keep_all)
    for n in notes:
        print(f"swarmcity: warning: {n}", file=sys.stderr)
    reps = [s.report for s in kept]
    groups = C.group_reports(reps, by, [s.scenario for s in kept])
    summ = C.summarise(groups, list(C.METRICS))
    if args.json:
        print(json.dumps(_jsonable(summ), indent=2))
    else:
        print(f"{'group':24s} {'metric':18s} {'n':>3s} {'mean':>8s} {'sd':>8s}  95 % CI")
        for g, ms in summ.items():
            for name, s in ms.items():
                if s["n"] == 0:
                    continue
                lo, hi = s["ci95"]
                ci = f"[{lo:.3f}, {hi:.3f}]" if s["n"] > 1 else "(n = 1: no interval)"
                sd = f"{s['sd']:8.3f}" if s["n"] > 1 else f"{'–':>8s}"
                print(
                    f"{g:24s} {name:18s} {s['n']:3d} {s['mean']:8.3f} "
                    f"{sd}  {ci}  seeds {s['seeds']}"
                )
    if args.out is not None:
        metric = args.metric or _default_metric(reps)
        plots.plot_comparison(
            {g: s[metric]["values"] for g, s in summ.items()},
            args.out,
            metric=metric,
            ci={g: tuple(s[metric]["ci95"]) for g, s in summ.items()},
            title=f"{metric} by {args.by}: mean and 95 % t-interval",
        )
        print(f"wrote {args.out}")
    return 0


def _progress(total: int) -> Any:
    """A progress callback (done, total) drawing a tqdm bar on stderr for long comparisons;
    call it with (-1, -1) to close."""
    state: dict[str, Any] = {}

    def update(done: int, n: int) -> None:
        if done < 0:
            if "bar" in state:
                state["bar"].close()
            return
        if "bar" not in state:
            if n - done < 4 or not sys.stderr.isatty():
                return
            from tqdm import tqdm

            state["bar"] = tqdm(total=n, initial=done, desc="reading logs", unit="log")
            return
        state["bar"].n = done
        state["bar"].refresh()

    return update


def _default_metric(reps: list[dict[str, Any]]) -> str:
    task = reps[0]["run"]["task"] if reps else ""
    return {
        "environment": "E_final",
        "surveillance": "E_final",
        "pedestrians": "eta_ped_final",
    }.get(task, "eta_cars_final")


def _results(args: argparse.Namespace) -> int:
    from analysis.results import write_results_doc

    notes = args.notes.read_text() if args.notes is not None else ""
    out = write_results_doc(
        args.main,
        args.out,
        args.scaling,
        args.robustness,
        notes,
        bench_json=args.bench,
        robustness_all_dir=args.robustness_all,
        separation_dir=args.separation,
        ablation_dir=args.ablation,
    )
    print(f"wrote {out}")
    return 0
