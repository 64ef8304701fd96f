"""The sweep file and its plan: scenarios x variants x strategies x drone counts x seeds, each
run with its command, its log and (for replays) the run whose traffic it replays.

A sweep file is TOML with one ``[sweep]`` table (validated like a scenario, errors name the file
and the field)::

    [sweep]
    scenarios  = ["scenarios/traffic.toml"]   # base scenario file(s), relative to the cwd
    strategies = ["bbsva", "random"]          # first one records the traffic (see below)
    drones     = [10]
    seeds      = [1, 2, 3]
    duration_s = 600.0                        # optional: overrides run.duration_s
    set        = ["traffic.cars=150"]         # optional: --set overrides for every run
    out_dir    = "out/sweep-demo"             # logs, results.csv/json, summary.csv/json
    replay     = true                         # strategies share the first strategy's traffic

    [[sweep.variants]]                        # optional fault / parameter settings
    name = "nominal"
    set  = []
    [[sweep.variants]]
    name = "loss50"
    set  = ["swarm.faults.p_loss=0.5"]
    [[sweep.variants]]                        # only for some strategies / scenario files
    name       = "tuned"
    strategies = ["bbsva"]
    scenarios  = ["scenarios/traffic.toml"]
    set        = ["swarm.behaviours.d_r_m=48.0"]

**Traffic replay.** Per (scenario, seed, traffic-relevant overrides) the first run in plan order
(first variant, first strategy, first drone count) simulates SUMO live; every other run of that
group replays its log (``--set run.traffic_source=replay --set run.replay_log=...``), so every
strategy, drone count and fault setting sees the same cars. Replayed runs start when their source
has finished.
"""

from __future__ import annotations

import fnmatch
import os
import re
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from swarmcity.config import Config, from_mapping, param, read_toml
from swarmcity.errors import ConfigError
from swarmcity.plugins import strategy_label

#: Override sections that change the traffic: runs differing in them get their own live source.
TRAFFIC_SECTIONS = (
    "city.",
    "traffic.",
    "pedestrians.",
    "environment.",
    "run.task",
    "run.duration_s",
)
#: Run fields a sweep sets itself; ``set`` lists may not touch them.
RESERVED = (
    "run.seed",
    "run.strategy",
    "run.drones",
    "run.out",
    "run.traffic_source",
    "run.replay_log",
)


# --- the sweep file ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepVariant(Config):
    """One fault / parameter setting: a name, its ``--set`` overrides, and where it applies.

    ``strategies`` and ``scenarios`` restrict the variant to some of the sweep's strategies and
    scenario files (empty: all), e.g. tuned BB-SvA parameters that only BB-SvA reads, tuned for
    one task. Two variants may share a name when their ``scenarios`` lists are disjoint (one
    tuned fragment per task under one label).
    """

    name: str = param("", doc="label of the variant (default: its overrides joined)")
    set: tuple[str, ...] = param((), doc="section.field=value overrides of this variant")
    strategies: tuple[str, ...] = param((), doc="only these strategies run it (empty: all)")
    scenarios: tuple[str, ...] = param((), doc="only these scenario files run it (empty: all)")

    def applies(self, scenario: str, strategy: str) -> bool:
        """Whether this variant runs for ``scenario`` (as listed in the sweep) and ``strategy``."""
        return (not self.strategies or strategy in self.strategies) and (
            not self.scenarios or scenario in self.scenarios
        )


@dataclass(frozen=True)
class SweepSpec(Config):
    """The ``[sweep]`` table of a sweep file."""

    scenarios: tuple[str, ...] = param(doc="base scenario TOML files (relative to the cwd)")
    strategies: tuple[str, ...] = param(("bbsva",), doc="goal selectors; the first records traffic")
    drones: tuple[int, ...] = param((10,), lo=0, hi=250, doc="drone counts")
    seeds: tuple[int, ...] = param((1,), lo=0, hi=2**31 - 1, doc="seeds")
    duration_s: float | None = param(None, lo=0.0, lo_open=True, doc="mission length, s")
    set: tuple[str, ...] = param((), doc="--set overrides applied to every run")
    variants: tuple[SweepVariant, ...] = param((), doc="fault / parameter settings")
    out_dir: str = param("out/sweep", doc="directory of the logs and the results tables")
    replay: bool = param(True, doc="replay the first strategy's traffic to the others")
    timeout_s: float = param(0.0, lo=0.0, doc="wall-time limit of one run, s (0: none)")

    def validate(self) -> None:
        """Non-empty, duplicate-free axes; no reserved overrides."""
        for name in ("scenarios", "strategies", "drones", "seeds"):
            values = getattr(self, name)
            if not values:
                raise ConfigError("", name, "must list at least one value")
            if len(set(values)) != len(values):
                raise ConfigError("", name, f"has duplicates: {list(values)}")
        seen: dict[str, tuple[str, ...]] = {}
        for i, v in enumerate(self.variants):
            for name, values in (("strategies", v.strategies), ("scenarios", v.scenarios)):
                unknown = [x for x in values if x not in getattr(self, name)]
                if unknown:
                    raise ConfigError(
                        "",
                        f"variants[{i}].{name}",
                        f"{unknown} not in the sweep's {name} {list(getattr(self, name))}",
                    )
            vname = v.name or _variant_label(v.set)
            if vname in seen:
                other = seen[vname]
                if not (v.scenarios and other and not set(v.scenarios) & set(other)):
                    raise ConfigError(
                        "",
                        f"variants[{i}].name",
                        f"{vname!r} is used twice; variant names must be unique unless their "
                        "scenarios lists are disjoint",
                    )
            seen[vname] = v.scenarios
        for field, sets in [("set", self.set)] + [
            (f"variants[{i}].set", v.set) for i, v in enumerate(self.variants)
        ]:
            for item in sets:
                key = item.split("=", 1)[0].strip()
                if "=" not in item:
                    raise ConfigError("", field, f"expected section.field=value, got {item!r}")
                if key in RESERVED:
                    raise ConfigError(
                        "", field, f"{key} is set by the sweep itself (use its own list instead)"
                    )


def _variant_label(sets: Sequence[str]) -> str:
    if not sets:
        return "default"
    return re.sub(r"[^A-Za-z0-9._=-]+", "_", ",".join(sets)).replace("=", "-")


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file.

    Raises:
        ConfigError: naming the file and the dotted field (``sweep.seeds[2]``, ...).
    """
    data = read_toml(Path(path))
    extra = sorted(set(data) - {"sweep"})
    if extra:
        raise ConfigError(str(path), extra[0], "unknown table; a sweep file has one [sweep] table")
    if "sweep" not in data:
        raise ConfigError(str(path), "sweep", "missing [sweep] table")
    return from_mapping(SweepSpec, data["sweep"], source=str(path), prefix="sweep")


# --- the plan ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: everything a worker needs (paths absolute, picklable)."""

    run_id: str
    scenario: str  # absolute path of the base scenario file
    scenario_name: str
    variant: str
    strategy: str
    drones: int
    seed: int
    overrides: tuple[str, ...]  # --set overrides (common + variant + duration), no replay ones
    out: str  # absolute path of the log
    cwd: str
    source_id: str | None = None  # run_id whose log this run replays (None: live traffic)
    replay_log: str | None = None
    timeout_s: float = 0.0
    metrics: bool = True  # compute the key metrics (False: just make the log, e.g. a recording)

    def command(self) -> list[str]:
        """The ``swarmcity run`` command line of this run (``sys.executable -m bridge.cli``)."""
        cmd = [
            sys.executable,
            "-m",
            "bridge.cli",
            "run",
            self.scenario,
            "--no-progress",
            "--seed",
            str(self.seed),
            "--strategy",
            self.strategy,
            "--drones",
            str(self.drones),
            "--out",
            self.out,
        ]
        sets = list(self.overrides)
        if self.replay_log:
            sets += ["run.traffic_source=replay", f"run.replay_log={self.replay_log}"]
        for s in sets:
            cmd += ["--set", s]
        return cmd


def plan_sweep(
    spec: SweepSpec, out_dir: str | Path | None = None, only: Sequence[str] = ()
) -> list[RunSpec]:
    """Expand the sweep into runs, validating every resolved scenario.

    Order: scenario, variant, seed, strategy, drones (the traffic source of each group first).
    ``only``: shell patterns over run ids (``traffic/tuned/*``); with any, only the runs that
    match one are planned, and the first of them in each traffic group simulates SUMO (a run
    whose group source is left out does not wait for it). Run ids and log paths stay those of
    the whole plan, so the runs land where the whole sweep would put them.

    Raises:
        ConfigError: a scenario file or an override is wrong (names the file and the field).
    """
    from bridge.cosim.scenario import load_scenario

    cwd = os.getcwd()
    root = Path(out_dir if out_dir is not None else spec.out_dir).resolve()
    variants = spec.variants or (SweepVariant("default", ()),)
    runs: list[RunSpec] = []
    stems: dict[str, int] = {}
    sources: dict[tuple[Any, ...], RunSpec] = {}  # (scenario, seed, traffic overrides) -> live run
    for scen_path in spec.scenarios:
        p = Path(scen_path).resolve()
        if not p.is_file():
            raise ConfigError(str(scen_path), "", "scenario file not found")
        stem = p.stem
        stems[stem] = stems.get(stem, 0) + 1
        if stems[stem] > 1:
            stem = f"{stem}-{stems[stem]}"
        for var in variants:
            vname = var.name or _variant_label(var.set)
            sets = list(spec.set) + list(var.set)
            if spec.duration_s is not None:
                sets.append(f"run.duration_s={spec.duration_s!r}")
            for seed in spec.seeds:
                for strategy in spec.strategies:
                    if not var.applies(scen_path, strategy):
                        continue
                    for n in spec.drones:
                        sc = load_scenario(
                            p, sets, {"run": {"seed": seed, "strategy": strategy, "drones": n}}
                        )
                        label = strategy_label(strategy)  # file-name safe (user code)
                        run_id = f"{stem}/{vname}/{label}/n{n}/s{seed}"
                        if only and not any(fnmatch.fnmatchcase(run_id, o) for o in only):
                            continue
                        out = root / stem / vname / f"{label}-n{n}-s{seed}.mcap"
                        run = RunSpec(
                            run_id,
                            str(p),
                            stem,
                            vname,
                            strategy,
                            n,
                            seed,
                            tuple(sets),
                            str(out),
                            cwd,
                            timeout_s=spec.timeout_s,
                        )
                        if spec.replay and sc.uses_sumo and sc.run.traffic_source == "live":
                            tkey = (
                                seed,
                                *sorted(s for s in sets if s.startswith(TRAFFIC_SECTIONS)),
                            )
                            src = sources.get((stem, *tkey))
                            if src is None:
                                sources[(stem, *tkey)] = run
                            else:
                                run = replace(run, source_id=src.run_id, replay_log=src.out)
                        runs.append(run)
    return runs


def rows_as_dicts(runs: Sequence[RunSpec]) -> list[dict[str, Any]]:
    """The plan as plain dicts (``--dry-run``)."""
    return [asdict(r) for r in runs]
