"""The design-choice switches of the plain-area ablation (issue 15 item 4; docs/results.md,
Plain-area ablation): each is a validated scenario field whose default leaves behaviour as it
was, and switching it changes behaviour."""

from __future__ import annotations

import numpy as np
import pytest
from _pairs import resolve_coincident
from _plain import plain_world, small_params

from swarmcity.avoidance import AvoidanceParams, exchange_init
from swarmcity.errors import ConfigError
from swarmcity.params import KnowledgeParams
from swarmcity.swarm import Detections, Swarm


def test_initial_maps_is_validated_and_defaults_to_truth() -> None:
    assert KnowledgeParams().initial_maps == "truth"
    with pytest.raises(ConfigError, match="initial_maps"):
        small_params(knowledge={"initial_maps": "zero"})
    with pytest.raises(ConfigError, match="initial_maps"):
        KnowledgeParams(initial_maps="empty")  # type: ignore[arg-type]


def _track(sw: Swarm, n_epochs: int) -> np.ndarray:
    xy = []
    for k in range(n_epochs):
        sw.epoch(k * sw.epoch_s, Detections.empty())
        for _ in range(5):
            sw.step()
        xy.append(sw.true_xy_m.copy())
    return np.asarray(xy)


def test_initial_maps_none_starts_the_maps_at_zero_and_changes_the_flight() -> None:
    w = plain_world(30, 20)
    truth = Swarm(w, small_params(), 3, "bbsva", 5)
    none = Swarm(w, small_params(knowledge={"initial_maps": "none"}), 3, "bbsva", 5)
    phi_t = truth.maps()["environment/P"]
    phi_n = none.maps()["environment/P"]
    valid = phi_t > 0
    # truth: phi(0) = S_P·a(0) with S_P = 1 on the area (spec §5.4); none: nothing known
    assert valid.any()
    np.testing.assert_allclose(phi_t[valid], truth.initial_age_s.reshape(phi_t.shape)[valid])
    assert not phi_n.any()
    # the metrics' a(0) is the same draw in both (only the swarm's knowledge differs)
    np.testing.assert_array_equal(truth.initial_age_s, none.initial_age_s)
    a, b = _track(truth, 80), _track(none, 80)
    assert np.abs(a - b).max() > 1.0  # different decisions, so different flights (m)


def test_t_c_beyond_the_mission_means_no_redecision() -> None:
    """no-redecide: with T_c longer than the mission the coincident-goal timer never fires
    (spec §8.3 rule 2); with the default T_c = 1 s the higher id decides again."""
    goal = np.array([[4, 2], [4, 2]])
    exch = np.full((2, 2), -1)
    received = np.ones((2, 2), bool)
    fired = {}
    for t_c in (1.0, 1e6):
        ap = AvoidanceParams(t_c_s=t_c)
        ex = exchange_init(2)
        fired[t_c] = False
        for k in range(20):  # 10 s of epochs with the goals coinciding
            co = resolve_coincident(goal, goal, exch, received, ex, np.ones(2, bool), k * 0.5, ap)
            ex = co.state
            fired[t_c] |= bool(co.redecide.any())
    assert fired[1.0] and not fired[1e6]
