"""Turn a SwarmCity MCAP log into the arrays the metrics need (the only I/O of the analysis).

:func:`load_log` opens a log with :class:`bridge.log.reader.LogReader` (truncation-tolerant, with a
warning; :class:`~swarmcity.errors.LogFormatError` for a file that is not a SwarmCity log) and
returns a :class:`LogData`. :func:`assemble` builds the same from decoded records, so tests and
other tools can feed records without a file.

Sensing instants are the times of ``/detections`` messages (one per epoch, empty ones too); the
truth (``/truth/traffic``) and the drones (``/swarm/state``) are taken at the same instants, and an
instant missing any of them is dropped (a truncated log ends early). A log that holds no
``/truth/traffic`` at all (a plain-area run: no SUMO) has its instants from the detections and
states alone, with nothing present. Object ids (SUMO strings) are coded as integers per kind, in
order of first appearance.

Speed: the log is read in one pass over its chunks (:meth:`bridge.log.reader.LogReader.raw`),
JSON is decoded with orjson into light records holding only what the metrics use, and the
per-instant rows are concatenated into arrays at once.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from itertools import chain
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import orjson
from numpy.typing import NDArray

from analysis.metrics import Ragged, footprints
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


class _XY(NamedTuple):
    """(k, 2) positions kept as the two JSON columns (x, y) / ``scale`` until they are needed:
    many rows are then converted at once (:func:`_rows_xy`)."""

    x: Sequence[Any]
    y: Sequence[Any]
    scale: float = 1.0

    def __array__(self, dtype: Any = None, copy: Any = None) -> FloatArray:
        a = np.array((self.x, self.y), dtype=np.float64).T.reshape(-1, 2)
        return a / self.scale if self.scale != 1.0 else a

    def __len__(self) -> int:
        return len(self.x)


def _rows_xy(rows: Sequence[Any]) -> FloatArray:
    """(n_total, 2) float64 of per-row (k, 2) positions (arrays or :class:`_XY`)."""
    if rows and all(isinstance(r, _XY) for r in rows):
        n = sum(len(r.x) for r in rows)
        out = np.empty((n, 2))
        out[:, 0] = np.fromiter(chain.from_iterable(r.x for r in rows), np.float64, n)
        out[:, 1] = np.fromiter(chain.from_iterable(r.y for r in rows), np.float64, n)
        scales = {r.scale for r in rows}
        if scales != {1.0}:
            (scale,) = scales
            out /= scale
        return out
    parts = [np.asarray(r, dtype=np.float64).reshape(-1, 2) for r in rows]
    return np.concatenate(parts) if parts else np.zeros((0, 2))


def _offsets(lengths: Sequence[int] | IntArray) -> IntArray:
    out = np.zeros(len(lengths) + 1, dtype=np.int64)
    np.cumsum(np.asarray(lengths, dtype=np.int64), out=out[1:])
    return out


def _select(offsets: IntArray, values: np.ndarray, keep: BoolArray) -> Ragged:
    """The entries of a ragged array (offsets, values) where ``keep`` (n_total,)."""
    row = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
    counts = np.bincount(row[keep], minlength=len(offsets) - 1)
    return Ragged(_offsets(counts), values[keep])


def _kind(
    kind: str,
    frames: Sequence[Any],
    dets: Sequence[Any],
    area: BoolArray,
    geometry: GridGeometry,
    drone_index: Mapping[int, int],
) -> KindData:
    index: dict[str, int] = {}
    car = kind == "car"
    p_codes: list[int] = []
    p_len: list[int] = []
    d_codes: list[int] = []
    d_sel: list[bool] = []
    d_len: list[int] = []
    get = index.get
    last: list[Any] = [None, None]  # the previous row's names and codes (often the same cars)

    def code(names: Sequence[str]) -> list[int]:
        if names == last[0]:
            return last[1]  # type: ignore[no-any-return]
        out = list(map(get, names))
        if None in out:  # new names, coded in order of first appearance
            for i, v in enumerate(out):
                if v is None:
                    out[i] = index.setdefault(names[i], len(index))
        last[0], last[1] = names, out
        return out  # type: ignore[return-value]

    for fr, d in zip(frames, dets, strict=True):
        ids = fr.vehicle_ids if car else fr.person_ids
        p_codes += code(ids)
        p_len.append(len(ids))
        sel = [k == kind for k in d.kind]
        obj = [o for o, s in zip(d.object_id, sel, strict=True) if s] if d.kind else []
        d_codes += code(obj)
        d_sel += sel
        d_len.append(len(obj))
    p_off = _offsets(p_len)
    xy = _rows_xy([fr.vehicle_xy_m if car else fr.person_xy_m for fr in frames])
    keep = _inside(area, geometry, xy)
    codes = np.asarray(p_codes, dtype=np.int64)
    present = _select(p_off, codes, keep)
    present_xy = _select(p_off, xy, keep)
    d_off = _offsets(d_len)
    sel_all = np.array(d_sel, dtype=bool)
    det_xy = _rows_xy([d.true_xy_m for d in dets])[sel_all]
    drones = np.fromiter(chain.from_iterable(d.drone for d in dets), np.int64)[sel_all]
    det_drone = np.array([drone_index.get(int(x), -1) for x in drones], dtype=np.int64)
    return KindData(
        tuple(index),
        present,
        present_xy,
        Ragged(d_off, np.asarray(d_codes, dtype=np.int64)),
        Ragged(d_off, det_xy.reshape(-1, 2)),
        Ragged(d_off, det_drone),
    )


def _ids_equal(a: Any, ids: list[int]) -> bool:
    return (a if isinstance(a, list) else np.asarray(a).tolist()) == ids


def _states(st: Sequence[Any], ids: IntArray) -> tuple[FloatArray, IntArray, BoolArray, FloatArray]:
    """(xy (n, N, 2), mode (n, N), sensing (n, N), charge (n, N)) of the states, by drone index
    (a drone missing from a state: NaN / -1 / False / NaN)."""
    n, nd = len(st), len(ids)
    xy = np.full((n, nd, 2), np.nan)
    mode = np.full((n, nd), -1, dtype=np.int64)
    sens = np.zeros((n, nd), dtype=bool)
    charge = np.full((n, nd), np.nan)
    id_list = ids.tolist()
    same = [i for i, s in enumerate(st) if _ids_equal(s.drone_id, id_list)]
    if same and nd:  # (no drones at all: nothing to fill)
        rows = np.asarray(same)
        xy[rows] = _rows_xy([st[i].xy_m for i in same]).reshape(len(same), nd, 2)
        mode[rows] = np.array([st[i].mode for i in same], dtype=np.int64).reshape(-1, nd)
        sens[rows] = np.array([st[i].sensing for i in same], dtype=bool).reshape(-1, nd)
        charge[rows] = np.array([st[i].charge for i in same], dtype=np.float64).reshape(-1, nd)
    drone_index = {int(d): i for i, d in enumerate(ids)}
    for i in sorted(set(range(n)) - set(same)):
        s = st[i]
        cols = np.array([drone_index.get(int(d), -1) for d in s.drone_id], dtype=np.int64)
        ok = cols >= 0
        xy[i, cols[ok]] = np.asarray(s.xy_m, dtype=np.float64).reshape(-1, 2)[ok]
        mode[i, cols[ok]] = np.asarray(s.mode)[ok]
        sens[i, cols[ok]] = np.asarray(s.sensing, dtype=bool)[ok]
        charge[i, cols[ok]] = np.asarray(s.charge, dtype=np.float64)[ok]
    return xy, mode, sens, charge


class _Dets(NamedTuple):
    """The part of a ``/detections`` record the metrics use."""

    t_s: float
    drone: Any
    kind: Sequence[str]
    object_id: Sequence[str]
    true_xy_m: FloatArray


_NO_DETECTIONS = _Dets(0.0, np.zeros(0, np.int64), (), (), np.zeros((0, 2)))


class _NoTruth(NamedTuple):
    """The empty ground truth of an instant of a log without ``/truth/traffic``."""

    t_s: float
    vehicle_ids: tuple[str, ...] = ()
    vehicle_xy_m: FloatArray = np.zeros((0, 2))
    person_ids: tuple[str, ...] = ()
    person_xy_m: FloatArray = np.zeros((0, 2))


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
    no_truth: bool = False,
) -> LogData:
    """Build a :class:`LogData` from decoded records (any order within a topic is accepted).

    Records need only the attributes the metrics use (``t_s``, ids, positions, ...), so light
    records decoded straight from JSON do as well as :mod:`bridge.log.topics` ones.
    ``no_truth``: the log holds no ``/truth/traffic`` at all (a plain-area run), so instants are
    taken from the states and detections, with nothing present.
    """
    notes = list(warnings_)
    geometry = raster_geometry or city.grid
    frames = {_ns(f.t_s): f for f in traffic}
    st = {_ns(s.t_s): s for s in states}
    dt = {_ns(d.t_s): d for d in detections}
    if frames or not no_truth:
        common = sorted(set(frames) & set(st) & set(dt))
        dropped = len(set(dt) | set(frames)) - len(common)
    else:  # no ground truth in the log at all (plain-area run): detections and states
        common = sorted(set(st) & set(dt)) if dt else sorted(st)
        dropped = len(set(dt) | set(st)) - len(common)
    if dropped and common:
        notes.append(f"{dropped} instant(s) without all of truth, state and detections dropped")
    if frames:
        fr = [frames[k] for k in common]
    else:
        fr = [_NoTruth(st[k].t_s) for k in common]
    t = np.array([f.t_s for f in fr], dtype=np.float64)
    area = np.asarray(rasters.get("area", np.ones(geometry.shape, bool)), dtype=bool)

    ids = np.asarray(st[common[0]].drone_id, dtype=np.int64) if common else np.zeros(0, np.int64)
    drone_index = {int(d): i for i, d in enumerate(ids)}
    xy, mode, sens, charge = _states([st[k] for k in common], ids)

    de = [dt.get(k) or _NO_DETECTIONS for k in common]
    cars = _kind("car", fr, de, area, geometry, drone_index)
    peds = _kind("pedestrian", fr, de, area, geometry, drone_index)

    env = list(env_samples)
    env_t = np.concatenate([np.full(len(e.drone), e.t_s) for e in env]) if env else np.zeros(0)
    env_xy = _rows_xy([e.xy_m for e in env])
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
    if all(isinstance(p, list) for p in parts):  # JSON columns: one conversion (None -> NaN)
        return np.array(list(chain.from_iterable(parts)), dtype=np.float64).reshape(-1)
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
    seen: set[str] = set()
    for w in reversed(caught):
        msg = str(w.message)
        if msg in seen:
            continue
        seen.add(msg)
        data.warnings.insert(0, msg)
    for msg in data.warnings[: len(seen)]:
        warnings.warn(msg, stacklevel=2)
    return data


class _Frame(NamedTuple):
    """The part of a ``/truth/traffic`` frame the metrics use."""

    t_s: float
    vehicle_ids: list[str]
    vehicle_xy_m: _XY
    person_ids: list[str]
    person_xy_m: _XY


class _State(NamedTuple):
    """The part of a ``/swarm/state`` record the metrics use."""

    t_s: float
    drone_id: list[int]
    xy_m: _XY
    mode: list[int]
    sensing: list[bool]
    charge: list[float]


class _Env(NamedTuple):
    """The part of an ``/environment/samples`` record the metrics use."""

    t_s: float
    drone: list[int]
    xy_m: _XY
    temperature_c: list[Any]
    humidity_pct: list[Any]
    pollution_ug_m3: list[Any]


def _cols(d: Mapping[str, Any], kx: str, ky: str, scale: float = 1.0) -> _XY:
    return _XY(d[kx], d[ky], scale)


def _frame(d: Mapping[str, Any]) -> _Frame:
    return _Frame(
        d["t_s"],
        d["veh_id"],
        _cols(d, "veh_x_cm", "veh_y_cm", 100.0),
        d["ped_id"],
        _cols(d, "ped_x_cm", "ped_y_cm", 100.0),
    )


def _state(d: Mapping[str, Any]) -> _State:
    return _State(d["t_s"], d["id"], _cols(d, "x", "y"), d["mode"], d["sensing"], d["charge"])


def _dets(d: Mapping[str, Any]) -> _Dets:
    return _Dets(d["t_s"], d["drone"], d["kind"], d["object_id"], _cols(d, "x", "y"))


def _env(d: Mapping[str, Any]) -> _Env:
    return _Env(
        d["t_s"],
        d["drone"],
        _cols(d, "x", "y"),
        d["temperature_c"],
        d["humidity_pct"],
        d["pollution_ug_m3"],
    )


#: Topic -> light decoder of its JSON (the other topics are decoded by the reader).
_LIGHT = {
    T.TRUTH_TRAFFIC: _frame,
    T.STATE: _state,
    T.DETECTIONS: _dets,
    T.ENV_SAMPLES: _env,
}


def _read(reader_cls: Any, p: Path) -> LogData:
    """One pass over the log with :class:`bridge.log.reader.LogReader`, into :func:`assemble`."""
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
        bad: dict[str, int] = {}
        loads = orjson.loads
        for topic, t_ns, payload in r.raw(topics):
            try:
                light = _LIGHT.get(topic)
                if light is not None:
                    recs.setdefault(topic, []).append(light(loads(payload)))
                elif topic.startswith((T.TRUTH_ENV_PREFIX, T.FINAL_MAPS_PREFIX)):
                    grids.append(r.grid(topic, t_ns, payload))
                else:
                    recs.setdefault(topic, []).append(r.decode(topic, t_ns, payload))
            except (orjson.JSONDecodeError, KeyError, TypeError, ValueError, LogFormatError):
                bad[topic] = bad.get(topic, 0) + 1
        no_truth = r.topics().get(T.TRUTH_TRAFFIC, 0) == 0
    notes = [f"{n} undecodable message(s) on {t} skipped" for t, n in sorted(bad.items())]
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
        warnings_=notes,
        no_truth=no_truth,
    )
