"""Fixed scenarios whose end-state checksums pin the swarm's results bit for bit.

The reference digests in ``test_bit_identity.py`` were recorded from the implementation before
the speed-up work (commit b8869c2); any change that alters a trajectory, a decision, a mode
history or a map bit changes them.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
from _plain import plain_world, small_params

from swarmcity.config import from_mapping
from swarmcity.grid import GridGeometry, SearchGrid
from swarmcity.params import SwarmParams
from swarmcity.swarm import Detections, Swarm, World


def city_world(n_cells: int = 400) -> World:
    """n_cells x n_cells fine cells of 2 m, l_s = 16 m, Manhattan road mask, 5 bases."""
    geom = GridGeometry((0.0, 0.0), 2.0, (n_cells, n_cells))
    grid = SearchGrid.build(np.ones((n_cells, n_cells), bool), geom, 16.0)
    xs = (np.arange(n_cells) + 0.5) * 2.0
    on = (xs % 100.0) < 12.0
    road = on[:, None] | on[None, :]
    s = n_cells * 2.0 / 800.0
    bases = s * np.array([[200, 200], [600, 200], [200, 600], [600, 600], [400, 400]], float)
    return World(grid, road, road.copy(), bases)


def _run(sw: Swarm, seconds: float, det_seed: int, n_det: int) -> str:
    """Run ``seconds`` with random detections; sha256 of the trajectory, goals, modes, maps."""
    h = hashlib.sha256()
    rng = np.random.default_rng(det_seed)
    n = sw.n_drones
    k = 0
    while k * sw.epoch_s < seconds - 1e-9:
        det = Detections(
            rng.integers(0, n, n_det),
            rng.integers(0, 2, n_det).astype(np.int8),
            rng.uniform(-8.0, 8.0, (n_det, 2)),
        )
        sw.epoch(k * sw.epoch_s, det)
        for _ in range(round(sw.epoch_s / sw.control_dt_s)):
            sw.step()
            h.update(np.ascontiguousarray(sw.true_xy_m).tobytes())
            h.update(sw.mode.astype(np.int8).tobytes())
        h.update(np.ascontiguousarray(sw.goal_cell, dtype=np.int64).tobytes())
        k += 1
    for name, m in sorted(sw.maps().items()):
        h.update(name.encode())
        h.update(np.ascontiguousarray(m).tobytes())
    h.update(np.ascontiguousarray(sw.charge).tobytes())
    h.update(np.ascontiguousarray(sw.vel_m_s).tobytes())
    ev = sw.drain_events()
    h.update(repr(ev).encode())
    return h.hexdigest()


def scenario(name: str) -> str:
    """Digest of the named fixed scenario (see SCENARIOS)."""
    return SCENARIOS[name]()


def _city_traffic() -> str:
    """The benchmark case: 10 drones, traffic, shared map, PM, 300 s (800 x 800 m)."""
    p = from_mapping(SwarmParams, {"knowledge": {"map_mode": "shared"}})
    sw = Swarm(city_world(), p, 10, "bbsva", 7, "traffic")
    return _run(sw, 300.0, 11, 4)


def _city_small_mixed() -> str:
    """400 x 400 m, 8 drones, mixed tasks, per-agent maps with loss, position errors, model Bn,
    short endurance (returns, queues, exchanges), 300 s."""
    p = from_mapping(
        SwarmParams,
        {
            "knowledge": {"map_mode": "per_agent"},
            "faults": {"p_loss": 0.1, "sigma_pos_m": 1.0, "tau_pos_s": 2.0},
            "vehicle": {"model": "Bn"},
            "battery": {"endurance_s": 250.0},
        },
    )
    tasks = ["traffic", "environment", "pedestrians", "traffic"] * 2
    sw = Swarm(city_world(200), p, 8, "bbsva", 3, tasks)
    return _run(sw, 300.0, 5, 6)


def _baseline(strategy: str, model: str = "PM") -> Any:
    def run() -> str:
        p = small_params(battery={"endurance_s": 150.0}, vehicle={"model": model})
        sw = Swarm(plain_world(60, 40), p, 6, strategy, 9, "environment")
        return _run(sw, 300.0, 1, 0)

    return run


SCENARIOS = {
    "city_traffic": _city_traffic,
    "city_small_mixed": _city_small_mixed,
    "bbsva_A": _baseline("bbsva", "A"),
    "bbsva_C": _baseline("bbsva", "C"),
    "random": _baseline("random"),
    "greedy": _baseline("greedy"),
    "evap": _baseline("evap"),
    "kn-repel": _baseline("kn-repel"),
}

if __name__ == "__main__":
    import time

    for k in SCENARIOS:
        t0 = time.perf_counter()
        print(f'    "{k}": "{scenario(k)}",  # {time.perf_counter() - t0:.1f} s', flush=True)
