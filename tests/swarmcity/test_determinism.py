"""The same seed twice in the same process gives the same run (spec §10 "Reproducible").

Each fixed scenario of ``_reference.py`` (150 s: PM, A, C, Bn with losses and position errors,
battery returns and exchanges, every strategy) is run twice; the true positions and modes at
every tick, the goal cells at every epoch, the maps, charges, velocities and every event must be
equal exactly. Both runs are computed here, on this machine: no digest is stored.
A different seed must give a different run (the record is sensitive to the seed).
"""

from __future__ import annotations

import numpy as np
import pytest
from _reference import SCENARIOS, Record, scenario


def _assert_equal(a: Record, b: Record) -> None:
    assert len(a.ticks) == len(b.ticks) and len(a.epochs) == len(b.epochs)
    for x, y in zip(a.ticks + a.epochs, b.ticks + b.epochs, strict=True):
        np.testing.assert_array_equal(x, y)
    assert a.end.keys() == b.end.keys()
    for k in a.end:
        np.testing.assert_array_equal(a.end[k], b.end[k], err_msg=k)
    assert a.events == b.events


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_same_seed_same_run(name: str) -> None:
    first = scenario(name)
    kinds = {e["type"] for e in first.events}
    assert "decision" in kinds
    if name != "city_traffic":  # short endurance: the battery logic is exercised
        assert "battery_exchange" in kinds, kinds
    _assert_equal(first, scenario(name))


def test_other_seed_other_run() -> None:
    from _plain import plain_world, small_params

    from swarmcity.swarm import Detections, Swarm

    def run(seed: int) -> np.ndarray:
        sw = Swarm(plain_world(60, 40), small_params(), 6, "bbsva", seed, "environment")
        for k in range(40):
            sw.epoch(k * sw.epoch_s, Detections.empty())
            for _ in range(5):
                sw.step()
        return sw.true_xy_m.copy()

    assert not np.array_equal(run(1), run(2))
    np.testing.assert_array_equal(run(1), run(1))
