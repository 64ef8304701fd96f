"""Cost of ``--live`` with no viewer connected: the same run with and without it, interleaved.

Each run is a separate ``swarmcity run`` process (libsumo: one SUMO per process); the runs of the
two configurations alternate (plain, live, plain, live, ...) so that a slow phase of the machine
hits both alike. The figure compared is the simulation's own wall time (the ``done: ... s wall``
line: the run loop with SUMO, the swarm and the log, without process start and city load), and
also the whole process. Target: live / plain <= 1.10. First, in this process, the cost per
message of the live tee (no viewer) against the plain MCAP write of the same message.

Usage: ``python benchmarks/bench_live.py [--duration 600] [--repeat 3] [--net NET.xml]
[--micro-only]``
(``--net`` e.g. the Braunschweig net of the eclipse-sumo wheel, which also writes geo topics).
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
_DONE = re.compile(r"done: [\d.]+ simulated s in ([\d.]+) s wall")


def run(args: list[str]) -> tuple[float, float]:
    """(simulation wall s, process wall s) of one ``swarmcity run``."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "run", "--no-progress", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    wall = time.perf_counter() - t0
    m = _DONE.search(proc.stdout)
    if proc.returncode != 0 or m is None:
        raise SystemExit(f"run failed: {' '.join(args)}\n{proc.stdout}\n{proc.stderr}")
    return float(m.group(1)), wall


def per_message_cost_us(n: int = 20000, size: int = 2000) -> tuple[float, float]:
    """(µs per message written to an MCAP file, µs per message through the live tee with no
    viewer), in this process: the same messages, alternating rounds, best of 5."""
    import io

    from mcap.writer import Writer

    from bridge.cosim.live import LiveServer

    data = bytes(range(256)) * (size // 256)
    server = LiveServer("127.0.0.1", 0)
    best = {"plain": float("inf"), "live": float("inf")}
    try:
        for _ in range(5):
            for key in best:
                w: Any = Writer(io.BytesIO())
                if key == "live":
                    w = server.tee(w)
                w.start()
                sid = w.register_schema("s", "jsonschema", b"{}")
                ch = w.register_channel("/t", "json", sid)
                t0 = time.perf_counter()
                for i in range(n):
                    w.add_message(ch, i, data, i)
                best[key] = min(best[key], (time.perf_counter() - t0) / n * 1e6)
                w.finish()
    finally:
        server.stop()
    return best["plain"], best["live"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="simulated seconds")
    ap.add_argument("--drones", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3, help="runs per configuration")
    ap.add_argument("--net", help="a SUMO net instead of the built-in SwarmCity")
    ap.add_argument("--micro-only", action="store_true", help="only the per-message figure")
    a = ap.parse_args()
    plain_us, live_us = per_message_cost_us()
    print(
        f"per message (2 kB): MCAP write {plain_us:.2f} µs, through the live tee with no viewer "
        f"{live_us:.2f} µs (+{live_us - plain_us:.2f} µs)"
    )
    if a.micro_only:
        return
    common = ["--duration", str(a.duration), "--drones", str(a.drones), "--seed", str(a.seed)]
    if a.net:
        common += ["--net", a.net]
    cases = {"plain": [], "live": ["--live", "127.0.0.1:0"]}
    sim: dict[str, list[float]] = {k: [] for k in cases}
    proc: dict[str, list[float]] = {k: [] for k in cases}
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        run([*common, "--duration", "30", "--out", str(d / "warm.mcap")])  # city + numba caches
        for _ in range(a.repeat):
            for key, extra in cases.items():
                s, w = run([*common, *extra, "--out", str(d / f"{key}.mcap")])
                sim[key].append(s)
                proc[key].append(w)
    print(
        f"{a.duration:g} simulated s, {a.drones} drones, {a.net or 'SwarmCity'}, "
        f"{a.repeat} interleaved runs each; --live with no viewer connected"
    )
    print(f"{'':8s} {'sim min s':>10s} {'sim median s':>13s} {'process median s':>17s}")
    for key in cases:
        print(
            f"{key:8s} {min(sim[key]):10.2f} {statistics.median(sim[key]):13.2f} "
            f"{statistics.median(proc[key]):17.2f}"
        )
    r_min = min(sim["live"]) / min(sim["plain"])
    r_med = statistics.median(sim["live"]) / statistics.median(sim["plain"])
    print(f"live / plain, simulation wall: {r_min:.3f} (min), {r_med:.3f} (median); target <= 1.10")
    print(
        "all runs, sim s: "
        + "; ".join(f"{k} " + ", ".join(f"{v:.2f}" for v in sim[k]) for k in cases)
    )


if __name__ == "__main__":
    main()
