"""SWEEP baseline (spec algorithm.md §13) against metrics.md §7 on a plain rectangle.

One drone per strip, lanes 2·R_f = 20 m apart flown edge to edge (800 m), model PM,
V_n = 5 m/s, ages from swarmcity.ages.AgeTracker at 2 Hz:

- 80 m strip, 4 lanes: closed circuit, E ≈ L_lanes/(L_lanes + L_turns + L_return)
  = 3200/(3200 + 60 + 60) = 0.964;
- 60 m strip, 3 lanes: back and forth, E → 0.75 (revisit intervals 2τ and 2(T_rev − τ)).
"""

from __future__ import annotations

import numpy as np
import pytest

from swarmcity.ages import AgeTracker
from swarmcity.config import from_mapping
from swarmcity.grid import GridGeometry, SearchGrid, footprint_cells
from swarmcity.params import SwarmParams
from swarmcity.swarm import Detections, Swarm, World


def _world(width_m: float, n_bases: int = 1) -> World:
    nx = round(width_m / 2.0)
    grid = SearchGrid.build(
        np.ones((nx, 400), bool), GridGeometry((0.0, 0.0), 2.0, (nx, 400)), 16.0
    )
    bases = np.array([[width_m / 2, 400.0]] * n_bases)
    return World.plain(grid, bases)


def _efficiency(sw: Swarm, t_end_s: float, t_from_s: float) -> float:
    grid = sw.world.grid
    tr = AgeTracker(grid.flyable, np.zeros(grid.fine.shape))
    r_f = sw.params.sensing.footprint_radius_m
    ages = []
    k = 0
    while k * sw.epoch_s <= t_end_s:
        t = k * sw.epoch_s
        sw.epoch(t, Detections.empty())
        tr.observe(t, footprint_cells(grid.fine, sw.true_xy_m[sw.sensing], r_f))
        if t >= t_from_s:
            ages.append(tr.mean_age(t))
        for _ in range(5):
            sw.step()
        k += 1
    return sw.a_min_s / float(np.mean(ages))  # ratio of means (metrics.md §1)


def _swarm(width_m: float, n: int = 1, **over: dict) -> Swarm:
    data = {"battery": {"endurance_s": 1e6}, "avoidance": {"enabled": False}}
    for k, v in over.items():
        data.setdefault(k, {}).update(v)
    w = _world(width_m)
    return Swarm(w, from_mapping(SwarmParams, data), n, "sweep", 1, "environment",
                 initial_age_s=np.zeros(w.grid.fine.shape))  # fmt: skip


def test_sweep_lanes_strips_and_circuit() -> None:
    sw = _swarm(160.0, 2)
    st = sw._strategy
    for a, x0 in enumerate((0.0, 80.0)):
        xs = np.unique(st.paths[a][:, 0])
        np.testing.assert_allclose(xs, x0 + np.array([10.0, 30.0, 50.0, 70.0]))
        assert st.closed[a]
    np.testing.assert_allclose(np.unique(st.paths[0][:, 1]), [0.0, 800.0])
    odd = _swarm(60.0)._strategy
    assert not odd.closed[0] and len(np.unique(odd.paths[0][:, 0])) == 3


def test_closed_circuit_sweep_efficiency() -> None:
    e = _efficiency(_swarm(80.0), 2000.0, 672.0)  # two circuits of 664 s
    expect = 3200.0 / (3200.0 + 60.0 + 60.0)
    assert e == pytest.approx(expect, abs=0.02)


def test_back_and_forth_sweep_efficiency() -> None:
    e = _efficiency(_swarm(60.0), 1904.0, 952.0)  # one up-and-back cycle
    assert e == pytest.approx(0.75, abs=0.04)


def test_sweep_resumes_where_it_left_off() -> None:
    """After a battery exchange the drone flies back to its exit point, then on to the
    waypoint it was heading for (spec §13)."""
    sw = _swarm(80.0, battery={"endurance_s": 400.0, "initial_spread": 0.0})
    st = sw._strategy
    left = None
    for k in range(1600):
        sw.epoch(k * 0.5, Detections.empty())
        for _ in range(5):
            sw.step()
        for e in sw.drain_events():
            if e["type"] == "mode_change" and e["to"] == "RETURN":
                left = (st.resume_m[0].copy(), int(st.index[0]))
            if e["type"] == "battery_exchange":
                assert left is not None
                np.testing.assert_array_equal(sw.goal_m[0], left[0])
                resumed_at = k
        if left is not None and "resumed_at" in locals() and k > resumed_at + 2:
            if np.isnan(st.resume_m[0, 0]):  # exit point reached: heading to the old waypoint
                np.testing.assert_array_equal(sw.goal_m[0], st.paths[0][left[1]])
                assert int(st.index[0]) == left[1]
                return
    pytest.fail("no battery exchange / resume observed")
