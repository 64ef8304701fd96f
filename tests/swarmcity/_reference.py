"""Fixed scenarios whose full records (trajectories, modes, goals, maps, events) test determinism.

``test_determinism.py`` runs each scenario twice in the same process and compares the two
records exactly. Nothing recorded on one machine is stored: the records are computed in the test.
"""

from __future__ import annotations

from dataclasses import dataclass, field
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


#: Simulated seconds of every scenario (battery returns and exchanges happen within it).
SECONDS = 150.0


@dataclass
class Record:
    """Everything a run produced: per tick true positions (N, 2) and modes (N,); per epoch goal
    cells (N, 2); at the end the maps, charges, velocities and every event."""

    ticks: list[np.ndarray] = field(default_factory=list)
    epochs: list[np.ndarray] = field(default_factory=list)
    end: dict[str, np.ndarray] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)

    def update(self, target: list[np.ndarray], a: np.ndarray) -> None:
        target.append(np.array(a, copy=True))


def _run(sw: Swarm, seconds: float, det_seed: int, n_det: int) -> Record:
    """Run ``seconds`` with random detections; the record of the trajectory, goals, modes, maps."""
    h = Record()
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
            h.update(h.ticks, sw.true_xy_m)
            h.update(h.ticks, sw.mode)
        h.update(h.epochs, sw.goal_cell)
        k += 1
    h.end = {name: m.copy() for name, m in sorted(sw.maps().items())}
    h.end["charge"] = sw.charge.copy()
    h.end["vel_m_s"] = sw.vel_m_s.copy()
    h.events = sw.drain_events()
    return h


def scenario(name: str) -> Record:
    """Record of the named fixed scenario (see SCENARIOS)."""
    return SCENARIOS[name]()


def _city_traffic() -> Record:
    """The benchmark case: 10 drones, traffic, shared map, PM (800 x 800 m)."""
    p = from_mapping(SwarmParams, {"knowledge": {"map_mode": "shared"}})
    sw = Swarm(city_world(), p, 10, "bbsva", 7, "traffic")
    return _run(sw, SECONDS, 11, 4)


def _city_small_mixed() -> Record:
    """400 x 400 m, 8 drones, mixed tasks, per-agent maps with loss, position errors, model Bn,
    short endurance (returns, queues, exchanges)."""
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
    return _run(sw, SECONDS, 5, 6)


def _baseline(strategy: str, model: str = "PM") -> Any:
    def run() -> Record:
        p = small_params(battery={"endurance_s": 150.0}, vehicle={"model": model})
        sw = Swarm(plain_world(60, 40), p, 6, strategy, 9, "environment")
        return _run(sw, SECONDS, 1, 0)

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
