"""Every topic, schema and record of a SwarmCity MCAP log, in one module.

The writer (:mod:`bridge.log.writer`) and the reader (:mod:`bridge.log.reader`) both use the codecs
defined here, so they cannot drift apart. Conventions:

- ``log_time`` = ``publish_time`` = simulated time in integer nanoseconds (:func:`log_time_ns`).
- Frame id ``"map"`` for everything spatial: world frame, metres, x east, y north, origin at the
  lower-left corner of the city's bounding box. Grid arrays are indexed ``[ix, iy]``, shape
  ``(nx, ny)``; in a ``foxglove.Grid`` they are stored y-major (row = iy), as Foxglove expects.
- JSON messages use ``message_encoding="json"`` with a JSON Schema (draft 2020-12,
  ``schema_encoding="jsonschema"``); Foxglove messages are protobuf with the well-known schemas of
  ``foxglove_schemas_protobuf``. Per-drone and per-object data are columnar (one array per field).

Topics (default period in brackets; every period is a :class:`~bridge.log.settings.LogSettings`
field, "epoch" = every epoch, 0.5 s = 2 Hz):

- ``/swarm/scene`` [0.5 s], foxglove.SceneUpdate: drones (sphere coloured by mode, flat
  translucent cylinder = 10 m footprint, id + mode label), bases (cubes).
- ``/swarm/state`` [epoch], swarmcity.SwarmState: t_s + per-drone arrays id, true and estimated
  x/y, vx/vy, mode (int; names in metadata ``mode_names``), charge, goal cell (I, J), task, sensing.
- ``/detections`` [epoch], swarmcity.Detections: t_s + per-detection arrays drone, kind
  (car|pedestrian), object id, type, colour, true and mapped x/y.
- ``/environment/samples`` [epoch], swarmcity.EnvironmentSamples: per-drone T, RH, PM samples.
- ``/truth/traffic`` [epoch], swarmcity.TrafficTruth: a whole TrafficFrame; positions in integer
  centimetres, NOx in integer µg/s (the replay source reads it).
- ``/truth/environment/<field>`` [60 s], foxglove.Grid: truth field coarsened x4 (8 m cells),
  quantised uint16, scale in ``/maps/meta``.
- ``/maps/<task>/<layer>`` [10 s], foxglove.Grid: pheromone layers, quantised uint8, scale in
  ``/maps/meta``.
- ``/maps/final/<task>/<layer>`` [once, at the end], foxglove.Grid float32: final S2, exact.
- ``/maps/meta`` [with every quantised Grid], swarmcity.GridScale: value = offset + scale * code,
  same log_time as its Grid.
- ``/metrics`` [per 30 s window], swarmcity.MetricsWindow: the run's own online numbers.
- ``/events`` [as they occur], swarmcity.Event: run start/end, mode changes, battery exchanges,
  losses, avoidance, goal exchanges.
- ``/decisions`` [as they occur, optional], swarmcity.Decision: decision records (algorithm §11).
- ``/run/end`` [once], swarmcity.RunEnd: completed | interrupted | error, simulated and wall s.
- ``/city/streets`` [once, SUMO cities], foxglove.Grid uint8: 0 open, 1 pedestrian way, 2 road.
- ``/geo/...`` [when the city has a projection]: LocationFix per drone and GeoJSON of bases,
  footprints and the traffic map (:mod:`bridge.log.geo`).

MCAP metadata: ``"swarmcity"`` (:class:`RunInfo`: format version, software versions, seed,
strategy, task, duration, mode names, log settings, resolved scenario as JSON) and ``"city"``
(:class:`CityInfo`: bbox, bases, grid geometry). Attachments: ``city_rasters.npz``
(:func:`city_rasters_npz`) and ``scenario.toml``.

Quantisation shared by live and replay: the swarm must sense :func:`quantise_frame` (frame) in a
live run, so that a replay of ``/truth/traffic`` (which stores exactly that) is bit-identical.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numba
import numpy as np
import orjson
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from google.protobuf.timestamp_pb2 import Timestamp
from numpy.typing import NDArray

from bridge.traffic.protocol import TrafficFrame
from swarmcity.grid import GridGeometry

#: Version of the log layout. The reader accepts the same major version only.
FORMAT_VERSION = "1.0"
FRAME_ID = "map"
JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

# --- topic names ------------------------------------------------------------------------------
SCENE = "/swarm/scene"
STATE = "/swarm/state"
DETECTIONS = "/detections"
ENV_SAMPLES = "/environment/samples"
TRUTH_TRAFFIC = "/truth/traffic"
TRUTH_ENV_PREFIX = "/truth/environment/"
MAPS_PREFIX = "/maps/"
FINAL_MAPS_PREFIX = "/maps/final/"
GRID_SCALE = "/maps/meta"
METRICS = "/metrics"
EVENTS = "/events"
DECISIONS = "/decisions"
RUN_END = "/run/end"
# geo-referenced topics (bridge/log/geo.py; only when the city has a geographic projection)
GEO_DRONE_PREFIX = "/geo/drones/"  # + drone id: foxglove.LocationFix
GEO_BASES = "/geo/bases"  # foxglove.GeoJSON, once
GEO_FOOTPRINTS = "/geo/footprints"  # foxglove.GeoJSON, with /swarm/scene
GEO_TRAFFIC = "/geo/maps/traffic"  # foxglove.GeoJSON, coarse traffic-map cells, with /maps
CITY_STREETS = "/city/streets"  # foxglove.Grid uint8 (0 open, 1 pedestrian, 2 road), once
#: Topics whose last message a late live viewer gets at once (bridge/live.py; plus /maps/*).
LIVE_STATIC_TOPICS = frozenset({CITY_STREETS, GEO_BASES, GEO_TRAFFIC})

ENV_FIELDS = ("temperature", "humidity", "pollution")
#: Default mode names (index = mode int); the run records its own table in RunInfo.mode_names.
DEFAULT_MODE_NAMES = ("SURVEY", "RETURN", "QUEUED", "LANDED", "TAKEOFF", "LOST")
#: Known event kinds (others are allowed; analysis ignores kinds it does not know).
EVENT_KINDS = (
    "run_start",
    "run_end",
    "mode_change",
    "battery_exchange",
    "loss",
    "avoidance",
    "goal_exchange",
    "message",
)
RUN_STATUS = ("completed", "interrupted", "error")
DETECTION_KINDS = ("car", "pedestrian")

#: Stored position resolution of /truth/traffic: 1 cm.
POSITION_QUANTUM_M = 0.01
#: Stored NOx resolution of /truth/traffic: 1 µg/s = 0.001 mg/s.
NOX_QUANTUM_MG_S = 0.001

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]


def log_time_ns(t_s: float) -> int:
    """Simulated time ``t_s`` (s) as the integer nanoseconds used for MCAP log/publish time."""
    return round(t_s * 1_000_000_000)


def topic_map(task: str, layer: str) -> str:
    """Topic of a pheromone-layer snapshot, e.g. ``/maps/traffic/L1``."""
    return f"{MAPS_PREFIX}{task}/{layer}"


def topic_final_map(task: str, layer: str) -> str:
    """Topic of a final float32 map, e.g. ``/maps/final/traffic/S2``."""
    return f"{FINAL_MAPS_PREFIX}{task}/{layer}"


def topic_truth_env(field_name: str) -> str:
    """Topic of a truth environment field, e.g. ``/truth/environment/temperature``."""
    return f"{TRUTH_ENV_PREFIX}{field_name}"


def match_topics(patterns: str | Sequence[str] | None, topics: Sequence[str]) -> list[str]:
    """Topics among ``topics`` matching any of ``patterns`` (exact names or fnmatch globs)."""
    if patterns is None:
        return list(topics)
    if isinstance(patterns, str):
        patterns = [patterns]
    return [t for t in topics if any(t == p or fnmatch.fnmatchcase(t, p) for p in patterns)]


# --- JSON helpers -----------------------------------------------------------------------------


def _dumps(obj: Any) -> bytes:
    """Compact UTF-8 JSON of ``obj`` (dicts, lists, str, int, float, bool, None, numpy scalars).

    orjson writes every float as its shortest round-trip form (``json.loads`` gives back the
    same float64), like ``float.__repr__``, at about a tenth of the cost of the ``json``
    module; the exponent is spelt ``1e-5`` rather than ``1e-05``. JSON has no NaN: float
    arrays go through :func:`_floats`, which writes non-finite values as null.
    """
    try:
        return orjson.dumps(obj, option=orjson.OPT_SERIALIZE_NUMPY)
    except orjson.JSONEncodeError as exc:  # pragma: no cover - a bug in a to_json()
        raise ValueError(f"cannot encode a log message as JSON: {exc}") from exc


def _floats(a: Any) -> list[Any]:
    """A float array as a (nested) list; NaN becomes None (JSON null)."""
    arr = np.asarray(a, dtype=np.float64)
    out = arr.tolist()
    if arr.size and not np.isfinite(arr).all():
        flat = np.where(np.isfinite(arr), arr, np.nan).ravel().tolist()
        flat = [None if math.isnan(v) else v for v in flat]
        return flat if arr.ndim == 1 else np.array(flat, dtype=object).reshape(arr.shape).tolist()
    return out


def _from_floats(v: Any, shape_tail: tuple[int, ...] = ()) -> FloatArray:
    arr = np.array(v, dtype=np.float64) if len(v) else np.zeros((0, *shape_tail))
    return arr.reshape((-1, *shape_tail)) if shape_tail else arr


def _ints(a: Any) -> list[int]:
    return np.asarray(a, dtype=np.int64).tolist()


def _from_ints(v: Any) -> IntArray:
    return np.array(v, dtype=np.int64).reshape(-1)


def _xy(a: Any) -> FloatArray:
    return np.asarray(a, dtype=np.float64).reshape(-1, 2)


def _schema(title: str, description: str, props: dict[str, Any]) -> dict[str, Any]:
    return {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": title,
        "description": description,
        "type": "object",
        "properties": props,
        "required": sorted(props),
        "additionalProperties": False,
    }


_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_T = {"type": "number", "description": "simulated time, s"}


def _arr(items: dict[str, Any], description: str) -> dict[str, Any]:
    return {"type": "array", "items": items, "description": description}


def array_equal_records(a: Any, b: Any) -> bool:
    """Field-wise equality of two records (dataclasses holding numpy arrays), NaN == NaN."""
    if type(a) is not type(b):
        return False
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            x, y = np.asarray(x), np.asarray(y)
            if x.shape != y.shape:
                return False
            if x.dtype.kind in "fc" or y.dtype.kind in "fc":
                if not np.array_equal(x, y, equal_nan=True):
                    return False
            elif not np.array_equal(x, y):
                return False
        elif dataclasses.is_dataclass(x) and not isinstance(x, type):
            if not array_equal_records(x, y):
                return False
        elif x != y:
            return False
    return True


class _Record:
    """Mixin: equality with numpy arrays compared element-wise; JSON encode/decode."""

    TOPIC: ClassVar[str]
    SCHEMA_NAME: ClassVar[str]
    SCHEMA: ClassVar[dict[str, Any]]

    def __eq__(self, other: object) -> bool:
        return array_equal_records(self, other)

    __hash__ = None  # type: ignore[assignment]

    def to_json(self) -> dict[str, Any]:  # pragma: no cover - overridden
        raise NotImplementedError

    def encode(self) -> bytes:
        """The JSON message bytes (UTF-8), valid against ``SCHEMA``."""
        return _dumps(self.to_json())

    @classmethod
    def decode(cls, data: bytes) -> Any:
        """The record from JSON message bytes."""
        return cls.from_json(json.loads(data))  # type: ignore[attr-defined]


# --- /swarm/state -----------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SwarmState(_Record):
    """The swarm at one epoch (``/swarm/state``).

    Attributes:
        t_s: simulated time, s.
        drone_id: (n,) int drone ids.
        xy_m: (n, 2) true positions, m.
        est_xy_m: (n, 2) positions the drones believe they are at, m (NaN = none).
        v_m_s: (n, 2) velocities, m/s.
        mode: (n,) int modes (names: ``RunInfo.mode_names``).
        charge: (n,) battery charge, fraction of a full battery in [0, 1].
        goal_ij: (n, 2) int goal search cells (I, J); -1 = none.
        task: (n,) task names (``traffic``, ``pedestrians``, ``environment``).
        sensing: (n,) bool, whether the drone senses at this instant.
    """

    TOPIC: ClassVar[str] = STATE
    SCHEMA_NAME: ClassVar[str] = "swarmcity.SwarmState"

    t_s: float
    drone_id: IntArray
    xy_m: FloatArray
    est_xy_m: FloatArray
    v_m_s: FloatArray
    mode: IntArray
    charge: FloatArray
    goal_ij: IntArray
    task: tuple[str, ...]
    sensing: NDArray[np.bool_]

    SCHEMA: ClassVar[dict[str, Any]] = _schema(
        "swarmcity.SwarmState",
        "Per-drone state at one epoch; every array has one entry per drone (columnar).",
        {
            "t_s": _T,
            "id": _arr(_INT, "drone ids"),
            "x": _arr(_NUM, "true x, m (world frame, east)"),
            "y": _arr(_NUM, "true y, m (north)"),
            "est_x": _arr(_NUM_OR_NULL, "estimated x, m (null = no estimate)"),
            "est_y": _arr(_NUM_OR_NULL, "estimated y, m"),
            "vx": _arr(_NUM, "velocity east, m/s"),
            "vy": _arr(_NUM, "velocity north, m/s"),
            "mode": _arr(_INT, "mode index; names in metadata swarmcity.mode_names"),
            "charge": _arr(_NUM, "battery charge, fraction of a full battery"),
            "goal_i": _arr(_INT, "goal search cell I (-1 = none)"),
            "goal_j": _arr(_INT, "goal search cell J (-1 = none)"),
            "task": _arr(_STR, "task name"),
            "sensing": _arr({"type": "boolean"}, "sensing on at this instant"),
        },
    )

    def to_json(self) -> dict[str, Any]:
        xy, est, v, g = _xy(self.xy_m), _xy(self.est_xy_m), _xy(self.v_m_s), self.goal_ij
        g = np.asarray(g, dtype=np.int64).reshape(-1, 2)
        return {
            "t_s": float(self.t_s),
            "id": _ints(self.drone_id),
            "x": xy[:, 0].tolist(),
            "y": xy[:, 1].tolist(),
            "est_x": _floats(est[:, 0]),
            "est_y": _floats(est[:, 1]),
            "vx": v[:, 0].tolist(),
            "vy": v[:, 1].tolist(),
            "mode": _ints(self.mode),
            "charge": np.asarray(self.charge, dtype=np.float64).tolist(),
            "goal_i": g[:, 0].tolist(),
            "goal_j": g[:, 1].tolist(),
            "task": list(self.task),
            "sensing": np.asarray(self.sensing, dtype=bool).tolist(),
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> SwarmState:
        def col2(a: str, b: str, conv: Any = np.float64) -> Any:
            return np.array([d[a], d[b]], dtype=conv).T.reshape(-1, 2)

        return cls(
            t_s=d["t_s"],
            drone_id=_from_ints(d["id"]),
            xy_m=col2("x", "y"),
            est_xy_m=col2("est_x", "est_y"),
            v_m_s=col2("vx", "vy"),
            mode=_from_ints(d["mode"]),
            charge=_from_floats(d["charge"]),
            goal_ij=col2("goal_i", "goal_j", np.int64),
            task=tuple(d["task"]),
            sensing=np.array(d["sensing"], dtype=bool).reshape(-1),
        )


# --- /detections ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Detections(_Record):
    """Everything detected at one sensing instant (``/detections``); k detections.

    Attributes:
        t_s: simulated time, s.
        drone: (k,) int id of the detecting drone.
        kind: (k,) ``"car"`` or ``"pedestrian"``.
        object_id: (k,) SUMO vehicle or person id.
        type: (k,) SUMO vehicle type id (``""`` for pedestrians).
        colour: (k, 3) uint8 RGB of the object (0 for pedestrians).
        true_xy_m: (k, 2) true object positions, m.
        mapped_xy_m: (k, 2) positions the drone put in its map (p̂ + (x_obj − p)), m.
    """

    TOPIC: ClassVar[str] = DETECTIONS
    SCHEMA_NAME: ClassVar[str] = "swarmcity.Detections"

    t_s: float
    drone: IntArray
    kind: tuple[str, ...]
    object_id: tuple[str, ...]
    type: tuple[str, ...]
    colour: NDArray[np.uint8]
    true_xy_m: FloatArray
    mapped_xy_m: FloatArray

    SCHEMA: ClassVar[dict[str, Any]] = _schema(
        "swarmcity.Detections",
        "Detections at one sensing instant; one array entry per detection (columnar).",
        {
            "t_s": _T,
            "drone": _arr(_INT, "detecting drone id"),
            "kind": _arr({"enum": list(DETECTION_KINDS)}, "object kind"),
            "object_id": _arr(_STR, "SUMO vehicle or person id"),
            "type": _arr(_STR, "SUMO vehicle type ('' for pedestrians)"),
            "colour": _arr(
                {"type": "integer", "minimum": 0, "maximum": 0xFFFFFF},
                "object colour packed as 0xRRGGBB",
            ),
            "x": _arr(_NUM, "true x, m"),
            "y": _arr(_NUM, "true y, m"),
            "mapped_x": _arr(_NUM_OR_NULL, "x placed in the drone's map, m"),
            "mapped_y": _arr(_NUM_OR_NULL, "y placed in the drone's map, m"),
        },
    )

    @classmethod
    def empty(cls, t_s: float) -> Detections:
        """No detection at ``t_s``."""
        z2 = np.zeros((0, 2))
        return cls(t_s, np.zeros(0, np.int64), (), (), (), np.zeros((0, 3), np.uint8), z2, z2)

    def to_json(self) -> dict[str, Any]:
        xy, m = _xy(self.true_xy_m), _xy(self.mapped_xy_m)
        return {
            "t_s": float(self.t_s),
            "drone": _ints(self.drone),
            "kind": list(self.kind),
            "object_id": list(self.object_id),
            "type": list(self.type),
            "colour": pack_rgb(self.colour).tolist(),
            "x": xy[:, 0].tolist(),
            "y": xy[:, 1].tolist(),
            "mapped_x": _floats(m[:, 0]),
            "mapped_y": _floats(m[:, 1]),
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Detections:
        return cls(
            t_s=d["t_s"],
            drone=_from_ints(d["drone"]),
            kind=tuple(d["kind"]),
            object_id=tuple(d["object_id"]),
            type=tuple(d["type"]),
            colour=unpack_rgb(d["colour"]),
            true_xy_m=_pairs(d["x"], d["y"]),
            mapped_xy_m=_pairs(d["mapped_x"], d["mapped_y"]),
        )


def _pairs(x: Sequence[Any], y: Sequence[Any]) -> FloatArray:
    """(n, 2) float64 from two columns (None -> NaN)."""
    return np.array([x, y], dtype=np.float64).T.reshape(-1, 2)


def pack_rgb(rgb: Any) -> IntArray:
    """(n, 3) uint8 RGB -> (n,) int 0xRRGGBB."""
    c = np.asarray(rgb, dtype=np.int64).reshape(-1, 3)
    return (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]


def unpack_rgb(packed: Any) -> NDArray[np.uint8]:
    """(n,) int 0xRRGGBB -> (n, 3) uint8 RGB."""
    p = np.asarray(packed, dtype=np.int64).reshape(-1)
    return np.stack([(p >> 16) & 255, (p >> 8) & 255, p & 255], axis=1).astype(np.uint8)


# --- /environment/samples ---------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class EnvironmentSamples(_Record):
    """Environmental samples of the sensing drones at one instant (``/environment/samples``).

    Attributes:
        t_s: simulated time, s.
        drone: (n,) int drone ids.
        xy_m: (n, 2) sampled positions (true ground points), m.
        temperature_c: (n,) °C.  humidity_pct: (n,) %RH.  pollution_ug_m3: (n,) µg/m³.
    """

    TOPIC: ClassVar[str] = ENV_SAMPLES
    SCHEMA_NAME: ClassVar[str] = "swarmcity.EnvironmentSamples"

    t_s: float
    drone: IntArray
    xy_m: FloatArray
    temperature_c: FloatArray
    humidity_pct: FloatArray
    pollution_ug_m3: FloatArray

    SCHEMA: ClassVar[dict[str, Any]] = _schema(
        "swarmcity.EnvironmentSamples",
        "Environmental samples at one instant; one entry per sampling drone (columnar).",
        {
            "t_s": _T,
            "drone": _arr(_INT, "drone id"),
            "x": _arr(_NUM, "x, m"),
            "y": _arr(_NUM, "y, m"),
            "temperature_c": _arr(_NUM_OR_NULL, "temperature, degC"),
            "humidity_pct": _arr(_NUM_OR_NULL, "relative humidity, %"),
            "pollution_ug_m3": _arr(_NUM_OR_NULL, "pollution, ug/m3"),
        },
    )

    def to_json(self) -> dict[str, Any]:
        xy = _xy(self.xy_m)
        return {
            "t_s": float(self.t_s),
            "drone": _ints(self.drone),
            "x": xy[:, 0].tolist(),
            "y": xy[:, 1].tolist(),
            "temperature_c": _floats(self.temperature_c),
            "humidity_pct": _floats(self.humidity_pct),
            "pollution_ug_m3": _floats(self.pollution_ug_m3),
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> EnvironmentSamples:
        f = lambda k: np.array(d[k], dtype=np.float64).reshape(-1)  # noqa: E731
        return cls(
            d["t_s"],
            _from_ints(d["drone"]),
            _pairs(d["x"], d["y"]),
            f("temperature_c"),
            f("humidity_pct"),
            f("pollution_ug_m3"),
        )


# --- /truth/traffic ---------------------------------------------------------------------------


def _cm(xy: Any) -> IntArray:
    return np.rint(np.asarray(xy, dtype=np.float64).reshape(-1, 2) / POSITION_QUANTUM_M).astype(
        np.int64
    )


def quantise_frame(frame: TrafficFrame) -> TrafficFrame:
    """The frame as ``/truth/traffic`` stores it: positions to 1 cm, NOx to 1 µg/s.

    The live loop must give the swarm this frame (not the raw one), so that a replay of the log is
    bit-identical to the live run. Idempotent.
    """
    xy = _cm(frame.vehicle_xy_m).astype(np.float64) / 100.0
    pxy = _cm(frame.person_xy_m).astype(np.float64) / 100.0
    nox = np.rint(np.asarray(frame.vehicle_nox_mg_s, dtype=np.float64) * 1000.0) / 1000.0
    return dataclasses.replace(
        frame,
        vehicle_xy_m=xy,
        vehicle_nox_mg_s=nox,
        vehicle_colour=np.asarray(frame.vehicle_colour, dtype=np.uint8).reshape(-1, 3),
        person_xy_m=pxy,
    )


TRAFFIC_SCHEMA: dict[str, Any] = _schema(
    "swarmcity.TrafficTruth",
    "Ground truth of the traffic at one instant (a bridge.traffic TrafficFrame). Positions are "
    "QUANTISED to integer centimetres and NOx to integer ug/s to keep the log small; the live run "
    "senses the same quantised values (bridge.log.topics.quantise_frame).",
    {
        "t_s": _T,
        "veh_id": _arr(_STR, "SUMO vehicle ids"),
        "veh_x_cm": _arr(_INT, "vehicle x, integer cm (x_m = veh_x_cm / 100)"),
        "veh_y_cm": _arr(_INT, "vehicle y, integer cm"),
        "veh_type": _arr(_STR, "SUMO vehicle type ids"),
        "veh_colour": _arr(
            {"type": "integer", "minimum": 0, "maximum": 0xFFFFFF}, "colour packed as 0xRRGGBB"
        ),
        "veh_nox_ug_s": _arr(_INT, "NOx emission rate, integer ug/s (mg/s = value / 1000)"),
        "ped_id": _arr(_STR, "ids of walking persons"),
        "ped_x_cm": _arr(_INT, "person x, integer cm"),
        "ped_y_cm": _arr(_INT, "person y, integer cm"),
        "teleports": {"type": "integer", "minimum": 0, "description": "teleports since last"},
    },
)


def encode_traffic(frame: TrafficFrame) -> bytes:
    """``/truth/traffic`` JSON bytes of ``frame`` (quantised, see :func:`quantise_frame`)."""
    v, p = _cm(frame.vehicle_xy_m), _cm(frame.person_xy_m)
    nox = np.rint(np.asarray(frame.vehicle_nox_mg_s, dtype=np.float64) * 1000.0).astype(np.int64)
    return _dumps(
        {
            "t_s": float(frame.t_s),
            "veh_id": list(frame.vehicle_ids),
            "veh_x_cm": v[:, 0].tolist(),
            "veh_y_cm": v[:, 1].tolist(),
            "veh_type": list(frame.vehicle_type),
            "veh_colour": pack_rgb(frame.vehicle_colour).tolist(),
            "veh_nox_ug_s": nox.tolist(),
            "ped_id": list(frame.person_ids),
            "ped_x_cm": p[:, 0].tolist(),
            "ped_y_cm": p[:, 1].tolist(),
            "teleports": int(frame.teleports),
        }
    )


def decode_traffic(data: bytes) -> TrafficFrame:
    """The (quantised) TrafficFrame from ``/truth/traffic`` JSON bytes."""
    d = json.loads(data)

    def xy(kx: str, ky: str) -> FloatArray:
        return np.array([d[kx], d[ky]], dtype=np.float64).T.reshape(-1, 2) / 100.0

    return TrafficFrame(
        t_s=d["t_s"],
        vehicle_ids=tuple(d["veh_id"]),
        vehicle_xy_m=xy("veh_x_cm", "veh_y_cm"),
        vehicle_type=tuple(d["veh_type"]),
        vehicle_colour=unpack_rgb(d["veh_colour"]),
        vehicle_nox_mg_s=np.array(d["veh_nox_ug_s"], dtype=np.float64).reshape(-1) / 1000.0,
        person_ids=tuple(d["ped_id"]),
        person_xy_m=xy("ped_x_cm", "ped_y_cm"),
        teleports=d["teleports"],
    )


def frames_equal(a: TrafficFrame, b: TrafficFrame) -> bool:
    """Exact equality of two traffic frames (arrays compared element-wise)."""
    return array_equal_records(a, b)


# --- grids ------------------------------------------------------------------------------------

_GRID_TYPES = {
    "uint8": (PackedElementField.UINT8, np.dtype("u1")),
    "uint16": (PackedElementField.UINT16, np.dtype("<u2")),
    "float32": (PackedElementField.FLOAT32, np.dtype("<f4")),
}
_GRID_TYPE_NAMES = {v[0]: k for k, v in _GRID_TYPES.items()}


@dataclass(frozen=True, eq=False)
class GridSnapshot(_Record):
    """A 2-D field on a regular grid at one instant (maps, truth fields, final maps).

    Attributes:
        t_s: simulated time, s.
        topic: the topic it is logged on (``/maps/traffic/L1``, ``/truth/environment/...``).
        geometry: grid geometry (origin, cell side in m, shape (nx, ny)).
        values: (nx, ny) values indexed [ix, iy]; float64 after a quantised round trip (within
            ``scale/2`` of the written values, NaN kept), float32 for ``/maps/final/...``.
    """

    t_s: float
    topic: str
    geometry: GridGeometry
    values: NDArray[np.floating[Any]]


@dataclass(frozen=True, eq=False)
class GridScale(_Record):
    """Scale of one quantised Grid (``/maps/meta``): ``value = offset + scale * code``.

    ``nan_code`` (the dtype's maximum) encodes NaN. Same log_time as the Grid it describes.
    """

    TOPIC: ClassVar[str] = GRID_SCALE
    SCHEMA_NAME: ClassVar[str] = "swarmcity.GridScale"

    t_s: float
    topic: str
    dtype: str
    scale: float
    offset: float
    nan_code: int

    SCHEMA: ClassVar[dict[str, Any]] = _schema(
        "swarmcity.GridScale",
        "Dequantisation of a foxglove.Grid logged at the same log_time on `topic`: "
        "value = offset + scale * code; code == nan_code means NaN (no value).",
        {
            "t_s": _T,
            "topic": _STR,
            "dtype": {"enum": ["uint8", "uint16"]},
            "scale": _NUM,
            "offset": _NUM,
            "nan_code": _INT,
        },
    )

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> GridScale:
        return cls(**d)


def quantise(values: Any, dtype: str) -> tuple[NDArray[Any], float, float, int]:
    """Linear quantisation of a float array into ``dtype`` (``uint8`` | ``uint16``).

    Returns (codes, scale, offset, nan_code): codes in [0, nan_code - 1] map the finite range
    [min, max] linearly; NaN/inf become ``nan_code``. Error at most ``scale / 2``.
    """
    np_dtype = _GRID_TYPES[dtype][1]
    nan_code = int(np.iinfo(np_dtype).max)
    v = np.ascontiguousarray(values, dtype=np.float64)
    levels = nan_code - 1
    flat = v.reshape(-1)
    lo, hi = _finite_range_nb(flat)
    scale = (hi - lo) / levels if hi > lo else 1.0
    codes = np.empty(v.shape, dtype=np_dtype)
    _codes_nb(flat, lo, scale, float(levels), nan_code, codes.reshape(-1))
    return codes, scale, lo, nan_code


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _finite_range_nb(flat: FloatArray) -> tuple[float, float]:
    """(min, max) of the finite values of ``flat``, (0, 0) if there is none."""
    lo = hi = 0.0
    seen = False
    for n in range(flat.shape[0]):
        x = flat[n]
        if not np.isfinite(x):
            continue
        if not seen:
            lo = hi = x
            seen = True
        elif x < lo:
            lo = x
        elif x > hi:
            hi = x
    return lo, hi


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _codes_nb(
    flat: FloatArray, lo: float, scale: float, levels: float, nan_code: int, out: NDArray[Any]
) -> None:
    """code = clip(rint((x - lo) / scale), 0, levels) into ``out``; non-finite x -> nan_code."""
    for n in range(flat.shape[0]):
        x = flat[n]
        if not np.isfinite(x):
            out[n] = nan_code
            continue
        c = np.rint((x - lo) / scale)
        out[n] = min(max(c, 0.0), levels)


def dequantise(codes: NDArray[Any], scale: float, offset: float, nan_code: int) -> FloatArray:
    """Inverse of :func:`quantise` (float64, NaN where ``code == nan_code``)."""
    out = offset + scale * codes.astype(np.float64)
    out[codes == nan_code] = np.nan
    return out


def coarsen(values: Any, factor: int) -> FloatArray:
    """Block mean of an (nx, ny) array over ``factor`` x ``factor`` cells (NaN-aware).

    The array is padded with NaN up to a multiple of ``factor``; result shape ceil(n / factor).
    """
    v = np.asarray(values, dtype=np.float64)
    if factor <= 1:
        return v
    nx, ny = v.shape
    px, py = -nx % factor, -ny % factor
    if px or py:
        v = np.pad(v, ((0, px), (0, py)), constant_values=np.nan)
    b = v.reshape(v.shape[0] // factor, factor, v.shape[1] // factor, factor)
    cnt = np.isfinite(b).sum(axis=(1, 3))
    s = np.nansum(b, axis=(1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, s / np.maximum(cnt, 1), np.nan)


def _stamp(t_s: float) -> Timestamp:
    ns = log_time_ns(t_s)
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def grid_message(t_s: float, geometry: GridGeometry, codes: NDArray[Any], dtype: str) -> Grid:
    """A foxglove.Grid of ``codes`` (nx, ny) already in ``dtype`` (uint8 | uint16 | float32)."""
    ftype, np_dtype = _GRID_TYPES[dtype]
    nx, _ny = codes.shape
    g = Grid(
        timestamp=_stamp(t_s),
        frame_id=FRAME_ID,
        column_count=nx,
        row_stride=nx * np_dtype.itemsize,
        cell_stride=np_dtype.itemsize,
        data=np.ascontiguousarray(codes.T, dtype=np_dtype).tobytes(),
    )
    g.pose.position.x, g.pose.position.y = float(geometry.origin_m[0]), float(geometry.origin_m[1])
    g.pose.orientation.w = 1.0
    g.cell_size.x = g.cell_size.y = float(geometry.cell_m)
    g.fields.append(PackedElementField(name="value", offset=0, type=ftype))
    return g


def grid_from_message(g: Grid) -> tuple[GridGeometry, NDArray[Any], str]:
    """(geometry, (nx, ny) array in the stored dtype, dtype name) of a foxglove.Grid."""
    dtype = _GRID_TYPE_NAMES[g.fields[0].type]
    np_dtype = _GRID_TYPES[dtype][1]
    nx = g.column_count
    ny = len(g.data) // g.row_stride
    arr = np.frombuffer(g.data, dtype=np_dtype).reshape(ny, nx).T.astype(np_dtype.newbyteorder("="))
    geo = GridGeometry(
        origin_m=(g.pose.position.x, g.pose.position.y), cell_m=g.cell_size.x, shape=(nx, ny)
    )
    return geo, arr, dtype


# --- /swarm/scene -----------------------------------------------------------------------------

#: RGBA (0-1) per mode index, cycled.
MODE_COLOURS: tuple[tuple[float, float, float, float], ...] = (
    (0.12, 0.47, 0.71, 1.0),  # SURVEY blue
    (1.00, 0.50, 0.05, 1.0),  # RETURN orange
    (0.84, 0.75, 0.10, 1.0),  # QUEUED yellow
    (0.17, 0.63, 0.17, 1.0),  # LANDED green
    (0.58, 0.40, 0.74, 1.0),  # TAKEOFF purple
    (0.84, 0.15, 0.16, 1.0),  # LOST red
    (0.50, 0.50, 0.50, 1.0),
)


def _pose(x: float, y: float, z: float) -> Pose:
    p = Pose()
    p.position.x, p.position.y, p.position.z = x, y, z
    p.orientation.w = 1.0
    return p


def scene_update(
    state: SwarmState,
    bases_xy_m: Any,
    *,
    footprint_radius_m: float = 10.0,
    altitude_m: float = 20.0,
    mode_names: Sequence[str] = DEFAULT_MODE_NAMES,
) -> SceneUpdate:
    """The ``/swarm/scene`` SceneUpdate of a swarm state.

    One entity per drone (``drone/<id>``: sphere at the flight altitude coloured by mode, a flat
    translucent cylinder of radius ``footprint_radius_m`` on the ground, an id label) and one per
    base (``base/<b>``: a 4 m cube). Entities are replaced by id at each update.
    """
    stamp = _stamp(state.t_s)
    up = SceneUpdate()
    xy = _xy(state.xy_m)
    ids = np.asarray(state.drone_id).tolist()
    modes = np.asarray(state.mode).tolist()
    d = 2.0 * footprint_radius_m
    for i, (did, mode) in enumerate(zip(ids, modes, strict=True)):
        x, y = float(xy[i, 0]), float(xy[i, 1])
        r, g, b, a = MODE_COLOURS[mode % len(MODE_COLOURS)]
        name = mode_names[mode] if 0 <= mode < len(mode_names) else str(mode)
        e = SceneEntity(timestamp=stamp, frame_id=FRAME_ID, id=f"drone/{did}")
        e.spheres.append(
            SpherePrimitive(pose=_pose(x, y, altitude_m), color=Color(r=r, g=g, b=b, a=a))
        )
        e.spheres[0].size.x = e.spheres[0].size.y = e.spheres[0].size.z = 3.0
        cyl = CylinderPrimitive(
            pose=_pose(x, y, 0.05),
            bottom_scale=1.0,
            top_scale=1.0,
            color=Color(r=r, g=g, b=b, a=0.25),
        )
        cyl.size.x, cyl.size.y, cyl.size.z = d, d, 0.1
        e.cylinders.append(cyl)
        e.texts.append(
            TextPrimitive(
                pose=_pose(x, y, altitude_m + 3.0),
                billboard=True,
                font_size=14.0,
                scale_invariant=True,
                color=Color(r=1, g=1, b=1, a=1),
                text=f"{did} {name}",
            )
        )
        up.entities.append(e)
    for b, (bx, by) in enumerate(np.asarray(bases_xy_m, dtype=np.float64).reshape(-1, 2)):
        e = SceneEntity(timestamp=stamp, frame_id=FRAME_ID, id=f"base/{b}")
        cube = CubePrimitive(
            pose=_pose(float(bx), float(by), 0.5), color=Color(r=0.2, g=0.2, b=0.2, a=1.0)
        )
        cube.size.x, cube.size.y, cube.size.z = 4.0, 4.0, 1.0
        e.cubes.append(cube)
        up.entities.append(e)
    return up


class SceneBuilder:
    """Builds ``/swarm/scene`` updates fast: the SceneUpdate of the first state is kept and only
    its timestamps, positions, colours and labels are updated afterwards (same drones and bases).
    ``build(state)`` returns a message equal to ``scene_update(state, ...)``."""

    def __init__(
        self,
        bases_xy_m: Any,
        *,
        footprint_radius_m: float = 10.0,
        altitude_m: float = 20.0,
        mode_names: Sequence[str] = DEFAULT_MODE_NAMES,
    ) -> None:
        self._bases = bases_xy_m
        self._kw: dict[str, Any] = dict(
            footprint_radius_m=footprint_radius_m, altitude_m=altitude_m, mode_names=mode_names
        )
        self._mode_names = tuple(mode_names)
        self._ids: list[int] | None = None
        self._modes: list[int] = []
        self._up = SceneUpdate()
        self._stamps: list[Any] = []
        self._drones: list[tuple[Any, ...]] = []

    def build(self, state: SwarmState) -> SceneUpdate:
        """The SceneUpdate of ``state`` (the same object, updated in place, on each call)."""
        ids = np.asarray(state.drone_id).tolist()
        modes = np.asarray(state.mode).tolist()
        if ids != self._ids:
            self._up = scene_update(state, self._bases, **self._kw)
            self._ids, self._modes = ids, modes
            ents = self._up.entities
            # references to the sub-messages written on every call (valid while _up lives)
            self._stamps = [e.timestamp for e in ents]
            self._drones = [
                (
                    e.spheres[0],
                    e.cylinders[0],
                    e.texts[0],
                    e.spheres[0].pose.position,
                    e.cylinders[0].pose.position,
                    e.texts[0].pose.position,
                )
                for e in list(ents)[: len(ids)]
            ]
            return self._up
        ns = log_time_ns(state.t_s)
        sec, nanos = ns // 1_000_000_000, ns % 1_000_000_000
        for ts in self._stamps:
            ts.seconds, ts.nanos = sec, nanos
        xy = _xy(state.xy_m).tolist()
        old_modes = self._modes
        for i, (sp, cy, tx, p1, p2, p3) in enumerate(self._drones):
            x, y = xy[i]
            p1.x = p2.x = p3.x = x
            p1.y = p2.y = p3.y = y
            mode = modes[i]
            if mode != old_modes[i]:
                r, g, b, a = MODE_COLOURS[mode % len(MODE_COLOURS)]
                sp.color.r, sp.color.g, sp.color.b, sp.color.a = r, g, b, a
                cy.color.r, cy.color.g, cy.color.b = r, g, b
                mn = self._mode_names
                tx.text = f"{ids[i]} {mn[mode] if 0 <= mode < len(mn) else mode}"
        self._modes = modes
        return self._up


# --- /metrics, /events, /decisions, /run/end --------------------------------------------------


@dataclass(frozen=True, eq=False)
class MetricsWindow(_Record):
    """The run's own online numbers for one window (``/metrics``).

    Attributes:
        t_s: simulated time at which the window closed, s.
        window: window index k (W_k = [k T_w, (k+1) T_w)).
        t_start_s, t_end_s: window bounds, s.
        values: named numbers, e.g. ``eta_cars``, ``eta_pedestrians``, ``E``, ``mean_age_s``,
            ``max_age_s`` (None = not defined in this run).
    """

    TOPIC: ClassVar[str] = METRICS
    SCHEMA_NAME: ClassVar[str] = "swarmcity.MetricsWindow"

    t_s: float
    window: int
    t_start_s: float
    t_end_s: float
    values: Mapping[str, float | None] = field(default_factory=dict)

    SCHEMA: ClassVar[dict[str, Any]] = _schema(
        "swarmcity.MetricsWindow",
        "Online metrics of one window (metrics.md §1-§2).",
        {
            "t_s": _T,
            "window": {"type": "integer", "minimum": 0},
            "t_start_s": _NUM,
            "t_end_s": _NUM,
            "values": {
                "type": "object",
                "additionalProperties": _NUM_OR_NULL,
                "description": "eta_cars, eta_pedestrians (window efficiency), E, mean_age_s, "
                "max_age_s, ...",
            },
        },
    )

    def to_json(self) -> dict[str, Any]:
        vals = {
            k: (None if v is None or not math.isfinite(v) else float(v))
            for k, v in self.values.items()
        }
        return {
            "t_s": float(self.t_s),
            "window": int(self.window),
            "t_start_s": float(self.t_start_s),
            "t_end_s": float(self.t_end_s),
            "values": vals,
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> MetricsWindow:
        return cls(d["t_s"], d["window"], d["t_start_s"], d["t_end_s"], dict(d["values"]))


@dataclass(frozen=True, eq=False)
class Event(_Record):
    """A discrete event (``/events``).

    Attributes:
        t_s: simulated time, s.
        kind: one of :data:`EVENT_KINDS` (others allowed).
        drone: drone id, -1 if the event concerns no single drone.
        data: JSON-able details (e.g. ``{"from": 0, "to": 1}`` for a mode change).
    """

    TOPIC: ClassVar[str] = EVENTS
    SCHEMA_NAME: ClassVar[str] = "swarmcity.Event"

    t_s: float
    kind: str
    drone: int = -1
    data: Mapping[str, Any] = field(default_factory=dict)

    SCHEMA: ClassVar[dict[str, Any]] = _schema(
        "swarmcity.Event",
        "A discrete event. Known kinds: " + ", ".join(EVENT_KINDS) + ".",
        {
            "t_s": _T,
            "kind": {"type": "string", "examples": list(EVENT_KINDS)},
            "drone": {"type": "integer", "minimum": -1, "description": "-1 = none"},
            "data": {"type": "object", "description": "kind-specific details"},
        },
    )

    def to_json(self) -> dict[str, Any]:
        return {
            "t_s": float(self.t_s),
            "kind": self.kind,
            "drone": int(self.drone),
            "data": dict(self.data),
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Event:
        return cls(d["t_s"], d["kind"], d["drone"], d["data"])


@dataclass(frozen=True, eq=False)
class Decision(_Record):
    """One goal-cell decision (``/decisions``, algorithm.md §11); c candidates.

    Attributes:
        t_s: simulated time, s.  drone: drone id.  task: the drone's task.
        prev_goal: (I, J) of g⁻, or None.  goal: (I, J) chosen g.
        candidates: (c, 2) int search cells (I, J).
        scores: (6, c) behaviour scores b.  weights: (6,) behaviour weights.
        value: (c,) fused value V.  chosen: index into candidates.  tie: a tie was broken.
    """

    TOPIC: ClassVar[str] = DECISIONS
    SCHEMA_NAME: ClassVar[str] = "swarmcity.Decision"

    t_s: float
    drone: int
    task: str
    prev_goal: tuple[int, int] | None
    goal: tuple[int, int]
    candidates: IntArray
    scores: FloatArray
    weights: FloatArray
    value: FloatArray
    chosen: int
    tie: bool

    SCHEMA: ClassVar[dict[str, Any]] = _schema(
        "swarmcity.Decision",
        "A goal-cell decision record (algorithm.md §11).",
        {
            "t_s": _T,
            "drone": _INT,
            "task": _STR,
            "prev_goal": {"oneOf": [{"type": "null"}, _arr(_INT, "(I, J)")]},
            "goal": _arr(_INT, "(I, J)"),
            "candidates": _arr(_arr(_INT, "(I, J)"), "candidate cells"),
            "scores": _arr(_arr(_NUM_OR_NULL, "per candidate"), "6 behaviours x candidates"),
            "weights": _arr(_NUM, "behaviour weights"),
            "value": _arr(_NUM_OR_NULL, "fused value per candidate"),
            "chosen": _INT,
            "tie": {"type": "boolean"},
        },
    )

    def to_json(self) -> dict[str, Any]:
        return decision_json(
            self.t_s,
            self.drone,
            self.task,
            None if self.prev_goal is None else [int(v) for v in self.prev_goal],
            [int(v) for v in self.goal],
            np.asarray(self.candidates, dtype=np.int64).reshape(-1, 2).tolist(),
            np.asarray(self.scores, dtype=np.float64).reshape(6, -1).tolist(),
            np.asarray(self.weights, dtype=np.float64).tolist(),
            np.asarray(self.value, dtype=np.float64).reshape(-1).tolist(),
            self.chosen,
            self.tie,
        )

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Decision:
        return cls(
            d["t_s"],
            d["drone"],
            d["task"],
            None if d["prev_goal"] is None else tuple(d["prev_goal"]),  # type: ignore[arg-type]
            tuple(d["goal"]),  # type: ignore[arg-type]
            np.array(d["candidates"], dtype=np.int64).reshape(-1, 2),
            np.array(d["scores"], dtype=np.float64).reshape(6, -1),
            np.array(d["weights"], dtype=np.float64),
            np.array(d["value"], dtype=np.float64).reshape(-1),
            d["chosen"],
            d["tie"],
        )


def _nan_to_none(v: list[float]) -> list[float | None]:
    return [None if x != x else x for x in v] if any(x != x for x in v) else v


def decision_json(
    t_s: float,
    drone: int,
    task: str,
    prev_goal: list[int] | None,
    goal: list[int],
    candidates: list[list[int]],
    scores: list[list[float]],
    weights: list[float],
    value: list[float],
    chosen: int,
    tie: bool,
) -> dict[str, Any]:
    """The ``/decisions`` JSON object of :class:`Decision` from plain Python lists.

    ``candidates`` (c, 2) cells, ``scores`` 6 rows of c floats, ``weights`` (6,), ``value``
    (c,); NaN becomes null. The writer's per-decision path (no arrays on the way).
    """
    return {
        "t_s": float(t_s),
        "drone": int(drone),
        "task": task,
        "prev_goal": prev_goal,
        "goal": goal,
        "candidates": candidates,
        "scores": [_nan_to_none(r) for r in scores],
        "weights": weights,
        "value": _nan_to_none(value),
        "chosen": int(chosen),
        "tie": bool(tie),
    }


@dataclass(frozen=True, eq=False)
class RunEnd(_Record):
    """How the run ended (``/run/end``, written once by the writer).

    Attributes:
        t_s: last simulated time reached, s.
        status: ``completed`` | ``interrupted`` | ``error``.
        message: empty, or what happened (signal, exception text).
        wall_s: wall-clock duration of the run, s.
    """

    TOPIC: ClassVar[str] = RUN_END
    SCHEMA_NAME: ClassVar[str] = "swarmcity.RunEnd"

    t_s: float
    status: str
    message: str
    wall_s: float

    SCHEMA: ClassVar[dict[str, Any]] = _schema(
        "swarmcity.RunEnd",
        "How the run ended.",
        {
            "t_s": _T,
            "status": {"enum": list(RUN_STATUS)},
            "message": _STR,
            "wall_s": {"type": "number", "minimum": 0, "description": "wall-clock seconds"},
        },
    )

    def to_json(self) -> dict[str, Any]:
        return {
            "t_s": float(self.t_s),
            "status": self.status,
            "message": self.message,
            "wall_s": float(self.wall_s),
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> RunEnd:
        return cls(**d)


#: JSON record classes by topic (fixed topics).
JSON_RECORDS: dict[str, type[_Record]] = {
    r.TOPIC: r
    for r in (
        SwarmState,
        Detections,
        EnvironmentSamples,
        GridScale,
        MetricsWindow,
        Event,
        Decision,
        RunEnd,
    )
}


def json_schema_for(topic: str) -> tuple[str, dict[str, Any]]:
    """(schema name, JSON Schema) of a JSON topic."""
    if topic == TRUTH_TRAFFIC:
        return "swarmcity.TrafficTruth", TRAFFIC_SCHEMA
    rec = JSON_RECORDS[topic]
    return rec.SCHEMA_NAME, rec.SCHEMA


# --- metadata and attachments -----------------------------------------------------------------


@dataclass(frozen=True)
class RunInfo:
    """The ``"swarmcity"`` metadata record of a log.

    Attributes:
        seed: master seed.  strategy: strategy name.  task: task(s) of the run.
        duration_s: configured mission length, s.
        scenario: resolved scenario (plain mapping, stored as JSON).
        software: name -> version (swarmcity, python, numpy, mcap, sumo, ...).
        mode_names: names of the mode ints of ``/swarm/state``.
        epoch_s: broadcast/sensing epoch T_b, s.
        log_settings: the LogSettings of the writer (filled in by the writer).
        format_version: log layout version (:data:`FORMAT_VERSION`).
    """

    seed: int = 0
    strategy: str = ""
    task: str = ""
    duration_s: float = 0.0
    scenario: Mapping[str, Any] = field(default_factory=dict)
    software: Mapping[str, str] = field(default_factory=dict)
    mode_names: tuple[str, ...] = DEFAULT_MODE_NAMES
    epoch_s: float = 0.5
    log_settings: Mapping[str, Any] = field(default_factory=dict)
    format_version: str = FORMAT_VERSION

    def to_metadata(self) -> dict[str, str]:
        """MCAP metadata (string -> string; structured values are JSON)."""
        return {
            "format_version": self.format_version,
            "seed": str(int(self.seed)),
            "strategy": self.strategy,
            "task": self.task,
            "duration_s": repr(float(self.duration_s)),
            "epoch_s": repr(float(self.epoch_s)),
            "scenario": json.dumps(self.scenario, sort_keys=True, default=str),
            "software": json.dumps(dict(self.software), sort_keys=True),
            "mode_names": json.dumps(list(self.mode_names)),
            "log_settings": json.dumps(dict(self.log_settings), sort_keys=True),
        }

    @classmethod
    def from_metadata(cls, m: Mapping[str, str]) -> RunInfo:
        return cls(
            seed=int(m.get("seed", "0")),
            strategy=m.get("strategy", ""),
            task=m.get("task", ""),
            duration_s=float(m.get("duration_s", "0")),
            scenario=json.loads(m.get("scenario", "{}")),
            software=json.loads(m.get("software", "{}")),
            mode_names=tuple(json.loads(m.get("mode_names", "[]"))) or DEFAULT_MODE_NAMES,
            epoch_s=float(m.get("epoch_s", "0.5")),
            log_settings=json.loads(m.get("log_settings", "{}")),
            format_version=m.get("format_version", ""),
        )


@dataclass(frozen=True)
class CityInfo:
    """The ``"city"`` metadata record of a log.

    Attributes:
        name: city name.
        bbox_m: (x_min, y_min, x_max, y_max) of the city in the world frame, m.
        bases_m: ((x, y), ...) charging bases, m.
        grid: fine grid geometry (dl = 2 m).
        search_cell_m: side l_s of a search cell, m.
        offset_m: SUMO network offset: world = sumo + offset, m.
        net_digest: content digest of the SUMO network (its build hash; "" for the plain area
            and for logs written before it was recorded).
    """

    name: str = ""
    bbox_m: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    bases_m: tuple[tuple[float, float], ...] = ()
    grid: GridGeometry = GridGeometry((0.0, 0.0), 2.0, (0, 0))
    search_cell_m: float = 16.0
    offset_m: tuple[float, float] = (0.0, 0.0)
    net_digest: str = ""

    def to_metadata(self) -> dict[str, str]:
        g = self.grid
        return {
            "name": self.name,
            "bbox_m": json.dumps([float(v) for v in self.bbox_m]),
            "bases_m": json.dumps([[float(x), float(y)] for x, y in self.bases_m]),
            "grid": json.dumps(
                {"origin_m": list(g.origin_m), "cell_m": g.cell_m, "shape": list(g.shape)}
            ),
            "search_cell_m": repr(float(self.search_cell_m)),
            "offset_m": json.dumps([float(v) for v in self.offset_m]),
            "net_digest": self.net_digest,
        }

    @classmethod
    def from_metadata(cls, m: Mapping[str, str]) -> CityInfo:
        g = json.loads(m.get("grid", '{"origin_m":[0,0],"cell_m":2.0,"shape":[0,0]}'))
        return cls(
            name=m.get("name", ""),
            bbox_m=tuple(json.loads(m.get("bbox_m", "[0,0,0,0]"))),  # type: ignore[arg-type]
            bases_m=tuple(tuple(b) for b in json.loads(m.get("bases_m", "[]"))),  # type: ignore[misc]
            grid=GridGeometry(tuple(g["origin_m"]), float(g["cell_m"]), tuple(g["shape"])),  # type: ignore[arg-type]
            search_cell_m=float(m.get("search_cell_m", "16.0")),
            offset_m=tuple(json.loads(m.get("offset_m", "[0,0]"))),  # type: ignore[arg-type]
            net_digest=m.get("net_digest", ""),
        )


@dataclass(frozen=True)
class Attachment:
    """A file stored in the log. ``media_type`` e.g. ``application/toml``."""

    name: str
    media_type: str
    data: bytes


CITY_RASTERS = "city_rasters.npz"
SCENARIO_TOML = "scenario.toml"


def city_rasters_npz(rasters: Mapping[str, Any], geometry: GridGeometry) -> Attachment:
    """The ``city_rasters.npz`` attachment: each raster (nx, ny) under its name (``road``, ``ped``,
    ``district``, ``area``, ...) plus ``origin_m`` (2,), ``cell_m`` () and ``shape`` (2,)."""
    buf = io.BytesIO()
    np.savez_compressed(
        buf,
        **{k: np.asarray(v) for k, v in rasters.items()},
        origin_m=np.asarray(geometry.origin_m, dtype=np.float64),
        cell_m=np.float64(geometry.cell_m),
        shape=np.asarray(geometry.shape, dtype=np.int64),
    )
    return Attachment(CITY_RASTERS, "application/x-npz", buf.getvalue())


def read_city_rasters(data: bytes) -> tuple[dict[str, NDArray[Any]], GridGeometry]:
    """Inverse of :func:`city_rasters_npz`: (rasters by name, geometry)."""
    with np.load(io.BytesIO(data)) as z:
        out = {k: z[k] for k in z.files if k not in ("origin_m", "cell_m", "shape")}
        geo = GridGeometry(
            tuple(float(v) for v in z["origin_m"]),  # type: ignore[arg-type]
            float(z["cell_m"]),
            tuple(int(v) for v in z["shape"]),  # type: ignore[arg-type]
        )
    return out, geo


def scenario_toml(text: str) -> Attachment:
    """The ``scenario.toml`` attachment (the resolved scenario as TOML text)."""
    return Attachment(SCENARIO_TOML, "application/toml", text.encode())
