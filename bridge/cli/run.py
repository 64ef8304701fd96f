"""``swarmcity run``: monitor the city with a swarm and record everything to an MCAP log."""

from __future__ import annotations

import argparse
import math
from typing import Any

from swarmcity.errors import ConfigError

RUN_HELP = """\
Run a monitoring scenario: SUMO city + swarm, one MCAP log that opens in Foxglove.

With no scenario file, the defaults run a 1-hour traffic mission with 10 drones over the
built-in 800 x 800 m SwarmCity and 150 cars. Scenario files live in scenarios/:
traffic.toml, pedestrians.toml, environment.toml and surveillance.toml (a plain area, no SUMO).
Any field of the scenario can be changed with --set section.field=value (validated like the
file), e.g. --set swarm.motion.speed_m_s=10 --set swarm.sensing.footprint_radius_m=12.
"""

RUN_EPILOG = """\
examples:
  swarmcity run                                         # 1 h of traffic, 10 drones, seed 1
  swarmcity run scenarios/pedestrians.toml --seed 3
  swarmcity run --duration 600 --strategy random --out out/random.mcap
  swarmcity run --drones 0 --out out/traffic-only.mcap  # the traffic alone (speed baseline)
  swarmcity run --net my.net.xml --routes my.rou.xml    # your own SUMO network
  swarmcity run --set run.traffic_source=replay --set run.replay_log=out/run.mcap
  swarmcity run --live --realtime 10                    # watch it in Foxglove, 10x real time

then:
  swarmcity report OUT.mcap          swarmcity map OUT.mcap --out map.png
"""


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``swarmcity run``."""
    p = sub.add_parser(
        "run",
        help="run a monitoring scenario and write an MCAP log",
        description=RUN_HELP,
        epilog=RUN_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", nargs="?", help="scenario TOML file (default: built-in traffic)")
    p.add_argument("--seed", type=int, help="seed of the run (swarm, demand and SUMO --seed)")
    p.add_argument("--duration", type=float, metavar="S", help="mission length, simulated s")
    p.add_argument("--drones", type=int, metavar="N", help="number of drones (0 = traffic only)")
    p.add_argument(
        "--strategy",
        help="bbsva (default), random, sweep, greedy, evap, kn-repel, or your own strategy as "
        "path/to/file.py:Class or module:Class (docs/guide.md, 'Your own strategy')",
    )
    p.add_argument(
        "--task",
        choices=("traffic", "pedestrians", "environment", "surveillance"),
        help="what the swarm monitors",
    )
    p.add_argument("--out", metavar="PATH", help="MCAP log to write (default out/run.mcap)")
    p.add_argument("--net", metavar="NET", help="your own SUMO .net.xml instead of SwarmCity")
    p.add_argument("--routes", metavar="ROUTES", help="route file for --net (optional)")
    add_set_option(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_live_options(p)
    p.set_defaults(func=run_command)


def add_live_options(p: argparse.ArgumentParser) -> None:
    """``--live [HOST:]PORT`` and ``--realtime FACTOR`` (bridge/cosim/live.py)."""
    p.add_argument(
        "--live", nargs="?", const="127.0.0.1:8765", metavar="[HOST:]PORT",
        help="serve the run to Foxglove over WebSocket while it runs (default 127.0.0.1:8765; "
        "in Foxglove: Open connection -> Foxglove WebSocket); the log is written as usual",
    )  # fmt: skip
    p.add_argument(
        "--realtime", type=float, metavar="FACTOR",
        help="pace the simulation: FACTOR simulated s per wall s (1 = real time; "
        "default: as fast as it goes)",
    )  # fmt: skip


def live_options(args: argparse.Namespace) -> Any:
    """The :class:`bridge.cosim.live.LiveOptions` of ``--live``/``--realtime``, or None."""
    if args.live is None and args.realtime is None:
        return None
    from bridge.cosim.live import LiveOptions, Pacer, parse_endpoint

    if args.realtime is not None:
        Pacer(args.realtime)  # validates the factor (> 0)
    host, port = parse_endpoint(args.live) if args.live is not None else ("", 0)
    return LiveOptions(host, port, args.realtime or 0.0, serve=args.live is not None)


def add_set_option(
    p: argparse.ArgumentParser, help: str = "override any scenario field (repeatable)"
) -> None:
    """``--set SECTION.FIELD=VALUE`` (repeatable), collected in ``args.overrides``."""
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help=help,
    )


def cli_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The CLI options as a nested mapping of scenario fields."""
    run: dict[str, Any] = {}
    for opt, key in (
        ("seed", "seed"),
        ("duration", "duration_s"),
        ("drones", "drones"),
        ("strategy", "strategy"),
        ("task", "task"),
        ("out", "out"),
    ):
        value = getattr(args, opt)
        if value is not None:
            run[key] = value
    extra: dict[str, Any] = {"run": run} if run else {}
    city: dict[str, Any] = {}
    if args.net:
        city["net"] = args.net
    if args.routes:
        if not args.net:
            raise ConfigError("--routes", "routes", "goes with --net NET (your own network)")
        city["routes"] = args.routes
    if city:
        extra["city"] = city
    return extra


def run_command(args: argparse.Namespace) -> int:
    """Load, validate, run, summarise."""
    from bridge.cosim.runner import run_scenario
    from bridge.cosim.scenario import load_scenario

    live = live_options(args)
    scenario = load_scenario(args.scenario, args.overrides, cli_overrides(args))
    r = scenario.run
    where = args.scenario or "built-in defaults"
    print(
        f"swarmcity run: {r.task}, {r.drones} drones, strategy {r.strategy}, "
        f"{r.duration_s:g} s, seed {r.seed} ({where})"
    )
    result = run_scenario(scenario, progress=not args.no_progress, live=live)
    print(summary_text(result, scenario))
    return 0


def summary_text(result: Any, scenario: Any) -> str:
    """The short summary printed at the end of a run."""
    s = result.stats
    eff = s.efficiency
    rtf = s.t_s / s.wall_s if s.wall_s > 0 else math.inf
    lines = [
        f"done: {s.t_s:.0f} simulated s in {s.wall_s:.1f} s wall ({rtf:.0f}x real time)",
    ]
    task = scenario.run.task
    if task in ("traffic", "pedestrians"):
        kind = "cars" if task == "traffic" else "pedestrians"
        eta = eff.get(f"eta_{kind}_mean", math.nan)
        if math.isnan(eta):
            lines.append(
                f"window efficiency ({kind}, 30 s windows, all windows; the run is shorter than "
                f"the 300 s burn-in): {eff.get(f'eta_{kind}_all', math.nan):.3f}"
            )
        else:
            lines.append(f"window efficiency ({kind}, 30 s windows, after 300 s): {eta:.3f}")
    if scenario.run.drones:
        e = eff.get("E_mean", math.nan)
        a_min = eff.get("a_min_s", math.nan)
        if math.isnan(e):
            lines.append(
                f"information-age efficiency E = a_min / mean age at the end: "
                f"{eff.get('E_end', math.nan):.3f} (a_min = {a_min:.0f} s; the mean over "
                f"[5 a_min, T] needs a run longer than {5 * a_min:.0f} s)"
            )
        else:
            lines.append(
                f"information-age efficiency E = a_min / mean age over [5 a_min, T]: {e:.3f} "
                f"(a_min = {a_min:.0f} s)"
            )
    lines.append(
        f"detections: {s.detections['car']} cars, {s.detections['pedestrian']} pedestrians; "
        f"battery exchanges: {s.battery_exchanges}; drones lost: {s.losses}; "
        f"SUMO teleports: {s.teleports}"
    )
    left_out = []
    if s.traffic_invalid_positions:
        left_out.append(
            f"{s.traffic_invalid_positions} object positions (teleporting or not on the network)"
        )
    if s.traffic_object_errors:
        left_out.append(f"{s.traffic_object_errors} objects that vanished during a step")
    if left_out:
        lines.append("left out of the traffic truth and the detections: " + "; ".join(left_out))
    health = getattr(s, "health", None)
    if health is not None:
        from swarmcity.health import run_warnings

        h = health
        lines.append(
            f"road area observed: {100 * h.road_observed_fraction:.1f} % (the footprints could "
            f"have swept {100 * h.coverable_fraction:.0f} %); closest approach "
            f"{h.min_separation_m:.2f} m"
        )
        lines.extend(f"warning: {w}" for w in run_warnings(h))
    lines.append(f"log: {result.out} ({result.size_bytes / 1e6:.1f} MB)")
    lines.append(f"next: swarmcity report {result.out}")
    lines.append(f"      swarmcity map {result.out} --out map.png")
    return "\n".join(lines)
