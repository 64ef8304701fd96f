"""The numba battery kernel (fastbattery) equals battery_step(fast=False) bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

import swarmcity.battery as bat
from swarmcity import fastbattery
from swarmcity.battery import BatteryParams, BatteryState, BatteryUpdate, battery_step
from swarmcity.modes import Mode

needs_numba = pytest.mark.skipif(not fastbattery.AVAILABLE, reason="numba not installed")

FIELDS = ("mode", "started_return", "queued", "landed", "resumed", "resumed_base", "lost")
STATE_FIELDS = ("charge", "target_base", "queue_t_s", "timer_s")


def _same(x: np.ndarray, y: np.ndarray) -> bool:
    """Same dtype, shape and bytes (so -0.0 != 0.0 and NaN payloads count)."""
    return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()


def _assert_same(a: BatteryUpdate, b: BatteryUpdate) -> None:
    for f in FIELDS:
        assert _same(getattr(a, f), getattr(b, f)), f
    for f in STATE_FIELDS:
        assert _same(getattr(a.state, f), getattr(b.state, f)), f
        assert np.array_equal(getattr(a.state, f), getattr(b.state, f), equal_nan=True), f


def _random_case(rng: np.random.Generator, k: int) -> tuple[tuple, dict[str, int]]:
    """Random inputs of battery_step that reach every stage of the mode logic."""
    n = int(rng.integers(1, 13))
    nb = int(rng.integers(1, 6))
    bases = rng.integers(0, 5, (nb, 2)).astype(np.float64) * 40.0  # duplicates: ties
    if nb > 1 and rng.random() < 0.3:
        bases[1] = bases[0]
    mode = rng.integers(0, 6, n).astype(np.int8)
    target = np.where(mode == Mode.SURVEY, -1, rng.integers(0, nb, n)).astype(np.int64)
    target[(mode == Mode.LOST) & (rng.random(n) < 0.5)] = -1
    anchor = bases[np.where(target >= 0, target, rng.integers(0, nb, n))]
    kind = rng.integers(0, 6, n)
    off = np.empty((n, 2))
    for i in range(n):
        if kind[i] == 0:  # on or near the pad
            off[i] = rng.choice([0.0, 0.5, 1.0, -1.0, 2.0], 2)
        elif kind[i] == 1:  # near the ring
            off[i] = rng.uniform(-16.0, 16.0, 2)
        elif kind[i] == 2:  # far away
            off[i] = rng.uniform(-200.0, 200.0, 2)
        else:
            off[i] = rng.uniform(-1.2, 1.2, 2)
    pos = anchor + off
    mid = (kind == 5) & (nb > 1)
    if mid.any():  # midpoints between two bases: exact distance ties
        j = rng.integers(0, nb, (int(mid.sum()), 2))
        pos[mid] = (bases[j[:, 0]] + bases[j[:, 1]]) / 2.0
    pick = rng.integers(0, 5, n)
    charge = np.choose(
        pick, [rng.uniform(0, 1, n), np.full(n, 1e-5), rng.uniform(0.0, 0.12, n), 0.0 * pick, pick]
    ).astype(np.float64)
    charge[pick == 4] = 1.0
    queue_t = np.full(n, np.inf)
    q = mode == Mode.QUEUED
    queue_t[q] = rng.choice([0.0, 1.0, 2.0, 3.5], int(q.sum()))  # ties in the FIFO
    timer = np.zeros(n)
    pad = (mode == Mode.LANDED) | (mode == Mode.TAKEOFF)
    timer[pad] = rng.choice([0.05, 0.1, 1e-10, 0.0, 30.0, 1.0], int(pad.sum()))
    v_n = float(rng.choice([5.0, 8.0]))
    speed = rng.uniform(0.0, 12.0, n)
    speed[rng.random(n) < 0.3] = v_n
    dpsi = rng.uniform(-math.pi, math.pi, n)
    dpsi[rng.random(n) < 0.5] = 0.0
    if k % 17 == 0:  # non-finite inputs propagate as in numpy
        speed[0] = np.nan
        pos[-1, 0] = np.nan
        queue_t[q & (rng.random(n) < 0.5)] = np.nan
        charge[mode == Mode.LANDED] = -0.0  # np.maximum(-0.0, 0.0) is +0.0
        charge[rng.random(n) < 0.2] = np.nan
    params = BatteryParams(
        model=str(rng.choice(["time", "model_a"])),  # type: ignore[arg-type]
        endurance_s=float(rng.choice([200.0, 1200.0])),
        base_choice=str(rng.choice(["nearest", "least_eta"])),  # type: ignore[arg-type]
        takeoff_s=float(rng.choice([0.0, 0.1, 5.0])),
        land_radius_m=float(rng.choice([1.0, 1.5])),
        reserve_s=float(rng.choice([0.0, 60.0])),
    )
    load_kind = int(rng.integers(0, 3))
    load = None
    if load_kind == 1:
        load = rng.integers(0, 3, nb)
    elif load_kind == 2:
        load = rng.integers(0, 3, (n, nb))
    dt = float(rng.choice([0.1, 1.0]))
    t_s = float(rng.choice([10.0, 2.0]))
    state = BatteryState(charge, target, queue_t, timer)
    args = (mode, state, pos, speed, dpsi, t_s, dt, bases, v_n, params, load)
    return args, {"n": n}


@needs_numba
def test_kernel_equals_reference_on_random_states() -> None:
    rng = np.random.default_rng(12345)
    seen = dict.fromkeys(("started_return", "queued", "landed", "resumed", "lost"), 0)
    modes_seen: set[int] = set()
    takeoff_done = 0
    for k in range(3000):
        args, _ = _random_case(rng, k)
        ref = battery_step(*args, fast=False)
        up = bat._battery_step_kernel(*args)
        assert up is not None  # the kernel applies to these inputs
        _assert_same(up, ref)
        _assert_same(battery_step(*args, fast=True), ref)
        for f in seen:
            seen[f] += int(getattr(ref, f).sum())
        modes_seen |= set(ref.mode.tolist())
        takeoff_done += int(((args[0] == Mode.TAKEOFF) & ref.resumed).sum())
    assert min(seen.values()) > 50, seen
    assert modes_seen == set(range(6))
    assert takeoff_done > 10


@needs_numba
def test_kernel_landing_fifo_ties_and_busy_pad() -> None:
    """Two QUEUED heads on one pad: the FIFO order (time, then index) decides; busy pad waits."""
    p = BatteryParams()
    bases = np.array([[0.0, 0.0], [100.0, 0.0]])
    pos = np.array([[0.2, 0.0], [0.0, 0.3], [100.0, 0.5], [100.0, 0.0]])
    for qt, mode3 in (([1.0, 1.0], Mode.SURVEY), ([2.0, 1.0], Mode.LANDED), ([1.0, 1.0], 4)):
        mode = np.array([Mode.QUEUED, Mode.QUEUED, Mode.QUEUED, mode3], dtype=np.int8)
        tb = np.array([0, 0, 1, 1 if mode3 != Mode.SURVEY else -1])
        st = BatteryState(np.full(4, 0.5), tb, np.array([*qt, 0.0, np.inf]), np.full(4, 30.0))
        args = (mode, st, pos, np.zeros(4), np.zeros(4), 5.0, 0.1, bases, 5.0, p, None)
        ref = battery_step(*args, fast=False)
        _assert_same(bat._battery_step_kernel(*args), ref)
        assert ref.landed.sum() == (1 if mode3 != Mode.SURVEY else 2)


@needs_numba
def test_kernel_base_ties_pick_the_lowest_index() -> None:
    p = BatteryParams(base_choice="least_eta")
    bases = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 0.0]])
    pos = np.array([[50.0, 0.0], [100.0, 30.0], [50.0, 0.0]])
    st = BatteryState(np.full(3, 0.01), np.full(3, -1), np.full(3, np.inf), np.zeros(3))
    mode = np.zeros(3, dtype=np.int8)
    for load in (None, np.array([0, 0, 0]), np.array([[1, 0, 0], [0, 1, 0], [0, 0, 0]])):
        args = (mode, st, pos, np.zeros(3), np.zeros(3), 1.0, 0.1, bases, 5.0, p, load)
        ref = battery_step(*args, fast=False)
        _assert_same(bat._battery_step_kernel(*args), ref)
        assert ref.started_return.all()


@needs_numba
def test_kernel_falls_back_outside_its_domain() -> None:
    """No bases, int32 targets or a misshaped load: the numpy path runs instead."""
    p = BatteryParams(base_choice="least_eta")
    bases = np.array([[0.0, 0.0], [10.0, 0.0]])
    mode = np.zeros(2, dtype=np.int8)
    st = BatteryState(
        np.full(2, 0.5), np.full(2, -1, dtype=np.int32), np.full(2, np.inf), np.zeros(2)
    )
    args = (mode, st, bases, np.zeros(2), np.zeros(2), 1.0, 0.1, bases, 5.0, p, None)
    assert bat._battery_step_kernel(*args) is None
    assert battery_step(*args).state.target_base.dtype == np.int32  # the numpy path ran
    assert bat._battery_step_kernel(*args[:7], bases[:0], *args[8:]) is None
    st64 = BatteryState(st.charge, st.target_base.astype(np.int64), st.queue_t_s, st.timer_s)
    bad_load = (mode, st64, bases, np.zeros(2), np.zeros(2), 1.0, 0.1, bases, 5.0, p, [1, 2, 3])
    assert bat._battery_step_kernel(*bad_load) is None


def test_numpy_fast_path_without_numba(monkeypatch: pytest.MonkeyPatch) -> None:
    """With the kernel unavailable, battery_step(fast=True) is the numpy fast path (exact)."""
    rng = np.random.default_rng(7)
    cases = [_random_case(rng, k)[0] for k in range(300)]
    monkeypatch.setattr(fastbattery, "AVAILABLE", False)
    for args in cases:
        _assert_same(battery_step(*args, fast=True), battery_step(*args, fast=False))
