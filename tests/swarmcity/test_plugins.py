"""Strategies from outside the package: ``file.py:Class``, ``module:Class`` (swarmcity.plugins)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _plain import plain_world, small_params

from swarmcity.errors import ConfigError
from swarmcity.plugins import strategy_label
from swarmcity.strategies import RandomWalk, make_strategy, resolve_strategy
from swarmcity.strategy_api import Strategy
from swarmcity.swarm import Detections, Swarm

LAWN = '''
import numpy as np
from swarmcity.decision import argmax_ties
from swarmcity.strategy_api import BaseStrategy, Choice


class East(BaseStrategy):
    """Always the first valid candidate counting from east (MOORE order)."""

    def choose(self, swarm, ctx, u_tie):
        v = np.where(ctx.valid, -np.arange(8.0)[None, :], -np.inf)
        idx, tie = argmax_ties(v, u_tie)
        return Choice(idx, None, v, tie)


class Half:
    def choose(self, swarm, ctx, u_tie):
        return None

NOT_A_CLASS = 3
'''


@pytest.fixture
def plugin(tmp_path: Path) -> Path:
    f = tmp_path / "lawn.py"
    f.write_text(LAWN)
    return f


def test_file_strategy_flies(plugin: Path) -> None:
    spec = f"{plugin}:East"
    s = make_strategy(spec)
    assert isinstance(s, Strategy) and s.name == spec  # unnamed: the string it was given
    sw = Swarm(plain_world(40, 30), small_params(), 2, spec, 3)
    for k in range(40):
        sw.epoch(k * 0.5, Detections.empty())
        for _ in range(5):
            sw.step()
    dec = [e for e in sw.drain_events() if e["type"] == "decision"]
    assert len(dec) > 4
    # "first valid from east": E whenever E is valid, so x of the goal never decreases
    # while E is available
    for e in dec:
        full = len(e["candidates"]) == 8
        assert e["chosen"] == (0 if full else e["chosen"])
        assert e["values"] is not None


def test_module_strategy() -> None:
    assert resolve_strategy("swarmcity.strategies:RandomWalk") is RandomWalk


@pytest.mark.parametrize(
    "spec,message",
    [
        ("{dir}/nope.py:East", "file '.*nope.py' not found"),
        ("{dir}/lawn.py:West", "has no 'West' \\(classes defined there: .*East"),
        ("{dir}/lawn.py:Half", "does not satisfy the Strategy interface.*missing name"),
        ("{dir}/lawn.py:NOT_A_CLASS", "is not a class"),
        ("no_such_module_xyz:East", "no module 'no_such_module_xyz'"),
        ("{dir}/lawn.py", "expected one of"),
        ("{dir}/lawn.py:", "expected 'path/to/file.py:ClassName'"),
    ],
)
def test_mistakes_are_config_errors(plugin: Path, spec: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as err:
        resolve_strategy(spec.format(dir=plugin.parent))
    assert err.value.exit_code == 2 and err.value.field == "strategy"


def test_import_error_names_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text("import numpy as np\nraise RuntimeError('boom')\n")
    with pytest.raises(ConfigError, match=r"importing .*bad\.py failed: RuntimeError: boom"):
        resolve_strategy(f"{bad}:X")


def test_strategy_label_is_a_file_name() -> None:
    assert strategy_label("bbsva") == "bbsva"
    assert strategy_label("/a/b/my_strategy.py:Lawn") == "my_strategy.Lawn"
    assert strategy_label("pkg.mod:Lawn") == "pkg.mod.Lawn"
    assert np.all([c not in strategy_label("C:/x y/m.py:K") for c in "/: "])


def test_sweep_plans_a_file_strategy(plugin: Path, tmp_path: Path) -> None:
    """The same string works in a sweep: validated, passed to the run, file-name-safe paths."""
    from bridge.experiments.plan import SweepSpec, plan_sweep

    root = Path(__file__).resolve().parents[2]
    spec = f"{plugin}:East"
    sweep = SweepSpec(scenarios=(str(root / "scenarios" / "surveillance.toml"),),
                      strategies=("bbsva", spec), drones=(2,))  # fmt: skip
    runs = plan_sweep(sweep, tmp_path / "out")
    own = [r for r in runs if r.strategy == spec]
    assert len(own) == 1 and own[0].command()[own[0].command().index("--strategy") + 1] == spec
    assert Path(own[0].out).parent == tmp_path / "out" / "surveillance" / "default"
    assert Path(own[0].out).name == "lawn.East-n2-s1.mcap"
    bad = SweepSpec(scenarios=sweep.scenarios, strategies=(f"{plugin}:Nope",))
    with pytest.raises(ConfigError, match="has no 'Nope'"):
        plan_sweep(bad, tmp_path / "out")


def test_guide_behaviour_of_ones_own(tmp_path: Path) -> None:
    """The guide's ``# my_bbsva.py``: a BBSvA subclass with B1 inverted flies otherwise."""
    import re

    root = Path(__file__).resolve().parents[2]
    blocks = re.findall(r"```python\n(.*?)```", (root / "docs" / "guide.md").read_text(), re.S)
    src = next(b for b in blocks if b.startswith("# my_bbsva.py"))
    (tmp_path / "my_bbsva.py").write_text(src)

    def fly(spec: str) -> list[dict]:
        sw = Swarm(plain_world(40, 30), small_params(), 3, spec, 4)
        for k in range(40):
            sw.epoch(k * 0.5, Detections.empty())
            for _ in range(5):
                sw.step()
        return [e for e in sw.drain_events() if e["type"] == "decision"]

    base, own = fly("bbsva"), fly(f"{tmp_path}/my_bbsva.py:Fresh")
    np.testing.assert_allclose(own[0]["scores"][0], 1 - np.array(base[0]["scores"][0]))
    assert [e["chosen"] for e in own] != [e["chosen"] for e in base]
