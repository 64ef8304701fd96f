"""Task layers and the per-epoch update (spec §4, §5.3)."""

from __future__ import annotations

import numpy as np

from swarmcity.grid import GridGeometry, SearchGrid
from swarmcity.knowledge import suppress
from swarmcity.layers import add_sources, build_layers, epoch_update
from swarmcity.params import LayerParams


def _grid() -> SearchGrid:
    return SearchGrid.build(np.ones((24, 16), bool), GridGeometry((0.0, 0.0), 2.0, (24, 16)), 8.0)


def test_build_and_init_from_ages() -> None:
    g = _grid()
    road = np.zeros(g.fine.shape, bool)
    road[:, 6:9] = True
    a0 = np.full(g.fine.shape, 10.0)
    ls = build_layers(g, road, road, ["traffic", "environment"], LayerParams(), 0.5, 2, a0)
    assert set(ls.phi) == {"environment/P", "traffic/L1", "traffic/L2"}
    assert ls.phi["environment/P"].shape == (2, 24, 16)
    np.testing.assert_allclose(ls.phi["traffic/L1"][0][road], 10.0)
    np.testing.assert_allclose(ls.phi["traffic/L1"][0][~road], 0.5)
    assert np.all(ls.phi["traffic/L2"] == 0)


def test_epoch_update_consume_entry_once_and_sources() -> None:
    g = _grid()
    z = np.zeros(g.fine.shape, bool)
    ls = build_layers(g, z, z, ["traffic"], LayerParams(), 0.5, 1, np.full(g.fine.shape, 4.0))
    f = np.zeros((1, *g.fine.shape), bool)
    f[0, 2:5, 2:5] = True
    epoch_update(ls, f, {"traffic/S2": [np.array([[12, 8]])]})
    assert np.all(ls.phi["traffic/L1"][0][f[0]] == 0.0)  # delta = 1 resets on entry
    assert ls.s2["traffic/S2"][0].sum() == 1.0 and ls.s2["traffic/S2"][0][11:14, 7:10].min() > 0
    before = ls.phi["traffic/L1"][0][3, 3]
    epoch_update(ls, f)  # still covered: H = F_prev & F_k, no production, no new consumption
    assert ls.phi["traffic/L1"][0][3, 3] >= before  # only diffusion inflow


def test_add_sources_edges() -> None:
    s2 = np.zeros((5, 5))
    add_sources(s2, np.array([[0, 0]]))
    assert s2.sum() == 4 / 9


def test_suppression() -> None:
    acc = suppress(
        10.0,
        np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]]),
        np.array([1.0]),
        np.array([[10.0, 1.0]]),
        10.0,
        5.0,
    )
    assert acc.tolist() == [True, False, False]  # 2nd: near the 1st; 3rd: near history
    acc = suppress(
        5.0, np.array([[10.0, 0.0]]), np.array([1.0]), np.array([[10.0, 1.0]]), 10.0, 5.0
    )
    assert acc.tolist() == [False]


def test_suppression_expires() -> None:
    acc = suppress(
        20.0, np.array([[10.0, 0.0]]), np.array([1.0]), np.array([[10.0, 1.0]]), 10.0, 5.0
    )
    assert acc.tolist() == [True]
