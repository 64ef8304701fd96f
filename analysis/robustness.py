"""Robustness tables and plots (docs/results.md; metrics.md §5): each fault condition's score as
a fraction of the same strategy's fault-free score on the same seed, with the drones'
separation; for BB-SvA alone and for every strategy side by side."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from analysis.sweeps import TASK_METRIC, cell, strategy_rank, task_of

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


#: The plots' fault series: name -> (panel, [(variant, fault size)], x label).
FAULT_SERIES: dict[str, tuple[str, list[tuple[str, float]], str]] = {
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


def paired(
    rows: Sequence[Mapping[str, Any]],
    metric: str = "E_mean",
    nominal: str = "nominal",
    how: str = "ratio",
) -> dict[tuple[str, str, str], dict[str, Any]]:
    """Per (scenario, strategy, variant): metric(variant, seed) against metric(nominal, seed) of
    the same strategy, per seed.

    ``rows`` are a sweep's per-run rows (``results.json``); runs pair up by scenario, strategy,
    drone count and seed. ``how`` is ``"ratio"`` (variant / nominal) or ``"diff"`` (variant -
    nominal). Returns {(scenario, strategy, variant): {"n", "mean", "ci95": [lo, hi], "seeds",
    "wins"}}
    (``wins``: seeds where the variant scored higher) over the seeds both runs completed.
    """
    from analysis.compare import t_interval

    ok = [r for r in rows if r.get("status") == "ok" and r.get(metric) is not None]

    def key(r: Mapping[str, Any]) -> tuple[Any, ...]:
        return (r["scenario"], r["strategy"], r["drones"], r["seed"])

    base = {key(r): float(r[metric]) for r in ok if r["variant"] == nominal}
    pairs: dict[tuple[str, str, str], list[tuple[int, float, float]]] = {}
    for r in ok:
        b = base.get(key(r))
        if b is None or (how == "ratio" and b == 0.0):
            continue
        v = float(r[metric])
        pairs.setdefault((r["scenario"], r["strategy"], r["variant"]), []).append(
            (int(r["seed"]), v, b)
        )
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
    """Per variant: the mean [95 % CI] of the per-seed ratio to the nominal run (one scenario
    and one strategy, as in the BB-SvA robustness sweep)."""
    return {v: m for (_, _, v), m in paired(rows, metric, nominal, "ratio").items()}


def strategy_fractions(
    rows: Sequence[Mapping[str, Any]], task: str
) -> dict[str, dict[str, dict[str, Any]]]:
    """{strategy: {variant: paired ratio}} of one task's rows, scored by the task's metric
    (``TASK_METRIC``), each strategy against its own fault-free runs."""
    metric = TASK_METRIC[task][0]
    sel = [r for r in rows if task_of(r["scenario"]) == task]
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for (_, strategy, variant), m in paired(sel, metric, "nominal", "ratio").items():
        out.setdefault(strategy, {})[variant] = m
    return out


def _strategies(rows: Sequence[Mapping[str, Any]], task: str) -> list[str]:
    names = {r["strategy"] for r in rows if task_of(r["scenario"]) == task}
    return sorted(names, key=lambda n: (strategy_rank(n), n))


def strategies_table(rows: Sequence[Mapping[str, Any]], task: str) -> str:
    """Markdown table of one task of the all-strategy robustness sweep: a column per strategy,
    the fault-free score on the first line, then each condition as a fraction of the strategy's
    own fault-free score, paired per seed (mean [95 % CI]); a second table gives the closest
    approach of each strategy and condition (lowest of the runs) and the sampled instants with a
    pair under 1 m (total)."""
    from analysis.compare import t_interval

    metric = TASK_METRIC[task][0]
    names = _strategies(rows, task)
    fr = strategy_fractions(rows, task)
    ok = [r for r in rows if task_of(r["scenario"]) == task and r.get("status") == "ok"]
    head = "| condition | " + " | ".join(names) + " |"
    rule = "|---|" + "---|" * len(names)
    nominal = []
    for n in names:
        v = [float(r[metric]) for r in ok if r["strategy"] == n and r["variant"] == "nominal"]
        v = [x for x in v if math.isfinite(x)]
        if v:
            mean, _, lo, hi = t_interval(v)
            nominal.append(cell({"mean": mean, "ci95": [lo, hi], "n": len(v)}, 3))
        else:
            nominal.append("–")
    score = ["fault-free score, mean [95 % CI]" + " | " + " | ".join(nominal)]
    lines = [head, rule, "| " + score[0] + " |"]
    sep_lines = [head, rule]
    for key, label in VARIANT_LABELS.items():
        present = [n for n in names if any(r["strategy"] == n and r["variant"] == key for r in ok)]
        if not present:
            continue
        if key != "nominal":
            cells = [cell(fr.get(n, {}).get(key), 2) for n in names]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        sep_cells = []
        for n in names:
            runs = [r for r in ok if r["strategy"] == n and r["variant"] == key]
            closest = _known(r.get("min_separation_m") for r in runs)
            n_under = int(sum(_known(r.get("instants_under_1m") for r in runs)))
            sep_cells.append(f"{min(closest):.2f} ({n_under})" if closest else "–")
        sep_lines.append(f"| {label} | " + " | ".join(sep_cells) + " |")
    return (
        "\n".join(lines)
        + "\n\nClosest approach of two drones, m (lowest of the runs), and in brackets the "
        "sampled instants with a pair under 1 m (all runs):\n\n" + "\n".join(sep_lines)
    )


def _finite(v: Any) -> float | None:
    return float(v) if v not in (None, "") and math.isfinite(float(v)) else None


def _known(values: Iterable[Any]) -> list[float]:
    """The finite values of ``values`` (None, "" and non-finite left out)."""
    return [x for x in (_finite(v) for v in values) if x is not None]


def _separation_cells(
    variant: str, group: Mapping[str, Any], rows: Sequence[Mapping[str, Any]] | None
) -> str:
    """The separation cells of one robustness row: the closest approach (lowest of the runs,
    or the mean of the group without rows), the sampled instants with a pair under 1 m (total
    over the runs) and the time with a pair under R_s (mean per run), "–" where unknown."""

    if rows:
        ok = [r for r in rows if r.get("variant") == variant and r.get("status") == "ok"]
        closest = _known(r.get("min_separation_m") for r in ok)
        under1 = _known(r.get("instants_under_1m") for r in ok)
        t_rs = _known(r.get("time_under_r_s_s") for r in ok)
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
            frac = cell(fractions[key], 2)
        else:
            frac = f"{m / base:.2f}" if base and m is not None else "–"
        lines.append(
            f"| {VARIANT_LABELS[key]} | {g['n_runs']} | {cell(g.get(metric))} | {frac} | "
            f"{_separation_cells(key, g, rows)} |"
        )
    return "\n".join(lines)


def _robustness_plot(fractions: Mapping[str, Mapping[str, Any]], out: Path) -> None:
    """Fraction of the fault-free efficiency per fault kind, against the fault's size."""
    fig = Figure(figsize=(12, 3.6), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axs = dict(zip(("loss", "pos", "fail"), fig.subplots(1, 3), strict=True))
    for name, (ax_key, points, xlabel) in FAULT_SERIES.items():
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


def strategies_plot(rows: Sequence[Mapping[str, Any]], out: Path) -> None:
    """Fraction of each strategy's own fault-free score against the fault's size: a row of
    panels per task (message loss, position error white and correlated, failures), a line per
    strategy (paired per seed, mean)."""
    tasks = [t for t in TASK_METRIC if any(task_of(r["scenario"]) == t for r in rows)]
    if not tasks:
        return
    fig = Figure(figsize=(14, 3.4 * len(tasks)), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axs = np.atleast_2d(fig.subplots(len(tasks), len(FAULT_SERIES), squeeze=False))
    for ti, task in enumerate(tasks):
        fr = strategy_fractions(rows, task)
        for ci, (name, (_, points, xlabel)) in enumerate(FAULT_SERIES.items()):
            ax = axs[ti, ci]
            for strategy in _strategies(rows, task):
                f = fr.get(strategy, {})
                pts = [(x, 1.0 if v == "nominal" else f[v]["mean"]) for v, x in points
                       if v == "nominal" or v in f]  # fmt: skip
                if len(pts) >= 2:
                    ax.plot(*zip(*pts, strict=True), "o-", ms=3, label=strategy)
            ax.axhline(1.0, color="0.6", lw=0.8)
            ax.set_ylim(0, 1.3)
            ax.set_title(f"{task}: {name}", fontsize=9)
            ax.set_xlabel(xlabel)
        axs[ti, 0].set_ylabel("fraction of own fault-free score")
    for ax in axs.flat:  # one legend, on the first panel with lines
        if ax.get_lines()[:-1]:
            ax.legend(fontsize=7, loc="lower left")
            break
    fig.suptitle("Every strategy under the same faults, 10 drones, 1 h: paired per seed, mean")
    fig.savefig(out)


def separation_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """Markdown table of the nominal separation sweep: a row per strategy, per task the closest
    approach of two airborne drones (lowest of the runs, and each seed's), the sampled instants
    with a pair under 1 m (all runs) and the time with a pair under R_s (mean per run)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    tasks = [t for t in TASK_METRIC if any(task_of(r["scenario"]) == t for r in ok)]
    head = "| strategy | " + " | ".join(
        f"{t}: closest, m (per seed) | {t}: instants < 1 m | {t}: time < R_s, s/run" for t in tasks
    )
    lines = [head + " |", "|---|" + "---|---|---|" * len(tasks)]
    names = sorted({r["strategy"] for r in ok}, key=lambda n: (strategy_rank(n), n))
    for name in names:
        cells = []
        for t in tasks:
            runs = sorted(
                (r for r in ok if r["strategy"] == name and task_of(r["scenario"]) == t),
                key=lambda r: int(r["seed"]),
            )
            closest = [_finite(r.get("min_separation_m")) for r in runs]
            known = [c for c in closest if c is not None]
            per_seed = ", ".join("–" if c is None else f"{c:.2f}" for c in closest)
            under = _known(r.get("instants_under_1m") for r in runs)
            t_rs = _known(r.get("time_under_r_s_s") for r in runs)
            cells += [
                f"**{min(known):.2f}** ({per_seed})" if known else "–",
                f"{int(sum(under))}" if under else "–",
                f"{sum(t_rs) / len(t_rs):.1f}" if t_rs else "–",
            ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
