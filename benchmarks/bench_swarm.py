"""Cost of one simulated second of the swarm on the 800 x 800 m city grid (400 x 400 cells).

Prints wall time per simulated second split into epoch work (messages + maps + goal exchange),
decisions, avoidance (forecast + virtual force, per tick) and the rest of the dynamics (tracking,
vehicle model, battery), for 10 drones with shared and per-agent maps and 100 drones (shared),
and the cost of one simulated hour. Synthetic road mask: a Manhattan grid of 12 m roads every
100 m; the full swarm (model PM, avoidance, batteries). Run:
``.venv/bin/python benchmarks/bench_swarm.py [--quick]``.

Measured (2-core dev box, s per simulated hour, before -> after the sparse-mask / in-place
FTCS / fast-path work): 10 shared environment 43 -> 18, traffic 58 -> 21, 10 per-agent 153 ->
42, 100 shared 240 -> 139, 100 per-agent 1871 -> 740.

Fused tick (swarmcity/ticks.py) + fused BB-SvA scorer (swarmcity/decision.py fused_kernel), same box
with other jobs running (load ~3), b8869c2 -> now, s per simulated hour [ms per simulated s:
epoch / decisions / avoidance / dynamics]: 10 shared environment 17.7 -> 8.1 [1.61/1.05/
0.23/2.03 -> 1.44/0.43/0.20/0.18], 10 shared traffic 22.3 -> 11.2 [2.26/1.34/0.45/2.15 ->
2.09/0.45/0.38/0.19], 10 per-agent 50.5 -> 33.4, 100 shared 152.6 -> 118.4, 100 per-agent
1011 -> 712. The FTCS kernel (~1.1 ms per simulated s for two 400 x 400 layers) is now half
of the traffic case. A row-chunk parallel FTCS (removed since) helped only on an idle machine;
under load it made every case several times slower.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from swarmcity.config import from_mapping
from swarmcity.grid import GridGeometry, SearchGrid
from swarmcity.params import SwarmParams
from swarmcity.swarm import Detections, Swarm, World


def city_world() -> World:
    """800 x 800 m, dl = 2 m, l_s = 16 m, Manhattan road mask, 5 bases."""
    geom = GridGeometry((0.0, 0.0), 2.0, (400, 400))
    grid = SearchGrid.build(np.ones((400, 400), bool), geom, 16.0)
    xs = (np.arange(400) + 0.5) * 2.0
    on = (xs % 100.0) < 12.0
    road = on[:, None] | on[None, :]
    bases = np.array([[200, 200], [600, 200], [200, 600], [600, 600], [400, 400]], float)
    return World(grid, road, road.copy(), bases)


def _timed(obj: Any, name: str, acc: dict[str, float], key: str) -> None:
    orig: Callable[..., Any] = getattr(obj, name)

    def wrapper(*a: Any, **k: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return orig(*a, **k)
        finally:
            acc[key] += time.perf_counter() - t0

    setattr(obj, name, wrapper)


def bench(
    n: int, mode: str, tasks: str, seconds: float, avoidance: bool = True
) -> dict[str, float]:
    """Wall seconds per simulated second, by part."""
    p = from_mapping(
        SwarmParams, {"knowledge": {"map_mode": mode}, "avoidance": {"enabled": avoidance}}
    )
    sw = Swarm(city_world(), p, n, "bbsva", 1, tasks)
    acc = {"decisions": 0.0, "avoidance": 0.0}
    _timed(sw, "_decide", acc, "decisions")
    _timed(sw, "_avoid", acc, "avoidance")
    sw.epoch(0.0, Detections.empty())  # warm-up (JIT)
    for _ in range(5):
        sw.step()
    acc.update(dict.fromkeys(acc, 0.0))
    t_epoch = t_dyn = 0.0
    k = 1
    while k * sw.epoch_s <= seconds:
        d0 = acc["decisions"]
        t0 = time.perf_counter()
        sw.epoch(k * sw.epoch_s, Detections.empty())
        t_epoch += time.perf_counter() - t0 - (acc["decisions"] - d0)
        d0, a0 = acc["decisions"], acc["avoidance"]
        t0 = time.perf_counter()
        for _ in range(5):
            sw.step()
        t_dyn += time.perf_counter() - t0 - (acc["decisions"] - d0) - (acc["avoidance"] - a0)
        k += 1
    sim = (k - 1) * sw.epoch_s
    total = t_epoch + t_dyn + acc["avoidance"] + acc["decisions"]
    return {
        "epoch(maps+msgs)": t_epoch / sim,
        "decisions": acc["decisions"] / sim,
        "avoidance": acc["avoidance"] / sim,
        "dynamics": t_dyn / sim,
        "total": total / sim,
    }


def main() -> None:
    quick = "--quick" in sys.argv
    f = 0.25 if quick else 1.0
    cases = [
        (10, "shared", "environment", 120.0 * f, True),
        (10, "shared", "environment", 120.0 * f, False),
        (10, "shared", "traffic", 120.0 * f, True),
        (10, "per_agent", "environment", 40.0 * f, True),
        (100, "shared", "environment", 40.0 * f, True),
        (100, "per_agent", "environment", 10.0 * f, True),
    ]
    for n, mode, tasks, sec, avoid in cases:
        r = bench(n, mode, tasks, sec, avoid)
        parts = "  ".join(f"{k} {v * 1e3:6.2f}" for k, v in r.items())
        print(
            f"N={n:3d} {mode:9s} {tasks:11s} avoid={'on ' if avoid else 'off'} "
            f"ms per simulated s: {parts}  -> 1 h = {r['total'] * 3600:6.1f} s",
            flush=True,
        )


if __name__ == "__main__":
    main()
