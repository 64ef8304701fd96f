"""One evaluation of ``swarmcity tune``: a candidate's scenario run in a fresh process
(``python -m bridge.experiments.evaluate JSON``) and scored from its log: mean 30 s window
efficiency (traffic, pedestrians) or mean information-age efficiency E (environment,
surveillance) after the warm-up.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bridge.experiments.genes import (
    _ROAD,
    SWARM_TASK,
)
from bridge.experiments.process import call, error_tail


def evaluate_log(path: str | Path, task: str, warmup_s: float | None) -> dict[str, Any]:
    """Fitness of one log: window efficiency (road tasks) or age efficiency E (environment).

    Returns {"fitness": float (NaN if undefined), "warmup_s": s, "n": windows or instants}.
    """
    from analysis.loader import load_log
    from analysis.report import compute_report

    swarm_task = SWARM_TASK[task]
    road = swarm_task in _ROAD
    rep = compute_report(load_log(path), age=not road)
    t_end = float(rep["run"]["covered_to_s"] or 0.0)
    if road:
        part = rep["cars" if swarm_task == "traffic" else "pedestrians"]["series"]
        w = 300.0 if warmup_s is None else warmup_s
        w = min(w, t_end / 4) if warmup_s is None else w
        t = np.asarray(part["start_s"], float)
        v = np.asarray([np.nan if e is None else e for e in part["eta"]], float)
        sel = (t >= w) & (t + 30.0 <= 1800.0 + 1e-9) & np.isfinite(v)
    else:
        age = rep.get("age") or {}
        ser = age.get("series") or {"t_s": [], "E": []}
        w = float(age.get("t_burn_s", 0.0)) if warmup_s is None else warmup_s
        w = min(w, t_end / 4) if warmup_s is None else w
        t = np.asarray(ser["t_s"], float)
        v = np.asarray([np.nan if e is None else e for e in ser["E"]], float)
        sel = (t >= w) & np.isfinite(v)
    fit = float(v[sel].mean()) if sel.any() else math.nan
    return {"fitness": fit, "warmup_s": w, "n": int(sel.sum())}


@dataclass(frozen=True)
class Evaluation:
    """One run to score: the scenario, its overrides, where to log, how to score (picklable)."""

    scenario: str
    overrides: tuple[str, ...]
    out: str
    task: str
    warmup_s: float | None
    cwd: str
    keep_log: bool = False

    def __call__(self, _: Any = None) -> float:
        """Run in a fresh process and return the fitness (NaN on failure)."""
        return float(self.run()["fitness"])

    def run(self) -> dict[str, Any]:
        """Run in a fresh process: {"fitness", "warmup_s", "n"} or {"fitness": nan, "error"}."""
        spec = json.dumps(self.__dict__)
        cmd = [sys.executable, "-m", "bridge.experiments.evaluate", spec]
        rc, out, err = call(cmd, self.cwd, 0)
        if rc != 0:
            return {"fitness": math.nan, "error": error_tail(err, rc)}
        return dict(json.loads(out.strip().splitlines()[-1]))


def _evaluate_main(spec_json: str) -> int:
    """``python -m bridge.experiments.evaluate JSON``: run one evaluation, print its score."""
    from bridge.cosim.runner import run_scenario
    from bridge.cosim.scenario import load_scenario

    ev = Evaluation(**json.loads(spec_json))
    sc = load_scenario(ev.scenario, list(ev.overrides), {"run": {"out": ev.out}})
    run_scenario(sc, progress=False, handle_signals=True)
    try:
        res = evaluate_log(ev.out, ev.task, ev.warmup_s)
    finally:
        if not ev.keep_log:
            Path(ev.out).unlink(missing_ok=True)
    print(json.dumps(res))
    return 0


if __name__ == "__main__":  # pragma: no cover
    if len(sys.argv) == 2:
        from swarmcity.errors import SwarmCityError

        try:
            sys.exit(_evaluate_main(sys.argv[1]))
        except SwarmCityError as exc:
            print(f"swarmcity: error: {exc}", file=sys.stderr)
            sys.exit(exc.exit_code)
    print("usage: python -m bridge.experiments.evaluate JSON", file=sys.stderr)
    sys.exit(2)
