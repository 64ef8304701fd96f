"""``swarmcity tune``: gene mapping, and a tiny end-to-end tuning with real SUMO."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from bridge.cosim.scenario import load_scenario
from bridge.experiments.executors import LocalExecutor
from bridge.experiments.genes import GENES, decode, default_vector, genes_for_task
from bridge.experiments.tune import TuneResult, adopted, fragment_text, tune
from swarmcity.errors import ConfigError
from swarmcity.params import SwarmParams

REPO = Path(__file__).resolve().parents[2]


def test_genes_per_task_match_spec_table() -> None:
    assert len(genes_for_task("traffic")) == 21  # spec §12: n = 21 for traffic
    assert len(genes_for_task("pedestrians")) == 21
    assert len(genes_for_task("environment")) == 14
    with pytest.raises(ConfigError, match="kappa"):
        genes_for_task("environment", ["kappa"])


@pytest.mark.parametrize("task", ["traffic", "environment"])
def test_defaults_round_trip_through_genes(task: str) -> None:
    sw = SwarmParams()
    genes = genes_for_task(task)
    x0 = default_vector(genes, sw, task)
    assert np.all((x0 >= 0) & (x0 <= 1))
    values = decode(x0, genes, sw, task)
    assert values["behaviours.weights"] == pytest.approx(sw.behaviours.weights, abs=1e-6)
    assert values["behaviours.n_s"] == sw.behaviours.n_s
    for k, v in values.items():
        if k == "behaviours.weights":
            continue
        node = sw
        for part in k.split("."):
            node = getattr(node, part)
        assert v == pytest.approx(node, rel=1e-9, abs=1e-12), k


def test_best_distinct_skips_duplicates_in_energy_order() -> None:
    from bridge.experiments.tune import best_distinct

    pop = np.array([[0.1, 0.2], [0.5, 0.5], [0.1, 0.2], [0.9, 0.0]])
    got = best_distinct(pop, np.array([-0.3, -0.1, -0.3, -0.2]), 3)
    assert [e for _, e in got] == [-0.3, -0.2, -0.1]
    assert np.allclose(got[1][0], [0.9, 0.0])


def test_gene_ranges_and_weight_normalisation() -> None:
    sw = SwarmParams()
    genes = genes_for_task("traffic")
    for u in (0.0, 1.0):
        vals = decode(np.full(len(genes), u), genes, sw, "traffic")
        assert sum(vals["behaviours.weights"]) == pytest.approx(1.0, abs=1e-5)
        # every decoded vector is a valid scenario
        sets = [f"swarm.{k}={v!r}" for k, v in vals.items()]
        load_scenario(None, sets)
    by = {g.name: g for g in GENES}
    assert by["rho_p"].value(0.1) == 0.0 and by["rho_p"].value(1.0) == pytest.approx(1e-2)
    assert by["n_s"].value(0.99) == 4 and by["d_r"].value(0.0) == 16.0


def _tiny_tune(tmp_path: Path, out: Path) -> TuneResult:
    with LocalExecutor(2) as ex:
        return tune(
            str(REPO / "scenarios" / "traffic.toml"),
            executor=ex,
            overrides=["traffic.cars=60"],
            duration_s=60.0,
            drones=2,
            seeds=1,
            test_seeds=1,
            maxiter=1,
            popsize=1,
            gene_names=["w1", "kappa"],
            select=2,
            select_seeds=1,
            warmup_s=0.0,
            out=out,
            work_dir=tmp_path / "work",
            progress=False,
        )


@pytest.mark.sumo
def test_tiny_tune_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "tuned.toml"
    r = _tiny_tune(tmp_path, out)
    assert math.isfinite(r.tuning_fitness_best) and math.isfinite(r.tuning_fitness_default)
    # selection: the 2 best distinct members plus the defaults, re-scored on seed 201; the kept
    # parameters are the best there
    sel = r.settings["selection"]
    assert r.settings["selection_seeds"] == [201] and len(sel) in (2, 3)
    assert sum(c["default"] for c in sel) == 1
    kept = max(sel, key=lambda c: c["selection_fitness"])
    assert np.allclose(kept["x"], r.best_x)
    assert len(r.test_default) == len(r.test_tuned) == 1 and r.test_seeds == (1001,)
    text = out.read_text()
    assert "held-out seeds [1001]" in text and "[swarm.behaviours]" in text
    assert "re-scored on seeds [201]" in text
    assert r.adopted == adopted(r.test_default, r.test_tuned)
    assert ("NOT ADOPTED" in text) == (not r.adopted)
    sc = load_scenario(out)  # the fragment is a loadable scenario
    assert sc.swarm.behaviours.weights == pytest.approx(r.best_values["behaviours.weights"])
    assert sc.swarm.layers.traffic.kappa == pytest.approx(r.best_values["layers.traffic.kappa"])
    # and merges into the scenario it was tuned for
    merged = load_scenario(
        REPO / "scenarios" / "traffic.toml",
        [f"swarm.layers.traffic.kappa={sc.swarm.layers.traffic.kappa!r}"],
    )
    assert merged.run.task == "traffic"
    assert not list((tmp_path / "work" / "eval").glob("*.mcap")), "evaluation logs not removed"
    assert r.settings["resumed_evaluations"] == 0
    # Interrupted: two of the finished evaluations are lost (as if killed before they ended).
    # The same command again runs only those two and ends with the same result.
    (ctx,) = (tmp_path / "work" / "memo").iterdir()
    kept = sorted(ctx.glob("*.json"))
    # every distinct evaluation is kept (the defaults on the tuning seeds are DE's first member)
    assert 3 <= len(kept) <= r.evaluations
    for f in kept[:2]:
        f.unlink()
    again = _tiny_tune(tmp_path, tmp_path / "again.toml")
    assert again.settings["resumed_evaluations"] == len(kept) - 2
    assert len(list(ctx.glob("*.json"))) == len(kept)
    assert again.best_x == r.best_x and again.best_values == r.best_values
    assert again.test_default == r.test_default and again.test_tuned == r.test_tuned
    assert again.tuning_fitness_best == r.tuning_fitness_best
    assert again.settings["selection"] == r.settings["selection"]
    assert "resumed: " in (tmp_path / "again.toml").read_text()


def test_selection_without_seeds_is_a_config_error(tmp_path: Path) -> None:
    with LocalExecutor(1) as ex, pytest.raises(ConfigError, match="select-seeds"):
        tune(
            str(REPO / "scenarios" / "traffic.toml"),
            executor=ex,
            select=2,
            select_seeds=0,
            work_dir=tmp_path,
            progress=False,
        )


def test_a_tune_that_does_not_beat_the_defaults_ships_the_defaults(tmp_path: Path) -> None:
    """Held-out means 0.30 (defaults) against 0.29 or 0.30 (tuned): not adopted; 0.31: adopted.
    A fragment that is not adopted says so and holds the defaults' values."""
    assert not adopted([0.2, 0.4], [0.28, 0.30])
    assert not adopted([0.2, 0.4], [0.3, 0.3])  # a tie is not an improvement
    assert adopted([0.2, 0.4], [0.3, 0.32])
    sc = load_scenario(REPO / "scenarios" / "traffic.toml")
    genes = genes_for_task("traffic", ["w1", "kappa"])
    defaults = decode(default_vector(genes, sc.swarm, "traffic"), genes, sc.swarm, "traffic")
    r = TuneResult(
        genes=("w1", "kappa"), best_x=(0.9, 0.9), best_values=defaults,
        tuning_fitness_best=0.5, tuning_fitness_default=0.4, test_seeds=(1001, 1002),
        test_default=(0.2, 0.4), test_tuned=(0.28, 0.30), evaluations=10, wall_s=1.0,
        fragment=str(tmp_path / "f.toml"),
        settings={"scenario": "traffic.toml", "task": "traffic", "drones": 10,
                  "duration_s": 600.0, "tuning_seeds": [101], "maxiter": 1, "popsize": 1,
                  "de_seed": 1, "model": "PM"},
        adopted=False,
    )  # fmt: skip
    text = fragment_text(r)
    assert "NOT ADOPTED" in text and "DEFAULTS' values" in text
    f = tmp_path / "f.toml"
    f.write_text(text)
    back = load_scenario(f)
    assert back.swarm.layers.traffic.kappa == pytest.approx(sc.swarm.layers.traffic.kappa)
    assert back.swarm.behaviours.weights == pytest.approx(sc.swarm.behaviours.weights)
