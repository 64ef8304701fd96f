"""Strategy registry and baselines (spec §13)."""

from __future__ import annotations

import numpy as np
import pytest
from _plain import plain_world, small_params

from swarmcity.behaviours import BEHAVIOURS
from swarmcity.errors import ConfigError
from swarmcity.strategies import STRATEGIES, make_strategy
from swarmcity.swarm import Detections, Swarm


def test_registries() -> None:
    assert list(BEHAVIOURS) == [
        "surveillance",
        "keep_distance",
        "straight",
        "borders",
        "far_field",
        "random",
    ]
    assert {"bbsva", "random", "sweep", "greedy", "evap", "kn-repel"} <= set(STRATEGIES)
    with pytest.raises(ConfigError, match=r"expected one of .*bbsva.*file\.py:Class"):
        make_strategy("nope")


@pytest.mark.parametrize("name", sorted(STRATEGIES))
def test_every_strategy_flies(name: str) -> None:
    w = plain_world(40, 30)
    sw = Swarm(w, small_params(), 3, name, 4)
    for k in range(60):
        sw.epoch(k * 0.5, Detections.empty())
        for _ in range(5):
            sw.step()
    moves = [e for e in sw.drain_events() if e["type"] == "decision"]
    # the sweep flies whole lanes (metre waypoints), the cell selectors one cell per decision
    assert len(moves) > (3 if name == "sweep" else 10)
    # goals always valid cells, adjacent to the previous goal
    assert np.all(w.grid.valid[sw.goal_cell[:, 0], sw.goal_cell[:, 1]])


def test_greedy_adjusts_layers() -> None:
    p = make_strategy("greedy").adjust_params(small_params())
    assert p.layers.environment.d_p_m2_s == 0.0 and p.behaviours.weights[0] == 1.0
    assert p.layers.max_step_epochs == 1  # the ages every epoch, as before the step period
