"""The names of a SwarmCity log: topics, frame, enumerations and stored resolutions.

Everything else in :mod:`bridge.log` refers to topics by these constants (the full list of topics
with their periods and schemas is in :mod:`bridge.log.topics`).
"""

from __future__ import annotations

import fnmatch
from collections.abc import Sequence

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
#: Topics whose last message a late live viewer gets at once (bridge/cosim/live.py; plus /maps/*).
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
