"""Radio: the 80-byte broadcast message, quantisation, delivery faults, position errors.

Spec algorithm.md §6.2-§6.4; excerpt §9.5 (2 Hz broadcasts, 80-byte XBee-class payload),
§11.5.1 (message loss, p_det), §12.4.3 (next_cell / exchanged_next_cell).

Public API (all arrays float64 unless stated; N drones):

Message layout (spec §6.3)
    ``HEADER_FORMAT = '<BBHhhBhhBBBBBBBB'`` (21 bytes), ``HEADER_SIZE``, ``MAX_SOURCES = 29``,
    ``MAX_MESSAGE_BYTES = 79``, ``INVALID_CELL = -1`` (decoded), 255 on the wire.
    ``MessageFields``: frozen record of one message (decoded units: m, m/s, 0..1, cells).
    ``pack_message(fields: MessageFields) -> bytes``: encode (quantises and saturates).
    ``unpack_message(data: bytes) -> MessageFields``: decode; raises ``ValueError`` if malformed.
    ``quantise_message(fields: MessageFields) -> MessageFields`` == ``unpack(pack(fields))``.

Vectorised quantisation (apply to (N, 2) / (N,) arrays in the hot loop; bit-identical to the
decoded message values):
    ``quantise_position(xy_m: (..., 2), step_m) -> (..., 2)``   ``step_m``, saturating int16
    ``position_step_m(geometry) -> float``: the area's position step (0.05 m up to 1638 m)
    ``quantise_velocity(v_m_s: (..., 2)) -> (..., 2)``  0.01 m/s, saturating int16
    ``quantise_altitude(z_m: (...)) -> (...)``          0.2 m, saturating uint8
    ``quantise_soc(soc: (...)) -> (...)``               0..1 in 255 steps
    ``encode_position`` / ``decode_position`` etc.: the integer codes themselves.
    ``source_offsets(fine, sender_xy_m: (2,), cells: (K, 2) int) -> (K, 2) int``, and
    ``source_cells(fine, sender_xy_m: (2,), offsets: (K, 2) int) -> (K, 2) int``: detection
    sources as fine-cell offsets from the fine cell containing the *quantised* sender position.

Delivery and faults (spec §6.4)
    ``RadioParams`` (broadcast period, version), ``FaultParams`` (p_loss, R_com, σ_pos, τ_pos,
    failures, p_det).
    ``delivery_mask(positions_m: (N, 2), alive: (N,) bool, params: FaultParams, rng) -> (N, N)
    bool``: ``mask[s, r]`` = the epoch message of sender ``s`` reaches receiver ``r``; the
    diagonal (own message) is True for live agents. One (N, N) uniform draw per call, always.
    ``failure_times(n: int, params: FaultParams, rng) -> (N,) float``: t_fail per drone (inf =
    never); ``round(share * N)`` drones chosen at random fail at ``failure_time_s``.
    ``position_error_init(n, params, rng) -> (N, 2)`` and
    ``position_error_step(error_m: (N, 2), params, epoch_s, rng) -> (N, 2)``: AR(1) Gaussian
    error, per-axis std σ_pos, correlation exp(-T_b/τ_pos) between epochs (τ_pos = 0:
    independent), stationary from the start. p̂ = p + e, e held for one epoch.
    Detection with probability p_det is drawn where detections are made
    (``bridge.cosim.sensors.camera_hits``).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarmcity.config import Config, param
from swarmcity.grid import GridGeometry

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

# --- layout (spec §6.3) -----------------------------------------------------------------------
HEADER_FORMAT = "<BBHhhBhhBBBBBBBB"
HEADER_SIZE = struct.calcsize(HEADER_FORMAT)  # 21
MAX_SOURCES = 29
MAX_NIBBLE = 15
MAX_MESSAGE_BYTES = HEADER_SIZE + 2 * MAX_SOURCES  # 79
INVALID_CELL = -1  # decoded value of an invalid cell index (the excerpt's [-1, -1])
_WIRE_INVALID = 255  # on-the-wire value of an invalid u8 index / base

#: Position step of an area whose coordinates stay within 32767 x 0.05 = 1638.35 m of the
#: origin; larger areas double it until the int16 codes reach (:func:`position_step_m`).
POS_STEP_M = 0.05
VEL_STEP_M_S = 0.01
ALT_STEP_M = 0.2
SOC_STEPS = 255
MSG_TYPE_BROADCAST = 0
PROTOCOL_VERSION = 1

_I16_LO, _I16_HI = -32768, 32767

assert HEADER_SIZE == 21


@dataclass(frozen=True)
class RadioParams(Config):
    """Broadcast settings (spec §6.2; excerpt §9.5: f_b = 2 Hz)."""

    period_s: float = param(0.5, lo=0.0, lo_open=True, hi=10.0, doc="broadcast/map epoch T_b, s")
    version: int = param(PROTOCOL_VERSION, lo=0, hi=15, doc="protocol version nibble")


@dataclass(frozen=True)
class FaultParams(Config):
    """Faults of spec §6.4, all off by default."""

    p_loss: float = param(0.0, lo=0.0, hi=1.0, doc="Bernoulli loss per (sender, receiver, epoch)")
    r_com_m: float = param(math.inf, lo=0.0, lo_open=True, doc="radio range R_com, m")
    sigma_pos_m: float = param(0.0, lo=0.0, hi=100.0, doc="position error std per axis, m")
    tau_pos_s: float = param(0.0, lo=0.0, doc="position error correlation time, s (0: white)")
    failure_share: float = param(0.0, lo=0.0, hi=1.0, doc="share of drones that fail")
    failure_time_s: float = param(math.inf, lo=0.0, doc="time at which they fail, s")
    p_det: float = param(1.0, lo=0.0, hi=1.0, doc="detection probability in a footprint")


@dataclass(frozen=True)
class MessageFields:
    """One broadcast message, decoded (spec §6.3).

    Cells are ``(I, J)`` search-cell indices, ``(-1, -1)`` when invalid; ``target_base`` is -1
    for none; ``car_sources`` / ``ped_sources`` are fine-cell offsets ``(di, dj)`` in [-128, 127]
    from the fine cell of the quantised (x, y). ``mode`` is a :class:`swarmcity.modes.Mode` code
    (0..7), ``task`` 0..3, ``soc`` state of charge 0..1. ``epoch`` is the epoch counter mod 2^16.
    """

    sender: int
    epoch: int
    x_m: float
    y_m: float
    z_m: float = 20.0
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    next_cell: tuple[int, int] = (INVALID_CELL, INVALID_CELL)
    exchanged_next_cell: tuple[int, int] = (INVALID_CELL, INVALID_CELL)
    mode: int = 0
    sensing: bool = True
    task: int = 0
    soc: float = 1.0
    target_base: int = -1
    car_sources: tuple[tuple[int, int], ...] = ()
    ped_sources: tuple[tuple[int, int], ...] = ()
    version: int = PROTOCOL_VERSION
    msg_type: int = MSG_TYPE_BROADCAST


# --- integer codes and quantisation (vectorised) ----------------------------------------------
def _sat_round(x: FloatArray, step: float, lo: int, hi: int) -> IntArray:
    """round(x / step) saturated to [lo, hi] (round half to even, numpy ``rint``)."""
    q = np.rint(np.asarray(x, dtype=np.float64) / step)
    return np.clip(q, lo, hi).astype(np.int64)


def position_step_m(geometry: GridGeometry) -> float:
    """The position step of the area ``geometry`` covers (spec §6.3): POS_STEP_M * 2^k, m, for
    the smallest k >= 0 whose int16 codes reach every point of the area from the origin (0.05 m
    up to 1638.35 m, 0.1 m up to 3276.7 m, ...). Every agent knows the area, so sender and
    receivers agree on it. A fixed 0.05 m step would saturate every position beyond 1638 m:
    drones there would broadcast (and consume their maps at) the clamped position."""
    x0, x1, y0, y1 = geometry.extent_m
    reach = max(abs(x0), abs(x1), abs(y0), abs(y1))
    step = POS_STEP_M
    while _I16_HI * step < reach:
        step *= 2.0
    return step


def encode_position(xy_m: FloatArray, step_m: float = POS_STEP_M) -> IntArray:
    """int16 codes (..., 2) of positions (..., 2) m from the area origin (``step_m``, the
    area's :func:`position_step_m`; saturating)."""
    return _sat_round(xy_m, step_m, _I16_LO, _I16_HI)


def decode_position(code: IntArray, step_m: float = POS_STEP_M) -> FloatArray:
    """Positions (..., 2) m of int16 codes (..., 2) in steps of ``step_m``."""
    return np.asarray(code, dtype=np.float64) * step_m


def encode_velocity(v_m_s: FloatArray) -> IntArray:
    """int16 codes (..., 2) of velocities (..., 2) m/s (0.01 m/s, saturating)."""
    return _sat_round(v_m_s, VEL_STEP_M_S, _I16_LO, _I16_HI)


def decode_velocity(code: IntArray) -> FloatArray:
    """Velocities (..., 2) m/s of int16 codes."""
    return np.asarray(code, dtype=np.float64) * VEL_STEP_M_S


def encode_altitude(z_m: FloatArray) -> IntArray:
    """uint8 codes of altitudes m (0.2 m, 0..51 m)."""
    return _sat_round(z_m, ALT_STEP_M, 0, 255)


def decode_altitude(code: IntArray) -> FloatArray:
    """Altitudes m of uint8 codes."""
    return np.asarray(code, dtype=np.float64) * ALT_STEP_M


def encode_soc(soc: FloatArray) -> IntArray:
    """uint8 codes of states of charge in [0, 1] (255 steps, saturating)."""
    return _sat_round(soc, 1.0 / SOC_STEPS, 0, SOC_STEPS)


def decode_soc(code: IntArray) -> FloatArray:
    """States of charge of uint8 codes: code / 255."""
    return np.asarray(code, dtype=np.float64) / SOC_STEPS


def quantise_position(xy_m: FloatArray, step_m: float) -> FloatArray:
    """Positions (..., 2) m as every receiver decodes them (spec §6.3: steps of ``step_m``, the
    area's :func:`position_step_m`; no default, so that no caller saturates a large area)."""
    return decode_position(encode_position(xy_m, step_m), step_m)


def quantise_velocity(v_m_s: FloatArray) -> FloatArray:
    """Velocities (..., 2) m/s as decoded (spec §6.3: 0.01 m/s steps)."""
    return decode_velocity(encode_velocity(v_m_s))


def quantise_altitude(z_m: FloatArray) -> FloatArray:
    """Altitudes m as decoded."""
    return decode_altitude(encode_altitude(z_m))


def quantise_soc(soc: FloatArray) -> FloatArray:
    """States of charge as decoded."""
    return decode_soc(encode_soc(soc))


def source_offsets(fine: GridGeometry, sender_xy_m: FloatArray, cells: IntArray) -> IntArray:
    """Fine-cell offsets (K, 2) of detection-source cells (K, 2) from the sender's fine cell.

    The sender cell is that of the *quantised* position, so that every map decodes the same
    cells. Raises ``ValueError`` if an offset does not fit in int8.
    """
    xy = np.asarray(sender_xy_m, dtype=np.float64)
    base = fine.index_of(quantise_position(xy, position_step_m(fine)))
    off = np.asarray(cells, dtype=np.int64).reshape(-1, 2) - base
    if off.size and (off.min() < -128 or off.max() > 127):
        raise ValueError("detection source too far from the sender for an int8 offset")
    return off


def source_cells(fine: GridGeometry, sender_xy_m: FloatArray, offsets: IntArray) -> IntArray:
    """Fine cells (K, 2) of offsets (K, 2) from the fine cell of the quantised sender position."""
    xy = np.asarray(sender_xy_m, dtype=np.float64)
    base = fine.index_of(quantise_position(xy, position_step_m(fine)))
    return np.asarray(offsets, dtype=np.int64).reshape(-1, 2) + base


# --- pack / unpack (spec §6.3) ----------------------------------------------------------------
def _cell_to_wire(cell: tuple[int, int]) -> tuple[int, int]:
    i, j = int(cell[0]), int(cell[1])
    if i < 0 or j < 0:
        return _WIRE_INVALID, _WIRE_INVALID
    if i >= _WIRE_INVALID or j >= _WIRE_INVALID:
        raise ValueError(f"cell index {cell} does not fit in u8 (255 is invalid)")
    return i, j


def _cell_from_wire(i: int, j: int) -> tuple[int, int]:
    if i == _WIRE_INVALID or j == _WIRE_INVALID:
        return INVALID_CELL, INVALID_CELL
    return i, j


def pack_message(fields: MessageFields, pos_step_m: float = POS_STEP_M) -> bytes:
    """Encode one message: 21-byte header plus 2 bytes per source, at most 79 bytes
    (positions in steps of ``pos_step_m``, the area's :func:`position_step_m`).

    Continuous values are quantised and saturated (see ``quantise_*``); raises ``ValueError`` on
    out-of-range discrete fields (ids, cells >= 255, mode > 7, task > 3, too many sources).
    """
    f = fields
    n_car, n_ped = len(f.car_sources), len(f.ped_sources)
    if n_car > MAX_NIBBLE or n_ped > MAX_NIBBLE or n_car + n_ped > MAX_SOURCES:
        raise ValueError(f"too many sources: {n_car} cars + {n_ped} pedestrians")
    if not (0 <= f.version <= 15 and 0 <= f.msg_type <= 15):
        raise ValueError("version and message type are 4-bit")
    if not (0 <= f.sender <= 255):
        raise ValueError("sender id is u8")
    if not (0 <= f.mode <= 7 and 0 <= f.task <= 3):
        raise ValueError("mode is 3-bit and task 2-bit")
    if f.target_base > 254:
        raise ValueError("target base must be < 255")
    base = _WIRE_INVALID if f.target_base < 0 else int(f.target_base)
    x, y = (int(c) for c in encode_position(np.array([f.x_m, f.y_m]), pos_step_m))
    vx, vy = (int(c) for c in encode_velocity(np.array([f.vx_m_s, f.vy_m_s])))
    z = int(encode_altitude(np.array(f.z_m)))
    soc = int(encode_soc(np.array(f.soc)))
    ni, nj = _cell_to_wire(f.next_cell)
    ei, ej = _cell_to_wire(f.exchanged_next_cell)
    flags = (int(f.mode) & 0x7) | (int(bool(f.sensing)) << 3) | ((int(f.task) & 0x3) << 4)
    head = struct.pack(
        HEADER_FORMAT,
        (f.version << 4) | f.msg_type,
        f.sender,
        f.epoch % 65536,
        x,
        y,
        z,
        vx,
        vy,
        ni,
        nj,
        ei,
        ej,
        flags,
        soc,
        base,
        (n_car << 4) | n_ped,
    )
    src = [*f.car_sources, *f.ped_sources]
    body = struct.pack(f"<{2 * len(src)}b", *(int(v) for s in src for v in s)) if src else b""
    return head + body


def unpack_message(data: bytes, pos_step_m: float = POS_STEP_M) -> MessageFields:
    """Decode one message produced by :func:`pack_message` with the same ``pos_step_m``;
    ``ValueError`` if malformed."""
    if len(data) < HEADER_SIZE:
        raise ValueError(f"message too short: {len(data)} bytes")
    (vt, sender, epoch, x, y, z, vx, vy, ni, nj, ei, ej, flags, soc, base, counts) = (
        struct.unpack_from(HEADER_FORMAT, data)
    )
    n_car, n_ped = counts >> 4, counts & 0xF
    if n_car + n_ped > MAX_SOURCES or len(data) != HEADER_SIZE + 2 * (n_car + n_ped):
        raise ValueError("message length does not match its source counts")
    vals = struct.unpack_from(f"<{2 * (n_car + n_ped)}b", data, HEADER_SIZE)
    pairs = tuple((vals[2 * k], vals[2 * k + 1]) for k in range(n_car + n_ped))
    xy = decode_position(np.array([x, y]), pos_step_m)
    v = decode_velocity(np.array([vx, vy]))
    return MessageFields(
        sender=sender,
        epoch=epoch,
        x_m=float(xy[0]),
        y_m=float(xy[1]),
        z_m=float(decode_altitude(np.array(z))),
        vx_m_s=float(v[0]),
        vy_m_s=float(v[1]),
        next_cell=_cell_from_wire(ni, nj),
        exchanged_next_cell=_cell_from_wire(ei, ej),
        mode=flags & 0x7,
        sensing=bool((flags >> 3) & 1),
        task=(flags >> 4) & 0x3,
        soc=float(decode_soc(np.array(soc))),
        target_base=-1 if base == _WIRE_INVALID else base,
        car_sources=pairs[:n_car],
        ped_sources=pairs[n_car:],
        version=vt >> 4,
        msg_type=vt & 0xF,
    )


def quantise_message(fields: MessageFields, pos_step_m: float = POS_STEP_M) -> MessageFields:
    """The record every receiver sees: ``unpack_message(pack_message(fields))``."""
    return unpack_message(pack_message(fields, pos_step_m), pos_step_m)


# --- delivery and faults (spec §6.4) ----------------------------------------------------------
def delivery_mask(
    positions_m: FloatArray,
    alive: BoolArray,
    params: FaultParams,
    rng: np.random.Generator,
) -> BoolArray:
    """(N, N) bool, ``[s, r]`` True if the epoch message of sender s reaches receiver r.

    Args:
        positions_m: (N, 2) *true* positions p (the range test uses them), m.
        alive: (N,) bool, agents still in the swarm (not failed, not lost). Landed agents are
            alive: they keep receiving (and sending, if the swarm makes them broadcast).
        params: p_loss (Bernoulli per pair and epoch) and r_com_m.
        rng: the message-loss stream; exactly one ``rng.random((N, N))`` draw per call, so the
            stream stays aligned whatever p_loss is.
    """
    p = np.asarray(positions_m, dtype=np.float64)
    alive = np.asarray(alive, dtype=bool)
    n = len(p)
    draw = rng.random((n, n))
    ok = draw >= params.p_loss
    if math.isfinite(params.r_com_m):
        d2 = np.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=-1)
        ok &= d2 <= params.r_com_m**2
    np.fill_diagonal(ok, True)
    ok &= alive[:, None] & alive[None, :]
    return ok


def failure_times(n: int, params: FaultParams, rng: np.random.Generator) -> FloatArray:
    """(N,) failure time t_fail per drone, s (inf: never). round(share·N) drones drawn at random."""
    t = np.full(n, np.inf)
    k = round(params.failure_share * n)
    who = rng.permutation(n)[:k]
    t[who] = params.failure_time_s
    return t


def _ar_coefficient(params: FaultParams, epoch_s: float) -> float:
    return 0.0 if params.tau_pos_s <= 0.0 else math.exp(-epoch_s / params.tau_pos_s)


def position_error_init(n: int, params: FaultParams, rng: np.random.Generator) -> FloatArray:
    """(N, 2) stationary initial position error e ~ N(0, σ_pos²) per axis, m."""
    return params.sigma_pos_m * rng.standard_normal((n, 2))


def position_error_step(
    error_m: FloatArray, params: FaultParams, epoch_s: float, rng: np.random.Generator
) -> FloatArray:
    """Next epoch's error (N, 2): e' = a·e + sqrt(1 − a²)·σ·w, a = exp(−T_b/τ_pos), m."""
    a = _ar_coefficient(params, epoch_s)
    w = rng.standard_normal(np.shape(error_m))
    return a * np.asarray(error_m, dtype=np.float64) + math.sqrt(1.0 - a * a) * (
        params.sigma_pos_m * w
    )
