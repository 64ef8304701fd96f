"""What the analysis knows of one log: :class:`LogData` (arrays indexed by sensing instant).

Sensing instants are the times of ``/detections`` messages (one per epoch, empty ones too); the
truth (``/truth/traffic``) and the drones (``/swarm/state``) are taken at the same instants.
Object ids (SUMO strings) are coded as integers per kind (:class:`KindData`), in order of first
appearance. :mod:`analysis.loader` reads a log into a :class:`LogData`,
:mod:`analysis.assemble` builds one from decoded records.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from analysis.metrics import footprints
from analysis.ragged import Ragged
from bridge.log import topics as T
from swarmcity.grid import GridGeometry, SearchGrid

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = ["KindData", "LogData", "scenario_value"]


@dataclass(frozen=True, eq=False)
class KindData:
    """Truth and detections of one object kind (cars or pedestrians) at the sensing instants.

    Attributes:
        names: object ids (SUMO strings); the integer code of an object is its index here.
        present: n rows of codes of the objects inside the area at each instant.
        present_xy_m: n rows of (k, 2) positions of those objects, metres.
        detected: n rows of codes of the detected objects (one entry per detection).
        detected_xy_m: n rows of (k, 2) true positions of those detections, metres.
        detected_drone: n rows of drone indices (into ``LogData.drone_ids``) of the detections.
    """

    names: tuple[str, ...]
    present: Ragged
    present_xy_m: Ragged
    detected: Ragged
    detected_xy_m: Ragged
    detected_drone: Ragged

    def distinct_detected_xy(self) -> Ragged:
        """n rows of the positions of the distinct objects detected at each instant (each
        object once, at its first detection of the instant, in logged order)."""
        ids = self.detected.values
        if not len(ids):
            return Ragged(self.detected.offsets.copy(), self.detected_xy_m.values[:0])
        row = self.detected.row_index()
        _, first = np.unique(row * (int(ids.max()) + 1) + ids, return_index=True)
        first = np.sort(first)
        counts = np.bincount(row[first], minlength=self.detected.n_rows)
        offsets = np.zeros(self.detected.n_rows + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        return Ragged(offsets, self.detected_xy_m.values[first].reshape(-1, 2))


@dataclass(eq=False)
class LogData:
    """Everything the analysis uses from one log (arrays indexed by sensing instant).

    Attributes:
        path: the log file ("" if assembled from records).
        run: the ``swarmcity`` metadata (seed, strategy, task, duration, scenario, ...).
        city: the ``city`` metadata (bbox, bases, grid).
        rasters: city rasters by name (``road``, ``ped``, ``area``, ...), (nx, ny) on ``geometry``.
        geometry: the fine grid of the rasters.
        t_s: (n,) sensing instants, seconds.
        cars, pedestrians: :class:`KindData`.
        drone_ids: (N,) drone ids.
        drone_xy_m: (n, N, 2) true drone positions, metres.
        mode: (n, N) int modes.
        sensing: (n, N) bool, sensing on.
        charge: (n, N) battery charge fraction.
        env_t_s, env_xy_m, env_values: environment samples: (K,) s, (K, 2) m, name -> (K,).
        truth_env: field name -> list of GridSnapshot (coarsened truth fields).
        final_maps: "task/layer" -> GridSnapshot (``/maps/final``), e.g. "traffic/S2".
        events: the ``/events`` records.
        metrics: the run's own ``/metrics`` records.
        run_end: the ``/run/end`` record, None if the log is truncated.
        warnings: what the reader or the loader warned about.
        cache: values derived from the arrays and shared by the report and the map (the search
            grid, the cells seen at each instant, ...); filled on first use.
    """

    path: str
    run: T.RunInfo
    city: T.CityInfo
    rasters: dict[str, np.ndarray]
    geometry: GridGeometry
    t_s: FloatArray
    cars: KindData
    pedestrians: KindData
    drone_ids: IntArray
    drone_xy_m: FloatArray
    mode: IntArray
    sensing: BoolArray
    charge: FloatArray
    env_t_s: FloatArray
    env_xy_m: FloatArray
    env_values: dict[str, FloatArray]
    truth_env: dict[str, list[T.GridSnapshot]] = field(default_factory=dict)
    final_maps: dict[str, T.GridSnapshot] = field(default_factory=dict)
    events: list[T.Event] = field(default_factory=list)
    metrics: list[T.MetricsWindow] = field(default_factory=list)
    run_end: T.RunEnd | None = None
    warnings: list[str] = field(default_factory=list)
    cache: dict[Any, Any] = field(default_factory=dict, repr=False)

    @property
    def n_drones(self) -> int:
        """Nominal number of drones N (all drones of the state, landed ones included)."""
        return len(self.drone_ids)

    @property
    def epoch_s(self) -> float:
        """Sensing period, seconds (from the instants, else the run metadata)."""
        if len(self.t_s) > 1:
            return float(np.median(np.diff(self.t_s)))
        return float(self.run.epoch_s)

    @property
    def t_end_s(self) -> float:
        """End of the covered time: last instant + one epoch, seconds (0 if empty)."""
        return float(self.t_s[-1] + self.epoch_s) if len(self.t_s) else 0.0

    def grid(self) -> SearchGrid:
        """The search grid over the area raster (no-fly from a ``nofly`` raster if present)."""
        if "grid" not in self.cache:
            self.cache["grid"] = self._grid()
        return self.cache["grid"]

    def seen(self, footprint_radius_m: float) -> Ragged:
        """The fine cells (flat indices on ``grid().fine``) seen by the sensing drones at each
        instant (:func:`analysis.metrics.footprints`)."""
        key = ("seen", float(footprint_radius_m))
        if key not in self.cache:
            active = self.sensing & np.isfinite(self.drone_xy_m).all(-1)
            xy = np.where(np.isfinite(self.drone_xy_m), self.drone_xy_m, 0.0)
            self.cache[key] = footprints(self.grid().fine, xy, active, footprint_radius_m)
        return self.cache[key]

    def _grid(self) -> SearchGrid:
        area = self.rasters.get("area")
        if area is None:
            area = np.ones(self.geometry.shape, dtype=bool)
        nofly = self.rasters.get("nofly")
        return SearchGrid.build(
            np.asarray(area, bool),
            self.geometry,
            self.city.search_cell_m,
            None if nofly is None else np.asarray(nofly, bool),
        )

    def mask(self, name: str) -> BoolArray:
        """A raster as a bool mask (all False if absent)."""
        r = self.rasters.get(name)
        return np.zeros(self.geometry.shape, bool) if r is None else np.asarray(r, dtype=bool)

    def param(self, keys: Sequence[str], default: Any) -> Any:
        """A scenario value by any of ``keys`` (see :func:`scenario_value`)."""
        return scenario_value(self.run.scenario, keys, default)


def scenario_value(scenario: Mapping[str, Any], keys: Sequence[str], default: Any) -> Any:
    """First value found in the (nested) scenario mapping under a dotted path or a leaf name.

    ``keys`` are tried in order; a key with dots is a path (``swarm.motion.speed_m_s``), a key
    without dots matches a leaf anywhere (depth-first).
    """

    def leaf(d: Any, name: str) -> Any:
        if isinstance(d, Mapping):
            if name in d and not isinstance(d[name], Mapping):
                return d[name]
            for v in d.values():
                r = leaf(v, name)
                if r is not None:
                    return r
        return None

    for k in keys:
        if "." in k:
            node: Any = scenario
            for part in k.split("."):
                node = node.get(part) if isinstance(node, Mapping) else None
            if node is not None and not isinstance(node, Mapping):
                return node
        else:
            r = leaf(scenario, k)
            if r is not None:
                return r
    return default
