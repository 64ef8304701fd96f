"""Cost of one simulated hour of the whole co-simulation, and the size of its log.

Each configuration is a separate ``swarmcity run`` process (libsumo: one SUMO per process):

- ``drones 0``: SUMO and the traffic log alone (the baseline);
- ``10 drones, minimal log``: the swarm with maps, scene and truth fields logged only once;
- ``10 drones, full log``: the default logging;
- ``10 drones, replay``: the traffic replayed from the full-log run, no SUMO.

Prints wall seconds, the ratio to the baseline (target <= 2 for the swarm plus logging) and the
log sizes. With ``--repeat N`` every configuration runs N times, interleaved (so that a slow
phase of the machine hits all of them alike), and the table gives the fastest and the median
run of each. Usage: ``python benchmarks/bench_run.py [--duration 3600] [--seed 1] [--repeat 1]``.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = str(ROOT / "scenarios" / "traffic.toml")
MINIMAL_LOG = [
    "--set",
    "log.maps_period_s=2e6",
    "--set",
    "log.scene_period_s=2e6",
    "--set",
    "log.truth_env_period_s=2e6",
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
    ap.add_argument(
        "--repeat", type=int, default=1, help="runs per configuration (min and median reported)"
    )
    a = ap.parse_args()
    if a.repeat < 1:
        raise SystemExit("--repeat must be >= 1")
    common = ["--duration", str(a.duration), "--seed", str(a.seed)]
    labels = [
        "drones 0 (SUMO + traffic log)",
        "10 drones, minimal log",
        "10 drones, full log",
        "10 drones, full log, replay (no SUMO)",
    ]
    walls: list[list[float]] = [[] for _ in labels]
    sizes = [0] * len(labels)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        # Build (or fetch) the city once so that no configuration pays for it.
        subprocess.run(
            [sys.executable, "-m", "bridge.cli", "city", "build"],
            cwd=ROOT,
            check=True,
            capture_output=True,
        )
        # Warm the numba cache (a fresh checkout compiles every kernel once, ~10 s): untimed.
        run(["--duration", "30", "--seed", str(a.seed), "--out", str(d / "warm.mcap")])
        replay = [
            "--set",
            "run.traffic_source=replay",
            "--set",
            f"run.replay_log={d / 'full.mcap'}",
        ]
        cases = [
            (["--drones", "0"], "d0"),
            (["--drones", "10", *MINIMAL_LOG], "min"),
            (["--drones", "10"], "full"),
            (["--drones", "10", *replay], "replay"),
        ]
        for _ in range(a.repeat):
            for k, (extra, key) in enumerate(cases):
                out = d / f"{key}.mcap"
                walls[k].append(run([*common, *extra, "--out", str(out)]))
                sizes[k] = out.stat().st_size
    best = [min(w) for w in walls]
    med = [statistics.median(w) for w in walls]
    print(
        f"one run of {a.duration:g} simulated s (process start and city load included), "
        f"{a.repeat} run(s) per configuration"
    )
    if a.repeat == 1:
        print(f"{'configuration':42s} {'wall s':>8s} {'x base':>7s} {'RTF':>7s} {'log MB':>8s}")
        for k, label in enumerate(labels):
            w = best[k]
            print(
                f"{label:42s} {w:8.1f} {w / best[0]:7.2f} {a.duration / w:7.0f} "
                f"{sizes[k] / 1e6:8.1f}"
            )
        return
    print(
        f"{'configuration':42s} {'min s':>7s} {'x base':>7s} {'median s':>9s} {'x base':>7s} "
        f"{'log MB':>8s}"
    )
    for k, label in enumerate(labels):
        print(
            f"{label:42s} {best[k]:7.1f} {best[k] / best[0]:7.2f} {med[k]:9.1f} "
            f"{med[k] / med[0]:7.2f} {sizes[k] / 1e6:8.1f}"
        )
    print(
        "all runs, s: "
        + "; ".join(
            f"{key} " + ", ".join(f"{w:.1f}" for w in walls[k]) for k, (_, key) in enumerate(cases)
        )
    )


if __name__ == "__main__":
    main()
