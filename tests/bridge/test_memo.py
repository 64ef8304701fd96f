"""The scores an interrupted ``swarmcity tune`` resumes from (bridge.experiments.memo)."""

from __future__ import annotations

import math
from pathlib import Path

from bridge.experiments import memo
from bridge.experiments.genes import genes_for_task
from bridge.experiments.tune import Objective
from swarmcity.params import SwarmParams

REPO = Path(__file__).resolve().parents[2]
SCEN = str(REPO / "scenarios" / "traffic.toml")


def test_a_kept_score_is_recalled_for_the_same_job_only(tmp_path: Path) -> None:
    ctx = tmp_path / "ctx"
    sets = ["swarm.behaviours.d_r_m=24.0"]
    assert memo.recall(ctx, sets, 101, "/x/traffic-s101.mcap") is None
    memo.keep(ctx, sets, 101, "/x/traffic-s101.mcap", 0.3125)
    assert memo.recall(ctx, sets, 101, "/elsewhere/traffic-s101.mcap") == 0.3125
    assert memo.recall(ctx, sets, 102, "/x/traffic-s101.mcap") is None
    assert memo.recall(ctx, ["swarm.behaviours.d_r_m=24.5"], 101, "/x/traffic-s101.mcap") is None
    assert memo.recall(ctx, sets, 101, "/x/traffic-s102.mcap") is None
    assert memo.count(ctx) == 1
    # a failed run (NaN) is not kept: it runs again on resume
    memo.keep(ctx, sets, 103, "/x/traffic-s103.mcap", math.nan)
    assert memo.count(ctx) == 1 and memo.recall(ctx, sets, 103, "/x/traffic-s103.mcap") is None
    # a damaged file is not trusted
    (path,) = ctx.glob("*.json")
    path.write_text("{")
    assert memo.recall(ctx, sets, 101, "/x/traffic-s101.mcap") is None
    assert not list(ctx.glob("*.partial")), "a half-written score was left behind"


def test_the_context_changes_with_code_scenario_task_warmup_and_overrides(tmp_path: Path) -> None:
    scen = tmp_path / "s.toml"
    scen.write_text("[run]\n")
    base = dict(work_dir=tmp_path, scenario=str(scen), task="traffic", warmup_s=None)
    a = memo.context_dir(**base, overrides=["traffic.cars=60"], code="c1")
    assert a == memo.context_dir(**base, overrides=["traffic.cars=60"], code="c1")
    assert a.parent == tmp_path / "memo"
    others = {
        memo.context_dir(**base, overrides=["traffic.cars=61"], code="c1"),
        memo.context_dir(**base, overrides=["traffic.cars=60"], code="c2"),
        memo.context_dir(**{**base, "task": "pedestrians"}, overrides=[], code="c1"),
        memo.context_dir(**{**base, "warmup_s": 0.0}, overrides=["traffic.cars=60"], code="c1"),
    }
    assert a not in others and len(others) == 4
    scen.write_text("[run]\nseed = 2\n")
    assert memo.context_dir(**base, overrides=["traffic.cars=60"], code="c1") != a


def test_the_objective_reads_a_kept_score_instead_of_running(tmp_path: Path) -> None:
    """With the score kept, ``one`` returns it (running would fail: there is no such log)."""
    genes = genes_for_task("traffic", ["w1", "kappa"])
    log = str(tmp_path / "traffic-s101.mcap")  # does not exist
    obj = Objective(
        SCEN, ("traffic.cars=60",), ((101, log),), tuple(genes), SwarmParams(), "traffic", 0.0,
        str(tmp_path / "eval"), str(REPO), str(tmp_path / "ctx"),
    )  # fmt: skip
    x = [0.5, 0.5]
    from bridge.experiments.genes import as_overrides, decode

    sets = as_overrides(decode(x, genes, SwarmParams(), "traffic"))
    memo.keep(tmp_path / "ctx", sets, 101, log, 0.25)
    assert obj.fitnesses(x) == [0.25]
    assert obj(x) == -0.25
