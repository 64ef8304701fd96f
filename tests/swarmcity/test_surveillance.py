"""Plain-area surveillance check (spec task brief; metrics.md §7 ordering): BB-SvA beats random
walk clearly and EVAP on every seed.

140 x 70 m, 5 drones, V_n = 2.5 m/s, R_f = 7 m, model PM, 600 s, 5 seeds, full swarm (avoidance,
goal exchange, batteries); E = a_min / mean age over [5 a_min, 600 s] (metrics.md §1).

Checks: random walk as before (1.5 x on the mean, and BB-SvA's worst seed above random's best).
EVAP (which the goal-cell exchange of spec §8.3 made much better, ~0.6 vs BB-SvA ~0.71) is
compared by a paired test that is not tuned to the result: BB-SvA beats EVAP on every seed and
the 95 % t-interval of the paired differences (BB-SvA - EVAP, same seed) lies above 0.
"""

from __future__ import annotations

import numpy as np
from _plain import plain_world, small_params
from scipy import stats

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


def paired_t_interval(diff: list[float], level: float = 0.95) -> tuple[float, float]:
    """Two-sided t-interval (level) of the mean of paired differences (n - 1 dof)."""
    d = np.asarray(diff, dtype=np.float64)
    half = stats.t.ppf(0.5 + level / 2, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
    return float(d.mean() - half), float(d.mean() + half)


def test_bbsva_beats_random_and_evap() -> None:
    seeds = range(5)
    e = {s: [run_efficiency(s, i) for i in seeds] for s in ("bbsva", "random", "evap")}
    diff = [b - v for b, v in zip(e["bbsva"], e["evap"], strict=True)]
    lo, hi = paired_t_interval(diff)
    for i in seeds:
        print(
            f"seed {i}: bbsva {e['bbsva'][i]:.3f}  random {e['random'][i]:.3f}  "
            f"evap {e['evap'][i]:.3f}  bbsva-evap {diff[i]:+.3f}"
        )
    print(f"bbsva - evap: mean {np.mean(diff):+.3f}, 95 % t-interval [{lo:+.3f}, {hi:+.3f}]")
    assert np.mean(e["bbsva"]) > 1.5 * np.mean(e["random"])
    assert min(e["bbsva"]) > max(max(e["random"]), max(e["evap"]))
    # paired, not tuned to the result: better on every seed, and the 95 % t-interval of the
    # paired differences lies above 0
    assert all(d > 0 for d in diff)
    assert lo > 0
