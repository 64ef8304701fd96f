"""The JSON records of a log, one per JSON topic; each field declared once (:mod:`jsonrecord`).

``/swarm/state`` :class:`SwarmState`, ``/detections`` :class:`Detections`,
``/environment/samples`` :class:`EnvironmentSamples`, ``/maps/meta`` :class:`GridScale`,
``/metrics`` :class:`MetricsWindow`, ``/events`` :class:`Event`, ``/decisions`` :class:`Decision`,
``/run/end`` :class:`RunEnd`; ``/truth/traffic`` is a TrafficFrame (:mod:`bridge.log.truth`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bridge.log import names as N
from bridge.log.jsonrecord import (
    INT,
    NUM,
    NUM_OR_NULL,
    FloatArray,
    IntArray,
    Record,
    array,
    column,
    json_record,
)
from bridge.log.truth import TRAFFIC_SCHEMA


@json_record(
    N.STATE,
    "swarmcity.SwarmState",
    "Per-drone state at one epoch; every array has one entry per drone (columnar).",
)
class SwarmState(Record):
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

    t_s: float = column("time")
    drone_id: IntArray = column("ints", ("id", "drone ids"))
    xy_m: FloatArray = column(
        "xy", ("x", "true x, m (world frame, east)"), ("y", "true y, m (north)")
    )
    est_xy_m: FloatArray = column(
        "xy",
        ("est_x", "estimated x, m (null = no estimate)"),
        ("est_y", "estimated y, m"),
        item=NUM_OR_NULL,
    )
    v_m_s: FloatArray = column("xy", ("vx", "velocity east, m/s"), ("vy", "velocity north, m/s"))
    mode: IntArray = column("ints", ("mode", "mode index; names in metadata swarmcity.mode_names"))
    charge: FloatArray = column(
        "floats", ("charge", "battery charge, fraction of a full battery"), item=NUM
    )
    goal_ij: IntArray = column(
        "ij",
        ("goal_i", "goal search cell I (-1 = none)"),
        ("goal_j", "goal search cell J (-1 = none)"),
    )
    task: tuple[str, ...] = column("strs", ("task", "task name"))
    sensing: NDArray[np.bool_] = column("bools", ("sensing", "sensing on at this instant"))


@json_record(
    N.DETECTIONS,
    "swarmcity.Detections",
    "Detections at one sensing instant; one array entry per detection (columnar).",
)
class Detections(Record):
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

    t_s: float = column("time")
    drone: IntArray = column("ints", ("drone", "detecting drone id"))
    kind: tuple[str, ...] = column(
        "strs", ("kind", "object kind"), item={"enum": list(N.DETECTION_KINDS)}
    )
    object_id: tuple[str, ...] = column("strs", ("object_id", "SUMO vehicle or person id"))
    type: tuple[str, ...] = column("strs", ("type", "SUMO vehicle type ('' for pedestrians)"))
    colour: NDArray[np.uint8] = column("rgb", ("colour", "object colour packed as 0xRRGGBB"))
    true_xy_m: FloatArray = column("xy", ("x", "true x, m"), ("y", "true y, m"))
    mapped_xy_m: FloatArray = column(
        "xy",
        ("mapped_x", "x placed in the drone's map, m"),
        ("mapped_y", "y placed in the drone's map, m"),
        item=NUM_OR_NULL,
    )

    @classmethod
    def empty(cls, t_s: float) -> Detections:
        """No detection at ``t_s``."""
        z2 = np.zeros((0, 2))
        return cls(t_s, np.zeros(0, np.int64), (), (), (), np.zeros((0, 3), np.uint8), z2, z2)


@json_record(
    N.ENV_SAMPLES,
    "swarmcity.EnvironmentSamples",
    "Environmental samples at one instant; one entry per sampling drone (columnar).",
)
class EnvironmentSamples(Record):
    """Environmental samples of the sensing drones at one instant (``/environment/samples``).

    Attributes:
        t_s: simulated time, s.
        drone: (n,) int drone ids.
        xy_m: (n, 2) sampled positions (true ground points), m.
        temperature_c: (n,) °C.  humidity_pct: (n,) %RH.  pollution_ug_m3: (n,) µg/m³.
    """

    t_s: float = column("time")
    drone: IntArray = column("ints", ("drone", "drone id"))
    xy_m: FloatArray = column("xy", ("x", "x, m"), ("y", "y, m"))
    temperature_c: FloatArray = column("floats", ("temperature_c", "temperature, degC"))
    humidity_pct: FloatArray = column("floats", ("humidity_pct", "relative humidity, %"))
    pollution_ug_m3: FloatArray = column("floats", ("pollution_ug_m3", "pollution, ug/m3"))


@json_record(
    N.GRID_SCALE,
    "swarmcity.GridScale",
    "Dequantisation of a foxglove.Grid logged at the same log_time on `topic`: "
    "value = offset + scale * code; code == nan_code means NaN (no value).",
)
class GridScale(Record):
    """Scale of one quantised Grid (``/maps/meta``): ``value = offset + scale * code``.

    ``nan_code`` (the dtype's maximum) encodes NaN. Same log_time as the Grid it describes.
    """

    t_s: float = column("time")
    topic: str = column("str")
    dtype: str = column("str", item={"enum": ["uint8", "uint16"]})
    scale: float = column("float")
    offset: float = column("float")
    nan_code: int = column("int")


@json_record(
    N.METRICS, "swarmcity.MetricsWindow", "Online metrics of one window (metrics.md §1-§2)."
)
class MetricsWindow(Record):
    """The run's own online numbers for one window (``/metrics``).

    Attributes:
        t_s: simulated time at which the window closed, s.
        window: window index k (W_k = [k T_w, (k+1) T_w)).
        t_start_s, t_end_s: window bounds, s.
        values: named numbers, e.g. ``eta_cars``, ``eta_pedestrians``, ``E``, ``mean_age_s``,
            ``max_age_s`` (None = not defined in this run).
    """

    t_s: float = column("time")
    window: int = column("int", item={"type": "integer", "minimum": 0})
    t_start_s: float = column("float")
    t_end_s: float = column("float")
    values: Mapping[str, float | None] = column(
        "numbers",
        schema={
            "type": "object",
            "additionalProperties": NUM_OR_NULL,
            "description": "eta_cars, eta_pedestrians (window efficiency), E, mean_age_s, "
            "max_age_s, ...",
        },
        default_factory=dict,
    )


@json_record(
    N.EVENTS, "swarmcity.Event", "A discrete event. Known kinds: " + ", ".join(N.EVENT_KINDS) + "."
)
class Event(Record):
    """A discrete event (``/events``).

    Attributes:
        t_s: simulated time, s.
        kind: one of :data:`~bridge.log.names.EVENT_KINDS` (others allowed).
        drone: drone id, -1 if the event concerns no single drone.
        data: JSON-able details (e.g. ``{"from": 0, "to": 1}`` for a mode change).
    """

    t_s: float = column("time")
    kind: str = column("str", schema={"type": "string", "examples": list(N.EVENT_KINDS)})
    drone: int = column(
        "int", schema={"type": "integer", "minimum": -1, "description": "-1 = none"}, default=-1
    )
    data: Mapping[str, Any] = column(
        "object",
        schema={"type": "object", "description": "kind-specific details"},
        default_factory=dict,
    )


@json_record(N.DECISIONS, "swarmcity.Decision", "A goal-cell decision record (algorithm.md §11).")
class Decision(Record):
    """One goal-cell decision (``/decisions``, algorithm.md §11); c candidates.

    Attributes:
        t_s: simulated time, s.  drone: drone id.  task: the drone's task.
        prev_goal: (I, J) of g⁻, or None.  goal: (I, J) chosen g.
        candidates: (c, 2) int search cells (I, J).
        scores: (6, c) behaviour scores b.  weights: (6,) behaviour weights.
        value: (c,) fused value V.  chosen: index into candidates.  tie: a tie was broken.

    Coded by :func:`decision_json` (the writer's per-decision path, from plain lists).
    """

    t_s: float = column("time")
    drone: int = column("int")
    task: str = column("str")
    prev_goal: tuple[int, int] | None = column(
        "raw", schema={"oneOf": [{"type": "null"}, array(INT, "(I, J)")]}
    )
    goal: tuple[int, int] = column("raw", schema=array(INT, "(I, J)"))
    candidates: IntArray = column("raw", schema=array(array(INT, "(I, J)"), "candidate cells"))
    scores: FloatArray = column(
        "raw", schema=array(array(NUM_OR_NULL, "per candidate"), "6 behaviours x candidates")
    )
    weights: FloatArray = column("raw", schema=array(NUM, "behaviour weights"))
    value: FloatArray = column("raw", schema=array(NUM_OR_NULL, "fused value per candidate"))
    chosen: int = column("int")
    tie: bool = column("bool")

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


@json_record(N.RUN_END, "swarmcity.RunEnd", "How the run ended.")
class RunEnd(Record):
    """How the run ended (``/run/end``, written once by the writer).

    Attributes:
        t_s: last simulated time reached, s.
        status: ``completed`` | ``interrupted`` | ``error``.
        message: empty, or what happened (signal, exception text).
        wall_s: wall-clock duration of the run, s.
    """

    t_s: float = column("time")
    status: str = column("str", item={"enum": list(N.RUN_STATUS)})
    message: str = column("str")
    wall_s: float = column(
        "float", schema={"type": "number", "minimum": 0, "description": "wall-clock seconds"}
    )


#: JSON record classes by topic (fixed topics).
JSON_RECORDS: dict[str, type[Record]] = {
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
    if topic == N.TRUTH_TRAFFIC:
        return "swarmcity.TrafficTruth", TRAFFIC_SCHEMA
    rec = JSON_RECORDS[topic]
    return rec.SCHEMA_NAME, rec.SCHEMA
