"""Cost of one simulated second of the swarm on the 800 x 800 m city grid (400 x 400 cells).

Prints wall time per simulated second split into pheromone update (epoch: messages + maps),
decisions, and dynamics (path tracking + PM; avoidance is not wired yet and reads 0), for
10 drones with shared and per-agent maps, and 100 drones (shared). Synthetic road mask: a
Manhattan grid of 12 m roads every 100 m. Run: ``.venv/bin/python benchmarks/bench_swarm.py``.
"""

from __future__ import annotations

import time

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


def bench(n: int, mode: str, tasks: str, seconds: float) -> dict[str, float]:
    """Wall seconds per simulated second, by part."""
    p = from_mapping(SwarmParams, {"knowledge": {"map_mode": mode}})
    sw = Swarm(city_world(), p, n, "bbsva", 1, tasks)
    t_epoch = t_dec = t_dyn = 0.0
    orig = sw._decide

    def timed(agents: np.ndarray) -> None:
        nonlocal t_dec
        t0 = time.perf_counter()
        orig(agents)
        t_dec += time.perf_counter() - t0

    sw._decide = timed  # type: ignore[method-assign]
    sw.epoch(0.0, Detections.empty())  # warm-up (JIT)
    k = 1
    while k * sw.epoch_s <= seconds:
        t0 = time.perf_counter()
        sw.epoch(k * sw.epoch_s, Detections.empty())
        t_epoch += time.perf_counter() - t0
        t0 = time.perf_counter()
        for _ in range(5):
            sw.step()
        t_dyn += time.perf_counter() - t0
        k += 1
    sim = (k - 1) * sw.epoch_s
    return {
        "pheromone+messages": t_epoch / sim,
        "decisions": t_dec / sim,
        "dynamics": (t_dyn - t_dec) / sim,
        "avoidance": 0.0,
        "total": (t_epoch + t_dyn) / sim,
    }


def main() -> None:
    cases = [
        (10, "shared", "environment", 60.0),
        (10, "shared", "traffic", 60.0),
        (10, "per_agent", "environment", 20.0),
        (100, "shared", "environment", 20.0),
    ]
    for n, mode, tasks, sec in cases:
        r = bench(n, mode, tasks, sec)
        parts = "  ".join(f"{k} {v * 1e3:7.2f} ms" for k, v in r.items())
        print(
            f"N={n:3d} {mode:9s} {tasks:11s} per simulated s: {parts}"
            f"  -> 1 h = {r['total'] * 3600:6.1f} s"
        )


if __name__ == "__main__":
    main()
