"""Reading the outputs of ``swarmcity sweep`` for the results page: the group summaries, each
task's scoring metric and the cell format (mean [95 % CI]) the tables share."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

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


def cell(m: Mapping[str, Any] | None, digits: int = 3) -> str:
    if not m or m.get("mean") is None:
        return "–"
    lo, hi = m.get("ci95", [None, None])
    show = lo is not None and hi is not None and m.get("n", 0) >= 2  # no interval from one run
    ci = f" [{lo:.{digits}f}, {hi:.{digits}f}]" if show else ""
    return f"{m['mean']:.{digits}f}{ci}"


def strategy_rank(name: str) -> int:
    return STRATEGY_ORDER.index(name) if name in STRATEGY_ORDER else len(STRATEGY_ORDER)


def seeds_text(seeds: Sequence[int]) -> str:
    s = list(seeds)
    if s and s == list(range(s[0], s[-1] + 1)):
        return f"{s[0]}–{s[-1]} ({len(s)})"
    return ", ".join(map(str, s))


def load_rows(sweep_dir: str | Path) -> list[dict[str, Any]] | None:
    """The per-run rows (``results.json``) of one sweep directory, None if absent."""
    p = Path(sweep_dir) / "results.json"
    return json.loads(p.read_text()) if p.exists() else None
