"""The summary printed at the end of ``swarmcity run`` says what the traffic truth left out."""

from __future__ import annotations

from pathlib import Path

from bridge.cli.run import summary_text
from bridge.cosim.runner import RunResult
from bridge.cosim.scenario import load_scenario
from bridge.cosim.sim import RunStats


def _summary(stats: RunStats) -> str:
    scenario = load_scenario(None, [], {})
    result = RunResult(Path("out/run.mcap"), "completed", stats, 2_500_000, {})
    return summary_text(result, scenario)


def test_a_clean_run_has_no_left_out_line() -> None:
    text = _summary(RunStats(t_s=60.0, wall_s=2.0, teleports=3))
    assert "SUMO teleports: 3" in text and "left out" not in text
    assert "out/run.mcap (2.5 MB)" in text


def test_positions_and_vanished_objects_left_out_are_counted() -> None:
    text = _summary(RunStats(t_s=60.0, wall_s=2.0, traffic_invalid_positions=17))
    assert "left out of the traffic truth and the detections: 17 object positions" in text
    assert "vanished" not in text
    both = _summary(RunStats(t_s=60.0, wall_s=2.0, traffic_invalid_positions=2,
                             traffic_object_errors=5))  # fmt: skip
    assert "2 object positions" in both and "5 objects that vanished during a step" in both
