"""Speed at scale: the cost of a simulated hour as the work grows (issue 6, part 4).

Configurations (each a separate ``swarmcity run`` process, traffic task, PM model, traffic
replayed from one recording per city so that only the swarm and the log are timed):

- 10, 30 and 100 drones over the 800 m SwarmCity, shared map;
- 10 and 30 drones with per-agent maps (``swarm.knowledge.map_mode=per_agent``);
- 10 drones over generated grid cities of 4x and 16x the area (netgenerate, 1600 m and 3200 m).

Prints wall seconds per simulated hour and per drone-step (a drone-step = one drone, one control
tick), so that growth with the number of drones is visible. Usage:
``python benchmarks/bench_scale.py [--duration 600] [--skip-large] [--json FILE]``. Start-up is
timed separately (a short run of each configuration) and removed.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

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


def timed_run(args: list[str], d_s: float, short_s: float) -> tuple[float, float]:
    """(wall s of a ``d_s`` run, wall s per simulated s net of start-up).

    The start-up (imports, city load, numba cache, log set-up) is removed by also timing a
    ``short_s`` run of the same configuration: per simulated s = (w(d_s) - w(short_s)) /
    (d_s - short_s).
    """
    long_args = [a.replace("{D}", str(d_s)) for a in args]
    short_args = [a.replace("{D}", str(short_s)) for a in args]
    w_short = swarmcity(*short_args)
    w_long = swarmcity(*long_args)
    return w_long, max(w_long - w_short, 0.0) / (d_s - short_s)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="simulated seconds per run")
    ap.add_argument("--skip-large", action="store_true", help="skip the 16x city")
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    a = ap.parse_args()
    d_s = a.duration
    short_s = min(20.0, d_s / 10)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        common = ["--duration", "{D}", "--no-progress", *THIN_LOG]
        rec = d / "rec.mcap"
        swarmcity(
            "run",
            SCENARIO,
            "--drones",
            "0",
            "--out",
            str(rec),
            *[x.replace("{D}", str(d_s)) for x in common],
        )
        replay = ["--set", "run.traffic_source=replay", "--set", f"run.replay_log={rec}"]
        configs: list[tuple[str, int, list[str]]] = []
        for n in (10, 30, 100):
            configs.append((f"800 m city, {n} drones, shared map", n, ["--drones", str(n)]))
        for n in (10, 30):
            configs.append(
                (
                    f"800 m city, {n} drones, per-agent maps",
                    n,
                    ["--drones", str(n), "--set", "swarm.knowledge.map_mode=per_agent"],
                )
            )
        for label, n, extra in configs:
            out = str(d / "run.mcap")
            w, per_s = timed_run(
                ["run", SCENARIO, "--out", out, *common, *replay, *extra], d_s, short_s
            )
            rows.append({"configuration": label, "drones": n, "wall_s": w, "per_sim_s": per_s})
            print(f"  {label}: {w:.1f} s", file=sys.stderr, flush=True)
        for factor, size in ((4, 1600.0), (16, 3200.0)):
            if factor == 16 and a.skip_large:
                continue
            net = d / f"grid{factor}.net.xml"
            grid_net(net, size)
            rec_g = d / f"rec{factor}.mcap"
            swarmcity(
                "run",
                SCENARIO,
                "--net",
                str(net),
                "--drones",
                "0",
                "--out",
                str(rec_g),
                *[x.replace("{D}", str(d_s)) for x in common],
            )
            label = f"{size:.0f} m grid city ({factor}x area), 10 drones"
            w, per_s = timed_run(
                [
                    "run",
                    SCENARIO,
                    "--net",
                    str(net),
                    "--drones",
                    "10",
                    "--out",
                    str(d / "g.mcap"),
                    *common,
                    "--set",
                    "run.traffic_source=replay",
                    "--set",
                    f"run.replay_log={rec_g}",
                ],
                d_s,
                short_s,
            )
            rows.append({"configuration": label, "drones": 10, "wall_s": w, "per_sim_s": per_s})
            print(f"  {label}: {w:.1f} s", file=sys.stderr, flush=True)
    ticks_per_s = 1 / 0.1
    print(
        f"cost of one simulated hour (runs of {d_s:g} s net of start-up, replayed traffic,"
        " thin log)"
    )
    print(f"{'configuration':46s} {'s / sim h':>10s} {'µs / drone-step':>16s}")
    for r in rows:
        per_s = float(r["per_sim_s"])
        r["s_per_sim_h"] = per_s * 3600.0
        r["us_per_drone_step"] = per_s / (int(r["drones"]) * ticks_per_s) * 1e6
        print(f"{r['configuration']:46s} {r['s_per_sim_h']:10.1f} {r['us_per_drone_step']:16.1f}")
    if a.json:
        import json

        a.json.write_text(json.dumps({"duration_s": d_s, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
