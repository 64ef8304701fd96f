"""Cost of one simulated hour of the whole co-simulation, and the size of its log.

Each configuration is a separate ``swarmcity run`` process (libsumo: one SUMO per process):

- ``drones 0``: SUMO and the traffic log alone (the baseline);
- ``10 drones, minimal log``: the swarm with maps, scene and truth fields logged only once;
- ``10 drones, full log``: the default logging;
- ``10 drones, replay``: the traffic replayed from the full-log run, no SUMO.

Prints wall seconds, the ratio to the baseline (target <= 2 for the swarm plus logging) and the
log sizes. Usage: ``python benchmarks/bench_run.py [--duration 3600] [--seed 1]``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = str(ROOT / "scenarios" / "traffic.toml")
MINIMAL_LOG = [
    "--set",
    "log.maps_period_s=1e9",
    "--set",
    "log.scene_period_s=1e9",
    "--set",
    "log.truth_env_period_s=1e9",
    "--set",
    "log.decisions=false",
]


def run(args: list[str]) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "run", SCENARIO, "--no-progress", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"run failed: {' '.join(args)}\n{proc.stdout}\n{proc.stderr}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated seconds")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    common = ["--duration", str(a.duration), "--seed", str(a.seed)]
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        # Build (or fetch) the city once so that no configuration pays for it.
        subprocess.run(
            [sys.executable, "-m", "bridge.cli", "city", "build"],
            cwd=ROOT,
            check=True,
            capture_output=True,
        )
        rows = []
        cases = [
            ("drones 0 (SUMO + traffic log)", ["--drones", "0"], "d0"),
            ("10 drones, minimal log", ["--drones", "10", *MINIMAL_LOG], "min"),
            ("10 drones, full log", ["--drones", "10"], "full"),
        ]
        for label, extra, key in cases:
            out = d / f"{key}.mcap"
            wall = run([*common, *extra, "--out", str(out)])
            rows.append((label, wall, out.stat().st_size))
        out = d / "replay.mcap"
        replay = [
            "--set",
            "run.traffic_source=replay",
            "--set",
            f"run.replay_log={d / 'full.mcap'}",
        ]
        wall = run([*common, "--drones", "10", *replay, "--out", str(out)])
        rows.append(("10 drones, full log, replay (no SUMO)", wall, out.stat().st_size))
    base = rows[0][1]
    print(f"one run of {a.duration:g} simulated s (process start and city load included)")
    print(f"{'configuration':42s} {'wall s':>8s} {'x base':>7s} {'RTF':>7s} {'log MB':>8s}")
    for label, wall, size in rows:
        print(
            f"{label:42s} {wall:8.1f} {wall / base:7.2f} {a.duration / wall:7.0f} {size / 1e6:8.1f}"
        )


if __name__ == "__main__":
    main()
