"""Build a :class:`~analysis.logdata.LogData` from decoded records (no file: :func:`assemble`).

The records need only the attributes the metrics use (``t_s``, ids, positions, ...), so the
light records :mod:`analysis.loader` decodes straight from JSON do as well as
:mod:`bridge.log.topics` ones. An instant missing any of truth, state and detections is dropped
(a truncated log ends early); a log that holds no ``/truth/traffic`` at all (a plain-area run:
no SUMO) has its instants from the detections and states alone, with nothing present.

Speed: per-instant rows are concatenated into arrays at once (positions kept as their JSON
columns until then, :class:`XY`), and object ids are coded with one dict lookup per entry.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from itertools import chain
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from analysis.logdata import KindData, LogData
from analysis.ragged import Ragged
from bridge.log import topics as T
from bridge.traffic.protocol import TrafficFrame
from swarmcity.grid import GridGeometry

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = ["XY", "Dets", "assemble", "rows_xy"]


def _ns(t_s: float) -> int:
    return T.log_time_ns(float(t_s))


def _inside(area: BoolArray, geometry: GridGeometry, xy: FloatArray) -> BoolArray:
    idx = geometry.index_of(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
    ok = geometry.contains_index(idx)
    out = np.zeros(len(idx), dtype=bool)
    out[ok] = area[idx[ok, 0], idx[ok, 1]]
    return out


class XY(NamedTuple):
    """(k, 2) positions kept as the two JSON columns (x, y) / ``scale`` until they are needed:
    many rows are then converted at once (:func:`rows_xy`)."""

    x: Sequence[Any]
    y: Sequence[Any]
    scale: float = 1.0

    def __array__(self, dtype: Any = None, copy: Any = None) -> FloatArray:
        a = np.array((self.x, self.y), dtype=np.float64).T.reshape(-1, 2)
        return a / self.scale if self.scale != 1.0 else a

    def __len__(self) -> int:
        return len(self.x)


def rows_xy(rows: Sequence[Any]) -> FloatArray:
    """(n_total, 2) float64 of per-row (k, 2) positions (arrays or :class:`XY`)."""
    if rows and all(isinstance(r, XY) for r in rows):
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
    if keep.all():
        return Ragged(offsets, values)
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
    """The :class:`KindData` of ``kind`` ("car" or "pedestrian") from the frames and the
    detections of the instants (one of each per instant)."""
    car = kind == "car"
    id_rows = [fr.vehicle_ids if car else fr.person_ids for fr in frames]
    obj_rows: list[Sequence[str]] = []
    d_sel: list[bool] = []
    for d in dets:
        sel = [k == kind for k in d.kind]
        obj_rows.append([o for o, s in zip(d.object_id, sel, strict=True) if s] if sel else ())
        d_sel += sel
    # codes in order of first appearance over (truth row 0, detections 0, truth row 1, ...):
    # the distinct names once, then one dict lookup per entry; a truth row equal to the one
    # before (the same objects, a third of the instants) reuses its codes
    same = [i > 0 and ids == id_rows[i - 1] for i, ids in enumerate(id_rows)]
    rows = chain.from_iterable(
        (o,) if s else (ids, o) for ids, o, s in zip(id_rows, obj_rows, same, strict=True)
    )
    index = {n: i for i, n in enumerate(dict.fromkeys(chain.from_iterable(rows)))}
    get = index.__getitem__
    p_off = _offsets(np.fromiter(map(len, id_rows), np.int64, len(id_rows)))
    d_off = _offsets(np.fromiter(map(len, obj_rows), np.int64, len(obj_rows)))
    row_codes: list[IntArray] = []
    for ids, s in zip(id_rows, same, strict=True):
        row_codes.append(row_codes[-1] if s else np.fromiter(map(get, ids), np.int64, len(ids)))
    codes = np.concatenate(row_codes) if row_codes else np.zeros(0, np.int64)
    d_codes = np.fromiter(map(get, chain.from_iterable(obj_rows)), np.int64, int(d_off[-1]))
    xy = rows_xy([fr.vehicle_xy_m if car else fr.person_xy_m for fr in frames])
    keep = _inside(area, geometry, xy)
    present = _select(p_off, codes, keep)
    present_xy = _select(p_off, xy, keep)
    sel_all = np.array(d_sel, dtype=bool)
    det_xy = rows_xy([d.true_xy_m for d in dets])[sel_all]
    drones = np.fromiter(chain.from_iterable(d.drone for d in dets), np.int64)[sel_all]
    det_drone = np.array([drone_index.get(int(x), -1) for x in drones], dtype=np.int64)
    return KindData(
        tuple(index),
        present,
        present_xy,
        Ragged(d_off, d_codes),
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
        xy[rows] = rows_xy([st[i].xy_m for i in same]).reshape(len(same), nd, 2)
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


class Dets(NamedTuple):
    """The part of a ``/detections`` record the metrics use."""

    t_s: float
    drone: Any
    kind: Sequence[str]
    object_id: Sequence[str]
    true_xy_m: FloatArray


_NO_DETECTIONS = Dets(0.0, np.zeros(0, np.int64), (), (), np.zeros((0, 2)))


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
    env_t = np.repeat(
        np.array([e.t_s for e in env], dtype=np.float64),
        np.fromiter((len(e.drone) for e in env), np.int64, len(env)),
    )
    env_xy = rows_xy([e.xy_m for e in env])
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
