"""``docs/results.md`` from the summaries of the results sweeps (scenarios/results/*.toml).

Reads ``summary.json`` (per scenario/variant/strategy/drones group: n, mean, sd, 95 % t-interval
of every metric, written by ``swarmcity sweep``) of the main, scaling and robustness sweeps and
writes a Markdown report with its plots beside it. Every number in it comes from those files,
which come from the logs the sweeps wrote.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from analysis.robustness import (
    _robustness_plot,
    paired,
    paired_fractions,
    robustness_table,
    separation_table,
    strategies_plot,
    strategies_table,
)
from analysis.sweeps import (
    DISSERTATION,
    TASK_BOUND,
    TASK_HEAT,
    TASK_METRIC,
    cell,
    load_rows,
    load_summary,
    seeds_text,
    strategy_rank,
    task_of,
)


def main_table(
    groups: Sequence[Mapping[str, Any]], rows: Sequence[Mapping[str, Any]] | None = None
) -> str:
    """Markdown tables of the main sweep: one per task, one row per strategy.

    With the per-run ``rows``, a tuned BB-SvA row is compared with the defaults seed by seed.
    """
    tuned = tuned_lines(rows) if rows else {}
    out: list[str] = []
    for task, (metric, label) in TASK_METRIC.items():
        rows = [g for g in groups if task_of(g["scenario"]) == task]
        if not rows:
            continue
        rows.sort(key=lambda g: strategy_rank(row_label(g)))
        seeds = sorted({s for g in rows for s in g["seeds"]})
        out.append(f"### {task.capitalize()}: {label}\n")
        head = "| strategy | runs | efficiency, mean [95 % CI] |"
        sep = "|---|---|---|"
        if task in TASK_HEAT:
            head += " Q_heat (S2 map vs truth) | Q_heat^obs (reference) | bound η_max |"
            sep += "---|---|---|"
        out += [head, sep]
        for g in rows:
            line = f"| {row_label(g)} | {g['n_runs']} | {cell(g.get(metric))} |"
            if task in TASK_HEAT:
                obs = "q_heat_obs_cars" if task == "traffic" else "q_heat_obs_ped"
                line += (
                    f" {cell(g.get(TASK_HEAT[task]), 2)} | {cell(g.get(obs), 2)} |"
                    f" {cell(g.get(TASK_BOUND[task]), 3).split(' [')[0]} |"
                )
            out.append(line)
        if task in tuned:
            out.append("\n" + tuned[task])
        out.append(
            f"\nDissertation (Unity city, best configuration, 1 h, 10 drones): "
            f"**{DISSERTATION[task]:.2f}**. Seeds: {seeds_text(seeds)}.\n"
        )
    return "\n".join(out)


def row_label(g: Mapping[str, Any]) -> str:
    """A main-table row's name: the strategy, with its variant unless that is ``default``."""
    v = g.get("variant", "default")
    return g["strategy"] if v in ("default", "", None) else f"{g['strategy']}-{v}"


def scaling_table(groups: Sequence[Mapping[str, Any]], metric: str = "eta_cars_mean") -> str:
    rows = sorted(groups, key=lambda g: g["drones"])
    lines = [
        "| drones | runs | window efficiency (cars) [95 % CI] | bound η_max |",
        "|---|---|---|---|",
    ]
    for g in rows:
        bound = cell(g.get("eta_max_cars")).split(" [")[0]
        lines.append(f"| {g['drones']} | {g['n_runs']} | {cell(g.get(metric))} | {bound} |")
    return "\n".join(lines)


def tuned_lines(rows: Sequence[Mapping[str, Any]]) -> dict[str, str]:
    """Per task: a sentence with the paired per-seed difference bbsva-tuned - bbsva."""
    out: dict[str, str] = {}
    bb = [r for r in rows if r.get("strategy") == "bbsva"]
    for task, (metric, _) in TASK_METRIC.items():
        sel = [r for r in bb if task_of(r["scenario"]) == task]
        d = paired(sel, metric, "default", "diff")
        m = next((v for (_, _, var), v in d.items() if var == "tuned"), None)
        if m is None or m["n"] < 1:
            continue
        ci = f" [{m['ci95'][0]:+.3f}, {m['ci95'][1]:+.3f}]" if m["n"] >= 2 else ""
        out[task] = (
            f"bbsva-tuned − bbsva, paired per seed: **{m['mean']:+.3f}**{ci}; the tuned "
            f"parameters scored higher on {m['wins']} of {m['n']} seeds."
        )
    return out


def scale_table(bench: Mapping[str, Any]) -> str:
    """Markdown table of ``bench_scale.py --json``: s per simulated hour, µs per drone-step and
    peak resident memory (each the median of the repeats, where the bench repeated)."""
    reps = int(bench.get("repeats", 1))
    what = f"the median of {reps} interleaved repeats" if reps > 1 else "one run each"
    lines = [
        f"Runs of {bench['duration_s']:g} s with a thin log, start-up removed ({what}); the"
        " cities replay recorded traffic; a drone-step is one drone for one 0.1 s control"
        " tick.\n",
        "| configuration | s per simulated hour | µs per drone-step | peak memory, MiB |",
        "|---|---|---|---|",
    ]
    for r in bench["rows"]:
        rss = r.get("peak_rss_mib")
        mem = f"{rss:.0f}" if rss is not None else "–"
        lines.append(
            f"| {r['configuration']} | {r['s_per_sim_h']:.1f} | {r['us_per_drone_step']:.1f}"
            f" | {mem} |"
        )
    return "\n".join(lines) + "\n"


def _bar_plot(groups: Sequence[Mapping[str, Any]], out: Path) -> None:
    fig = Figure(figsize=(12, 4), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axs = fig.subplots(1, 3)
    for ax, (task, (metric, label)) in zip(axs, TASK_METRIC.items(), strict=True):
        rows = sorted(
            (g for g in groups if task_of(g["scenario"]) == task),
            key=lambda g: strategy_rank(row_label(g)),
        )
        names = [row_label(g) for g in rows]
        mean = np.array([g[metric]["mean"] or np.nan for g in rows], dtype=float)
        lo = np.array([g[metric]["ci95"][0] or np.nan for g in rows], dtype=float)
        hi = np.array([g[metric]["ci95"][1] or np.nan for g in rows], dtype=float)
        x = np.arange(len(rows))
        ax.bar(x, mean, color="tab:blue", alpha=0.8)
        ax.errorbar(x, mean, yerr=[mean - lo, hi - mean], fmt="none", ecolor="k", capsize=3)
        ax.axhline(DISSERTATION[task], color="tab:red", ls="--", label="dissertation")
        ax.set_xticks(x, names, rotation=30, ha="right")
        ax.set_title(task)
        ax.set_ylabel(label.split(" (")[0])
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle("10 drones, 1 h: mean and 95 % t-interval over seeds")
    fig.savefig(out)


def _line_plot(
    groups: Sequence[Mapping[str, Any]], x_key: str, metric: str, out: Path, title: str, xlabel: str
) -> None:
    fig = Figure(figsize=(6, 4), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    rows = sorted(groups, key=lambda g: g[x_key])
    x = np.array([g[x_key] for g in rows], dtype=float)
    mean = np.array([g[metric]["mean"] or np.nan for g in rows], dtype=float)
    lo = np.array([g[metric]["ci95"][0] or np.nan for g in rows], dtype=float)
    hi = np.array([g[metric]["ci95"][1] or np.nan for g in rows], dtype=float)
    ax.plot(x, mean, "o-")
    ax.fill_between(x, lo, hi, alpha=0.25, label="95 % CI")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(metric)
    ax.set_title(title)
    ax.legend()
    fig.savefig(out)


def write_results_doc(
    main_dir: str | Path,
    out_md: str | Path,
    scaling_dir: str | Path | None = None,
    robustness_dir: str | Path | None = None,
    notes: str = "",
    bench_json: str | Path | None = None,
    robustness_all_dir: str | Path | None = None,
    separation_dir: str | Path | None = None,
    ablation_dir: str | Path | None = None,
) -> Path:
    """Write ``out_md`` and its PNGs (beside it, in ``<stem>/``) from the sweeps' summaries."""
    out_md = Path(out_md)
    img_dir = out_md.parent / out_md.stem
    img_dir.mkdir(parents=True, exist_ok=True)
    main = load_summary(main_dir)
    main_rows_path = Path(main_dir) / "results.json"
    main_rows = json.loads(main_rows_path.read_text()) if main_rows_path.exists() else None
    parts = [
        "# SwarmCity results\n",
        "Produced by one command (see the end of this page) from the logs of the results sweeps;"
        " every figure is a mean over seeds with its 95 % t-interval (metrics.md §6). Vehicle "
        "model PM, V_n = 5 m/s, R_f = 10 m, 150 cars, fault-free unless stated. Traffic was "
        "simulated once per (task, seed) and replayed to every strategy, so all strategies saw "
        "the same cars.\n",
        "## Strategies, 10 drones, 1 hour\n",
        main_table(main, main_rows),
        f"![strategies]({img_dir.name}/strategies.png)\n",
    ]
    _bar_plot(main, img_dir / "strategies.png")
    if scaling_dir is not None and (Path(scaling_dir) / "summary.json").exists():
        sc = load_summary(scaling_dir)
        _line_plot(
            sc,
            "drones",
            "eta_cars_mean",
            img_dir / "scaling.png",
            "BB-SvA on traffic: efficiency against swarm size",
            "drones",
        )
        parts += [
            "## Scaling with the number of drones (traffic, BB-SvA)\n",
            scaling_table(sc),
            f"\n![scaling]({img_dir.name}/scaling.png)\n",
        ]
    if robustness_dir is not None and (Path(robustness_dir) / "summary.json").exists():
        rb = load_summary(robustness_dir)
        rows_path = Path(robustness_dir) / "results.json"
        rb_rows = json.loads(rows_path.read_text()) if rows_path.exists() else None
        if rb_rows:
            _robustness_plot(paired_fractions(rb_rows), img_dir / "robustness.png")
        parts += [
            "## Robustness (environment task, BB-SvA, 10 drones, 1 hour)\n",
            robustness_table(rb, rows=rb_rows),
            "\nSource values for plain BB-SvA in its own scenarios (metrics.md §5): above 90 % of"
            " nominal at 80 % loss, a clear drop only at 95 %; above 80 % at 10 m position error;"
            " about −43 % when half of the agents fail.\n",
        ]
        if rb_rows:
            parts.append(f"![robustness]({img_dir.name}/robustness.png)\n")
    abl_rows = load_rows(ablation_dir) if ablation_dir is not None else None
    if abl_rows:
        from analysis.ablation import ablation_section

        png = img_dir / "ablation.png"
        parts.append(ablation_section(abl_rows, png, f"{img_dir.name}/{png.name}"))
    sep_rows = load_rows(separation_dir) if separation_dir is not None else None
    if sep_rows:
        parts += [
            "## Separation of the drones, every strategy, fault-free (10 drones, 1 hour)\n",
            "The closest approach of two airborne drones at a sampled instant (every 0.5 s), the "
            "instants with a pair under 1 m and the time with a pair under R_s = 4 m "
            "(metrics.md §4; `analysis.operations.log_separation`).\n",
            separation_table(sep_rows),
            "",
        ]
    all_rows = load_rows(robustness_all_dir) if robustness_all_dir is not None else None
    if all_rows:
        parts.append("## Every strategy under the same faults (10 drones, 1 hour)\n")
        parts.append(
            "Each condition as a fraction of the same strategy's fault-free score on the same "
            "seed (mean [95 % CI] of the per-seed ratios), so a strategy is judged against "
            "itself.\n"
        )
        for task, (_, label) in TASK_METRIC.items():
            if any(task_of(r["scenario"]) == task for r in all_rows):
                parts += [f"### {task.capitalize()}: {label}\n", strategies_table(all_rows, task)]
                parts.append("")
        strategies_plot(all_rows, img_dir / "robustness-all.png")
        parts.append(f"![robustness of every strategy]({img_dir.name}/robustness-all.png)\n")
    if bench_json is not None and Path(bench_json).exists():
        parts += [
            "## Speed at scale (benchmarks/bench_scale.py)\n",
            scale_table(json.loads(Path(bench_json).read_text())),
        ]
    if notes:
        parts += ["## Notes\n", notes]
    parts += [
        "## How to reproduce\n",
        "```bash\n"
        "bash scenarios/results/tune-all.sh"
        "  # the tunes; adopted ones go into main.toml's tuned variant\n"
        "swarmcity sweep scenarios/results/main.toml\n"
        "swarmcity sweep scenarios/results/scaling.toml\n"
        "swarmcity sweep scenarios/results/robustness.toml\n"
        "swarmcity sweep scenarios/results/robustness-all.toml\n"
        "swarmcity sweep scenarios/results/separation.toml\n"
        "swarmcity sweep scenarios/results/ablation.toml\n"
        "python benchmarks/bench_scale.py --plain --duration 1800 --repeat 2 "
        "--json docs/results/data/bench_scale.json\n"
        "python benchmarks/bench_scale.py --city-scale --duration 900 --repeat 3\n"
        "python benchmarks/bench_networks.py --duration 3600 --markdown\n"
        "swarmcity results --notes docs/results-notes.md --out docs/results.md\n"
        "```\n",
    ]
    tmp = out_md.with_name(out_md.name + ".partial")  # written beside, then renamed
    tmp.write_text("\n".join(parts))
    os.replace(tmp, out_md)
    return out_md
