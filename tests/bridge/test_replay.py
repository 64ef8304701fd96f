"""ReplaySource gives back exactly the (quantised) frames of the live run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bridge.log import topics as T
from bridge.log.replay import ReplaySource
from bridge.log.settings import LogSettings
from bridge.log.writer import LogWriter
from bridge.traffic.protocol import TrafficFrame, TrafficSource
from swarmcity.errors import SimulationError, SwarmCityError


def _raw_frame(rng: np.random.Generator, t_s: float) -> TrafficFrame:
    nv, npers = int(rng.integers(0, 20)), int(rng.integers(0, 30))
    return TrafficFrame(
        t_s,
        tuple(f"flow{i}.{int(rng.integers(100))}" for i in range(nv)),
        rng.random((nv, 2)) * 800,
        tuple(rng.choice(["passenger", "bus"], nv).tolist()),
        rng.integers(0, 256, (nv, 3)).astype(np.uint8),
        rng.random(nv) * 3,
        tuple(f"p{i}" for i in range(npers)),
        rng.random((npers, 2)) * 800,
        int(rng.integers(0, 3)),
    )


def _log(path: Path, n: int = 30, period_s: float = 0.0) -> list[TrafficFrame]:
    """Simulates the live loop: the swarm senses quantise_frame(raw); the log stores raw."""
    rng = np.random.default_rng(3)
    sensed = []
    with LogWriter(path, LogSettings(truth_traffic_period_s=period_s)) as log:
        for k in range(n):
            raw = _raw_frame(rng, k * 0.5)
            sensed.append(T.quantise_frame(raw))
            log.write_traffic(raw)
    return sensed


def test_replay_is_bit_identical(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sensed = _log(path)
    with ReplaySource(path) as src:
        assert isinstance(src, TrafficSource) and src.step_s == 0.5
        for f in sensed:
            got = src.advance(f.t_s)
            assert T.frames_equal(got, f)
            assert got.vehicle_xy_m.dtype == np.float64 and got.vehicle_colour.dtype == np.uint8
        with pytest.raises(SimulationError, match="ends before"):
            src.advance(100.0)


def test_replay_coarser_step_and_errors(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sensed = _log(path)
    with ReplaySource(path, step_s=1.0) as src:
        for f in sensed[::2]:
            assert T.frames_equal(src.advance(f.t_s), f)
        with pytest.raises(SimulationError, match="backwards"):
            src.advance(0.0)
    with ReplaySource(path) as src, pytest.raises(SimulationError, match="no recorded"):
        src.advance(0.25)
    with pytest.raises(SwarmCityError, match=r"recorded every 0\.5 s.*step of 0\.25 s"):
        ReplaySource(path, step_s=0.25)


def test_replay_refuses_sparse_truth(tmp_path: Path) -> None:
    path = tmp_path / "sparse.mcap"
    _log(path, period_s=2.0)
    with pytest.raises(SwarmCityError, match="recorded every 2 s"):
        ReplaySource(path, step_s=0.5)
    with ReplaySource(path, step_s=4.0) as src:
        assert src.advance(4.0).t_s == 4.0
    empty = tmp_path / "empty.mcap"
    with LogWriter(empty):
        pass
    with pytest.raises(SwarmCityError, match="no /truth/traffic"):
        ReplaySource(empty)
