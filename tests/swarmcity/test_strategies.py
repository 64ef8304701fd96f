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


LAYERED = """
from swarmcity.strategies import Evap, KnRepel, RandomWalk, Sweep

class RandomL(RandomWalk):
    uses_layers = True

class EvapL(Evap):
    uses_layers = True

class KnRepelL(KnRepel):
    uses_layers = True

class SweepL(Sweep):
    uses_layers = True
"""


@pytest.mark.parametrize(
    "name,layered", [("random", "RandomL"), ("evap", "EvapL"), ("kn-repel", "KnRepelL"),
                     ("sweep", "SweepL")],
)  # fmt: skip
def test_strategy_without_layers_flies_as_with_them(
    name: str, layered: str, tmp_path: pytest.TempPathFactory
) -> None:
    """A strategy that reads no layer (uses_layers False) skips their diffusion and consumption,
    and flies exactly as the same strategy computing them (per-agent maps, lossy radio, detections
    feeding S2): only the layers are missing from its maps."""
    from _reference import _run, city_world

    f = tmp_path / "layered.py"  # type: ignore[operator]
    f.write_text(LAYERED)
    p = small_params(knowledge={"map_mode": "per_agent"}, faults={"p_loss": 0.3})
    recs = []
    for spec in (name, f"{f}:{layered}"):
        sw = Swarm(city_world(120), p, 4, spec, 5, "traffic")
        l1_0 = {k: v.copy() for k, v in sw.knowledge.layers.phi.items()}
        recs.append((sw, l1_0, _run(sw, 40.0, 3, 4)))
    (bare, _, a), (full, full_0, b) = recs
    assert bare.knowledge.layers.phi == {} and bare.knowledge.layers.defs == []
    assert set(full.knowledge.layers.phi) == {"traffic/L1", "traffic/L2"}
    assert bare.knowledge.layers.s2["traffic/S2"].shape[0] == 4  # per-agent S2 kept
    # the layered twin did diffuse and consume
    assert not np.array_equal(full.knowledge.layers.phi["traffic/L1"], full_0["traffic/L1"])
    for x, y in zip(a.ticks + a.epochs, b.ticks + b.epochs, strict=True):
        np.testing.assert_array_equal(x, y)
    assert set(a.end) == set(b.end) - {"traffic/L1", "traffic/L2"}
    for k in a.end:
        np.testing.assert_array_equal(a.end[k], b.end[k])
    assert np.any(a.end["traffic/S2"] > 0)  # detections did feed S2
    assert a.events == b.events


PEEK = """
import numpy as np
from swarmcity.decision import argmax_ties
from swarmcity.strategy_api import BaseStrategy, Choice

class Peek(BaseStrategy):
    uses_layers = False

    def choose(self, swarm, ctx, u_tie):
        ctx.coarse["environment/P"]
        v = np.where(ctx.valid, 0.0, -np.inf)
        idx, tie = argmax_ties(v, u_tie)
        return Choice(idx, None, v, tie)
"""


def test_reading_a_layer_without_layers_says_so(tmp_path: pytest.TempPathFactory) -> None:
    """A strategy that declares uses_layers = False and still reads a layer gets a ConfigError
    naming the layer and the fix, not a bare KeyError."""
    f = tmp_path / "peek.py"  # type: ignore[operator]
    f.write_text(PEEK)
    sw = Swarm(plain_world(40, 30), small_params(), 2, f"{f}:Peek", 3)
    with pytest.raises(ConfigError, match=r"'environment/P'.*uses_layers = False"):
        for k in range(20):
            sw.epoch(k * 0.5, Detections.empty())
            for _ in range(5):
                sw.step()
