"""The plain-area ablation (issue 15 item 4): its scenario and sweep files load, E(t) at the
dissertation's instants reaches the results table, and the tables and plot are built from rows."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from analysis import metrics as M
from analysis.ablation import (
    T_MARKS_S,
    ablation_markdown,
    ablation_stats,
    config_label,
    main,
    paired_delta,
    plot_ablation,
)
from analysis.report import _at_hundreds
from bridge.cosim.scenario import load_scenario
from bridge.experiments.plan import load_sweep, plan_sweep
from bridge.experiments.results import E_AT_METRICS, E_AT_S, key_metrics

ROOT = Path(__file__).resolve().parents[2]
SCEN = {k: ROOT / "scenarios" / "ablation" / f"{k}.toml" for k in ("s1", "s2", "s3")}


def test_scenarios_are_the_dissertation_s1_s3() -> None:
    want = {"s1": (140.0, 70.0, 7.0), "s2": (212.0, 212.0, 7.0), "s3": (212.0, 212.0, 15.0)}
    for k, (w, h, r_f) in want.items():
        s = load_scenario(SCEN[k])
        assert (s.area.width_m, s.area.height_m) == (w, h)
        assert s.swarm.sensing.footprint_radius_m == r_f
        assert s.run.drones == 5 and s.run.duration_s == 600.0
        assert s.swarm.motion.speed_m_s == 2.5 and s.run.task == "surveillance"
        k_s = s.grid.search_cell_m / r_f
        assert math.sqrt(2) <= k_s <= 2.0  # spec §2
    # S1 is scenarios/surveillance.toml (but for the log path)
    a, b = load_scenario(SCEN["s1"]), load_scenario(ROOT / "scenarios" / "surveillance.toml")
    assert a.swarm == b.swarm and a.area == b.area and a.grid == b.grid


def test_sweep_file_loads_and_switches_only_bbsva(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    spec = load_sweep(ROOT / "scenarios" / "results" / "ablation.toml")
    runs = plan_sweep(spec, out_dir="out/test-ablation-plan")
    n_bbsva = len({v.name for v in spec.variants})
    assert len(runs) == 3 * 10 * (n_bbsva + 2)  # 3 scenarios, 10 seeds, + evap, random
    assert {r.variant for r in runs if r.strategy != "bbsva"} == {"default"}
    for r in runs:  # every override of every run is a valid scenario field
        load_scenario(r.scenario, overrides=r.overrides)


def test_e_at_hundreds_from_the_age_series() -> None:
    t = np.arange(0.0, 600.0)  # a 600 s run: samples every second up to 599 s
    mean_age = 100.0 + t
    s = M.AgeSeries(60.0, t, mean_age, t[:1], t[:1], t[:1])
    at = _at_hundreds(s)
    assert at["t_mark_s"] == [100.0, 200.0, 300.0, 400.0, 500.0, 600.0]
    assert at["t_s"] == [100.0, 200.0, 300.0, 400.0, 500.0, 599.0]
    np.testing.assert_allclose(at["E"], [60.0 / (100.0 + x) for x in at["t_s"]])
    # a gap of more than 1 s before an instant leaves it out
    s2 = M.AgeSeries(60.0, t[::10], mean_age[::10], t[:1], t[:1], t[:1])
    assert _at_hundreds(s2)["t_mark_s"] == [100.0, 200.0, 300.0, 400.0, 500.0]
    rep = {"age": {"at_100s": at}}
    km = key_metrics(rep)
    assert tuple(E_AT_S) == T_MARKS_S
    assert [km[k] for k in E_AT_METRICS] == pytest.approx(at["E"])
    assert key_metrics({})["E_600s"] is None


def _rows() -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for seed, e in enumerate((0.5, 0.7, 0.9)):
        for variant, strategy in (("default", "bbsva"), ("no-prior", "bbsva"), ("default", "evap")):
            r: dict[str, object] = {
                "scenario": "s1", "variant": variant, "strategy": strategy, "seed": seed,
                "status": "ok",
            }  # fmt: skip
            for i, t in enumerate(T_MARKS_S):
                r[f"E_{t}s"] = e + 0.01 * i
            rows.append(r)
    rows.append({**rows[0], "status": "failed", "E_100s": 5.0})
    return rows


def test_stats_table_and_plot(tmp_path: Path) -> None:
    rows = _rows()
    assert config_label(rows[1]) == "bbsva no-prior" and config_label(rows[2]) == "evap"
    st = ablation_stats(rows)
    s = st[("bbsva", "s1")]
    assert s.n == 3  # the failed run is left out
    assert s.mean[0] == pytest.approx(0.7) and s.lo[0] == 0.5 and s.hi[0] == 0.9
    assert s.mean[5] == pytest.approx(0.75)
    assert st[("bbsva", "s1")].per_seed[2] == pytest.approx(0.925)  # mean of 0.90 ... 0.95
    pd = paired_delta(st[("evap", "s1")], s)
    assert pd is not None and pd.n == 3 and pd.mean == pytest.approx(0.0) and pd.higher == 0
    md = ablation_markdown(st)
    lines = md.splitlines()
    assert "| bbsva | 3 | 0.700 [0.50, 0.90]" in md
    assert lines.index(next(x for x in lines if x.startswith("| bbsva |"))) < lines.index(
        next(x for x in lines if x.startswith("| evap |"))
    )
    png = plot_ablation(st, tmp_path / "a.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_errors_name_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path)]) == 2
    assert "results.json" in capsys.readouterr().err
