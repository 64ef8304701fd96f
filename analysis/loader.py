"""Turn a SwarmCity MCAP log into the arrays the metrics need (the only I/O of the analysis).

:func:`load_log` opens a log with :class:`bridge.log.reader.LogReader` (truncation-tolerant, with a
warning; :class:`~swarmcity.errors.LogFormatError` for a file that is not a SwarmCity log) and
returns a :class:`LogData`. :func:`assemble` builds the same from decoded records, so tests and
other tools can feed records without a file.

Sensing instants are the times of ``/detections`` messages (one per epoch, empty ones too); the
truth (``/truth/traffic``) and the drones (``/swarm/state``) are taken at the same instants, and an
instant missing any of the three is dropped (a truncated log ends early). Object ids (SUMO
strings) are coded as integers per kind, in order of first appearance.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from analysis.metrics import Ragged
from bridge.log import topics as T
from bridge.traffic.protocol import TrafficFrame
from swarmcity.errors import InputError, LogFormatError
from swarmcity.grid import GridGeometry, SearchGrid

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = ["KindData", "LogData", "assemble", "load_log", "scenario_value"]


def _ns(t_s: float) -> int:
    return T.log_time_ns(float(t_s))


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
        """n rows of the positions of the distinct objects detected at each instant."""
        rows = []
        for i in range(self.detected.n_rows):
            ids = self.detected.row(i)
            _, first = np.unique(ids, return_index=True)
            rows.append(self.detected_xy_m.row(i)[np.sort(first)])
        return Ragged.from_rows(rows, dtype=np.float64, width=2)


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


class _Coder:
    """Codes strings as integers in order of first appearance."""

    def __init__(self) -> None:
        self.index: dict[str, int] = {}

    def codes(self, names: Iterable[str]) -> IntArray:
        idx = self.index
        return np.fromiter((idx.setdefault(n, len(idx)) for n in names), dtype=np.int64)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.index)


def _inside(area: BoolArray, geometry: GridGeometry, xy: FloatArray) -> BoolArray:
    idx = geometry.index_of(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
    ok = geometry.contains_index(idx)
    out = np.zeros(len(idx), dtype=bool)
    out[ok] = area[idx[ok, 0], idx[ok, 1]]
    return out


def _kind(
    kind: str,
    frames: Sequence[TrafficFrame],
    dets: Sequence[T.Detections],
    area: BoolArray,
    geometry: GridGeometry,
    drone_index: Mapping[int, int],
) -> KindData:
    coder = _Coder()
    pres, pres_xy, det, det_xy, det_drone = [], [], [], [], []
    for fr, d in zip(frames, dets, strict=True):
        ids, xy = (
            (fr.vehicle_ids, fr.vehicle_xy_m) if kind == "car" else (fr.person_ids, fr.person_xy_m)
        )
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        keep = _inside(area, geometry, xy)
        codes = coder.codes(ids)
        pres.append(codes[keep])
        pres_xy.append(xy[keep])
        sel = np.array([k == kind for k in d.kind], dtype=bool)
        obj = [o for o, s in zip(d.object_id, sel, strict=True) if s]
        det.append(coder.codes(obj))
        det_xy.append(np.asarray(d.true_xy_m, dtype=np.float64).reshape(-1, 2)[sel])
        drones = np.asarray(d.drone, dtype=np.int64)[sel]
        det_drone.append(np.array([drone_index.get(int(x), -1) for x in drones], dtype=np.int64))
    return KindData(
        coder.names,
        Ragged.from_rows(pres),
        Ragged.from_rows(pres_xy, dtype=np.float64, width=2),
        Ragged.from_rows(det),
        Ragged.from_rows(det_xy, dtype=np.float64, width=2),
        Ragged.from_rows(det_drone),
    )


def assemble(
    *,
    run: T.RunInfo,
    city: T.CityInfo,
    rasters: Mapping[str, np.ndarray],
    raster_geometry: GridGeometry | None,
    traffic: Iterable[TrafficFrame],
    states: Iterable[T.SwarmState],
    detections: Iterable[T.Detections],
    env_samples: Iterable[T.EnvironmentSamples] = (),
    grids: Iterable[T.GridSnapshot] = (),
    events: Iterable[T.Event] = (),
    metrics: Iterable[T.MetricsWindow] = (),
    run_end: T.RunEnd | None = None,
    path: str = "",
    warnings_: Sequence[str] = (),
) -> LogData:
    """Build a :class:`LogData` from decoded records (any order within a topic is accepted)."""
    notes = list(warnings_)
    geometry = raster_geometry or city.grid
    frames = {_ns(f.t_s): f for f in traffic}
    st = {_ns(s.t_s): s for s in states}
    dt = {_ns(d.t_s): d for d in detections}
    common = sorted(set(frames) & set(st) & set(dt))
    dropped = len(set(dt) | set(frames)) - len(common)
    if dropped and common:
        notes.append(f"{dropped} instant(s) without all of truth, state and detections dropped")
    t = np.array([frames[k].t_s for k in common], dtype=np.float64)
    area = np.asarray(rasters.get("area", np.ones(geometry.shape, bool)), dtype=bool)

    ids = np.asarray(st[common[0]].drone_id, dtype=np.int64) if common else np.zeros(0, np.int64)
    drone_index = {int(d): i for i, d in enumerate(ids)}
    n, nd = len(common), len(ids)
    xy = np.full((n, nd, 2), np.nan)
    mode = np.full((n, nd), -1, dtype=np.int64)
    sens = np.zeros((n, nd), dtype=bool)
    charge = np.full((n, nd), np.nan)
    for i, k in enumerate(common):
        s = st[k]
        cols = np.array([drone_index.get(int(d), -1) for d in s.drone_id], dtype=np.int64)
        ok = cols >= 0
        xy[i, cols[ok]] = np.asarray(s.xy_m, dtype=np.float64).reshape(-1, 2)[ok]
        mode[i, cols[ok]] = np.asarray(s.mode)[ok]
        sens[i, cols[ok]] = np.asarray(s.sensing, dtype=bool)[ok]
        charge[i, cols[ok]] = np.asarray(s.charge, dtype=np.float64)[ok]

    fr = [frames[k] for k in common]
    de = [dt[k] for k in common]
    cars = _kind("car", fr, de, area, geometry, drone_index)
    peds = _kind("pedestrian", fr, de, area, geometry, drone_index)

    env = list(env_samples)
    env_t = np.concatenate([np.full(len(e.drone), e.t_s) for e in env]) if env else np.zeros(0)
    env_xy = (
        np.concatenate([np.asarray(e.xy_m, float).reshape(-1, 2) for e in env])
        if env
        else np.zeros((0, 2))
    )
    env_values = {
        "temperature": _cat([e.temperature_c for e in env]),
        "humidity": _cat([e.humidity_pct for e in env]),
        "pollution": _cat([e.pollution_ug_m3 for e in env]),
    }
    truth_env: dict[str, list[T.GridSnapshot]] = {}
    final_maps: dict[str, T.GridSnapshot] = {}
    for g in grids:
        if g.topic.startswith(T.TRUTH_ENV_PREFIX):
            truth_env.setdefault(g.topic[len(T.TRUTH_ENV_PREFIX) :], []).append(g)
        elif g.topic.startswith(T.FINAL_MAPS_PREFIX):
            final_maps[g.topic[len(T.FINAL_MAPS_PREFIX) :]] = g
    if run_end is None:
        notes.append("no /run/end record: the log is truncated or the run did not finish")
    return LogData(
        path=path,
        run=run,
        city=city,
        rasters={k: np.asarray(v) for k, v in rasters.items()},
        geometry=geometry,
        t_s=t,
        cars=cars,
        pedestrians=peds,
        drone_ids=ids,
        drone_xy_m=xy,
        mode=mode,
        sensing=sens,
        charge=charge,
        env_t_s=env_t,
        env_xy_m=env_xy,
        env_values=env_values,
        truth_env=truth_env,
        final_maps=final_maps,
        events=sorted(events, key=lambda e: e.t_s),
        metrics=sorted(metrics, key=lambda m: m.t_s),
        run_end=run_end,
        warnings=notes,
    )


def _cat(parts: Sequence[Any]) -> FloatArray:
    if not parts:
        return np.zeros(0)
    return np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1) for p in parts])


def load_log(path: str | Path) -> LogData:
    """Read one log into a :class:`LogData` (see the module docstring).

    Raises:
        InputError: the file does not exist.
        LogFormatError: the file is not a SwarmCity MCAP log (from the reader).
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such log file")
    from bridge.log.reader import LogReader  # the log engineer's reader

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        data = _read(LogReader, p)
    for w in caught:
        msg = str(w.message)
        data.warnings.insert(0, msg)
        warnings.warn(msg, stacklevel=2)
    return data


def _read(reader_cls: Any, p: Path) -> LogData:
    """Adapter from :class:`bridge.log.reader.LogReader` to :func:`assemble`."""
    with reader_cls(p) as r:
        run, city = r.run, r.city
        try:
            rasters, geo = r.city_rasters()
        except LogFormatError:
            rasters, geo = {}, None
        recs: dict[str, list[Any]] = {}
        grids: list[T.GridSnapshot] = []
        topics = [
            T.TRUTH_TRAFFIC,
            T.STATE,
            T.DETECTIONS,
            T.ENV_SAMPLES,
            T.EVENTS,
            T.METRICS,
            T.RUN_END,
            T.TRUTH_ENV_PREFIX + "*",
            T.FINAL_MAPS_PREFIX + "*",
        ]
        for m in r.messages(topics):
            if isinstance(m.record, T.GridSnapshot):
                grids.append(m.record)
            else:
                recs.setdefault(m.topic, []).append(m.record)
    ends = recs.get(T.RUN_END, [])
    return assemble(
        run=run,
        city=city,
        rasters=rasters,
        raster_geometry=geo,
        traffic=recs.get(T.TRUTH_TRAFFIC, []),
        states=recs.get(T.STATE, []),
        detections=recs.get(T.DETECTIONS, []),
        env_samples=recs.get(T.ENV_SAMPLES, []),
        grids=grids,
        events=recs.get(T.EVENTS, []),
        metrics=recs.get(T.METRICS, []),
        run_end=ends[-1] if ends else None,
        path=str(p),
    )
