"""What the log records, how often, and how it is compressed (scenario section ``[log]``).

Rates are periods in simulated seconds; ``0`` means "every epoch" (every call, 2 Hz at the default
epoch). A topic is due at ``t`` when ``t`` has reached the next multiple of its period.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from swarmcity.config import Config, param
from swarmcity.errors import ConfigError

#: Longest period of a topic, s (30 days, the longest mission).
MAX_PERIOD_S = 30 * 86400.0


@dataclass(frozen=True)
class LogSettings(Config):
    """Rates, quantisation and compression of the MCAP log."""

    scene_period_s: float = param(
        0.5, lo=0.0, hi=MAX_PERIOD_S, doc="/swarm/scene period, s (0 = every epoch)"
    )
    state_period_s: float = param(
        0.0, lo=0.0, hi=MAX_PERIOD_S, doc="/swarm/state period, s (0 = every epoch)"
    )
    detections_period_s: float = param(
        0.0,
        lo=0.0,
        hi=MAX_PERIOD_S,
        doc="/detections period, s (0 = every sensing epoch; metrics need it)",
    )
    env_samples_period_s: float = param(
        0.0, lo=0.0, hi=MAX_PERIOD_S, doc="/environment/samples period, s"
    )
    truth_traffic_period_s: float = param(
        0.0,
        lo=0.0,
        hi=MAX_PERIOD_S,
        doc="/truth/traffic period, s (0 = every epoch; replay needs every epoch)",
    )
    truth_env_period_s: float = param(
        60.0, lo=0.0, hi=MAX_PERIOD_S, doc="/truth/environment/* period, s"
    )
    truth_env_coarsen: int = param(
        4, lo=1, doc="block size of the truth-field grids in fine cells (4 x 2 m = 8 m)"
    )
    truth_env_dtype: Literal["uint8", "uint16"] = param(
        "uint16", doc="quantisation of the truth-field grids"
    )
    maps_period_s: float = param(
        10.0, lo=0.0, hi=MAX_PERIOD_S, doc="/maps/<task>/<layer> period, s"
    )
    maps_coarsen: int = param(1, lo=1, hi=64, doc="block size of the layer snapshots in fine cells")
    maps_dtype: Literal["uint8", "uint16"] = param(
        "uint8", doc="quantisation of the layer snapshots"
    )
    final_maps: bool = param(True, doc="write the final S2 maps at float32 precision")
    decisions: bool = param(True, doc="write /decisions records")
    compression: Literal["zstd", "lz4", "none"] = param("zstd", doc="chunk compression")
    chunk_size_bytes: int = param(
        4 * 1024 * 1024, lo=4096, doc="uncompressed chunk size, bytes (flushed when full)"
    )
    flush_period_s: float = param(
        120.0,
        lo=0.0,
        hi=MAX_PERIOD_S,
        doc="close the open chunk at least every this many simulated s (0 = never);"
        " bounds what a crash loses",
    )

    def validate(self) -> None:
        """Cross-field checks (called by ``from_mapping``)."""
        if self.truth_env_coarsen > 64:
            raise ConfigError("", "truth_env_coarsen", "expected at most 64")

    def period_s(self, key: str) -> float:
        """The period of a topic key (``scene``, ``state``, ``detections``, ``env_samples``,
        ``truth_traffic``, ``truth_env``, ``maps``), s."""
        return float(getattr(self, f"{key}_period_s"))
