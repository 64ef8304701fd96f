"""The ``swarmcity`` command line.

Each package contributes its sub-commands through a ``register(subparsers)`` function in its
``cli`` module; this module only assembles them and turns :class:`SwarmCityError` into a
one-line message and an exit code (no traceback for user mistakes), followed by the notes the
runner added (where the log is). An interrupted command exits 128 + the signal number: 130 on
SIGINT (Ctrl-C), 143 on SIGTERM.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from swarmcity.errors import SwarmCityError

#: Modules whose ``register(subparsers)`` adds sub-commands, in the order --help lists them.
COMMAND_MODULES = ("city.cli", "bridge.cli.run", "analysis.cli", "bridge.cli.experiments")

DESCRIPTION = """\
SwarmCity: what would a swarm of camera drones see over a city?

Runs an Eclipse SUMO city (cars, pedestrians, temperature, pollution) with a swarm of quadcopters
steered by BB-SvA, and records everything to an MCAP log that opens in Foxglove.
"""

EPILOG = """\
typical session:
  swarmcity run scenarios/traffic.toml --out out/traffic.mcap   # monitor traffic for 1 h
  swarmcity report out/traffic.mcap                             # efficiency, detections, ...
  swarmcity map out/traffic.mcap --out out/traffic-map.png      # traffic heat map over the city
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarmcity",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    try:
        return int(func(args) or 0)
    except SwarmCityError as exc:
        print(f"swarmcity: error: {exc}", file=sys.stderr)
        _print_notes(exc)
        return exc.exit_code
    except KeyboardInterrupt as exc:
        print(f"swarmcity: interrupted ({getattr(exc, 'signame', 'SIGINT')})", file=sys.stderr)
        _print_notes(exc)
        return int(getattr(exc, "exit_code", 130))


def _print_notes(exc: BaseException) -> None:
    for note in getattr(exc, "__notes__", ()):
        print(f"swarmcity: {note}", file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
