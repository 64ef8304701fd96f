"""``swarmcity sweep`` and ``swarmcity tune``: experiments over many runs."""

from __future__ import annotations

import argparse
import json
import sys
import time

from bridge.cli.run import add_set_option
from swarmcity.errors import ConfigError

SWEEP_HELP = """\
Run the product scenarios x variants x strategies x drone counts x seeds, one process per run.

Locally it uses this machine's cores (--workers); with --scheduler it submits the same runs to an
existing Dask distributed cluster. The first strategy of each (scenario, seed) simulates SUMO and
every other run replays its traffic, so all strategies see the same cars. Re-running the command
resumes: complete logs are kept, broken ones are redone. At the end results.csv/json (one row per
run) and summary.csv/json (mean, sd, 95 % interval per group) are written beside the logs.
"""

SWEEP_EPILOG = """\
sweep file (TOML):
  [sweep]
  scenarios  = ["scenarios/traffic.toml"]
  strategies = ["bbsva", "random"]
  drones     = [10]
  seeds      = [1, 2, 3]
  duration_s = 600.0                       # optional
  set        = ["traffic.cars=150"]        # optional, every run
  out_dir    = "out/sweep-demo"
  [[sweep.variants]]                       # optional fault / parameter settings
  name = "loss50"
  set  = ["swarm.faults.p_loss=0.5"]
  [[sweep.variants]]                       # ... limited to some strategies / scenario files
  name       = "tuned"                     # (a tuned fragment's "set = [...]" comment line)
  strategies = ["bbsva"]
  scenarios  = ["scenarios/traffic.toml"]
  set        = ["swarm.behaviours.d_r_m=48.0"]

examples:
  swarmcity sweep scenarios/sweep-demo.toml
  swarmcity sweep scenarios/sweep-demo.toml --workers 4 --out-dir out/demo2
  swarmcity sweep scenarios/sweep-demo.toml --scheduler tcp://10.0.0.5:8786
  swarmcity sweep scenarios/sweep-demo.toml --dry-run     # list the runs only
  swarmcity sweep scenarios/results/main.toml --only '*/tuned/*'   # one variant's runs only
"""

TUNE_HELP = """\
Tune the swarm's parameters (spec algorithm.md §12 genes) for a scenario with differential
evolution, on traffic recorded once per tuning seed and replayed, with the same seeds for every
candidate (model PM). The best parameters are written as a scenario TOML fragment ([swarm...]
tables), scored on fresh seeds that tuning never saw, beside the defaults on the same seeds.
"""

TUNE_EPILOG = """\
examples:
  swarmcity tune scenarios/traffic.toml --maxiter 2 --popsize 2 --duration 300 --seeds 2
  swarmcity tune scenarios/environment.toml --out out/tuned-env.toml --scheduler tcp://host:8786
then:
  swarmcity run scenarios/traffic.toml --set ...   or merge the fragment's tables into a scenario,
  or copy its "set = [...]" line into a sweep variant (swarmcity sweep --help)
seeds: tuning uses 101..100+M, the held-out scores 1001..1000+K, so results sweeps over seeds 1..100
never score a tuned row on traffic that tuning saw.
resuming: a tune that stops (Ctrl-C, a lost node, a walltime) resumes when the same command is
run again: the scores of finished evaluations are kept in --work-dir (keyed by the code, the
scenario and the overrides, so an edit of either starts afresh); the result is the one an
uninterrupted tune gives.
"""


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``swarmcity sweep`` and ``swarmcity tune``."""
    p = sub.add_parser(
        "sweep",
        help="run a sweep of scenarios x strategies x drones x faults x seeds",
        description=SWEEP_HELP,
        epilog=SWEEP_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("sweep_file", metavar="SWEEP.toml", help="sweep file")
    _executor_args(p)
    p.add_argument(
        "--out-dir",
        metavar="DIR",
        help="directory of logs and tables (default: the file's out_dir)",
    )
    p.add_argument("--dry-run", action="store_true", help="print the planned runs and stop")
    p.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="PATTERN",
        help="only the runs whose id matches this shell pattern (repeatable), e.g."
        " 'traffic/tuned/*' or '*/s1': a part of the sweep, in the same places (see --dry-run for"
        " the ids); the first selected run of each traffic group simulates SUMO",
    )
    p.add_argument(
        "--tables-only",
        action="store_true",
        help="run nothing: write results/summary tables of the runs already complete",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=sweep_command)

    t = sub.add_parser(
        "tune",
        help="tune the swarm's parameters with differential evolution",
        description=TUNE_HELP,
        epilog=TUNE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    t.add_argument("scenario", metavar="SCENARIO.toml", help="scenario to tune for")
    _executor_args(t)
    t.add_argument("--maxiter", type=int, default=30, help="DE generations (spec: 30)")
    t.add_argument("--popsize", type=int, default=6, help="DE population per gene (spec: 6)")
    t.add_argument("--duration", type=float, metavar="S", help="length of each evaluation, s")
    t.add_argument("--seeds", type=int, default=4, metavar="M", help="tuning seeds M (spec: 4)")
    t.add_argument("--test-seeds", type=int, default=5, metavar="K", help="fresh held-out seeds")
    t.add_argument(
        "--select",
        type=int,
        default=5,
        metavar="K",
        help="re-score the K best distinct candidates and the defaults on fresh seeds (spec: 5;"
        " 0: keep DE's best)",
    )
    t.add_argument(
        "--select-seeds", type=int, default=20, metavar="S", help="selection seeds (spec: 20)"
    )
    t.add_argument("--drones", type=int, metavar="N", help="number of drones")
    t.add_argument(
        "--genes", metavar="G1,G2", help="tune only these genes (w1..w6, d_r, n_s, kappa, ...)"
    )
    t.add_argument(
        "--warmup", type=float, metavar="S", help="fitness ignores [0, S) (default auto)"
    )
    t.add_argument("--de-seed", type=int, default=1, help="seed of the optimiser itself")
    t.add_argument(
        "--out", metavar="PATH", help="TOML fragment to write (default out/tuned-*.toml)"
    )
    t.add_argument(
        "--work-dir",
        metavar="DIR",
        help="recorded traffic, evaluation logs and the scores of finished evaluations: run the"
        " same command again with the same DIR and an interrupted tune resumes where it was"
        " (default out/tune-<scenario>)",
    )
    add_set_option(t, "override any scenario field of every evaluation (repeatable)")
    t.add_argument("--no-progress", action="store_true", help="no progress output")
    t.set_defaults(func=tune_command)


def _executor_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, metavar="N", help="local runs at once (default: cores)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler, e.g. tcp://host:8786")


def sweep_command(args: argparse.Namespace) -> int:
    """Plan, execute, tabulate."""
    from bridge.experiments.executors import make_executor
    from bridge.experiments.plan import load_sweep, plan_sweep, rows_as_dicts
    from bridge.experiments.results import write_results
    from bridge.experiments.sweep import run_sweep

    spec = load_sweep(args.sweep_file)
    out_dir = args.out_dir or spec.out_dir
    runs = plan_sweep(spec, out_dir, args.only)
    if args.only and not runs:
        raise ConfigError(
            str(args.sweep_file), "--only",
            f"no run id matches {', '.join(args.only)} (list them with --dry-run)",
        )  # fmt: skip
    if args.dry_run:
        for r in rows_as_dicts(runs):
            src = f"  (replays {r['source_id']})" if r["source_id"] else "  (live traffic)"
            print(r["run_id"] + src)
        print(f"{len(runs)} runs -> {out_dir}")
        return 0
    if args.tables_only:
        from bridge.experiments.sweep import completed_rows

        rows = completed_rows(runs)
        write_results(rows, out_dir)
        print(f"{len(rows)} of {len(runs)} runs complete; tables written to {out_dir}")
        _print_left_overs(out_dir)
        return 0
    if args.workers is not None and args.workers < 1:
        raise ConfigError("--workers", "workers", f"expected at least 1, got {args.workers}")
    t0 = time.perf_counter()
    with make_executor(args.workers, args.scheduler) as ex:
        where = f"Dask at {args.scheduler}" if args.scheduler else "this machine"
        print(f"swarmcity sweep: {len(runs)} runs on {where} ({ex.workers} at once) -> {out_dir}")
        rows = run_sweep(runs, ex, progress=not args.no_progress)
    paths = write_results(rows, out_dir)
    failed = [r for r in rows if r["status"] != "ok"]
    reused = sum(1 for r in rows if r["reused"])
    wall = time.perf_counter() - t0
    print(
        f"done: {len(rows) - len(failed)} ok ({reused} kept from before), {len(failed)} failed, "
        f"{wall:.1f} s wall"
    )
    for r in failed:
        print(f"  failed: {r['run_id']}: {r['error']}", file=sys.stderr)
    _print_left_overs(out_dir)
    print(f"results: {paths['results.csv']}  summary: {paths['summary.csv']}")
    _print_summary(json.loads(paths["summary.json"].read_text()))
    return 1 if failed else 0


def _print_left_overs(out_dir: str) -> None:
    """Name the partial logs that interrupted runs left (kept, never deleted: they hold what was
    recorded; each run was redone from the start)."""
    from bridge.log.output import left_overs

    found = left_overs(out_dir)
    if found:
        print(
            f"kept: {len(found)} partial log(s) of interrupted runs (each run was redone; the "
            "analysis reads them up to their last complete chunk; delete them when not needed):"
        )
        for p in found:
            print(f"  {p}")


def _print_summary(summary: list[dict]) -> None:
    keys = ("eta_cars_mean", "eta_ped_mean", "E_mean", "eta_cars_all", "E_all")
    for g in summary:
        parts = []
        for k in keys:
            m = g[k]
            if m["mean"] is None:
                continue
            lo, hi = m["ci95"]
            ci = f" [{lo:.3f}, {hi:.3f}]" if lo is not None and m["n"] > 1 else ""
            parts.append(f"{k} {m['mean']:.3f}{ci}")
        label = f"{g['scenario']}/{g['variant']}/{g['strategy']}/n{g['drones']}"
        print(f"  {label} (n={g['n_runs']}): " + ("; ".join(parts) or "no metric defined"))


def tune_command(args: argparse.Namespace) -> int:
    """Differential evolution over the spec §12 genes; see :mod:`bridge.experiments.tune`."""
    from bridge.experiments.tune import tune_main

    return tune_main(args)
