"""Task layers and the per-epoch update (spec §4, §5.3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmcity.grid import GridGeometry, SearchGrid
from swarmcity.knowledge import suppress, suppress_senders_nb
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


def test_suppress_senders_equals_each_sender_alone() -> None:
    """The one-call suppression of every sender equals :func:`suppress` per sender with its own
    history list, over epochs where histories expire, senders stop sensing and detections
    cluster (so candidates suppress each other and the history)."""
    rng = np.random.default_rng(7)
    n, window, radius = 5, 3.0, 2.0
    ref_t = [np.zeros(0) for _ in range(n)]
    ref_xy = [np.zeros((0, 2)) for _ in range(n)]
    start, h_t, h_xy = np.zeros(n + 1, np.int64), np.zeros(0), np.zeros((0, 2))
    n_acc = n_rej = 0
    for epoch in range(40):
        t = 0.5 * epoch
        est = rng.uniform(0.0, 8.0, (n, 2))
        sensing = rng.random(n) < 0.8
        sender = np.sort(rng.integers(0, n, rng.integers(0, 12)))
        rel = rng.uniform(-3.0, 3.0, (len(sender), 2))
        got_s, got_xy, start, h_t, h_xy = suppress_senders_nb(
            est, rel, sender, sensing, start, h_t, h_xy, t, t - window, radius * radius
        )
        want_s, want_xy = [], []
        for s in np.unique(sender):
            if not sensing[s]:
                continue
            cand = est[s] + rel[sender == s]
            acc = suppress(t, cand, ref_t[s], ref_xy[s], window, radius)
            n_acc, n_rej = n_acc + int(acc.sum()), n_rej + int((~acc).sum())
            want_s += [s] * int(acc.sum())
            want_xy += cand[acc].tolist()
            ref_t[s] = np.concatenate([ref_t[s], np.full(int(acc.sum()), t)])
            ref_xy[s] = np.concatenate([ref_xy[s], cand[acc]])
        assert got_s.tolist() == want_s
        assert got_xy.tolist() == want_xy
        for s in range(n):  # the kept history is each sender's recent points, in order
            recent = ref_t[s] > t - window
            np.testing.assert_array_equal(h_t[start[s] : start[s + 1]], ref_t[s][recent])
            np.testing.assert_array_equal(h_xy[start[s] : start[s + 1]], ref_xy[s][recent])
    assert n_acc > 20 and n_rej > 20  # both outcomes exercised


def _plain_layers(
    tasks: list[str], max_step_epochs: int = 1, **over: object
) -> tuple[SearchGrid, object]:
    """16 x 16 fine cells (2 m), search cells of 4 x 4, D = 0 everywhere, ρ = 0, a(0) = 10 s;
    every layer steps every epoch unless ``max_step_epochs`` > 1 (D = 0 has no limit)."""
    from swarmcity.config import from_mapping

    g = SearchGrid.build(np.ones((16, 16), bool), GridGeometry((0.0, 0.0), 2.0, (16, 16)), 8.0)
    road = np.zeros(g.fine.shape, bool)
    road[:, 4:8] = True
    data: dict[str, object] = {
        "max_step_epochs": max_step_epochs,
        "environment": {"d_p_m2_s": 0.0},
        "traffic": {"d_road_m2_s": 0.0, "d_off_m2_s": 0.0, "d2_m2_s": 0.0, "rho_l2_1_s": 0.0},
    }
    for k, v in over.items():
        data.setdefault(k, {}).update(v)  # type: ignore[attr-defined]
    lp = from_mapping(LayerParams, data)
    return g, build_layers(g, road, road, tasks, lp, 0.5, 1, np.full(g.fine.shape, 10.0))


def _cells(*ij: tuple[int, int]) -> list[np.ndarray]:
    return [np.array(sorted(i * 16 + j for i, j in ij), dtype=np.int64)]


def test_layer_update_by_hand_entry_reset() -> None:
    """Spec §5.3 with D = 0, S_P = 1, δ = 1, T_b = 0.5 s, φ(0) = S a(0) = 10.

    Epoch 1, F_0 = ∅, F_1 = {(0,0), (0,1)}: production everywhere (H = ∅), φ = 10.5, then the
    entered cells reset: φ(0,0) = φ(0,1) = 0.
    Epoch 2, F_2 = {(0,1), (0,2)}: H = {(0,1)} does not produce and is not consumed again
    (stays 0); (0,0) left the footprint: 0 + 0.5 = 0.5; (0,2) entered: 11 -> 0; others 11.
    Search cell (0, 0) (fine cells [0, 4) x [0, 4)): (0.5 + 13·11)/16 = 143.5/16 = 8.96875.
    """
    _, ls = _plain_layers(["environment"])
    epoch_update(ls, _cells((0, 0), (0, 1)))
    phi = ls.phi["environment/P"][0]
    assert phi[0, 0] == 0.0 and phi[0, 1] == 0.0 and phi[5, 5] == 10.5
    epoch_update(ls, _cells((0, 1), (0, 2)))
    assert (phi[0, 0], phi[0, 1], phi[0, 2], phi[5, 5]) == (0.5, 0.0, 0.0, 11.0)
    assert ls.coarse["environment/P"][0][0, 0] == 8.96875
    assert ls.coarse["environment/P"][0][1, 1] == 11.0


def test_layer_update_by_hand_partial_and_continuous() -> None:
    """δ_P = 0.5: epoch 1 (0,0) = 10.5·0.5 = 5.25; epoch 2 (0,1) in H keeps 5.25, (0,0) gets
    5.25 + 0.5 = 5.75, (0,2) entered: 11·0.5 = 5.5. Continuous consumption (k_δ = 1 1/s):
    every covered cell is multiplied by e^{−0.5} each epoch: (0,0) = 10.5·e^{−0.5}, then still
    covered (no production in H): 10.5·e^{−1}."""
    _, ls = _plain_layers(["environment"], environment={"delta_p": 0.5})
    phi = ls.phi["environment/P"][0]
    epoch_update(ls, _cells((0, 0), (0, 1)))
    assert phi[0, 0] == 5.25
    epoch_update(ls, _cells((0, 1), (0, 2)))
    assert (phi[0, 0], phi[0, 1], phi[0, 2]) == (5.75, 5.25, 5.5)
    _, lc = _plain_layers(["environment"])
    lc.consumption = "continuous"
    phi = lc.phi["environment/P"][0]
    epoch_update(lc, _cells((0, 0)), epoch_s=0.5)
    assert phi[0, 0] == pytest.approx(10.5 * math.exp(-0.5), rel=1e-15)
    epoch_update(lc, _cells((0, 0)), epoch_s=0.5)
    assert phi[0, 0] == pytest.approx(10.5 * math.exp(-1.0), rel=1e-15)


def test_detection_source_by_hand() -> None:
    """Spec §4.2, §5.3 step 3: a car detected at fine cell (8, 5) adds s_car/9 = 1/9 1/s to S2
    at (8, 5) and its 8 neighbours, after consumption; L2 (φ_L2(0) = 0, D2 = 0, ρ = 0)
    integrates it from the next epoch: 0.5 s · 1/9 = 1/18 at each of the 9 cells. A source at
    the corner (0, 0) keeps the 4 stencil cells inside the grid: 4/9 in all."""
    _, ls = _plain_layers(["traffic"])
    epoch_update(ls, _cells(), {"traffic/S2": [np.array([[8, 5]])]})
    s2 = ls.s2["traffic/S2"][0]
    assert s2[7:10, 4:7].tolist() == [[1 / 9] * 3] * 3 and s2.sum() == pytest.approx(1.0)
    l2 = ls.phi["traffic/L2"][0]
    assert not l2.any()  # the source is added after this epoch's integration
    epoch_update(ls, _cells())
    np.testing.assert_allclose(l2[7:10, 4:7], 0.5 / 9, rtol=1e-15)
    assert l2.sum() == pytest.approx(0.5)
    s2c = np.zeros((16, 16))
    add_sources(s2c, np.array([[0, 0]]))
    assert s2c[:2, :2].tolist() == [[1 / 9] * 2] * 2 and s2c.sum() == pytest.approx(4 / 9)


def test_step_period_by_hand() -> None:
    """Spec §5.2: the largest w <= cap with w T_b <= c_s dl^2/(4 D_max + rho dl^2), c_s = 0.9
    (excerpt Eq. 12.10). dl = 2 m, T_b = 0.5 s: D = 0.5 -> limit 2 s, 0.9 * 2 / 0.5 = 3.6 -> 3;
    D = 1 -> 1 s -> 1.8 -> 1; D = 0.2 -> 5 s -> 9 -> the cap 4; D = 0, rho = 0 -> no limit ->
    the cap; cap 1 -> 1."""
    from swarmcity.pheromone import step_epochs

    assert step_epochs(0.5, 0.5, 2.0, 0.0, 4) == 3
    assert step_epochs(0.5, 0.5, 2.0, 0.0, 2) == 2
    assert step_epochs(0.5, 1.0, 2.0, 0.0, 4) == 1
    assert step_epochs(0.5, 0.2, 2.0, 0.0, 4) == 4
    assert step_epochs(0.5, 0.0, 2.0, 0.0, 7) == 7
    assert step_epochs(0.5, 0.5, 2.0, 0.0, 1) == 1
    _, ls = _plain_layers(["environment", "traffic"], max_step_epochs=4)
    assert {d.name: d.period for d in ls.defs} == {
        "environment/P": 4, "traffic/L1": 4, "traffic/L2": 4
    }  # fmt: skip


@pytest.mark.parametrize(
    ("over", "consumption"),
    [({}, "entry"), ({"environment": {"delta_p": 0.5}}, "entry"), ({}, "continuous")],
    ids=["reset", "partial", "continuous"],
)
def test_stepping_every_few_epochs_equals_every_epoch_without_diffusion(
    over: dict, consumption: str
) -> None:
    """With D = 0 (no diffusion) a layer stepped every 4 epochs is exactly the per-epoch update
    at every 4th epoch: the window's held cells produce nothing for the epochs they were held,
    and a consumption before the step takes its share of the production before it
    (consumption on entry with δ = 1 and 0.5, and continuous consumption). Random footprints."""
    rng = np.random.default_rng(3)
    _, every = _plain_layers(["environment", "traffic"], 1, **over)
    _, windowed = _plain_layers(["environment", "traffic"], 4, **over)
    for ls in (every, windowed):
        ls.consumption = consumption
    for epoch in range(1, 41):
        cells = [np.flatnonzero(rng.random(256) < 0.15)]
        det = {"traffic/S2": [rng.integers(0, 16, (1, 2))]}
        epoch_update(every, cells, det)
        epoch_update(windowed, cells, det)
        if epoch % 4 == 0:
            for name in ("environment/P", "traffic/L1"):
                np.testing.assert_allclose(
                    windowed.phi[name], every.phi[name], rtol=1e-12, atol=1e-12
                )
                np.testing.assert_allclose(
                    windowed.coarse[name], every.coarse[name], rtol=1e-12, atol=1e-12
                )
    assert every.phi["environment/P"].max() > 10.0  # ages grew
    assert (every.phi["environment/P"] < 5.0).any()  # and were consumed


def test_layer_spans_follow_the_area_and_the_sources() -> None:
    """Real cities: the maps' bounding box is mostly outside the flyable area, and the FTCS
    computes each row only over its span (LayerSet.spans). Two owners, an L-shaped area, a
    few epochs of footprints and detection sources, one source in a row and columns no face
    reaches (outside the area): everything equals the same layers computed over every cell,
    bit for bit, and the L2 span of that row was widened to the source (without the
    widening its L2 would stay 0 and the test fails)."""
    import copy

    area = np.zeros((48, 40), bool)
    area[:, :16] = True
    area[:16, :] = True
    g = SearchGrid.build(area, GridGeometry((0.0, 0.0), 2.0, (48, 40)), 8.0)
    road = np.zeros(g.fine.shape, bool)
    road[:, 5:7] = True
    road[10:12, :] = True
    a0 = np.full(g.fine.shape, 3.0)
    ls = build_layers(g, road, road, ["traffic"], LayerParams(), 0.5, 2, a0)
    ref = copy.deepcopy(ls)
    ref.spans = {}  # every cell
    assert ls.spans["traffic/L2"][1, 40].tolist() == [0, 16]  # row 40: area at columns < 16
    for e in range(6):
        f = np.zeros((2, *g.fine.shape), bool)
        f[0, 2 + e : 5 + e, 3:6] = True
        f[1, 8:11, 2 + 2 * e : 5 + 2 * e] = True
        cells = [np.array([[4 + e, 5]]), np.array([[10, 3 + e]])]
        if e == 2:
            cells[1] = np.array([[10, 3 + e], [40, 30]])  # (40, 30): outside the area
        for lay in (ls, ref):
            epoch_update(lay, f, {"traffic/S2": [c.copy() for c in cells]})
    for name in ls.phi:
        assert np.array_equal(ls.phi[name], ref.phi[name]), name
        assert np.array_equal(ls.coarse[name], ref.coarse[name]), name
    assert ls.phi["traffic/L2"][1, 40, 30] > 0  # the lone source was integrated
    assert ls.spans["traffic/L2"][1, 40].tolist()[1] >= 31


def test_owners_sharing_footprint_arrays_equal_each_owner_alone() -> None:
    """Owners that received the same footprints are given one F_k array (the swarm's epoch)
    and share its split and their step's source overrides (layers._owner_updates, _step).
    Four owners with diffusion, P stepping every few epochs, random footprints where owners
    0-2 share one array object each epoch and owner 3 differs: every owner's maps and means
    equal those of a one-owner layer set fed only that owner's footprints, bit for bit."""
    rng = np.random.default_rng(11)
    g = SearchGrid.build(np.ones((32, 24), bool), GridGeometry((0.0, 0.0), 2.0, (32, 24)), 8.0)
    road = np.zeros(g.fine.shape, bool)
    road[:, 8:11] = True
    lp = LayerParams()
    a0 = rng.uniform(1.0, 20.0, g.fine.shape)
    tasks = ["environment", "traffic"]
    four = build_layers(g, road, road, tasks, lp, 0.5, 4, a0)
    alone = [build_layers(g, road, road, tasks, lp, 0.5, 1, a0) for _ in range(4)]
    assert max(d.period for d in four.defs) > 1  # a windowed step is covered
    for _ in range(12):
        common = np.flatnonzero(rng.random(32 * 24) < 0.1)
        other = np.flatnonzero(rng.random(32 * 24) < 0.1)
        det = [rng.integers(0, 24, (1, 2)) for _ in range(4)]
        f_k = [common, common, common, other]
        epoch_update(four, f_k, {"traffic/S2": det})
        for m in range(4):
            epoch_update(alone[m], [f_k[m].copy()], {"traffic/S2": [det[m]]})
    for name in four.phi:
        for m in range(4):
            assert np.array_equal(four.phi[name][m], alone[m].phi[name][0]), (name, m)
            assert np.array_equal(four.coarse[name][m], alone[m].coarse[name][0]), (name, m)
    p = four.phi["environment/P"]
    assert not np.array_equal(p[0], p[3])
