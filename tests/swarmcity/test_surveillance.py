"""Plain-area surveillance check (spec task brief; metrics.md §7 ordering): BB-SvA beats random
walk clearly and EVAP on every seed.

140 x 70 m, 5 drones, V_n = 2.5 m/s, R_f = 7 m, model PM, 600 s, 5 seeds, full swarm (avoidance,
goal exchange, batteries); E = a_min / mean age over [5 a_min, 600 s] (metrics.md §1).

Margins: with the goal-cell exchange of spec §8.3 wired in (shared by every strategy, §13), the
coincident-goal rule stops EVAP agents from trailing each other and EVAP rises from ~0.25 to
~0.6, so the EVAP margin is 10 % on the mean (was 50 % without §8.3); BB-SvA ~0.71.
"""

from __future__ import annotations

import numpy as np
from _plain import plain_world, small_params

from swarmcity.ages import AgeTracker
from swarmcity.grid import footprint_cells
from swarmcity.swarm import Detections, Swarm


def run_efficiency(strategy: str, seed: int, t_end_s: float = 600.0) -> float:
    """E of one run (ratio of means after the burn-in)."""
    world = plain_world()
    sw = Swarm(world, small_params(), 5, strategy, seed)
    tracker = AgeTracker(world.grid.flyable, sw.initial_age_s)
    ages = []
    k = 0
    while k * sw.epoch_s < t_end_s:
        t = k * sw.epoch_s
        sw.epoch(t, Detections.empty())
        tracker.observe(t, footprint_cells(world.grid.fine, sw.true_xy_m[sw.sensing], 7.0))
        if t >= 5 * sw.a_min_s:
            ages.append(tracker.mean_age(t))
        for _ in range(round(sw.epoch_s / sw.control_dt_s)):
            sw.step()
        k += 1
    return sw.a_min_s / float(np.mean(ages))


def test_bbsva_beats_random_and_evap() -> None:
    seeds = range(5)
    e = {s: [run_efficiency(s, i) for i in seeds] for s in ("bbsva", "random", "evap")}
    print({k: [round(x, 3) for x in v] for k, v in e.items()})
    assert np.mean(e["bbsva"]) > 1.5 * np.mean(e["random"])
    assert np.mean(e["bbsva"]) > 1.1 * np.mean(e["evap"])
    assert min(e["bbsva"]) > max(max(e["random"]), max(e["evap"]))
