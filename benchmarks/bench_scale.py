"""Speed at scale: the cost of a simulated hour as the work grows (issue 6, part 4).

Configurations (each a separate ``swarmcity run`` process, traffic task, PM model, traffic
replayed from one recording per city so that only the swarm and the log are timed):

- 10, 30 and 100 drones over the 800 m SwarmCity, shared map;
- 10 drones with per-agent maps (``swarm.knowledge.map_mode=per_agent``);
- 10 drones over generated grid cities of 4x and 16x the area (netgenerate, 1600 m and 3200 m).

Prints wall seconds per simulated hour and per drone-step (a drone-step = one drone, one control
tick), so that growth with the number of drones is visible. Usage:
``python benchmarks/bench_scale.py [--duration 600] [--skip-large]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = str(ROOT / "scenarios" / "traffic.toml")
THIN_LOG = [
    "--set",
    "log.maps_period_s=600",
    "--set",
    "log.scene_period_s=5",
    "--set",
    "log.decisions=false",
]


def swarmcity(*args: str) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "bridge.cli", *args], capture_output=True, text=True, cwd=ROOT
    )
    if proc.returncode != 0:
        raise SystemExit(f"failed: swarmcity {' '.join(args)}\n{proc.stderr}")
    return time.perf_counter() - t0


def grid_net(path: Path, size_m: float) -> None:
    """A generated grid city of ``size_m`` square (120 m blocks, one lane each way)."""
    import sumo

    n = int(size_m // 120) + 1
    netgenerate = os.path.join(sumo.SUMO_HOME, "bin", "netgenerate")
    subprocess.run(
        [
            netgenerate,
            "--grid",
            "--grid.number",
            str(n),
            "--grid.length",
            "120",
            "--default.lanenumber",
            "1",
            "--sidewalks.guess",
            "--crossings.guess",
            "-o",
            str(path),
        ],
        check=True,
        capture_output=True,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="simulated seconds per run")
    ap.add_argument("--skip-large", action="store_true", help="skip the 16x city")
    a = ap.parse_args()
    d_s = a.duration
    rows: list[tuple[str, int, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        common = ["--duration", str(d_s), "--no-progress", *THIN_LOG]
        rec = d / "rec.mcap"
        swarmcity("run", SCENARIO, "--drones", "0", "--out", str(rec), *common)
        replay = ["--set", "run.traffic_source=replay", "--set", f"run.replay_log={rec}"]
        for n in (10, 30, 100):
            w = swarmcity(
                "run",
                SCENARIO,
                "--drones",
                str(n),
                "--out",
                str(d / f"n{n}.mcap"),
                *common,
                *replay,
            )
            rows.append((f"800 m city, {n} drones, shared map", n, w))
        w = swarmcity(
            "run",
            SCENARIO,
            "--drones",
            "10",
            "--out",
            str(d / "pa.mcap"),
            *common,
            *replay,
            "--set",
            "swarm.knowledge.map_mode=per_agent",
        )
        rows.append(("800 m city, 10 drones, per-agent maps", 10, w))
        for factor, size in ((4, 1600.0), (16, 3200.0)):
            if factor == 16 and a.skip_large:
                continue
            net = d / f"grid{factor}.net.xml"
            grid_net(net, size)
            rec_g = d / f"rec{factor}.mcap"
            swarmcity(
                "run", SCENARIO, "--net", str(net), "--drones", "0", "--out", str(rec_g), *common
            )
            w = swarmcity(
                "run",
                SCENARIO,
                "--net",
                str(net),
                "--drones",
                "10",
                "--out",
                str(d / f"g{factor}.mcap"),
                *common,
                "--set",
                "run.traffic_source=replay",
                "--set",
                f"run.replay_log={rec_g}",
            )
            rows.append((f"{size:.0f} m grid city ({factor}x area), 10 drones", 10, w))
    ticks = d_s / 0.1
    print(f"wall time per simulated hour (runs of {d_s:g} s, replayed traffic, thin log)")
    print(f"{'configuration':46s} {'s / sim h':>10s} {'µs / drone-step':>16s}")
    for label, n, wall in rows:
        per_h = wall * 3600.0 / d_s
        print(f"{label:46s} {per_h:10.1f} {wall / (n * ticks) * 1e6:16.1f}")


if __name__ == "__main__":
    main()
