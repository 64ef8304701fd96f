"""The clock's tick arithmetic and the camera sensor."""

from __future__ import annotations

import numpy as np
import pytest

from bridge.cosim.clock import Clock
from bridge.cosim.sensors import camera_hits
from swarmcity.errors import ConfigError


def test_epoch_times_are_exact_integers_of_nanoseconds() -> None:
    clock = Clock(control_dt_s=0.1, epoch_s=0.5, sumo_step_s=0.5, duration_s=3600.0)
    assert clock.ticks_per_epoch == 5
    assert clock.n_epochs == 7200
    assert clock.epoch_time_ns(7199) == 3_599_500_000_000
    assert clock.epoch_time_s(3) == 1.5


@pytest.mark.parametrize(
    ("dt", "epoch", "sumo", "field"),
    [(0.3, 0.5, 0.5, "swarm.radio.period_s"), (0.1, 0.5, 0.2, "traffic.step_s")],
)
def test_incompatible_periods_are_refused(dt: float, epoch: float, sumo: float, field: str) -> None:
    with pytest.raises(ConfigError) as info:
        Clock(control_dt_s=dt, epoch_s=epoch, sumo_step_s=sumo, duration_s=10.0)
    assert info.value.field == field  # the scenario field that sets the period (clock.FIELDS)


def test_a_smaller_sumo_step_is_allowed() -> None:
    assert Clock(0.1, 0.5, 0.1, 10.0).ticks_per_epoch == 5


def test_camera_sees_exactly_the_objects_in_the_footprint() -> None:
    rng = np.random.default_rng(0)
    drones = np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0]])
    sensing = np.array([True, True, False])
    objs = np.array([[3.0, 4.0], [10.0, 0.0], [10.01, 0.0], [95.0, 0.0], [200.0, 0.0]])
    hits = camera_hits(drones, sensing, objs, 10.0, 1.0, rng)
    assert list(zip(hits.drone.tolist(), hits.obj.tolist(), strict=True)) == [
        (0, 0),
        (0, 1),
        (1, 3),
    ]


def test_detection_probability_thins_hits() -> None:
    rng = np.random.default_rng(1)
    drones = np.zeros((1, 2))
    objs = rng.uniform(-5, 5, size=(4000, 2))
    hits = camera_hits(drones, np.array([True]), objs, 10.0, 0.3, rng)
    assert 0.27 < len(hits) / 4000 < 0.33


def test_camera_hits_equal_the_all_pairs_distance_test() -> None:
    """Many drones and objects (some on the footprint's edge, some drones not sensing), with
    and without thinning: the pairs are those of the whole-array test |d|^2 <= R_f^2 (and one
    uniform draw per sensing drone and object, row-major, below p_det), in drone-then-object
    order."""
    rng = np.random.default_rng(7)
    drones = rng.uniform(0, 200, (40, 2))
    sensing = rng.random(40) < 0.8
    objs = np.concatenate([rng.uniform(0, 200, (600, 2)), drones[:5] + np.array([10.0, 0.0])])
    for p_det in (1.0, 0.6):
        idx = np.flatnonzero(sensing)
        d = drones[idx, None, :] - objs[None, :, :]
        inside = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] <= 100.0
        if p_det < 1.0:
            inside &= np.random.default_rng(3).random(inside.shape) < p_det
        di, oj = np.nonzero(inside)
        hits = camera_hits(drones, sensing, objs, 10.0, p_det, np.random.default_rng(3))
        assert hits.drone.tolist() == idx[di].tolist() and hits.obj.tolist() == oj.tolist()
        assert len(hits) > 20
