"""Radio: message layout and round trip, quantisation, delivery and position errors (spec §6)."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmcity.config import from_mapping
from swarmcity.grid import GridGeometry
from swarmcity.radio import (
    HEADER_FORMAT,
    HEADER_SIZE,
    MAX_MESSAGE_BYTES,
    POS_STEP_M,
    FaultParams,
    MessageFields,
    delivery_mask,
    failure_times,
    pack_message,
    position_error_init,
    position_error_step,
    quantise_altitude,
    quantise_message,
    quantise_position,
    quantise_soc,
    quantise_velocity,
    source_cells,
    source_offsets,
    unpack_message,
)

cells = st.one_of(st.just((-1, -1)), st.tuples(st.integers(0, 254), st.integers(0, 254)))
offsets = st.tuples(st.integers(-128, 127), st.integers(-128, 127))


@st.composite
def messages(draw: st.DrawFn) -> MessageFields:
    n_car = draw(st.integers(0, 15))
    n_ped = draw(st.integers(0, min(15, 29 - n_car)))
    return MessageFields(
        sender=draw(st.integers(0, 255)),
        epoch=draw(st.integers(0, 65535)),
        x_m=draw(st.floats(-1638.0, 1638.0)),
        y_m=draw(st.floats(-1638.0, 1638.0)),
        z_m=draw(st.floats(0.0, 51.0)),
        vx_m_s=draw(st.floats(-300.0, 300.0)),
        vy_m_s=draw(st.floats(-300.0, 300.0)),
        next_cell=draw(cells),
        exchanged_next_cell=draw(cells),
        mode=draw(st.integers(0, 5)),
        sensing=draw(st.booleans()),
        task=draw(st.integers(0, 2)),
        soc=draw(st.floats(0.0, 1.0)),
        target_base=draw(st.integers(-1, 254)),
        car_sources=tuple(draw(st.lists(offsets, min_size=n_car, max_size=n_car))),
        ped_sources=tuple(draw(st.lists(offsets, min_size=n_ped, max_size=n_ped))),
    )


def test_layout_constants() -> None:
    assert struct.calcsize(HEADER_FORMAT) == HEADER_SIZE == 21
    assert MAX_MESSAGE_BYTES == 79 < 80


@settings(max_examples=300, deadline=None)
@given(messages())
def test_round_trip(msg: MessageFields) -> None:
    data = pack_message(msg)
    assert len(data) == HEADER_SIZE + 2 * (len(msg.car_sources) + len(msg.ped_sources)) <= 79
    dec = unpack_message(data)
    # discrete fields survive exactly
    for name in (
        "sender",
        "epoch",
        "next_cell",
        "exchanged_next_cell",
        "mode",
        "sensing",
        "task",
        "target_base",
        "car_sources",
        "ped_sources",
        "version",
        "msg_type",
    ):
        assert getattr(dec, name) == getattr(msg, name), name
    # continuous fields within half a step, and equal to the vectorised quantisers
    assert abs(dec.x_m - msg.x_m) <= 0.025 + 1e-9 and abs(dec.y_m - msg.y_m) <= 0.025 + 1e-9
    assert abs(dec.vx_m_s - msg.vx_m_s) <= 0.005 + 1e-9
    assert abs(dec.soc - msg.soc) <= 0.5 / 255 + 1e-12
    q = quantise_position(np.array([msg.x_m, msg.y_m]), POS_STEP_M)
    assert (dec.x_m, dec.y_m) == (q[0], q[1])
    v = quantise_velocity(np.array([msg.vx_m_s, msg.vy_m_s]))
    assert (dec.vx_m_s, dec.vy_m_s) == (v[0], v[1])
    assert dec.z_m == quantise_altitude(np.array(msg.z_m))
    assert dec.soc == quantise_soc(np.array(msg.soc))
    # idempotent: packing the decoded message gives the same bytes
    assert pack_message(dec) == data
    assert quantise_message(msg) == dec


def test_vectorised_quantise_equals_pack_unpack_on_arrays() -> None:
    rng = np.random.default_rng(1)
    xy = rng.uniform(-50, 900, (200, 2))
    v = rng.uniform(-8, 8, (200, 2))
    soc = rng.uniform(0, 1, 200)
    qxy, qv, qs = quantise_position(xy, POS_STEP_M), quantise_velocity(v), quantise_soc(soc)
    for i in range(200):
        m = unpack_message(
            pack_message(
                MessageFields(0, 0, xy[i, 0], xy[i, 1], 20.0, v[i, 0], v[i, 1], soc=soc[i])
            )
        )
        assert (m.x_m, m.y_m, m.vx_m_s, m.vy_m_s, m.soc) == (
            qxy[i, 0],
            qxy[i, 1],
            qv[i, 0],
            qv[i, 1],
            qs[i],
        )


def test_saturation_and_errors() -> None:
    m = unpack_message(pack_message(MessageFields(1, 70000, 5000.0, -5000.0)))
    assert m.x_m == pytest.approx(32767 * 0.05) and m.y_m == pytest.approx(-32768 * 0.05)
    assert m.epoch == 70000 % 65536
    with pytest.raises(ValueError):
        pack_message(MessageFields(1, 0, 0.0, 0.0, car_sources=((0, 0),) * 16))
    with pytest.raises(ValueError):
        pack_message(
            MessageFields(1, 0, 0.0, 0.0, car_sources=((0, 0),) * 15, ped_sources=((0, 0),) * 15)
        )
    with pytest.raises(ValueError):
        unpack_message(b"\x00" * 10)
    with pytest.raises(ValueError):
        unpack_message(pack_message(MessageFields(1, 0, 0.0, 0.0))[:-1] + b"")  # truncated


def test_source_offsets_round_trip() -> None:
    fine = GridGeometry((0.0, 0.0), 2.0, (400, 400))
    sender = np.array([101.37, 55.02])
    cells_in = np.array([[50, 27], [52, 30], [45, 20]])
    off = source_offsets(fine, sender, cells_in)
    assert np.array_equal(source_cells(fine, quantise_position(sender, POS_STEP_M), off), cells_in)


def test_delivery_mask() -> None:
    rng = np.random.default_rng(0)
    n = 6
    pos = np.array([[0.0, 0.0], [10, 0], [100, 0], [0, 10], [5, 5], [3, 3]])
    alive = np.array([True, True, True, True, True, False])
    m = delivery_mask(pos, alive, FaultParams(), rng)
    assert m[:5, :5].all() and not m[5].any() and not m[:, 5].any()
    m = delivery_mask(pos, np.ones(n, bool), FaultParams(r_com_m=20.0), rng)
    assert not m[0, 2] and not m[2, 0] and m[0, 1] and np.diag(m).all()
    # Bernoulli loss rate
    big = np.zeros((50, 2))
    rates = [delivery_mask(big, np.ones(50, bool), FaultParams(p_loss=0.3), rng) for _ in range(20)]
    off = ~np.eye(50, dtype=bool)
    loss = 1 - np.mean([r[off].mean() for r in rates])
    assert abs(loss - 0.3) < 0.02
    assert all(np.diag(r).all() for r in rates)


def test_failures_and_params() -> None:
    p = from_mapping(FaultParams, {"failure_share": 0.5, "failure_time_s": 600})
    t = failure_times(10, p, np.random.default_rng(3))
    assert np.sum(t == 600.0) == 5 and np.sum(np.isinf(t)) == 5
    assert np.isinf(failure_times(10, FaultParams(), np.random.default_rng(3))).all()


def test_position_error_ar1_statistics() -> None:
    p = FaultParams(sigma_pos_m=3.0, tau_pos_s=5.0)
    rng = np.random.default_rng(7)
    e = position_error_init(4000, p, rng)
    e1 = e
    for _ in range(10):
        e1 = position_error_step(e1, p, 0.5, rng)
    assert abs(e1.std() - 3.0) < 0.1  # stationary
    corr = np.mean(e * e1) / 9.0
    assert abs(corr - math.exp(-5.0 / 5.0)) < 0.04
    white = position_error_step(e, FaultParams(sigma_pos_m=3.0), 0.5, rng)
    assert abs(np.mean(white * e) / 9.0) < 0.04
    assert not position_error_step(e, FaultParams(), 0.5, rng).any()


def test_quantisation_by_hand() -> None:
    """Spec §6.3: positions in 0.05 m steps, velocities in 0.01 m/s steps, int16 saturating,
    round half to even; -0.0 comes back as +0.0 (the integer round trip).

    0.12 m / 0.05 = 2.4 -> 2 -> 0.1 m; -0.13 / 0.05 = -2.6 -> -3; 1e9 saturates at 32767;
    -1e9 at -32768; 0.125 / 0.05 = 2.5 -> 2 (even). Velocities: 0.014 / 0.01 = 1.4 -> 1;
    -0.016 -> -2; 0.025 / 0.01 = 2.5 -> 2.
    """
    from swarmcity.radio import quantise_position, quantise_velocity

    got = quantise_position(np.array([[0.12, -0.13], [1e9, -1e9], [0.125, -0.0]]), 0.05)
    want = np.array([[2, -3], [32767, -32768], [2, 0]]) * 0.05
    np.testing.assert_array_equal(got, want)
    assert not np.signbit(got[2, 1])
    got = quantise_velocity(np.array([[0.014, -0.016], [0.025, 1e6]]))
    np.testing.assert_array_equal(got, np.array([[1, -2], [2, 32767]]) * 0.01)


def test_position_step_covers_the_area() -> None:
    """Spec §6.3: 0.05 m while the area reaches at most 32767 x 0.05 = 1638.35 m from the
    origin, doubled until the int16 codes reach it: 3200 m -> 0.1 m; the DRT city (1320 x 1672
    fine cells of 2 m: 3344 m) -> 0.2 m (0.1 m reaches 3276.7 m only). A position near the far
    corner survives quantisation and the message round trip to within half a step."""
    from swarmcity.radio import position_step_m

    assert position_step_m(GridGeometry((0.0, 0.0), 2.0, (400, 400))) == 0.05
    assert position_step_m(GridGeometry((0.0, 0.0), 2.0, (819, 100))) == 0.05  # 1638 m
    assert position_step_m(GridGeometry((0.0, 0.0), 2.0, (820, 100))) == 0.1  # 1640 m
    assert position_step_m(GridGeometry((0.0, 0.0), 2.0, (1600, 1600))) == 0.1
    assert position_step_m(GridGeometry((-2000.0, 0.0), 2.0, (10, 10))) == 0.1  # |x0| counts
    drt = GridGeometry((0.0, 0.0), 2.0, (1320, 1672))
    step = position_step_m(drt)
    assert step == 0.2
    xy = np.array([[2630.03, 3339.91], [1903.47, 400.21]])
    assert np.all(np.abs(quantise_position(xy, step) - xy) <= step / 2 + 1e-9)
    m = unpack_message(pack_message(MessageFields(1, 0, 2630.03, 3339.91), step), step)
    assert abs(m.x_m - 2630.03) <= step / 2 and abs(m.y_m - 3339.91) <= step / 2
    assert quantise_position(xy, 0.05)[0, 0] == pytest.approx(1638.35, abs=1e-9)  # saturates


def test_drone_far_from_the_origin_broadcasts_and_consumes_where_it_is() -> None:
    """A drone surveying 2300 m from the origin (plain area 2400 x 160 m): its broadcast
    position is its estimate to within half the area's step, and its footprint consumes the
    map P under it (δ_P = 1 on entry; what diffuses back in stays far below the unobserved
    level), not at a clamped position 1638 m out."""
    from swarmcity.config import from_mapping
    from swarmcity.grid import SearchGrid
    from swarmcity.modes import Mode
    from swarmcity.params import SwarmParams
    from swarmcity.radio import position_step_m
    from swarmcity.swarm import Detections, Swarm, World

    grid = SearchGrid.build(
        np.ones((1200, 80), bool), GridGeometry((0.0, 0.0), 2.0, (1200, 80)), 16.0
    )
    world = World.plain(grid, np.array([[2300.0, 80.0]]))
    params = from_mapping(SwarmParams, {"battery": {"endurance_s": 1e6}})
    sw = Swarm(world, params, 1, "bbsva", 1, "environment",
               initial_age_s=np.full(grid.fine.shape, 100.0))  # fmt: skip
    step = position_step_m(grid.fine)
    assert step == 0.1
    checked = 0
    for k in range(120):
        sw.epoch(k * sw.epoch_s, Detections.empty())
        if sw.mode[0] == Mode.SURVEY and sw.sensing[0]:
            assert np.all(np.abs(sw.broadcast_xy_m - sw.est_xy_m) <= step / 2 + 1e-9)
            i, j = grid.fine.index_of(sw.est_xy_m)[0]
            phi = sw.knowledge.layers.phi["environment/P"][0]
            assert phi[i, j] < 0.2 * np.median(phi)  # consumed (unobserved cells: 100 s + t)
            checked += 1
        for _ in range(5):
            sw.step()
    assert checked > 50 and sw.est_xy_m[0, 0] > 2000.0
