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


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add this package's sub-commands to the ``swarmcity`` parser."""
    p = sub.add_parser("report", help="metrics of one or more logs, from their ground truth")
    p.add_argument("logs", nargs="+", metavar="LOG", help="MCAP log file(s)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument(
        "--window",
        type=float,
        default=30.0,
        metavar="S",
        help="window T_w of the window efficiency, s (default 30)",
    )
    p.add_argument("--no-age", action="store_true", help="skip the information age (faster)")
    p.set_defaults(func=_report)

    m = sub.add_parser("map", help="draw a measured map (and its truth) over the city")
    m.add_argument("log", metavar="LOG")
    m.add_argument("--out", required=True, type=Path, help="output image (png, svg, pdf)")
    m.add_argument(
        "--kind", choices=("traffic", "pedestrians", "temperature", "pollution"), default="traffic"
    )
    m.set_defaults(func=_map)

    c = sub.add_parser("compare", help="compare groups of logs: mean and 95 %% t-interval")
    c.add_argument("logs", nargs="+", metavar="LOG")
    c.add_argument(
        "--by",
        default="strategy",
        help="comma-separated run keys to group by (strategy, task, n_drones, ...)",
    )
    c.add_argument(
        "--metric",
        default=None,
        help="metric to plot (default: by task; see analysis.compare.METRICS)",
    )
    c.add_argument("--out", type=Path, default=None, help="plot file")
    c.add_argument("--json", action="store_true")
    c.add_argument("--window", type=float, default=30.0, metavar="S")
    c.set_defaults(func=_compare)

    r = sub.add_parser(
        "results",
        help="write docs/results.md from the results sweeps' summaries",
        description="Write the results page (tables and plots) from the summary.json files of "
        "the sweeps in scenarios/results/ (run them first with swarmcity sweep).",
    )
    r.add_argument("--main", type=Path, default=Path("out/results/main"), help="main sweep dir")
    r.add_argument("--scaling", type=Path, default=Path("out/results/scaling"))
    r.add_argument("--robustness", type=Path, default=Path("out/results/robustness"))
    r.add_argument(
        "--bench",
        type=Path,
        default=Path("docs/results/data/bench_scale.json"),
        help="figures of benchmarks/bench_scale.py --json (skipped if missing)",
    )
    r.add_argument("--notes", type=Path, default=None, help="Markdown file appended as notes")
    r.add_argument("--out", type=Path, default=Path("docs/results.md"))
    r.set_defaults(func=_results)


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
        for r in reps:
            for part in ("cars", "pedestrians"):
                r[part].pop("series", None)
        print(json.dumps(_jsonable(reps if len(reps) > 1 else reps[0]), indent=2))
    return 0


def _map(args: argparse.Namespace) -> int:
    from analysis import fields as F
    from analysis import heatmap as H
    from analysis import plots

    d = _load(args.log)
    road = d.mask("road")
    if args.kind in ("traffic", "pedestrians"):
        kind = d.cars if args.kind == "traffic" else d.pedestrians
        grid = d.grid()
        mask = d.mask("road" if args.kind == "traffic" else "ped")
        area, comp = H.comparison_cells(grid, mask)
        g = H.truth_density(grid, area, d.t_s, kind.present_xy_m, H.truth_burn_in_s(d.t_s))
        snap = d.final_maps.get(f"{args.kind}/S2")
        s2 = (
            np.asarray(snap.values, float)
            if snap is not None
            else H.rebuild_s2(d.geometry, d.t_s, kind.detected_xy_m)
        )
        r = H.reconstruction(grid, s2, area)
        q = H.heat_score(r, g, comp)
        g = np.where(comp, g, np.nan)
        r = np.where(comp, r, np.nan)
        obj = "vehicles" if args.kind == "traffic" else "pedestrians"
        plots.plot_maps_side_by_side(
            g,
            r,
            grid.coarse,
            args.out,
            road=road,
            road_geometry=d.geometry,
            title=f"{args.kind}: truth vs swarm map (Q_heat = {q.q:.2f}, {q.n_cells} cells) — "
            f"{d.run.strategy or '?'}, seed {d.run.seed}",
            unit=f"{obj} / m² of mask (time mean)",
            measured_unit="S2 sources / m² of mask",
            same_scale=False,
            cmap="YlOrRd",
        )
    else:
        snaps = d.truth_env.get(args.kind)
        vals = d.env_values.get(args.kind)
        if not snaps or vals is None or not np.isfinite(vals).any():
            raise InputError(f"{args.log}: no {args.kind} truth field or samples in this log")
        truth = snaps[-1]
        est = F.reconstruct_field(truth.geometry, d.env_xy_m, vals)
        sc = F.field_score(est, truth.values)
        unit = "°C" if args.kind == "temperature" else "µg/m³"
        plots.plot_maps_side_by_side(
            np.asarray(truth.values, float),
            est,
            truth.geometry,
            args.out,
            road=road,
            road_geometry=d.geometry,
            title=f"{args.kind}: truth at {truth.t_s:.0f} s vs interpolated samples "
            f"(RMSE {sc.rmse:.2f} {unit}, Pearson {sc.pearson:.2f})",
            unit=unit,
            measured_title="reconstructed from drone samples",
        )
    print(f"wrote {args.out}")
    return 0


def _compare(args: argparse.Namespace) -> int:
    from analysis import compare as C
    from analysis import plots
    from analysis.report import compute_report

    reps, scen = [], []
    for path in args.logs:
        d = _load(path)
        reps.append(compute_report(d, window_s=args.window))
        scen.append(d.run.scenario)
    by = [b.strip() for b in args.by.split(",") if b.strip()]
    groups = C.group_reports(reps, by, scen)
    names = list(C.METRICS)
    summ = C.summarise(groups, names)
    if args.json:
        print(json.dumps(_jsonable(summ), indent=2))
    else:
        print(f"{'group':24s} {'metric':18s} {'n':>3s} {'mean':>8s} {'sd':>8s}  95 % CI")
        for g, ms in summ.items():
            for name, s in ms.items():
                if s["n"] == 0:
                    continue
                lo, hi = s["ci95"]
                print(
                    f"{g:24s} {name:18s} {s['n']:3d} {s['mean']:8.3f} "
                    f"{s['sd']:8.3f}  [{lo:.3f}, {hi:.3f}]  seeds {s['seeds']}"
                )
    if args.out is not None:
        metric = args.metric or _default_metric(reps)
        if metric not in C.METRICS:
            raise InputError(f"unknown metric {metric!r}; known: {', '.join(C.METRICS)}")
        plots.plot_comparison(
            {g: s[metric]["values"] for g, s in summ.items()},
            args.out,
            metric=metric,
            ci={g: tuple(s[metric]["ci95"]) for g, s in summ.items()},
            title=f"{metric} by {args.by}: mean and 95 % t-interval",
        )
        print(f"wrote {args.out}")
    return 0


def _default_metric(reps: list[dict[str, Any]]) -> str:
    task = reps[0]["run"]["task"] if reps else ""
    return {"environment": "E_final", "pedestrians": "eta_ped_final"}.get(task, "eta_cars_final")


def _results(args: argparse.Namespace) -> int:
    from analysis.results import write_results_doc

    notes = args.notes.read_text() if args.notes is not None else ""
    out = write_results_doc(
        args.main, args.out, args.scaling, args.robustness, notes, bench_json=args.bench
    )
    print(f"wrote {out}")
    return 0
