"""``docs/results.md`` from the summaries of the results sweeps (scenarios/results/*.toml).

Reads ``summary.json`` (per scenario/variant/strategy/drones group: n, mean, sd, 95 % t-interval
of every metric, written by ``swarmcity sweep``) of the main, scaling and robustness sweeps and
writes a Markdown report with its plots beside it. Every number in it comes from those files,
which come from the logs the sweeps wrote.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from swarmcity.errors import InputError

#: The dissertation's figures after one hour with 10 drones (excerpt §10.1.3).
DISSERTATION = {"traffic": 0.28, "pedestrians": 0.11, "environment": 0.48}
#: Which metric scores each task (metrics.md §1, §2).
TASK_METRIC = {
    "traffic": ("eta_cars_mean", "window efficiency of cars (30 s windows, after 300 s)"),
    "pedestrians": ("eta_ped_mean", "window efficiency of pedestrians (30 s windows, after 300 s)"),
    "environment": ("E_mean", "information-age efficiency E = a_min / mean age (after 5 a_min)"),
}
TASK_HEAT = {"traffic": "q_heat_cars", "pedestrians": "q_heat_ped"}
TASK_BOUND = {"traffic": "eta_max_cars", "pedestrians": "eta_max_ped"}
STRATEGY_ORDER = ("bbsva", "bbsva-tuned", "random", "sweep", "greedy", "evap", "kn-repel")
VARIANT_LABELS = {
    "nominal": "fault-free",
    "loss50": "50 % of messages lost",
    "loss80": "80 % of messages lost",
    "loss95": "95 % of messages lost",
    "pos5m": "position error σ = 5 m",
    "pos10m": "position error σ = 10 m",
    "pos5m-tau60": "position error σ = 5 m, correlated (τ = 60 s)",
    "pos10m-tau60": "position error σ = 10 m, correlated (τ = 60 s)",
    "fail25": "25 % of drones fail at 30 min",
    "fail50": "50 % of drones fail at 30 min",
    "loss80-prox": "80 % of messages lost, onboard proximity sense (10 m)",
    "loss95-prox": "95 % of messages lost, onboard proximity sense (10 m)",
}


def load_summary(sweep_dir: str | Path) -> list[dict[str, Any]]:
    """The group summaries of one sweep directory."""
    p = Path(sweep_dir) / "summary.json"
    if not p.exists():
        raise InputError(f"{p}: not found; run the sweep first (swarmcity sweep ...)")
    return json.loads(p.read_text())


def task_of(scenario: str) -> str:
    """The task of a sweep scenario path (``scenarios/traffic.toml`` -> ``traffic``)."""
    stem = Path(scenario).stem
    for task in DISSERTATION:
        if stem.startswith(task):
            return task
    return stem


def _cell(m: Mapping[str, Any] | None, digits: int = 3) -> str:
    if not m or m.get("mean") is None:
        return "–"
    lo, hi = m.get("ci95", [None, None])
    show = lo is not None and hi is not None and m.get("n", 0) >= 2  # no interval from one run
    ci = f" [{lo:.{digits}f}, {hi:.{digits}f}]" if show else ""
    return f"{m['mean']:.{digits}f}{ci}"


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
        rows.sort(key=lambda g: _order(row_label(g)))
        seeds = sorted({s for g in rows for s in g["seeds"]})
        out.append(f"### {task.capitalize()}: {label}\n")
        head = "| strategy | runs | efficiency, mean [95 % CI] |"
        sep = "|---|---|---|"
        if task in TASK_HEAT:
            head += " Q_heat (S2 map vs truth) | Q_heat^obs (reference) | bound η_max |"
            sep += "---|---|---|"
        out += [head, sep]
        for g in rows:
            line = f"| {row_label(g)} | {g['n_runs']} | {_cell(g.get(metric))} |"
            if task in TASK_HEAT:
                obs = "q_heat_obs_cars" if task == "traffic" else "q_heat_obs_ped"
                line += (
                    f" {_cell(g.get(TASK_HEAT[task]), 2)} | {_cell(g.get(obs), 2)} |"
                    f" {_cell(g.get(TASK_BOUND[task]), 3).split(' [')[0]} |"
                )
            out.append(line)
        if task in tuned:
            out.append("\n" + tuned[task])
        out.append(
            f"\nDissertation (Unity city, best configuration, 1 h, 10 drones): "
            f"**{DISSERTATION[task]:.2f}**. Seeds: {_seeds(seeds)}.\n"
        )
    return "\n".join(out)


def row_label(g: Mapping[str, Any]) -> str:
    """A main-table row's name: the strategy, with its variant unless that is ``default``."""
    v = g.get("variant", "default")
    return g["strategy"] if v in ("default", "", None) else f"{g['strategy']}-{v}"


def _order(name: str) -> int:
    return STRATEGY_ORDER.index(name) if name in STRATEGY_ORDER else len(STRATEGY_ORDER)


def _seeds(seeds: Sequence[int]) -> str:
    s = list(seeds)
    if s and s == list(range(s[0], s[-1] + 1)):
        return f"{s[0]}–{s[-1]} ({len(s)})"
    return ", ".join(map(str, s))


def scaling_table(groups: Sequence[Mapping[str, Any]], metric: str = "eta_cars_mean") -> str:
    rows = sorted(groups, key=lambda g: g["drones"])
    lines = [
        "| drones | runs | window efficiency (cars) [95 % CI] | bound η_max |",
        "|---|---|---|---|",
    ]
    for g in rows:
        bound = _cell(g.get("eta_max_cars")).split(" [")[0]
        lines.append(f"| {g['drones']} | {g['n_runs']} | {_cell(g.get(metric))} | {bound} |")
    return "\n".join(lines)


def paired(
    rows: Sequence[Mapping[str, Any]],
    metric: str = "E_mean",
    nominal: str = "nominal",
    how: str = "ratio",
) -> dict[tuple[str, str], dict[str, Any]]:
    """Per (scenario, variant): metric(variant, seed) against metric(nominal, seed), per seed.

    ``rows`` are a sweep's per-run rows (``results.json``); runs pair up by scenario, strategy,
    drone count and seed. ``how`` is ``"ratio"`` (variant / nominal) or ``"diff"`` (variant -
    nominal). Returns {(scenario, variant): {"n", "mean", "ci95": [lo, hi], "seeds", "wins"}}
    (``wins``: seeds where the variant scored higher) over the seeds both runs completed.
    """
    from analysis.compare import t_interval

    ok = [r for r in rows if r.get("status") == "ok" and r.get(metric) is not None]

    def key(r: Mapping[str, Any]) -> tuple[Any, ...]:
        return (r["scenario"], r["strategy"], r["drones"], r["seed"])

    base = {key(r): float(r[metric]) for r in ok if r["variant"] == nominal}
    pairs: dict[tuple[str, str], list[tuple[int, float, float]]] = {}
    for r in ok:
        b = base.get(key(r))
        if b is None or (how == "ratio" and b == 0.0):
            continue
        v = float(r[metric])
        pairs.setdefault((r["scenario"], r["variant"]), []).append((int(r["seed"]), v, b))
    out = {}
    for k, ps in pairs.items():
        vals = [v / b if how == "ratio" else v - b for _, v, b in ps]
        mean, _, lo, hi = t_interval(vals)
        out[k] = {
            "n": len(ps),
            "mean": mean,
            "ci95": [lo, hi],
            "seeds": [s for s, _, _ in ps],
            "wins": sum(v > b for _, v, b in ps),
        }
    return out


def paired_fractions(
    rows: Sequence[Mapping[str, Any]], metric: str = "E_mean", nominal: str = "nominal"
) -> dict[str, dict[str, Any]]:
    """Per variant: the mean [95 % CI] of the per-seed ratio to the nominal run (one scenario)."""
    return {v: m for (_, v), m in paired(rows, metric, nominal, "ratio").items()}


def tuned_lines(rows: Sequence[Mapping[str, Any]]) -> dict[str, str]:
    """Per task: a sentence with the paired per-seed difference bbsva-tuned - bbsva."""
    out: dict[str, str] = {}
    bb = [r for r in rows if r.get("strategy") == "bbsva"]
    for task, (metric, _) in TASK_METRIC.items():
        sel = [r for r in bb if task_of(r["scenario"]) == task]
        d = paired(sel, metric, "default", "diff")
        m = next((v for (_, var), v in d.items() if var == "tuned"), None)
        if m is None or m["n"] < 1:
            continue
        ci = f" [{m['ci95'][0]:+.3f}, {m['ci95'][1]:+.3f}]" if m["n"] >= 2 else ""
        out[task] = (
            f"bbsva-tuned − bbsva, paired per seed: **{m['mean']:+.3f}**{ci}; the tuned "
            f"parameters scored higher on {m['wins']} of {m['n']} seeds."
        )
    return out


def scale_table(bench: Mapping[str, Any]) -> str:
    """Markdown table of ``bench_scale.py --json``: s per simulated hour and µs per drone-step."""
    lines = [
        f"Runs of {bench['duration_s']:g} s of replayed traffic with a thin log, start-up removed;"
        " a drone-step is one drone for one 0.1 s control tick.\n",
        "| configuration | s per simulated hour | µs per drone-step |",
        "|---|---|---|",
    ]
    for r in bench["rows"]:
        lines.append(
            f"| {r['configuration']} | {r['s_per_sim_h']:.1f} | {r['us_per_drone_step']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def _separation_cells(
    variant: str, group: Mapping[str, Any], rows: Sequence[Mapping[str, Any]] | None
) -> str:
    """The separation cells of one robustness row: the closest approach (lowest of the runs,
    or the mean of the group without rows), the sampled instants with a pair under 1 m (total
    over the runs) and the time with a pair under R_s (mean per run), "–" where unknown."""

    def fin(v: Any) -> float | None:
        return float(v) if v not in (None, "") and math.isfinite(float(v)) else None

    if rows:
        ok = [r for r in rows if r.get("variant") == variant and r.get("status") == "ok"]
        closest = [v for v in (fin(r.get("min_separation_m")) for r in ok) if v is not None]
        under1 = [v for v in (fin(r.get("instants_under_1m")) for r in ok) if v is not None]
        t_rs = [v for v in (fin(r.get("time_under_r_s_s")) for r in ok) if v is not None]
        cells = (
            f"{min(closest):.2f}" if closest else "–",
            f"{int(sum(under1))}" if under1 else "–",
            f"{sum(t_rs) / len(t_rs):.1f}" if t_rs else "–",
        )
    else:
        c = (group.get("min_separation_m") or {}).get("mean")
        t = (group.get("time_under_r_s_s") or {}).get("mean")
        cells = (f"{c:.2f} (mean)" if c is not None else "–", "–", f"{t:.1f}" if t else "–")
    return " | ".join(cells)


def robustness_table(
    groups: Sequence[Mapping[str, Any]],
    metric: str = "E_mean",
    rows: Sequence[Mapping[str, Any]] | None = None,
) -> str:
    """Markdown table of the robustness sweep: E per condition and its fraction of fault-free,
    and the separation of the drones (:func:`_separation_cells`).

    With the per-run ``rows``, the fraction is paired per seed (mean [95 % CI] of the ratios);
    without, it is the ratio of the group means.
    """
    nominal = next((g for g in groups if g["variant"] == "nominal"), None)
    base = nominal[metric]["mean"] if nominal and nominal[metric]["mean"] else None
    fractions = paired_fractions(rows, metric) if rows else {}
    lines = [
        "| condition | runs | E, mean [95 % CI] | fraction of fault-free"
        + (", paired per seed [95 % CI]" if fractions else "")
        + " | closest approach, m | instants with a pair < 1 m | time with a pair < R_s, s/run |",
        "|---|---|---|---|---|---|---|",
    ]
    for key in VARIANT_LABELS:
        g = next((x for x in groups if x["variant"] == key), None)
        if g is None:
            continue
        m = g[metric]["mean"]
        if key in fractions:
            frac = _cell(fractions[key], 2)
        else:
            frac = f"{m / base:.2f}" if base and m is not None else "–"
        lines.append(
            f"| {VARIANT_LABELS[key]} | {g['n_runs']} | {_cell(g.get(metric))} | {frac} | "
            f"{_separation_cells(key, g, rows)} |"
        )
    return "\n".join(lines)


def _robustness_plot(fractions: Mapping[str, Mapping[str, Any]], out: Path) -> None:
    """Fraction of the fault-free efficiency per fault kind, against the fault's size."""
    series = {
        "message loss": (
            "loss",
            [("nominal", 0.0), ("loss50", 50.0), ("loss80", 80.0), ("loss95", 95.0)],
            "lost messages, %",
        ),
        "position error (white)": (
            "pos",
            [("nominal", 0.0), ("pos5m", 5.0), ("pos10m", 10.0)],
            "σ, m",
        ),
        "position error (τ = 60 s)": (
            "pos",
            [("nominal", 0.0), ("pos5m-tau60", 5.0), ("pos10m-tau60", 10.0)],
            "σ, m",
        ),
        "drone failures at 30 min": (
            "fail",
            [("nominal", 0.0), ("fail25", 25.0), ("fail50", 50.0)],
            "failed drones, %",
        ),
    }
    fig = Figure(figsize=(12, 3.6), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axs = dict(zip(("loss", "pos", "fail"), fig.subplots(1, 3), strict=True))
    for name, (ax_key, points, xlabel) in series.items():
        pts = [(x, fractions[v]) for v, x in points if v in fractions or v == "nominal"]
        pts = [(x, f if isinstance(f, Mapping) else None) for x, f in pts]
        x = np.array([p for p, _ in pts], dtype=float)
        mean = np.array([1.0 if f is None else f["mean"] for _, f in pts], dtype=float)
        lo = np.array([1.0 if f is None else f["ci95"][0] for _, f in pts], dtype=float)
        hi = np.array([1.0 if f is None else f["ci95"][1] for _, f in pts], dtype=float)
        if len(x) < 2:
            continue
        ax = axs[ax_key]
        ax.plot(x, mean, "o-", label=name)
        ax.fill_between(x, lo, hi, alpha=0.2)
        ax.set_xlabel(xlabel)
        ax.set_ylim(0, 1.2)
        ax.axhline(1.0, color="0.6", lw=0.8)
        ax.legend(fontsize=8, loc="lower left")
    axs["loss"].set_ylabel("fraction of fault-free E")
    fig.suptitle("BB-SvA, environment task, 10 drones, 1 h: paired per seed, mean and 95 % CI")
    fig.savefig(out)


def _bar_plot(groups: Sequence[Mapping[str, Any]], out: Path) -> None:
    fig = Figure(figsize=(12, 4), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axs = fig.subplots(1, 3)
    for ax, (task, (metric, label)) in zip(axs, TASK_METRIC.items(), strict=True):
        rows = sorted(
            (g for g in groups if task_of(g["scenario"]) == task),
            key=lambda g: _order(row_label(g)),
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
        "swarmcity sweep scenarios/results/main.toml\n"
        "swarmcity sweep scenarios/results/scaling.toml\n"
        "swarmcity sweep scenarios/results/robustness.toml\n"
        "python benchmarks/bench_scale.py --json docs/results/data/bench_scale.json\n"
        "swarmcity results --notes docs/results-notes.md --out docs/results.md\n"
        "```\n",
    ]
    out_md.write_text("\n".join(parts))
    return out_md
