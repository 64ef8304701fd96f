"""``/truth/traffic``: the ground truth of the traffic, a whole TrafficFrame per instant, stored
quantised (positions to 1 cm, NOx to 1 µg/s) so that the log stays small and a replay of it is
bit-identical to the live run, which senses the same quantised frame (:func:`quantise_frame`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import orjson

from bridge.log.jsonrecord import (
    INT,
    RGB,
    STR,
    TIME,
    FloatArray,
    IntArray,
    array,
    array_equal_records,
    dumps,
    pack_rgb,
    schema_of,
    unpack_rgb,
    xy_pairs,
)
from bridge.log.names import POSITION_QUANTUM_M
from bridge.traffic.protocol import TrafficFrame

TRAFFIC_SCHEMA: dict[str, Any] = schema_of(
    "swarmcity.TrafficTruth",
    "Ground truth of the traffic at one instant (a bridge.traffic TrafficFrame). Positions are "
    "QUANTISED to integer centimetres and NOx to integer ug/s to keep the log small; the live run "
    "senses the same quantised values (bridge.log.truth.quantise_frame).",
    {
        "t_s": TIME,
        "veh_id": array(STR, "SUMO vehicle ids"),
        "veh_x_cm": array(INT, "vehicle x, integer cm (x_m = veh_x_cm / 100)"),
        "veh_y_cm": array(INT, "vehicle y, integer cm"),
        "veh_type": array(STR, "SUMO vehicle type ids"),
        "veh_colour": array(RGB, "colour packed as 0xRRGGBB"),
        "veh_nox_ug_s": array(INT, "NOx emission rate, integer ug/s (mg/s = value / 1000)"),
        "ped_id": array(STR, "ids of walking persons"),
        "ped_x_cm": array(INT, "person x, integer cm"),
        "ped_y_cm": array(INT, "person y, integer cm"),
        "teleports": {"type": "integer", "minimum": 0, "description": "teleports since last"},
    },
)


def _cm(xy: Any) -> IntArray:
    """(n, 2) positions, m -> integer centimetres."""
    m = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return np.rint(m / POSITION_QUANTUM_M).astype(np.int64)


def _ug_s(nox_mg_s: Any) -> IntArray:
    """(n,) NOx rates, mg/s -> integer µg/s."""
    return np.rint(np.asarray(nox_mg_s, dtype=np.float64) * 1000.0).astype(np.int64)


def quantise_frame(frame: TrafficFrame) -> TrafficFrame:
    """The frame as ``/truth/traffic`` stores it: positions to 1 cm, NOx to 1 µg/s.

    The live loop must give the swarm this frame (not the raw one), so that a replay of the log is
    bit-identical to the live run. Idempotent.
    """
    return dataclasses.replace(
        frame,
        vehicle_xy_m=_cm(frame.vehicle_xy_m).astype(np.float64) / 100.0,
        vehicle_nox_mg_s=np.rint(np.asarray(frame.vehicle_nox_mg_s, dtype=np.float64) * 1000.0)
        / 1000.0,
        vehicle_colour=np.asarray(frame.vehicle_colour, dtype=np.uint8).reshape(-1, 3),
        person_xy_m=_cm(frame.person_xy_m).astype(np.float64) / 100.0,
    )


def encode_traffic(frame: TrafficFrame) -> bytes:
    """``/truth/traffic`` JSON bytes of ``frame`` (quantised, see :func:`quantise_frame`)."""
    v, p = _cm(frame.vehicle_xy_m), _cm(frame.person_xy_m)
    return dumps(
        {
            "t_s": float(frame.t_s),
            "veh_id": list(frame.vehicle_ids),
            "veh_x_cm": v[:, 0].tolist(),
            "veh_y_cm": v[:, 1].tolist(),
            "veh_type": list(frame.vehicle_type),
            "veh_colour": pack_rgb(frame.vehicle_colour).tolist(),
            "veh_nox_ug_s": _ug_s(frame.vehicle_nox_mg_s).tolist(),
            "ped_id": list(frame.person_ids),
            "ped_x_cm": p[:, 0].tolist(),
            "ped_y_cm": p[:, 1].tolist(),
            "teleports": int(frame.teleports),
        }
    )


def decode_traffic(data: bytes) -> TrafficFrame:
    """The (quantised) TrafficFrame from ``/truth/traffic`` JSON bytes."""
    d = orjson.loads(data)
    veh_m: FloatArray = xy_pairs(d["veh_x_cm"], d["veh_y_cm"]) / 100.0
    ped_m: FloatArray = xy_pairs(d["ped_x_cm"], d["ped_y_cm"]) / 100.0
    return TrafficFrame(
        t_s=d["t_s"],
        vehicle_ids=tuple(d["veh_id"]),
        vehicle_xy_m=veh_m,
        vehicle_type=tuple(d["veh_type"]),
        vehicle_colour=unpack_rgb(d["veh_colour"]),
        vehicle_nox_mg_s=np.array(d["veh_nox_ug_s"], dtype=np.float64).reshape(-1) / 1000.0,
        person_ids=tuple(d["ped_id"]),
        person_xy_m=ped_m,
        teleports=d["teleports"],
    )


def frames_equal(a: TrafficFrame, b: TrafficFrame) -> bool:
    """Exact equality of two traffic frames (arrays compared element-wise)."""
    return array_equal_records(a, b)
