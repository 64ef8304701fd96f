"""The battery formulas of spec §9, worked by hand, through the one implementation
(``swarmcity.energy``, run by ``battery.battery_step``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmcity import energy
from swarmcity.battery import BatteryParams, BatteryState, battery_step
from swarmcity.modes import Mode

V_N = 5.0
BASES = np.array([[200.0, 200.0], [600.0, 200.0]])


def _state(charge: list[float], target: list[int], queue_t: list[float], timer: list[float]):
    return BatteryState(
        np.array(charge, float), np.array(target, np.int64), np.array(queue_t), np.array(timer)
    )


def _step(mode: list[int], st: BatteryState, pos: list[list[float]], p: BatteryParams,
          dt: float = 0.1, t: float = 10.0, speed=0.0, dpsi=0.0):  # fmt: skip
    n = len(mode)
    return battery_step(
        np.array(mode, np.int8), st, np.array(pos, float), np.full(n, speed), np.full(n, dpsi),
        t, dt, BASES, V_N, p,
    )  # fmt: skip


def test_time_model_drain() -> None:
    """de = −dt/T_end while airborne: 0.1/1200 = 1/12000 per tick; LANDED draws nothing."""
    p = BatteryParams()
    assert energy.energy_use_time(0.1, 1200.0) == 0.1 / 1200.0
    up = _step([Mode.SURVEY, Mode.LANDED], _state([0.9, 0.5], [-1, 0], [np.inf] * 2, [0, 30.0]),
               [[400.0, 400.0], [200.0, 200.0]], p)  # fmt: skip
    assert up.state.charge[0] == pytest.approx(0.9 - 1 / 12000, rel=1e-15)
    assert up.state.charge[1] == 0.5


def test_model_a_drain() -> None:
    """Excerpt Eqs. 12.16-12.18: E_max = α_Ed·V_n·T_end = 0.1·5·1200 = 600. Hovering at
    |v| = 2 m/s costs cruise power: d = max(2, 5)·1 s = 5 m; a quarter turn costs
    0.3·(π/2)/π = 0.15; use = (0.1·5 + 0.15)/600 = 0.65/600."""
    assert energy.energy_use_model_a(2.0, math.pi / 2, 1.0, V_N, 0.1, 0.3, 600.0) == (
        pytest.approx(0.65 / 600, rel=1e-15)
    )
    # faster than V_n: d = 8 m, no turn: 0.8/600
    assert energy.energy_use_model_a(8.0, 0.0, 1.0, V_N, 0.1, 0.3, 600.0) == pytest.approx(
        0.8 / 600, rel=1e-15
    )
    p = BatteryParams(model="model_a")
    up = _step([Mode.SURVEY], _state([0.9], [-1], [np.inf], [0.0]), [[400.0, 400.0]], p,
               dt=1.0, speed=2.0, dpsi=math.pi / 2)  # fmt: skip
    assert up.state.charge[0] == pytest.approx(0.9 - 0.65 / 600, rel=1e-14)


def test_return_trigger_at_the_threshold() -> None:
    """At (200, 300) the nearest base is 100 m away: the trigger needs e·T_end ≤ 60 + 1.2·100/5
    = 84 s, e ≤ 0.07 after this tick's drain (1/12000)."""
    assert energy.nearest_base_m(200.0, 300.0, BASES) == 100.0
    assert energy.return_due(0.0699, 100.0, 1200.0, 60.0, 1.2, V_N)  # 83.88 s <= 84 s
    assert not energy.return_due(0.0701, 100.0, 1200.0, 60.0, 1.2, V_N)
    p = BatteryParams()
    pos = [[200.0, 300.0]] * 2
    e0 = 0.07 + 1 / 12000
    up = _step([Mode.SURVEY] * 2, _state([e0 - 1e-9, e0 + 1e-9], [-1, -1], [np.inf] * 2, [0, 0]),
               pos, p)  # fmt: skip
    assert up.started_return.tolist() == [True, False]
    assert up.mode.tolist() == [Mode.RETURN, Mode.SURVEY]
    assert up.state.target_base.tolist() == [0, -1]  # the nearest base


def test_ring_arrival_landing_exchange_and_depletion() -> None:
    """RETURN within the 15 m ring -> QUEUED at t; the queue head within 1 m of a free pad ->
    LANDED with the 60 s timer; LANDED with 0.05 s left -> after 0.1 s charge 1 and SURVEY
    (take-off 0 s), resumed from its base; airborne below one tick of energy -> LOST, e = 0."""
    p = BatteryParams()
    st = _state([0.5, 0.5, 0.2, 1e-5], [0, 1, 0, -1], [np.inf, 3.0, np.inf, np.inf],
                [0.0, 0.0, 0.05, 0.0])  # fmt: skip
    pos = [[200.0, 214.0], [600.5, 200.0], [200.0, 200.0], [400.0, 400.0]]
    up = _step([Mode.RETURN, Mode.QUEUED, Mode.LANDED, Mode.SURVEY], st, pos, p, t=10.0)
    assert up.mode.tolist() == [Mode.QUEUED, Mode.LANDED, Mode.SURVEY, Mode.LOST]
    assert up.state.queue_t_s[0] == 10.0 and up.queued.tolist() == [True, False, False, False]
    assert up.state.timer_s[1] == 60.0 and up.landed[1]
    assert up.state.charge[2] == 1.0 and up.resumed[2] and up.resumed_base[2] == 0
    assert up.state.target_base[2] == -1
    assert up.lost[3] and up.state.charge[3] == 0.0


def test_one_pad_first_come_first_served() -> None:
    """Two QUEUED agents within 1 m of pad 0: the one queued first (t = 2 s) lands; a pad with
    an agent LANDED on it takes nobody."""
    p = BatteryParams()
    st = _state([0.5, 0.5], [0, 0], [5.0, 2.0], [0.0, 0.0])
    up = _step([Mode.QUEUED, Mode.QUEUED], st, [[200.0, 200.5], [200.5, 200.0]], p)
    assert up.landed.tolist() == [False, True]
    st = _state([0.5, 0.5], [0, 0], [2.0, np.inf], [0.0, 30.0])
    up = _step([Mode.QUEUED, Mode.LANDED], st, [[200.0, 200.5], [200.0, 200.0]], p)
    assert not up.landed[0] and up.mode[0] == Mode.QUEUED
