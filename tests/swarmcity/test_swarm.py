"""Swarm orchestrator: contract, shared vs per-agent maps (spec §6.5), events."""

from __future__ import annotations

import numpy as np
import pytest
from _plain import plain_world, small_params

from swarmcity.modes import Mode
from swarmcity.swarm import Detections, Swarm


def _run(sw: Swarm, n_epochs: int, det: bool = False) -> list[dict[str, np.ndarray]]:
    snaps = []
    rng = np.random.default_rng(9)
    for k in range(n_epochs):
        d = Detections.empty()
        if det and k % 3 == 0:
            kk = 4
            d = Detections(
                rng.integers(0, sw.n_drones, kk),
                rng.integers(0, 2, kk).astype(np.int8),
                rng.normal(0, 3.0, (kk, 2)),
            )
        sw.epoch(k * sw.epoch_s, d)
        snaps.append({**{k2: v.copy() for k2, v in sw.maps().items()}, "xy": sw.true_xy_m.copy()})
        for _ in range(5):
            sw.step()
    return snaps


@pytest.mark.parametrize(
    "tasks", ["environment", ["traffic", "pedestrians", "environment", "traffic"]]
)
def test_shared_equals_per_agent(tasks: object) -> None:
    w = plain_world(40, 30)
    road = np.zeros(w.grid.fine.shape, bool)
    road[:, 10:14] = True
    w = type(w)(w.grid, road, road.copy(), w.bases_xy_m)
    kw = {"sigma_pos_m": 1.0}
    a = Swarm(w, small_params(knowledge={"map_mode": "shared"}, faults=kw), 4, "bbsva", 11, tasks)
    b = Swarm(
        w, small_params(knowledge={"map_mode": "per_agent"}, faults=kw), 4, "bbsva", 11, tasks
    )
    assert a.n_owners == 1 and b.n_owners == 4
    sa, sb = _run(a, 80, det=True), _run(b, 80, det=True)
    for x, y in zip(sa, sb, strict=True):
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])
    for name, phi in b.knowledge.layers.phi.items():
        for m in range(4):
            np.testing.assert_array_equal(phi[m], a.knowledge.layers.phi[name][0])


def test_contract_views_and_events() -> None:
    w = plain_world(30, 20)
    sw = Swarm(w, small_params(), 3, "bbsva", 1)
    assert sw.epoch_s == 0.5 and sw.control_dt_s == 0.1
    _run(sw, 20)
    n = 3
    assert sw.true_xy_m.shape == (n, 2) and sw.est_xy_m.shape == (n, 2)
    assert sw.mode.dtype == np.int8 and np.all(sw.mode == Mode.SURVEY)
    assert sw.goal_cell.shape == (n, 2) and sw.sensing.all()
    ev = sw.drain_events()
    dec = [e for e in ev if e["type"] == "decision"]
    assert dec and {"t_s", "agent", "goal", "candidates", "scores", "weights", "values"} <= set(
        dec[0]
    )
    assert sw.drain_events() == []
    assert "environment/P" in sw.maps()


def test_lossy_defaults_to_per_agent() -> None:
    w = plain_world(30, 20)
    sw = Swarm(w, small_params(faults={"p_loss": 0.3}), 3, "bbsva", 1)
    assert sw.n_owners == 3
    with pytest.raises(ValueError):
        Swarm(
            w, small_params(faults={"p_loss": 0.3}, knowledge={"map_mode": "shared"}), 3, "bbsva", 1
        )


def test_detection_sources_fifo_capacity() -> None:
    """At most 15 per kind and 29 per message; the rest wait in a FIFO (spec §6.2-§6.3)."""
    w = plain_world(120, 80)
    road = np.ones(w.grid.fine.shape, bool)
    w = type(w)(w.grid, road, road.copy(), w.bases_xy_m)
    sw = Swarm(w, small_params(), 1, "bbsva", 3, "traffic")
    # 40 cars and 20 pedestrians far apart (no suppression), all seen at epoch 0
    car = np.stack([(np.arange(40) % 8) * 6.0 - 21.0, (np.arange(40) // 8) * 6.0 - 12.0], 1)
    ped = car[:20] + 1.0
    det = Detections(
        np.zeros(60, np.int64),
        np.r_[np.zeros(40), np.ones(20)].astype(np.int8),
        np.r_[car, ped],
    )
    est = sw.est_xy_m.copy()
    sent = []
    for k in range(5):
        sw.t_s = k * 0.5
        out = sw._accept_sources(det if k == 0 else Detections.empty(), est)
        sent.append((len(out[0][0]), len(out[1][0])))
    assert sent[0] == (15, 14)  # cars first, 29 in all
    assert sent[1] == (15, 6) and sent[2] == (10, 0)  # the FIFO drains in later messages
    assert sum(c for c, _ in sent) == 40 and sum(p for _, p in sent) == 20
    assert all(c <= 15 and p <= 15 and c + p <= 29 for c, p in sent)


def test_agent_failure_stops_broadcasting_and_leaves() -> None:
    """failure_share / failure_time_s: the failing agents go LOST with reason "failure"."""
    w = plain_world(60, 40)
    p = small_params(faults={"failure_share": 0.5, "failure_time_s": 5.0})
    sw = Swarm(w, p, 4, "bbsva", 2)
    failing = np.flatnonzero(np.isfinite(sw.t_fail_s))
    assert len(failing) == 2
    _run(sw, 20)
    assert np.all(sw.mode[failing] == Mode.LOST)
    assert np.all(sw.mode[np.isinf(sw.t_fail_s)] == Mode.SURVEY)
    lost = [e for e in sw.drain_events() if e["type"] == "lost"]
    assert sorted(e["agent"] for e in lost) == failing.tolist()
    assert all(e["reason"] == "failure" and abs(e["t_s"] - 5.0) < 1e-6 for e in lost)
    # no message from a failed agent after t_fail: the others' tables stop at t <= 5 s
    alive = np.flatnonzero(np.isinf(sw.t_fail_s))
    assert np.all(sw.knowledge.nb_t[np.ix_(alive, failing)] <= 5.0 - 0.5 + 1e-9)
    pos = sw.true_xy_m[failing].copy()
    for _ in range(5):
        sw.step()
    np.testing.assert_array_equal(sw.true_xy_m[failing], pos)
