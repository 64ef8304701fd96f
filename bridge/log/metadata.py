"""The metadata and attachments of a log: the ``"swarmcity"`` record (:class:`RunInfo`), the
``"city"`` record (:class:`CityInfo`), and the ``city_rasters.npz`` and ``scenario.toml`` files.
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bridge.log.names import DEFAULT_MODE_NAMES, FORMAT_VERSION
from swarmcity.grid import GridGeometry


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
        geo: the run's geographic projection, world metres -> WGS84 (``proj``: PROJ string,
            ``net_offset_m``, ``world_offset_m``, ``source``: as :class:`bridge.log.geo.GeoFrame`);
            {} when the city has none (and in logs written before it was recorded).
    """

    name: str = ""
    bbox_m: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    bases_m: tuple[tuple[float, float], ...] = ()
    grid: GridGeometry = GridGeometry((0.0, 0.0), 2.0, (0, 0))
    search_cell_m: float = 16.0
    offset_m: tuple[float, float] = (0.0, 0.0)
    net_digest: str = ""
    geo: Mapping[str, Any] = field(default_factory=dict)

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
            "geo": json.dumps(dict(self.geo)),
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
            geo=json.loads(m.get("geo", "{}")),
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
