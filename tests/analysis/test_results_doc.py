"""docs/results.md generation from sweep summaries (numbers in, the same numbers out)."""

from __future__ import annotations

import json
from pathlib import Path

from analysis.results import write_results_doc
from bridge.experiments.results import METRIC_COLUMNS, summarise_rows


def _row(scenario: str, strategy: str, seed: int, value: float, variant: str = "default") -> dict:
    row = {
        "scenario": scenario,
        "variant": variant,
        "strategy": strategy,
        "drones": 10,
        "seed": seed,
        "status": "ok",
    }
    row.update({m: None for m in METRIC_COLUMNS})
    row.update(eta_cars_mean=value, E_mean=value / 2, q_heat_cars=0.6, eta_max_cars=0.27)
    return row


def test_results_page_quotes_the_summaries(tmp_path: Path) -> None:
    rows = [
        _row("scenarios/traffic.toml", s, seed, v + 0.01 * seed)
        for s, v in (("bbsva", 0.25), ("random", 0.08))
        for seed in (1, 2, 3)
    ] + [_row("scenarios/traffic.toml", "bbsva", seed, 0.35, "tuned") for seed in (1, 2, 3)]
    main = tmp_path / "main"
    main.mkdir()
    (main / "summary.json").write_text(json.dumps(summarise_rows(rows)))
    (main / "results.json").write_text(json.dumps(rows))
    rob = tmp_path / "rob"
    rob.mkdir()
    rrows = [
        _row("scenarios/environment.toml", "bbsva", seed, 1.0 if var == "nominal" else 0.8, var)
        for var in ("nominal", "loss80")
        for seed in (1, 2)
    ]
    (rob / "summary.json").write_text(json.dumps(summarise_rows(rrows)))
    bench = tmp_path / "bench.json"
    row = {"configuration": "800 m city, 10 drones, shared map", "drones": 10}
    row |= {"s_per_sim_h": 26.04, "us_per_drone_step": 72.34}
    bench.write_text(json.dumps({"duration_s": 600.0, "rows": [row]}))
    out = write_results_doc(main, tmp_path / "results.md", None, rob, bench_json=bench)
    text = out.read_text()
    assert "| bbsva | 3 | 0.270 [" in text and "| random | 3 | 0.100 [" in text
    # the tuned variant gets its own row, right after the defaults
    tuned = text.index("| bbsva-tuned | 3 | 0.350")
    assert text.index("| bbsva | 3") < tuned < text.index("| random")
    # paired per seed: 0.35 - (0.26, 0.27, 0.28) = 0.09, 0.08, 0.07
    assert "paired per seed: **+0.080** [" in text and "higher on 3 of 3 seeds" in text
    assert "**0.28**" in text
    assert "| 800 m city, 10 drones, shared map | 26.0 | 72.3 |" in text
    assert "| 80 % of messages lost | 2 | 0.400 [" in text and "| 0.80 |" in text
    assert (tmp_path / "results" / "strategies.png").stat().st_size > 10_000


def test_robustness_fraction_is_paired_per_seed(tmp_path: Path) -> None:
    env = "scenarios/environment.toml"
    nominal = {1: 0.6, 2: 0.8, 3: 0.7}
    loss = {1: 0.3, 2: 0.6, 3: 0.7}  # ratios 0.5, 0.75, 1.0: mean 0.75
    rows = [_row(env, "bbsva", s, 2 * v, "nominal") for s, v in nominal.items()]
    rows += [_row(env, "bbsva", s, 2 * v, "loss80") for s, v in loss.items()]
    rob = tmp_path / "rob"
    rob.mkdir()
    (rob / "summary.json").write_text(json.dumps(summarise_rows(rows)))
    (rob / "results.json").write_text(json.dumps(rows))
    main = tmp_path / "main"
    main.mkdir()
    (main / "summary.json").write_text(json.dumps(summarise_rows(rows[:3])))
    text = write_results_doc(main, tmp_path / "r.md", None, rob).read_text()
    line = next(x for x in text.splitlines() if x.startswith("| 80 % of messages lost"))
    # paired mean of the ratios is 0.75; the ratio of the means would be 1.6 / 2.1 = 0.76
    assert "| 0.75 [" in line and "paired per seed" in text
    assert (tmp_path / "r" / "robustness.png").stat().st_size > 10_000


def test_every_strategy_is_judged_against_its_own_fault_free_runs(tmp_path: Path) -> None:
    """The all-strategy robustness table (issue 15 item 2): per task, a column per strategy,
    fractions paired per seed against that strategy's own nominal runs, worked by hand."""
    from analysis.robustness import strategies_table

    traffic, env = "scenarios/traffic.toml", "scenarios/environment.toml"
    # bbsva: nominal 0.2, 0.3, 0.4; loss80 0.1, 0.3, 0.2 -> ratios 0.5, 1.0, 0.5 (mean 0.667)
    # random: nominal 0.1 x 3; loss80 0.05, 0.1, 0.15 -> ratios 0.5, 1.0, 1.5 (mean 1.0)
    values = {
        ("bbsva", "nominal"): (0.2, 0.3, 0.4),
        ("bbsva", "loss80"): (0.1, 0.3, 0.2),
        ("random", "nominal"): (0.1, 0.1, 0.1),
        ("random", "loss80"): (0.05, 0.1, 0.15),
    }
    rows = []
    for (strategy, variant), vals in values.items():
        for seed, v in zip((1, 2, 3), vals, strict=True):
            for scen in (traffic, env):
                r = _row(scen, strategy, seed, v, variant)  # E_mean = v / 2: same ratios
                r.update(min_separation_m=2.0 + seed + (variant == "loss80"), instants_under_1m=0)
                rows.append(r)
    rows[-1]["instants_under_1m"] = 3  # random, loss80, seed 3, environment
    rows[-1]["min_separation_m"] = 0.4
    text = strategies_table(rows, "traffic")
    lines = text.splitlines()
    assert lines[0] == "| condition | bbsva | random |"
    loss = next(x for x in lines if x.startswith("| 80 % of messages lost"))
    cells = [c.strip() for c in loss.strip("|").split("|")]
    assert cells[1].startswith("0.67 [") and cells[2].startswith("1.00 [")
    assert lines[2].startswith("| fault-free score") and "0.300 [" in lines[2]
    env_text = strategies_table(rows, "environment")
    sep = [x for x in env_text.splitlines() if x.startswith("| 80 % of messages lost")][-1]
    assert [c.strip() for c in sep.strip("|").split("|")][1:] == ["4.00 (0)", "0.40 (3)"]
    main = tmp_path / "main"
    main.mkdir()
    nominal = [r for r in rows if r["variant"] == "nominal"]
    (main / "summary.json").write_text(json.dumps(summarise_rows(nominal)))
    rob = tmp_path / "rob-all"
    rob.mkdir()
    (rob / "results.json").write_text(json.dumps(rows))
    page = write_results_doc(main, tmp_path / "r.md", robustness_all_dir=rob).read_text()
    assert "## Every strategy under the same faults" in page and loss in page
    assert (tmp_path / "r" / "robustness-all.png").stat().st_size > 10_000


def test_separation_table_quotes_every_run(tmp_path: Path) -> None:
    """The nominal separation table: per strategy and task the lowest closest approach with each
    seed's, the instants under 1 m summed, the time under R_s averaged (by hand)."""
    from analysis.robustness import separation_table

    rows = []
    for strategy, closest, under, t_rs in (
        ("bbsva", (3.0, 2.5), (0, 0), (1.0, 2.0)),
        ("random", (0.8, 4.0), (2, 0), (4.0, 0.0)),
    ):
        for seed, c, u, t in zip((1, 2), closest, under, t_rs, strict=True):
            r = _row("scenarios/traffic.toml", strategy, seed, 0.2, "default")
            r.update(min_separation_m=c, instants_under_1m=u, time_under_r_s_s=t)
            rows.append(r)
    lines = separation_table(rows).splitlines()
    assert lines[0].startswith("| strategy | traffic: closest, m (per seed) |")
    assert lines[2] == "| bbsva | **2.50** (3.00, 2.50) | 0 | 1.5 |"
    assert lines[3] == "| random | **0.80** (0.80, 4.00) | 2 | 2.0 |"
    main = tmp_path / "main"
    main.mkdir()
    (main / "summary.json").write_text(json.dumps(summarise_rows(rows)))
    sep = tmp_path / "sep"
    sep.mkdir()
    (sep / "results.json").write_text(json.dumps(rows))
    page = write_results_doc(main, tmp_path / "r.md", separation_dir=sep).read_text()
    assert "## Separation of the drones, every strategy" in page and lines[3] in page


def test_scale_table_quotes_the_bench_medians_and_memory() -> None:
    from analysis.results import scale_table

    bench = {
        "duration_s": 1800.0,
        "repeats": 3,
        "rows": [
            {"configuration": "plain 800 m, 10 drones", "s_per_sim_h": 16.94,
             "us_per_drone_step": 47.06, "peak_rss_mib": 193.6},
            {"configuration": "older row", "s_per_sim_h": 5.0, "us_per_drone_step": 1.0},
        ],
    }  # fmt: skip
    text = scale_table(bench)
    assert "the median of 3 interleaved repeats" in text and "1800 s" in text
    assert "| plain 800 m, 10 drones | 16.9 | 47.1 | 194 |" in text
    assert "| older row | 5.0 | 1.0 | – |" in text  # a JSON from before memory was recorded
