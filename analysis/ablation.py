"""The plain-area ablation (docs/results.md, "Plain-area ablation (S1-S3)"; issue 15 item 4).

Reads the per-run rows (``results.json``) of ``swarmcity sweep scenarios/results/ablation.toml``
and gives, per configuration and scenario, E(t) = a_min / mean age at t = 100, 200, ..., 600 s
(the dissertation's instants; the columns ``E_100s`` ... ``E_600s`` that
``bridge.experiments.results.key_metrics`` takes from the report's ``age.at_100s``, which the
report takes from ``analysis.metrics.AgeSeries.efficiency``): the mean and the [min, max] over
the seeds. It writes the Markdown tables and the plot of the results page::

    python -m analysis.ablation out/results/ablation --png docs/ablation.png --md ablation.md
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmcity.errors import InputError, SwarmCityError
from swarmcity.files import replace_when_done

#: The instants of the table, s (the results columns ``E_{t}s``).
T_MARKS_S = (100, 200, 300, 400, 500, 600)
#: Row order: BB-SvA with the defaults, then each design choice switched off, then the baselines.
CONFIG_ORDER = (
    "bbsva",
    "bbsva no-exchange",
    "bbsva no-prior",
    "bbsva no-redecide",
    "bbsva cell-2Rf",
    "bbsva consume-continuous",
    "bbsva vehicle-A",
    "bbsva avoid-spec",
    "evap",
    "random",
)
SCENARIO_TITLES = {
    "s1": "S1: 140 x 70 m, R_f 7 m",
    "s2": "S2: 212 x 212 m, R_f 7 m",
    "s3": "S3: 212 x 212 m, R_f 15 m",
}


@dataclass(frozen=True)
class EStats:
    """E(t) of one configuration in one scenario over its seeds.

    Attributes:
        n: number of completed runs (seeds) behind every value.
        mean, lo, hi: per instant of ``T_MARKS_S``, the mean, min and max of E over the seeds
            (NaN where no run has a value).
        per_seed: seed -> the mean of E over the instants of ``T_MARKS_S`` (runs with all six).
    """

    n: int
    mean: tuple[float, ...]
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    per_seed: Mapping[int, float]


@dataclass(frozen=True)
class Paired:
    """The paired difference of the time-mean E (mean over the six instants) to a reference
    configuration, over the seeds both ran (same seed: same initial ages and start).

    Attributes:
        n: common seeds; mean, lo, hi: mean, min, max of the difference; higher: seeds on
            which the configuration scored higher than the reference.
    """

    n: int
    mean: float
    lo: float
    hi: float
    higher: int


def paired_delta(s: EStats, ref: EStats) -> Paired | None:
    """:class:`Paired` of ``s`` against ``ref``; None without a common seed."""
    common = sorted(set(s.per_seed) & set(ref.per_seed))
    if not common:
        return None
    d = [s.per_seed[k] - ref.per_seed[k] for k in common]
    return Paired(len(d), sum(d) / len(d), min(d), max(d), sum(x > 0 for x in d))


def config_label(row: Mapping[str, Any]) -> str:
    """``bbsva`` for BB-SvA with the defaults, ``bbsva <variant>`` for a switched choice, and
    the strategy name for a baseline (which only runs the default variant)."""
    strategy, variant = str(row["strategy"]), str(row["variant"])
    if variant == "default":
        return strategy
    return f"{strategy} {variant}"


def ablation_stats(rows: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str], EStats]:
    """(configuration, scenario) -> :class:`EStats` over the completed runs (``status`` ok)."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        if r.get("status") == "ok":
            groups.setdefault((config_label(r), str(r["scenario"])), []).append(r)
    out: dict[tuple[str, str], EStats] = {}
    for key, rs in groups.items():
        mean, lo, hi = [], [], []
        for t in T_MARKS_S:
            vals = [float(r[f"E_{t}s"]) for r in rs if r.get(f"E_{t}s") is not None]
            vals = [v for v in vals if math.isfinite(v)]
            mean.append(sum(vals) / len(vals) if vals else math.nan)
            lo.append(min(vals) if vals else math.nan)
            hi.append(max(vals) if vals else math.nan)
        per_seed: dict[int, float] = {}
        for r in rs:
            v = [r.get(f"E_{t}s") for t in T_MARKS_S]
            if all(x is not None and math.isfinite(float(x)) for x in v):
                per_seed[int(r["seed"])] = sum(float(x) for x in v) / len(v)  # type: ignore[arg-type]
        out[key] = EStats(len(rs), tuple(mean), tuple(lo), tuple(hi), per_seed)
    return out


def _ordered(names: Sequence[str], order: Sequence[str]) -> list[str]:
    return [c for c in order if c in names] + sorted(c for c in names if c not in order)


def _cell(s: EStats, i: int) -> str:
    if not math.isfinite(s.mean[i]):
        return "–"
    return f"{s.mean[i]:.3f} [{s.lo[i]:.2f}, {s.hi[i]:.2f}]"


def ablation_markdown(stats: Mapping[tuple[str, str], EStats]) -> str:
    """One Markdown table per scenario: rows configurations, columns E(100) ... E(600), then
    the paired difference of the time-mean E to BB-SvA with the defaults (:func:`paired_delta`)."""
    scenarios = _ordered(sorted({s for _, s in stats}), list(SCENARIO_TITLES))
    configs = _ordered(sorted({c for c, _ in stats}), CONFIG_ORDER)
    parts: list[str] = []
    head = " | ".join(f"E({t})" for t in T_MARKS_S)
    for sc in scenarios:
        parts.append(f"**{SCENARIO_TITLES.get(sc, sc)}** (mean [min, max] over the seeds)\n")
        parts.append(f"| configuration | runs | {head} | Δ mean E vs bbsva, paired [min, max] |")
        parts.append("|---|---|" + "---|" * (len(T_MARKS_S) + 1))
        ref = stats.get(("bbsva", sc))
        for c in configs:
            s = stats.get((c, sc))
            if s is None:
                continue
            cells = " | ".join(_cell(s, i) for i in range(len(T_MARKS_S)))
            pd = paired_delta(s, ref) if ref is not None and c != "bbsva" else None
            delta = (
                f"{pd.mean:+.3f} [{pd.lo:+.2f}, {pd.hi:+.2f}], higher on {pd.higher}/{pd.n}"
                if pd is not None
                else "–"
            )
            parts.append(f"| {c} | {s.n} | {cells} | {delta} |")
        parts.append("")
    return "\n".join(parts)


def plot_ablation(stats: Mapping[tuple[str, str], EStats], path: str | Path) -> Path:
    """E(t) per configuration, one panel per scenario: the mean over the seeds, and the
    [min, max] band of BB-SvA with the defaults. Written to ``path`` (PNG) beside-and-rename."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    scenarios = _ordered(sorted({s for _, s in stats}), list(SCENARIO_TITLES))
    configs = _ordered(sorted({c for c, _ in stats}), CONFIG_ORDER)
    fig = Figure(figsize=(4.2 * len(scenarios) + 2.6, 4.2))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(scenarios), sharey=True, squeeze=False)[0]
    cmap = {c: f"C{i % 10}" for i, c in enumerate(configs)}
    t = list(T_MARKS_S)
    for ax, sc in zip(axes, scenarios, strict=True):
        for c in configs:
            s = stats.get((c, sc))
            if s is None:
                continue
            base = c in ("evap", "random")
            ax.plot(
                t, s.mean, marker="o", ms=3, color=cmap[c], label=c,
                ls="--" if base else "-", lw=2.2 if c == "bbsva" else 1.2,
            )  # fmt: skip
            if c == "bbsva":
                ax.fill_between(t, s.lo, s.hi, color=cmap[c], alpha=0.15, lw=0)
        ax.set_title(SCENARIO_TITLES.get(sc, sc), fontsize=10)
        ax.set_xlabel("t, s")
        ax.set_xticks(t)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("E(t) = a_min / mean age")
    axes[-1].legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8, frameon=False)
    fig.suptitle("Plain-area ablation: E(t), mean over the seeds (band: bbsva min-max)")
    fig.tight_layout()
    p = Path(path)
    with replace_when_done(p, "wb") as fh:
        fig.savefig(fh, dpi=110, format="png")
    return p


#: The results page's description of the ablation (above its tables).
ABLATION_INTRO = """\
The dissertation's outdoor surveillance scenarios, flown on the plain area (no SUMO): 5 drones at
V_n = 2.5 m/s for 600 s, one base at the middle of the lower edge; **S1** 140 x 70 m, R_f 7 m
(`scenarios/ablation/s1.toml`, the same as `scenarios/surveillance.toml`); **S2** 212 x 212 m,
R_f 7 m; **S3** 212 x 212 m, R_f 15 m (search cells 12, 12 and 24 m, about 1.6 R_f; d_R = 2 l_s,
d_B = l_s, R_ff = 8 l_s, r_dec = 0.3 l_s). E(t) = a_min / mean age of the area (metrics.md §1;
a_min = 28, 128 and 60 s), at t = 100, 200, ..., 600 s (the last 1 s sample at or before each
instant: 599 s for 600 s), from the logs; seeds 1–10 for every row, 240 runs, vehicle model PM.
Every row but the baselines is BB-SvA with the defaults and **one** of our design choices
switched off (sweep `scenarios/results/ablation.toml`); the same seed gives the same initial
ages, start and decision streams in every row, so the last column is the paired difference of
the mean of the six E values to the defaults, with the number of seeds on which the row scored
higher.

"""


#: The rows of the ablation and what each switches: (row, what is switched, scenario field).
SWITCHES: tuple[tuple[str, str, str], ...] = (
    ("bbsva", "nothing (the defaults)", "–"),
    (
        "no-exchange",
        "no goal-cell exchange: neither capture nor coincident-goal rules (spec §8.3); "
        "forecast and force stay",
        "`swarm.avoidance.exchange = false`",
    ),
    (
        "no-prior",
        "the maps start at zero instead of φ(0) = S·a(0) from the true initial ages "
        "(spec §5.4); the metrics start from a(0) in both",
        '`swarm.knowledge.initial_maps = "none"` (new; default `"truth"`)',
    ),
    (
        "no-redecide",
        "T_c beyond the mission: a coincident goal never makes the higher id decide again "
        "(spec §8.3 rule 2)",
        "`swarm.avoidance.t_c_s = 1e6`",
    ),
    (
        "cell-2Rf",
        "search cell l_s = 2 R_f (14, 14, 30 m) instead of ~1.6 R_f, with d_R, d_B, R_ff, "
        "r_dec kept in cells",
        "`grid.search_cell_m`, `swarm.behaviours.*`",
    ),
    (
        "vehicle-A",
        "the source's generic vehicle model A (speed drop after each heading change, excerpt "
        "Eq. 12.15) instead of our point mass PM",
        '`swarm.vehicle.model = "A"`',
    ),
    ("evap, random", "baselines (spec §13), defaults otherwise", "`run.strategy`"),
)


def ablation_section(rows: Sequence[Mapping[str, Any]], png: Path, png_ref: str) -> str:
    """The results page's section: the description, the tables and the plot (written to
    ``png``, linked as ``png_ref``); "" without completed runs."""
    stats = ablation_stats(rows)
    if not stats:
        return ""
    plot_ablation(stats, png)
    return (
        "## Plain-area ablation (S1-S3)\n\n"
        + ABLATION_INTRO
        + "\n| row | what is switched | scenario field |\n|---|---|---|\n"
        + "".join(f"| {r} | {w} | {f} |\n" for r, w, f in SWITCHES)
        + "\n"
        + ablation_markdown(stats)
        + f"\n![plain-area ablation]({png_ref})\n\nWhat each choice does to E(t): see the Notes.\n"
    )


def load_rows(out_dir: str | Path) -> list[dict[str, Any]]:
    """The rows of ``OUT_DIR/results.json`` (written by ``swarmcity sweep``)."""
    p = Path(out_dir) / "results.json"
    if not p.is_file():
        raise InputError(f"{p}: no such file (run the ablation sweep first)")
    try:
        rows = json.loads(p.read_text())
    except ValueError as exc:
        raise InputError(f"{p}: not a sweep results file ({exc})") from exc
    if not isinstance(rows, list):
        raise InputError(f"{p}: expected a list of run rows")
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m analysis.ablation OUT_DIR [--png FILE] [--md FILE]``."""
    ap = argparse.ArgumentParser(
        prog="python -m analysis.ablation",
        description="Tables and plot of the plain-area ablation from a sweep's results.json.",
    )
    ap.add_argument("out_dir", help="the sweep's out_dir (out/results/ablation)")
    ap.add_argument("--png", help="write the plot here (e.g. docs/ablation.png)")
    ap.add_argument("--md", help="write the tables here (default: print them)")
    a = ap.parse_args(argv)
    try:
        stats = ablation_stats(load_rows(a.out_dir))
        if not stats:
            raise InputError(f"{a.out_dir}: no completed runs")
        text = ablation_markdown(stats)
        if a.md:
            with replace_when_done(a.md, "w") as fh:
                fh.write(text)
        else:
            print(text)
        if a.png:
            plot_ablation(stats, a.png)
    except SwarmCityError as exc:
        print(f"ablation: error: {exc}", file=sys.stderr)
        return exc.exit_code
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
