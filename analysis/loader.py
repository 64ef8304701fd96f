"""Read a SwarmCity MCAP log into the arrays the metrics need (the only I/O of the analysis).

:func:`load_log` opens a log with :class:`bridge.log.reader.LogReader` (truncation-tolerant, with a
warning; :class:`~swarmcity.errors.LogFormatError` for a file that is not a SwarmCity log) and
returns a :class:`~analysis.logdata.LogData` (built by :func:`analysis.assemble.assemble`).

Speed: the log is read in one pass over its chunks (:meth:`bridge.log.reader.LogReader.raw`),
the ``/maps/meta`` scales of the quantised grids in the same pass (the grids are dequantised
after it); JSON is decoded with orjson into light records holding only what the metrics use
(the unused columns of the largest topics are cut before parsing, :func:`without_members`),
with the cyclic garbage collector paused (the records are millions of acyclic lists and
strings, whose allocation would otherwise trigger full collections over and over).
"""

from __future__ import annotations

import gc
import warnings
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import orjson

from analysis.assemble import XY, Dets, assemble
from analysis.logdata import KindData, LogData, scenario_value
from bridge.log import topics as T
from swarmcity.errors import InputError, LogFormatError

__all__ = ["KindData", "LogData", "assemble", "load_log", "scenario_value"]


@contextmanager
def _gc_paused() -> Iterator[None]:
    """The cyclic garbage collector paused for the block (restored as it was)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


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

    with warnings.catch_warnings(record=True) as caught, _gc_paused():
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
    vehicle_xy_m: XY
    person_ids: list[str]
    person_xy_m: XY


class _State(NamedTuple):
    """The part of a ``/swarm/state`` record the metrics use."""

    t_s: float
    drone_id: list[int]
    xy_m: XY
    mode: list[int]
    sensing: list[bool]
    charge: list[float]


class _Env(NamedTuple):
    """The part of an ``/environment/samples`` record the metrics use."""

    t_s: float
    drone: list[int]
    xy_m: XY
    temperature_c: list[Any]
    humidity_pct: list[Any]
    pollution_ug_m3: list[Any]


def _cols(d: Mapping[str, Any], kx: str, ky: str, scale: float = 1.0) -> XY:
    return XY(d[kx], d[ky], scale)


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


def _dets(d: Mapping[str, Any]) -> Dets:
    return Dets(d["t_s"], d["drone"], d["kind"], d["object_id"], _cols(d, "x", "y"))


def _env(d: Mapping[str, Any]) -> _Env:
    return _Env(
        d["t_s"],
        d["drone"],
        _cols(d, "x", "y"),
        d["temperature_c"],
        d["humidity_pct"],
        d["pollution_ug_m3"],
    )


def without_members(payload: bytes, first: str, upto: str) -> bytes:
    """The JSON object ``payload`` without its members from key ``first`` up to (not including)
    key ``upto``; unchanged unless both are found, in that order.

    Sound for the flat records of the log (an object of scalars and arrays of scalars): in JSON
    text the bytes ``,"key":`` can only be a member boundary of an object followed by that key
    (inside a string a quote is escaped, so ``,"`` there would end the string, and ``key":``
    cannot follow a string), and the bytes between two member boundaries of the same object
    are whole members. A record written in another key order may lose a member it needs: the
    caller then parses the whole payload (:func:`_projected`).
    """
    i = payload.find(b',"' + first.encode() + b'":')
    j = payload.find(b',"' + upto.encode() + b'":', i + 1) if i > 0 else -1
    return payload[:i] + payload[j:] if j > 0 else payload


#: The members of the largest JSON records that the analysis does not use, as runs of keys
#: ``(first, up to)`` in the order the writer puts them (:mod:`bridge.log.truth`,
#: :mod:`bridge.log.records`): the vehicles' types, colours and NOx (half of the parsing of
#: ``/truth/traffic``, the largest topic), the drones' estimates, velocities and goals.
_UNUSED: dict[str, tuple[tuple[str, str], ...]] = {
    T.TRUTH_TRAFFIC: (("veh_type", "ped_id"),),
    T.STATE: (("est_x", "mode"), ("goal_i", "sensing")),
}


def _projected(payload: Any, cuts: tuple[tuple[str, str], ...], make: Any) -> Any:
    """``make`` of a JSON payload parsed without the members of ``cuts`` (the whole payload if
    that loses a member ``make`` needs)."""
    data = bytes(payload)
    cut = data
    for first, upto in cuts:
        cut = without_members(cut, first, upto)
    try:
        return make(orjson.loads(cut))
    except (orjson.JSONDecodeError, KeyError):
        return make(orjson.loads(data))


#: Topic -> light decoder of its JSON payload (the other topics are decoded by the reader).
_LIGHT = {
    T.TRUTH_TRAFFIC: lambda p: _projected(p, _UNUSED[T.TRUTH_TRAFFIC], _frame),
    T.STATE: lambda p: _projected(p, _UNUSED[T.STATE], _state),
    T.DETECTIONS: lambda p: _dets(orjson.loads(p)),
    T.ENV_SAMPLES: lambda p: _env(orjson.loads(p)),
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
        grid_msgs: list[tuple[str, int, bytes]] = []
        scales: dict[tuple[str, int], T.GridScale] = {}
        grid_prefixes = (T.TRUTH_ENV_PREFIX, T.FINAL_MAPS_PREFIX)
        topics = [
            T.TRUTH_TRAFFIC,
            T.STATE,
            T.DETECTIONS,
            T.ENV_SAMPLES,
            T.EVENTS,
            T.METRICS,
            T.RUN_END,
            T.GRID_SCALE,
            *(prefix + "*" for prefix in grid_prefixes),
        ]
        bad: dict[str, int] = {}
        for topic, t_ns, payload in r.raw(topics):
            try:
                light = _LIGHT.get(topic)
                if light is not None:
                    recs.setdefault(topic, []).append(light(payload))
                elif topic.startswith(grid_prefixes):
                    grid_msgs.append((topic, t_ns, bytes(payload)))
                elif topic == T.GRID_SCALE:
                    sc = r.decode(topic, t_ns, payload)
                    if sc.topic.startswith(grid_prefixes):
                        scales[(sc.topic, t_ns)] = sc
                else:
                    recs.setdefault(topic, []).append(r.decode(topic, t_ns, payload))
            except (orjson.JSONDecodeError, KeyError, TypeError, ValueError, LogFormatError):
                bad[topic] = bad.get(topic, 0) + 1
        grids: list[T.GridSnapshot] = []
        for topic, t_ns, payload in grid_msgs:  # dequantised with the scales of the same pass
            try:
                grids.append(r.grid(topic, t_ns, payload, scales=scales))
            except (KeyError, TypeError, ValueError, LogFormatError):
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
