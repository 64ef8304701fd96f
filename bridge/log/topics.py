"""Every topic, schema and record of a SwarmCity MCAP log: the one namespace (``T``) that the
writer, the reader, the live view and the analysis use, so they cannot drift apart.

It gathers the modules that define them: :mod:`~bridge.log.names` (topics, enumerations),
:mod:`~bridge.log.jsonrecord` (how a JSON record is declared, coded and given its schema),
:mod:`~bridge.log.records` (the JSON records), :mod:`~bridge.log.truth` (``/truth/traffic``),
:mod:`~bridge.log.quantise` (grid quantisation), :mod:`~bridge.log.foxglove` (Grid and
SceneUpdate messages) and :mod:`~bridge.log.metadata` (metadata and attachments). Conventions:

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
  ``/maps/meta`` (only S2 for a strategy that reads no layer, ``uses_layers`` False).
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

# ruff: noqa: F401  (a namespace: everything below is imported to be re-exported)
from __future__ import annotations

from bridge.log.foxglove import (
    MODE_COLOURS,
    GridSnapshot,
    SceneBuilder,
    grid_from_message,
    grid_message,
    scene_update,
    stamp,
)
from bridge.log.jsonrecord import (
    ArrayRecord,
    FloatArray,
    IntArray,
    Record,
    array_equal_records,
    dumps,
    pack_rgb,
    unpack_rgb,
)
from bridge.log.metadata import (
    CITY_RASTERS,
    SCENARIO_TOML,
    Attachment,
    CityInfo,
    RunInfo,
    city_rasters_npz,
    read_city_rasters,
    scenario_toml,
)
from bridge.log.names import (
    CITY_STREETS,
    DECISIONS,
    DEFAULT_MODE_NAMES,
    DETECTION_KINDS,
    DETECTIONS,
    ENV_FIELDS,
    ENV_SAMPLES,
    EVENT_KINDS,
    EVENTS,
    FINAL_MAPS_PREFIX,
    FORMAT_VERSION,
    FRAME_ID,
    GEO_BASES,
    GEO_DRONE_PREFIX,
    GEO_FOOTPRINTS,
    GEO_TRAFFIC,
    GRID_SCALE,
    JSON_SCHEMA_DIALECT,
    LIVE_STATIC_TOPICS,
    MAPS_PREFIX,
    METRICS,
    NOX_QUANTUM_MG_S,
    POSITION_QUANTUM_M,
    RUN_END,
    RUN_STATUS,
    SCENE,
    STATE,
    TRUTH_ENV_PREFIX,
    TRUTH_TRAFFIC,
    log_time_ns,
    match_topics,
    topic_final_map,
    topic_map,
    topic_truth_env,
)
from bridge.log.quantise import (
    QUANTISED_DTYPES,
    coarsen,
    dequantise,
    quantise,
)
from bridge.log.records import (
    JSON_RECORDS,
    Decision,
    Detections,
    EnvironmentSamples,
    Event,
    GridScale,
    MetricsWindow,
    RunEnd,
    SwarmState,
    decision_json,
    json_schema_for,
)
from bridge.log.truth import (
    TRAFFIC_SCHEMA,
    decode_traffic,
    encode_traffic,
    frames_equal,
    quantise_frame,
)
