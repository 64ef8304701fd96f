"""Smoke tests of analysis.plots: every figure renders to a non-empty PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis import plots
from swarmcity.grid import GridGeometry


def test_all_plots_render(tmp_path: Path) -> None:
    geom = GridGeometry((0.0, 0.0), 2.0, (100, 80))
    road = np.zeros(geom.shape, bool)
    road[:, 38:42] = True
    rng = np.random.default_rng(0)
    t = np.arange(0, 600, 30.0)
    runs = [(t, rng.random(len(t)) * 0.3) for _ in range(3)]
    out = [
        plots.plot_efficiency(runs, tmp_path / "eta.png", reference={"source 0.28": 0.28}),
        plots.plot_map(rng.random(geom.shape) * road, geom, tmp_path / "map.png", road=road),
        plots.plot_maps_side_by_side(
            rng.random(geom.shape),
            rng.random(geom.shape),
            geom,
            tmp_path / "side.png",
            road=road,
            unit="°C",
            title="Temperature",
        ),
        plots.plot_tracks(
            t,
            rng.random((len(t), 3, 2)) * 150,
            geom,
            tmp_path / "tracks.png",
            swaps=[(120.0, 1)],
            bases_m=np.array([[50.0, 50.0]]),
            road=road,
        ),
        plots.plot_comparison(
            {"bbsva": [0.2, 0.25, 0.22], "random": [0.1, 0.12]},
            tmp_path / "cmp.png",
            ci={"bbsva": (0.18, 0.27)},
        ),
    ]
    assert len(out) == 5
    for name in ("eta", "map", "side", "tracks", "cmp"):
        assert (tmp_path / f"{name}.png").stat().st_size > 5000
