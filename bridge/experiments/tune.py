"""``swarmcity tune``: differential evolution over the swarm's parameters (spec algorithm.md §12).

* **Genes**: the §12 table for the scenario's task; each gene lives in [0, 1] and maps to its range
  (``lin``, ``log``, ``int`` choices, or ``zero_or_log`` for ρ_P: 0 below 0.2, else log); the six
  weights are normalised to sum 1. ``--genes`` restricts the search to a subset (the others stay at
  the scenario's values), for small budgets.
* **Evaluation**: each tuning seed's traffic is recorded once (a run with no drones) and replayed
  to every candidate; every candidate flies the same M seeds (common random numbers: same
  traffic, initial ages, start positions, decision and fault streams); vehicle model PM. One
  evaluation = one fresh process (``python -m bridge.experiments.evaluate JSON``) that runs
  the scenario and scores it.
* **Fitness** (maximised): traffic / pedestrians: mean 30 s window efficiency of the windows in
  [warm-up, 1800 s]; environment / surveillance: mean information-age efficiency E over
  [warm-up, end]. The default warm-up is the spec's (300 s; 5 a_min) capped at a quarter of the
  evaluation so short demo evaluations are scored too.
* **Optimiser**: ``scipy.optimize.differential_evolution`` (best1bin, mutation (0.5, 1),
  recombination 0.7, Latin hypercube init with the defaults as one member, polish off, deferred
  updating, fixed seed), its ``workers=`` being the sweep's executor (local cores or Dask).
* **Selection** (spec §12): the K best distinct members of the final population and the
  defaults are re-scored on fresh selection seeds (201..); the best mean there wins, so a
  candidate that was only lucky on the M tuning seeds is not kept.
* **Resuming**: each finished evaluation's score is kept in the work directory
  (:mod:`bridge.experiments.memo`); the same command run again after an interruption repeats
  none of them and ends with the result an uninterrupted tune would have had.
* **Result**: the best genes as a scenario TOML fragment (``[swarm.behaviours]``,
  ``[swarm.layers.*]`` tables) whose comment header gives the fitness of the defaults and of
  the tuned parameters on K fresh seeds (never used in tuning; their traffic is also recorded
  and replayed): mean and 95 % interval, and the paired difference.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bridge.experiments import memo
from bridge.experiments.evaluate import Evaluation
from bridge.experiments.executors import Executor, make_executor
from bridge.experiments.genes import (
    Gene,
    as_overrides,
    decode,
    default_vector,
    genes_for_task,
)
from bridge.experiments.results import log_status
from swarmcity.errors import ConfigError, SimulationError
from swarmcity.files import replace_when_done

#: Tuning seeds are TUNE_SEED_BASE + 1.., held-out seeds HELD_OUT_SEED_BASE + 1.. (results use 1..).
TUNE_SEED_BASE = 100
HELD_OUT_SEED_BASE = 1000
#: Selection seeds (re-scoring the best candidates, spec §12 "Selection") are SELECT_SEED_BASE + 1..
SELECT_SEED_BASE = 200


@dataclass(frozen=True)
class Objective:
    """DE's cost of a gene vector: minus the mean fitness over the tuning seeds (picklable).

    A failed evaluation counts as fitness 0 (the worst possible efficiency).
    """

    scenario: str
    base: tuple[str, ...]  # overrides of every evaluation (duration, drones, model, user --set)
    replays: tuple[tuple[int, str], ...]  # (seed, recorded traffic log)
    genes: tuple[Gene, ...]
    swarm: Any  # the scenario's SwarmParams (frozen)
    task: str
    warmup_s: float | None
    work_dir: str
    cwd: str
    #: where finished evaluations' scores are kept (:func:`bridge.experiments.memo.context_dir`);
    #: "" keeps none
    memo_dir: str = ""

    def fitnesses(self, x: Sequence[float], replays: Sequence[tuple[int, str]] = ()) -> list[float]:
        """Fitness of ``x`` on each seed (``replays`` default: the tuning seeds), in order."""
        sets = as_overrides(decode(x, self.genes, self.swarm, self.task))
        return [self.one(x, seed, log, sets) for seed, log in replays or self.replays]

    def one(self, x: Sequence[float], seed: int, log: str, sets: Sequence[str] = ()) -> float:
        """Fitness of ``x`` on one seed whose traffic is recorded in ``log`` (0 on failure);
        read from :attr:`memo_dir` when this evaluation finished before (an interrupted tune)."""
        sets = list(sets) or as_overrides(decode(x, self.genes, self.swarm, self.task))
        if self.memo_dir and (kept := memo.recall(self.memo_dir, sets, seed, log)) is not None:
            return kept
        path = str(Path(self.work_dir) / f"{uuid.uuid4().hex}.mcap")
        ev = Evaluation(
            self.scenario,
            (
                *self.base,
                *sets,
                f"run.seed={seed}",
                "run.traffic_source=replay",
                f"run.replay_log={log}",
            ),
            path,
            self.task,
            self.warmup_s,
            self.cwd,
        )
        f = ev()
        if self.memo_dir:
            memo.keep(self.memo_dir, sets, seed, log, f)
        return 0.0 if not math.isfinite(f) else f

    def __call__(self, x: Sequence[float]) -> float:
        return -float(np.mean(self.fitnesses(x)))


# --- tuning -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class TuneResult:
    """Outcome of :func:`tune` (fitness: higher is better, in [0, 1])."""

    genes: tuple[str, ...]
    best_x: tuple[float, ...]
    best_values: dict[str, Any]  # swarm field -> value
    tuning_fitness_best: float  # mean over the tuning seeds
    tuning_fitness_default: float
    test_seeds: tuple[int, ...]
    test_default: tuple[float, ...]  # per held-out seed
    test_tuned: tuple[float, ...]
    evaluations: int
    wall_s: float
    fragment: str  # path of the TOML fragment
    settings: dict[str, Any] = field(default_factory=dict)
    #: whether the fragment holds the tuned values: only when they beat the defaults on the
    #: held-out seeds (:func:`adopted`); otherwise it holds the defaults' values
    adopted: bool = True


def adopted(test_default: Sequence[float], test_tuned: Sequence[float]) -> bool:
    """A tune ships its result only if the mean over the held-out seeds is above the
    defaults' (a tie or a loss ships the defaults: a tune never makes a scenario worse)."""
    return bool(np.mean(test_tuned) > np.mean(test_default))


def _record(
    ex: Executor, scenario: str, base: Sequence[str], seeds: Sequence[int], rec_dir: Path, cwd: str
) -> list[tuple[int, str]]:
    """Record each seed's traffic once (no drones); complete recordings are kept."""
    from bridge.experiments.plan import RunSpec
    from bridge.experiments.sweep import execute_run

    runs = []
    for s in seeds:
        out = rec_dir / f"traffic-s{s}.mcap"
        runs.append(
            RunSpec(
                f"record/s{s}",
                scenario,
                "record",
                "record",
                "bbsva",
                0,
                s,
                tuple(base),
                str(out),
                cwd,
                metrics=False,
            )
        )
    todo = [r for r in runs if log_status(r.out) != "completed"]
    for row in ex.map(execute_run, todo):
        if row["status"] != "ok":
            raise SimulationError(
                f"recording the traffic of {row['run_id']} failed: {row['error']}"
            )
    return [(r.seed, r.out) for r in runs]


def tune(
    scenario_path: str,
    *,
    executor: Executor,
    overrides: Sequence[str] = (),
    duration_s: float | None = None,
    drones: int | None = None,
    seeds: int = 4,
    test_seeds: int = 5,
    select: int = 5,
    select_seeds: int = 20,
    maxiter: int = 30,
    popsize: int = 6,
    gene_names: Sequence[str] | None = None,
    warmup_s: float | None = None,
    de_seed: int = 1,
    out: str | Path | None = None,
    work_dir: str | Path | None = None,
    progress: bool = True,
) -> TuneResult:
    """Tune the swarm's parameters for a scenario; write the fragment; return the result.

    Tuning seeds are 101..100+M, held-out seeds 1001..1000+K (never seen in tuning); both are
    disjoint from the seeds of the results sweeps (1..100), so a tuned row in a results table is
    scored on traffic that tuning never saw.

    Selection (spec §12): DE's best value on M seeds is partly luck, so the ``select`` best
    distinct members of the final population, and the defaults, are re-scored on
    ``select_seeds`` fresh seeds (201..); the best mean there is the result (the defaults when
    nothing beats them). ``select=0`` keeps DE's best as it is. The selection flies the tuning
    model PM (the spec re-scores with Bn; the results here are reported with PM).
    """
    from scipy.optimize import differential_evolution

    from bridge.cosim.scenario import load_scenario

    t0 = time.perf_counter()
    cwd = os.getcwd()
    scen = str(Path(scenario_path).resolve())
    base = list(overrides)
    if duration_s is not None:
        base.append(f"run.duration_s={float(duration_s)!r}")
    sc0 = load_scenario(scen, base)
    task = sc0.run.task
    if drones is not None:
        base.append(f"run.drones={int(drones)}")
    base.append("swarm.vehicle.model=PM")
    sc = load_scenario(scen, base)
    if sc.run.drones < 1:
        raise ConfigError("--drones", "run.drones", "tuning needs at least one drone")
    if sc.run.strategy != "bbsva":
        base.append("run.strategy=bbsva")
    if task == "surveillance":
        raise ConfigError(scen, "run.task", "tune runs on replayed traffic: use a city task")
    if seeds < 1 or test_seeds < 1 or maxiter < 1 or popsize < 1:
        raise ConfigError("tune", "budget", "--seeds, --test-seeds, --maxiter, --popsize >= 1")
    if select < 0 or select_seeds < 0 or (select > 0 and select_seeds == 0):
        raise ConfigError(
            "tune", "selection", "--select K >= 0 and, when K >= 1, --select-seeds S >= 1"
        )
    if select == 0:
        select_seeds = 0  # no selection: no selection seeds to record
    genes = genes_for_task(task, gene_names)
    stem = Path(scen).stem
    wd = Path(work_dir or f"out/tune-{stem}").resolve()
    (wd / "eval").mkdir(parents=True, exist_ok=True)
    frag = Path(out or f"out/tuned-{stem}.toml")
    tune_seeds = list(range(TUNE_SEED_BASE + 1, TUNE_SEED_BASE + 1 + seeds))
    held_out = list(range(HELD_OUT_SEED_BASE + 1, HELD_OUT_SEED_BASE + 1 + test_seeds))
    sel_seeds = list(range(SELECT_SEED_BASE + 1, SELECT_SEED_BASE + 1 + select_seeds))
    rec_base = [*base, "run.drones=0"]

    def say(msg: str) -> None:
        if progress:
            print(f"tune: {msg}", file=sys.stderr, flush=True)

    say(
        f"{task}, {len(genes)} genes, {sc.run.drones} drones, {sc.run.duration_s:g} s per run, "
        f"M = {seeds} tuning seeds, {select} best re-scored on {select_seeds} selection seeds, "
        f"{test_seeds} held-out, {executor.workers} workers"
    )
    replays = _record(
        executor, scen, rec_base, tune_seeds + sel_seeds + held_out, wd / "traffic", cwd
    )
    ctx = memo.context_dir(wd, scen, task, warmup_s, base)
    if n_kept := memo.count(ctx):
        say(f"resuming: {n_kept} evaluations of an earlier run of this tune are kept in {ctx}")
    obj = Objective(
        scen,
        tuple(base),
        tuple(replays[:seeds]),
        genes,
        sc.swarm,
        task,
        warmup_s,
        str(wd / "eval"),
        cwd,
        str(ctx),
    )
    x0 = default_vector(genes, sc.swarm, task)
    n_eval = [0]
    gen = [0]

    def callback(intermediate_result: Any) -> None:
        gen[0] += 1
        say(f"generation {gen[0]}/{maxiter}: best fitness {-intermediate_result.fun:.4f}")

    def counted_map(fn: Any, xs: Any) -> list[Any]:
        xs = list(xs)
        n_eval[0] += len(xs) * seeds
        return executor.map(fn, xs)

    res = differential_evolution(
        obj,
        [(0.0, 1.0)] * len(genes),
        strategy="best1bin",
        maxiter=maxiter,
        popsize=popsize,
        mutation=(0.5, 1.0),
        recombination=0.7,
        init="latinhypercube",
        polish=False,
        updating="deferred",
        workers=counted_map,
        seed=de_seed,
        x0=x0,
        callback=callback,
        tol=0.0,
    )
    best = np.asarray(res.x, float)
    selection: list[dict[str, Any]] = []
    k = -1  # index of the kept candidate in ``selection``
    tuning_fit_best = float(-res.fun)
    if select > 0:
        cands = best_distinct(res.population, res.population_energies, select)
        if not any(np.allclose(x, x0) for x, _ in cands):
            cands.append((x0, math.nan))  # energy of the defaults: evaluated below
        sel = replays[seeds : seeds + select_seeds]
        jobs_s = [(obj, x, s, log) for x, _ in cands for s, log in sel]
        fits_s = executor.map(_one, jobs_s)
        n_eval[0] += len(jobs_s)
        for i, (x, energy) in enumerate(cands):
            f = fits_s[i * select_seeds : (i + 1) * select_seeds]
            selection.append(
                {
                    "default": bool(np.allclose(x, x0)),
                    "tuning_fitness": None if math.isnan(energy) else float(-energy),
                    "selection_fitness": float(np.mean(f)),
                    "x": [float(v) for v in x],
                }
            )
        k = int(np.argmax([c["selection_fitness"] for c in selection]))
        best = np.asarray(cands[k][0], float)
        say(
            "selection seeds: "
            + ", ".join(
                ("defaults " if c["default"] else "") + f"{c['selection_fitness']:.4f}"
                for c in selection
            )
            + f" -> candidate {k + 1}"
        )
    # the defaults on the tuning seeds, and defaults vs best on the held-out seeds, in parallel
    held = replays[seeds + select_seeds :]
    jobs = [(obj, x0, s, log) for s, log in replays[:seeds]]
    jobs += [(obj, x, s, log) for s, log in held for x in (x0, best)]  # pairs side by side
    fits = executor.map(_one, jobs)
    fit_default = float(np.mean(fits[:seeds]))
    test_def, test_tuned = fits[seeds::2], fits[seeds + 1 :: 2]
    if selection:
        chosen = selection[k]
        tuning_fit_best = chosen["tuning_fitness"] if not chosen["default"] else fit_default
    say(f"tuning seeds: defaults {fit_default:.4f}, best {tuning_fit_best:.4f}")
    adopt = adopted(test_def, test_tuned)
    values = decode(best if adopt else x0, genes, sc.swarm, task)
    result = TuneResult(
        genes=tuple(g.name for g in genes),
        best_x=tuple(best.tolist()),
        best_values=values,
        tuning_fitness_best=float(tuning_fit_best),
        tuning_fitness_default=float(fit_default),
        test_seeds=tuple(held_out),
        test_default=tuple(test_def),
        test_tuned=tuple(test_tuned),
        evaluations=n_eval[0] + seeds + 2 * test_seeds,
        wall_s=time.perf_counter() - t0,
        fragment=str(frag),
        settings={
            "scenario": scenario_path,
            "task": task,
            "drones": sc.run.drones,
            "duration_s": sc.run.duration_s,
            "tuning_seeds": tune_seeds,
            "selection_seeds": sel_seeds,
            "selection": selection,
            "maxiter": maxiter,
            "popsize": popsize,
            "de_seed": de_seed,
            "warmup_s": warmup_s,
            "overrides": list(overrides),
            "model": "PM",
            "code": _code_version(),
            "resumed_evaluations": n_kept,
        },
        adopted=adopt,
    )
    frag.parent.mkdir(parents=True, exist_ok=True)
    with replace_when_done(frag, "w") as fh:
        fh.write(fragment_text(result))
    return result


def best_distinct(
    population: NDArray[np.float64], energies: NDArray[np.float64], k: int
) -> list[tuple[NDArray[np.float64], float]]:
    """The ``k`` lowest-energy distinct rows of a DE population (S, n): [(x (n,), energy)]."""
    order = np.argsort(np.asarray(energies, float), kind="stable")
    out: list[tuple[NDArray[np.float64], float]] = []
    for i in order:
        x = np.asarray(population[i], float)
        if not any(np.allclose(x, y) for y, _ in out):
            out.append((x, float(energies[i])))
        if len(out) == k:
            break
    return out


def _code_version() -> str:
    """``git`` commit of the working tree (``+dirty`` if modified), or ``unknown``."""
    import subprocess

    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return rev + ("+dirty" if dirty else "")


def _one(args: tuple[Objective, NDArray[np.float64], int, str]) -> float:
    """Fitness of one (objective, gene vector, seed, recorded traffic) job."""
    obj, x, seed, log = args
    return obj.one(x, seed, log)


def _ci(values: Sequence[float]) -> str:
    from analysis.compare import t_interval

    m, _, lo, hi = t_interval(list(values))
    return f"{m:.4f} (95 % CI [{lo:.4f}, {hi:.4f}], n = {len(values)})"


def _selection_lines(s: Mapping[str, Any]) -> list[str]:
    sel = s.get("selection") or []
    if not sel:
        return []
    k = int(np.argmax([c["selection_fitness"] for c in sel]))
    parts = [
        ("defaults " if c["default"] else f"#{i + 1} ") + f"{c['selection_fitness']:.4f}"
        for i, c in enumerate(sel)
    ]
    return [
        f"# selection: {len(sel)} candidates re-scored on seeds {s['selection_seeds']}: "
        + ", ".join(parts),
        f"#   kept {'the defaults' if sel[k]['default'] else f'candidate #{k + 1}'}",
    ]


def fragment_text(r: TuneResult) -> str:
    """The TOML fragment: a comment header with the scores, then the [swarm...] tables."""
    diff = [t - d for t, d in zip(r.test_tuned, r.test_default, strict=True)]
    s = r.settings
    head = [
        f"# Tuned by: swarmcity tune {s['scenario']} (differential evolution, spec §12)",
        f"# task {s['task']}, {s['drones']} drones, {s['duration_s']:g} s per evaluation, "
        f"model {s['model']}, tuning seeds {s['tuning_seeds']}",
        f"# budget: maxiter {s['maxiter']}, popsize {s['popsize']}, DE seed {s['de_seed']}; "
        f"{r.evaluations} runs, {r.wall_s:.0f} s wall"
        + (
            f" (resumed: {s['resumed_evaluations']} runs' scores kept from before)"
            if s.get("resumed_evaluations")
            else ""
        ),
        f"# genes: {', '.join(r.genes)}; code {s.get('code', 'unknown')}",
        f"# fitness on the tuning seeds: defaults {r.tuning_fitness_default:.4f}, "
        f"tuned {r.tuning_fitness_best:.4f}",
        *_selection_lines(s),
        f"# fitness on held-out seeds {list(r.test_seeds)} (never used in tuning):",
        f"#   defaults: {_ci(r.test_default)}",
        f"#   tuned:    {_ci(r.test_tuned)}",
        f"#   tuned - defaults (paired): {_ci(diff)}",
        *(
            []
            if r.adopted
            else [
                "# NOT ADOPTED: the tuned parameters are not better than the defaults on the "
                "held-out seeds,",
                "# so the tables below hold the DEFAULTS' values (a tune never ships a worse "
                "configuration).",
            ]
        ),
        "# Use: merge these tables into a scenario file, or pass each line as --set swarm.<...>.",
        "# As a sweep variant (see bridge/experiments/plan.py):",
        "#   set = " + json.dumps(as_overrides(r.best_values)),
        "",
    ]
    tables: dict[str, dict[str, Any]] = {}
    for k, v in r.best_values.items():
        sect, name = k.rsplit(".", 1)
        tables.setdefault(f"swarm.{sect}", {})[name] = v
    body = []
    for sect, kv in tables.items():
        body.append(f"[{sect}]")
        for name, v in kv.items():
            if isinstance(v, list):
                body.append(f"{name} = [" + ", ".join(repr(float(e)) for e in v) + "]")
            else:
                body.append(f"{name} = {v!r}")
        body.append("")
    return "\n".join(head + body)


def tune_main(args: argparse.Namespace) -> int:
    """``swarmcity tune`` (arguments from :func:`bridge.cli.experiments.register`)."""
    genes = [g for g in (args.genes or "").split(",") if g] or None
    with make_executor(args.workers, args.scheduler) as ex:
        r = tune(
            args.scenario,
            executor=ex,
            overrides=args.overrides,
            duration_s=args.duration,
            drones=args.drones,
            seeds=args.seeds,
            test_seeds=args.test_seeds,
            maxiter=args.maxiter,
            popsize=args.popsize,
            select=args.select,
            select_seeds=args.select_seeds,
            gene_names=genes,
            warmup_s=args.warmup,
            de_seed=args.de_seed,
            out=args.out,
            work_dir=args.work_dir,
            progress=not args.no_progress,
        )
    diff = [t - d for t, d in zip(r.test_tuned, r.test_default, strict=True)]
    print(f"tuned {len(r.genes)} genes in {r.wall_s:.0f} s ({r.evaluations} runs)")
    print(f"held-out seeds {list(r.test_seeds)}: defaults {_ci(r.test_default)}")
    print(f"                      tuned    {_ci(r.test_tuned)}")
    print(f"                      tuned - defaults {_ci(diff)}")
    if not r.adopted:
        print(
            "the tuned parameters are not better than the defaults on the held-out seeds: "
            "the fragment holds the defaults (nothing to adopt)"
        )
    print(f"fragment: {r.fragment}")
    return 0
