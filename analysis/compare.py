"""Compare runs grouped by scenario metadata (spec metrics.md §6).

:func:`group_reports` groups reports by a key of the run (``strategy``, ``task``, ``n_drones``,
``seed`` or any scenario value by leaf name); :func:`summarise` gives per group the mean, the
standard deviation and a 95 % Student-t interval of a metric.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "METRICS",
    "check_keys",
    "get_metric",
    "group_label",
    "group_reports",
    "select_runs",
    "summarise",
    "t_interval",
]

#: Metric name -> path in a report from :func:`analysis.report.compute_report`.
METRICS: dict[str, tuple[str, ...]] = {
    "eta_cars_final": ("cars", "eta_final"),
    "eta_cars_mean": ("cars", "eta_mean"),
    "eta_ped_final": ("pedestrians", "eta_final"),
    "eta_ped_mean": ("pedestrians", "eta_mean"),
    "E_final": ("age", "E_final"),
    "E_mean": ("age", "E_mean"),
    "q_heat": ("cars", "heat", "q_heat"),
    "min_separation_m": ("operations", "min_separation_m"),
    "battery_swaps": ("operations", "battery_swaps"),
}


def get_metric(rep: Mapping[str, Any], name: str) -> float:
    """A metric of a report by name (:data:`METRICS`), NaN if missing."""
    node: Any = rep
    for k in METRICS[name]:
        node = node.get(k) if isinstance(node, Mapping) else None
    return math.nan if node is None else float(node)


def t_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float, float]:
    """(mean, sd, lo, hi) with a Student-t interval; lo = hi = mean for one value."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if len(v) == 0:
        return (math.nan,) * 4
    m = float(v.mean())
    if len(v) < 2:
        return m, math.nan, m, m
    sd = float(v.std(ddof=1))
    from scipy import stats  # here, not at the top: every `swarmcity` command imports this module

    h = float(stats.t.ppf(0.5 + level / 2, len(v) - 1)) * sd / math.sqrt(len(v))
    return m, sd, m - h, m + h


def _key(rep: Mapping[str, Any], by: str, scenario: Mapping[str, Any] | None) -> str:
    run = rep.get("run", {})
    if by in run:
        return str(run[by])
    if scenario is not None:
        from analysis.logdata import scenario_value

        return str(scenario_value(scenario, [by], "?"))
    return "?"


def check_keys(
    by: Sequence[str],
    reports: Sequence[Mapping[str, Any]],
    scenarios: Sequence[Mapping[str, Any]],
) -> None:
    """Refuse a ``--by`` key that is neither a run key nor a scenario field of any log.

    Raises:
        InputError: naming the key and the valid choices.
    """
    from analysis.logdata import scenario_value
    from swarmcity.errors import InputError

    run_keys = sorted({k for r in reports for k in r.get("run", {})} - {"path"})
    for b in by:
        if any(b in r.get("run", {}) for r in reports):
            continue
        if any(scenario_value(sc, [b], None) is not None for sc in scenarios):
            continue
        raise InputError(
            f"--by {b!r} is neither a run key nor a scenario field of these logs; run keys: "
            f"{', '.join(run_keys) or '(none)'}; or a scenario field by name or dotted path "
            "(e.g. cars, swarm.motion.speed_m_s)"
        )


def group_label(
    rep: Mapping[str, Any], by: Sequence[str], scenario: Mapping[str, Any] | None
) -> str:
    """The group of one report: the values of the ``by`` keys joined with ``/``."""
    return "/".join(_key(rep, b, scenario) for b in by)


def select_runs(
    summaries: Sequence[Any], by: Sequence[str], keep_all: bool = False
) -> tuple[list[Any], list[str]]:
    """The runs to pool, and warnings about the others.

    A truncated log (no ``/run/end``) covers less time than its group's, and a second log of
    the same (group, seed) is not an independent sample (a copy, or a rerun): both are left out,
    with a warning each, unless ``keep_all`` (then they are kept, still with a warning).

    Args:
        summaries: objects with ``path``, ``report`` and ``scenario`` (analysis.summaries).
        by: the grouping keys.
    """
    kept: list[Any] = []
    notes: list[str] = []
    first: dict[tuple[str, Any], str] = {}
    verb = "kept (--keep-all)" if keep_all else "left out (--keep-all keeps it)"
    for s in summaries:
        run = s.report.get("run", {})
        if run.get("status") == "truncated":
            notes.append(
                f"{s.path}: truncated log (covers {run.get('covered_to_s') or 0:.0f} s of "
                f"{run.get('configured_duration_s') or 0:.0f} s): {verb}"
            )
            if not keep_all:
                continue
        key = (group_label(s.report, by, s.scenario), run.get("seed"))
        if key in first:
            notes.append(
                f"{s.path}: group {key[0]!r} already has seed {key[1]} ({first[key]}): {verb}"
            )
            if not keep_all:
                continue
        else:
            first[key] = s.path
        kept.append(s)
    return kept, notes


def group_reports(
    reports: Sequence[Mapping[str, Any]],
    by: Sequence[str],
    scenarios: Sequence[Mapping[str, Any]] | None = None,
) -> dict[str, list[Mapping[str, Any]]]:
    """Group reports by the values of ``by`` keys (joined with ``/``), in first-seen order."""
    out: dict[str, list[Mapping[str, Any]]] = {}
    for i, rep in enumerate(reports):
        sc = scenarios[i] if scenarios is not None else None
        label = group_label(rep, by, sc)
        out.setdefault(label, []).append(rep)
    return out


def summarise(
    groups: Mapping[str, Sequence[Mapping[str, Any]]], metrics: Sequence[str]
) -> dict[str, dict[str, dict[str, Any]]]:
    """{group: {metric: {n, mean, sd, ci95: [lo, hi], seeds, values}}}."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for g, reps in groups.items():
        out[g] = {}
        for name in metrics:
            vals = [get_metric(r, name) for r in reps]
            m, sd, lo, hi = t_interval(vals)
            out[g][name] = {
                "n": sum(1 for v in vals if math.isfinite(v)),
                "mean": m,
                "sd": sd,
                "ci95": [lo, hi],
                "values": vals,
                "seeds": [r.get("run", {}).get("seed") for r in reps],
            }
    return out
