"""The MCAP log of a run: topics and records (:mod:`.topics`), the writer, the reader.

Importing this package loads neither SUMO nor the swarm; analysis reads logs through it.
"""

from bridge.log.reader import LogReader
from bridge.log.settings import LogSettings
from bridge.log.topics import (
    FORMAT_VERSION,
    Attachment,
    CityInfo,
    Decision,
    Detections,
    EnvironmentSamples,
    Event,
    GridScale,
    GridSnapshot,
    MetricsWindow,
    RunEnd,
    RunInfo,
    SwarmState,
    city_rasters_npz,
    log_time_ns,
    quantise_frame,
    scenario_toml,
)
from bridge.log.writer import LogWriter, RunInterrupted, software_versions

__all__ = [
    "FORMAT_VERSION",
    "Attachment",
    "CityInfo",
    "Decision",
    "Detections",
    "EnvironmentSamples",
    "Event",
    "GridScale",
    "GridSnapshot",
    "LogReader",
    "LogSettings",
    "LogWriter",
    "MetricsWindow",
    "RunEnd",
    "RunInfo",
    "RunInterrupted",
    "SwarmState",
    "city_rasters_npz",
    "log_time_ns",
    "quantise_frame",
    "scenario_toml",
    "software_versions",
]
