"""The context-managed MCAP writer of a run.

Usage::

    with LogWriter(path, settings, run=RunInfo(...), city=CityInfo(...),
                   attachments=[city_rasters_npz(...), scenario_toml(text)]) as log:
        for t_s in epochs:
            log.write_traffic(frame)               # rates are applied inside (settings)
            log.write_state(state)                 # also writes /swarm/scene when due
            log.write_detections(dets)
            if log.due("maps", t_s):
                log.write_maps(t_s, {("traffic", "L1"): l1, ...}, geometry)
            ...
        log.write_final_map(t_end, "traffic", "S2", s2, geometry)
    # on leaving: /run/end (completed | interrupted | error) and the MCAP summary are written

The log is written to ``<stem>.partial<suffix>`` beside ``path`` under an exclusive lock and renamed
onto ``path`` when it is finished (:mod:`bridge.log.output`): an existing ``path`` is replaced in
one step, never overwritten in place, and a second writer of the same ``path`` is refused.

Inside the context SIGINT and SIGTERM raise :class:`RunInterrupted` (a ``KeyboardInterrupt``), so
the run loop unwinds and the log is finished with ``/run/end.status = "interrupted"`` (a signal
that arrives while numba compiles is held until the compile ends, and raised by
:func:`check_interrupt`, which the run loop calls after every epoch); any other exception gives
``"error"`` with its message. The previous signal handlers are restored on exit.
Chunks are written to disk as soon as they are complete (and at least every ``flush_period_s``
simulated seconds), so a killed run still leaves every complete chunk readable
(:class:`~bridge.log.reader.LogReader` recovers them). A write that fails (disk full, file-size
limit) raises :class:`~swarmcity.errors.LogWriteError` once; nothing more is written, and the
partial file is kept, readable up to its last complete chunk.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import register_schema

from bridge.log import topics as T
from bridge.log.output import LogFile, LogOutput
from bridge.log.settings import LogSettings
from bridge.traffic.protocol import TrafficFrame
from swarmcity.config import to_mapping
from swarmcity.errors import LogWriteError
from swarmcity.grid import GridGeometry

_TOL_NS = 1_000  # 1 µs tolerance on due times


class RunInterrupted(KeyboardInterrupt):
    """Raised inside a :class:`LogWriter` context (and a :func:`interrupt_signals` block) when the
    process receives SIGINT or SIGTERM. ``exit_code`` is 128 + the signal number (130, 143);
    the runner adds a note (``add_note``) saying where the log of the run is."""

    def __init__(self, signame: str) -> None:
        super().__init__(f"received {signame}")
        self.signame = signame

    @property
    def exit_code(self) -> int:
        return 128 + int(getattr(signal, self.signame, signal.SIGINT))


_pending: list[str] = []  # signals received inside the current interrupt_signals() block
_UNSAFE = ("numba", "llvmlite")  # packages an exception must never be thrown into


def _in_unsafe_code(frame: FrameType | None) -> bool:
    """True when ``frame`` (or a caller) runs inside numba or llvmlite (compiling a kernel) or in a
    ``__del__`` finaliser: there an exception is swallowed ("Exception ignored in ...") and leaves
    the compiler broken (``no compiled object yet``) instead of unwinding the run."""
    while frame is not None:
        module = frame.f_globals.get("__name__", "")
        if module.split(".", 1)[0] in _UNSAFE or frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


def _on_signal(signum: int, frame: FrameType | None) -> None:
    """SIGINT/SIGTERM: raise :class:`RunInterrupted` here, unless the first signal arrives in
    unsafe code (:func:`_in_unsafe_code`), where it is held for :func:`check_interrupt`. Every
    signal is also recorded, so one whose exception got swallowed is still raised at the next
    check; a second signal always raises at once."""
    name = signal.Signals(signum).name
    held = bool(_pending)
    _pending.append(name)
    if not held and _in_unsafe_code(frame):
        return
    raise RunInterrupted(name)


def check_interrupt() -> None:
    """Raise the :class:`RunInterrupted` of a signal received in this block and not yet acted on
    (the run loop calls this after every epoch, the set-up once it has finished)."""
    if _pending:
        name = _pending[0]
        _pending.clear()
        raise RunInterrupted(name)


_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _install_signals() -> dict[int, Any]:
    """SIGINT/SIGTERM -> :class:`RunInterrupted`; returns the old handlers ({} off the main
    thread, where Python allows no handler)."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.signal(sig, _on_signal) for sig in _SIGNALS}


def _restore_signals(old: Mapping[int, Any]) -> None:
    for sig, handler in old.items():
        signal.signal(sig, handler if handler is not None else signal.SIG_DFL)


@contextmanager
def interrupt_signals(enabled: bool = True) -> Iterator[None]:
    """Inside the block SIGINT and SIGTERM raise :class:`RunInterrupted` (so a run interrupted
    while it sets up unwinds cleanly too); the old handlers are restored after it."""
    old = _install_signals() if enabled else {}
    _pending.clear()
    try:
        yield
        check_interrupt()
    finally:
        _pending.clear()
        _restore_signals(old)


_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


class LogWriter:
    """Writes one run into an MCAP file at ``path``.

    Args:
        path: the log to write; written as ``<stem>.partial<suffix>`` beside it and renamed onto
            it when finished (an existing file is replaced in one step, never written into).
        settings: rates, quantisation, compression.
        run: the ``"swarmcity"`` metadata (its ``log_settings`` is filled in from ``settings``).
        city: the ``"city"`` metadata.
        attachments: files to store (``city_rasters_npz(...)``, ``scenario_toml(...)``).
        footprint_radius_m, altitude_m: drawing of the drones in ``/swarm/scene``.
        handle_signals: install SIGINT/SIGTERM handlers inside the context (main thread only).
        output: the already acquired :class:`~bridge.log.output.LogOutput` of ``path`` (the
            runner takes the lock before it builds the city); by default the writer makes and
            acquires one when it opens (warning about a left-over partial file it moved aside).

    After :meth:`close`, :attr:`final_path` is where the log is: ``path``, or the partial file
        mirror: a :class:`bridge.cosim.live.LiveServer` (``--live``): it wraps the MCAP writer and
            serves every schema, channel and message of the log to Foxglove viewers.

    After :meth:`close`, :attr:`final_path` is where the log is: ``path``, or the partial file
    if it could not be finished (a failed write).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        settings: LogSettings | None = None,
        run: T.RunInfo | None = None,
        city: T.CityInfo | None = None,
        attachments: Iterable[T.Attachment] = (),
        *,
        footprint_radius_m: float = 10.0,
        altitude_m: float = 20.0,
        handle_signals: bool = True,
        output: LogOutput | None = None,
        mirror: Any = None,
    ) -> None:
        self._mirror = mirror  # a bridge.cosim.live.LiveServer: serves the log's own bytes live
        self.path = Path(path)
        self.output = output if output is not None else LogOutput(self.path)
        self.final_path: Path | None = None
        self.settings = settings or LogSettings()
        run = run or T.RunInfo()
        self.run = dataclasses.replace(run, log_settings=to_mapping(self.settings))
        self.city = city or T.CityInfo()
        self._attachments = list(attachments)
        self._footprint_radius_m = footprint_radius_m
        self._altitude_m = altitude_m
        self._handle_signals = handle_signals
        self._mcap: McapWriter | None = None
        self._stream: LogFile | None = None
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._next_due_ns: dict[str, int] = {}
        self._counts: dict[str, int] = {}
        self._t_last_s = 0.0
        self._last_flush_ns = 0
        self._wall0 = 0.0
        self._old_handlers: dict[int, Any] = {}
        self._end: tuple[str, str] | None = None
        self._scene = T.SceneBuilder(
            self.city.bases_m,
            footprint_radius_m=footprint_radius_m,
            altitude_m=altitude_m,
            mode_names=self.run.mode_names,
        )
        self.closed = False

    # --- lifecycle ----------------------------------------------------------------------------

    def __enter__(self) -> LogWriter:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc is None:
            status, message = self._end or ("completed", "")
        elif isinstance(exc, KeyboardInterrupt):
            status, message = "interrupted", str(exc) or "received SIGINT"
        else:
            status, message = "error", f"{type(exc).__name__}: {exc}"
        self.close(status, message)

    @property
    def partial_path(self) -> Path:
        """The file being written (renamed onto :attr:`path` when the log is finished)."""
        return self.output.partial

    @property
    def t_s(self) -> float:
        """The latest simulated time written so far, s."""
        return self._t_last_s

    def open(self) -> None:
        """Take the partial file (unless given acquired), write header, metadata, attachments
        and a ``run_start`` event."""
        out = self.output
        if not out.held:
            for p in out.acquire():
                warnings.warn(
                    f"{out.partial} was left by a run that did not finish; kept it as {p}",
                    UserWarning,
                    stacklevel=3,
                )
        self._stream = out.stream()
        s = self.settings
        try:
            self._mcap = McapWriter(
                self._stream,  # type: ignore[arg-type]
                chunk_size=s.chunk_size_bytes,
                compression=_COMPRESSION[s.compression],
            )
            if self._mirror is not None:
                self._mcap = self._mirror.tee(self._mcap)
            self._mcap.start(profile="", library="swarmcity bridge.log")
            self._mcap.add_metadata("swarmcity", self.run.to_metadata())
            self._mcap.add_metadata("city", self.city.to_metadata())
            now = time.time_ns()
            for a in self._attachments:
                self._mcap.add_attachment(now, 0, a.name, a.media_type, a.data)
        except BaseException as exc:  # nothing recorded yet: no partial file is left
            self._mcap = None
            reason = self._stream.reason()
            self._stream = None
            out.abandon(keep_bytes=False)
            if not isinstance(exc, LogWriteError):
                raise
            raise LogWriteError(
                f"could not start the log {self.path}: {reason} while writing {out.partial}; "
                "nothing was recorded (the partial file is removed)"
            ) from None
        self._wall0 = time.perf_counter()
        self._old_handlers = _install_signals() if self._handle_signals else {}
        self.write_event(T.Event(0.0, "run_start", -1, {"wall_time_unix_s": time.time()}))

    def end(self, status: str, message: str = "") -> None:
        """Set how the run ended when the context exits without an exception (default
        ``completed``); e.g. ``log.end("interrupted", "stopped by the user")``."""
        if status not in T.RUN_STATUS:
            raise ValueError(f"status must be one of {T.RUN_STATUS}, got {status!r}")
        self._end = (status, message)

    def close(self, status: str = "completed", message: str = "") -> None:
        """Write ``/run/end`` and the ``run_end`` event, finish the MCAP summary and rename the
        file onto :attr:`path`. Signals are held off while finishing, then the old handlers are
        restored. If a write failed (now or earlier) nothing more is written and the partial
        file is kept (:attr:`final_path`); a failure while closing raises its
        :class:`~swarmcity.errors.LogWriteError`. Idempotent."""
        if self.closed or self._mcap is None:
            return
        held = self._hold_signals()
        try:
            stream = self._stream
            assert stream is not None
            failed_before = stream.failed is not None
            if not failed_before:
                try:
                    wall_s = time.perf_counter() - self._wall0
                    end = T.RunEnd(self._t_last_s, status, message, wall_s)
                    t = self._t_last_s
                    data = {"status": status, "message": message}
                    self.write_event(T.Event(t, "run_end", -1, data))
                    self._write_json(T.RUN_END, t, end.encode())
                    self._mcap.finish()
                except LogWriteError:
                    self.final_path = self.output.release()
                    self.closed = True
                    raise
            if failed_before:
                self.final_path = self.output.release()
                self.closed = True
                return
            try:
                self.final_path = self.output.commit()
            except OSError as exc:
                self.final_path = self.output.partial
                raise LogWriteError(
                    f"could not finish the log: renaming {self.output.partial} onto {self.path} "
                    f"failed: {exc.strerror or exc}; the complete log is {self.output.partial}"
                ) from None
            finally:
                self.closed = True
        finally:
            self._restore_signals(held)

    # --- signals ------------------------------------------------------------------------------

    def _hold_signals(self) -> list[int]:
        """While finishing, record signals instead of raising; returns the list they land in."""
        got: list[int] = []
        if self._old_handlers:
            for sig in self._old_handlers:
                signal.signal(sig, lambda signum, frame: got.append(signum))
        return got

    def _restore_signals(self, held: list[int]) -> None:
        _restore_signals(self._old_handlers)
        self._old_handlers = {}
        if held:  # re-deliver what arrived while finishing, to the restored handlers
            for sig in dict.fromkeys(held):
                signal.raise_signal(sig)

    # --- rates --------------------------------------------------------------------------------

    def due(self, key: str, t_s: float) -> bool:
        """Whether topic key ``key`` (``scene``, ``state``, ``detections``, ``env_samples``,
        ``truth_traffic``, ``truth_env``, ``maps``) is due at ``t_s`` (does not consume it)."""
        return T.log_time_ns(t_s) >= self._next_due_ns.get(key, -(2**62)) - _TOL_NS

    def _take(self, key: str, t_s: float, force: bool) -> bool:
        if not (force or self.due(key, t_s)):
            return False
        p_ns = T.log_time_ns(self.settings.period_s(key))
        t_ns = T.log_time_ns(t_s)
        self._next_due_ns[key] = ((t_ns + _TOL_NS) // p_ns + 1) * p_ns if p_ns > 0 else t_ns + 1
        return True

    # --- low level ----------------------------------------------------------------------------

    def _channel(self, topic: str, schema_name: str, encoding: str, make_schema: Any) -> int:
        ch = self._channels.get(topic)
        if ch is None:
            assert self._mcap is not None
            sid = self._schemas.get(schema_name)
            if sid is None:
                sid = make_schema()
                self._schemas[schema_name] = sid
            ch = self._mcap.register_channel(topic, encoding, sid)
            self._channels[topic] = ch
        return ch

    def _add(self, ch: int, topic: str, t_s: float, data: bytes) -> None:
        if self.closed or self._mcap is None:
            raise RuntimeError(f"log {self.path} is not open")
        t_ns = T.log_time_ns(t_s)
        self._mcap.add_message(ch, t_ns, data, t_ns)
        self._counts[topic] = self._counts.get(topic, 0) + 1
        if t_s > self._t_last_s:
            self._t_last_s = t_s
        fp = self.settings.flush_period_s
        if fp > 0 and t_ns - self._last_flush_ns >= T.log_time_ns(fp):
            self._last_flush_ns = t_ns
            self._mcap.flush()

    def _write_json(self, topic: str, t_s: float, data: bytes) -> None:
        name, schema = T.json_schema_for(topic)
        ch = self._channel(
            topic,
            name,
            MessageEncoding.JSON,
            lambda: self._mcap.register_schema(  # type: ignore[union-attr]
                name, SchemaEncoding.JSONSchema, T.dumps(schema)
            ),
        )
        self._add(ch, topic, t_s, data)

    def _write_proto(self, topic: str, t_s: float, msg: Any) -> None:
        cls = type(msg)
        ch = self._channel(
            topic,
            cls.DESCRIPTOR.full_name,
            MessageEncoding.Protobuf,
            lambda: register_schema(self._mcap, cls),
        )
        self._add(ch, topic, t_s, msg.SerializeToString())

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages written so far, by topic."""
        return dict(self._counts)

    # --- records ------------------------------------------------------------------------------

    def write_state(self, state: T.SwarmState, *, force: bool = False) -> bool:
        """``/swarm/state`` if due, and ``/swarm/scene`` if due. Returns whether state was."""
        wrote = False
        if self._take("state", state.t_s, force):
            self._write_json(T.STATE, state.t_s, state.encode())
            wrote = True
        if self._take("scene", state.t_s, force):
            scene = self._scene.build(state)
            self._write_proto(T.SCENE, state.t_s, scene)
        return wrote

    def write_detections(self, det: T.Detections, *, force: bool = False) -> bool:
        """``/detections`` if due (write empty ones too: an instant with no detection counts)."""
        if not self._take("detections", det.t_s, force):
            return False
        self._write_json(T.DETECTIONS, det.t_s, det.encode())
        return True

    def write_env_samples(self, s: T.EnvironmentSamples, *, force: bool = False) -> bool:
        """``/environment/samples`` if due."""
        if not self._take("env_samples", s.t_s, force):
            return False
        self._write_json(T.ENV_SAMPLES, s.t_s, s.encode())
        return True

    def write_traffic(self, frame: TrafficFrame, *, force: bool = False) -> bool:
        """``/truth/traffic`` if due (stored quantised, see :func:`topics.quantise_frame`)."""
        if not self._take("truth_traffic", frame.t_s, force):
            return False
        self._write_json(T.TRUTH_TRAFFIC, frame.t_s, T.encode_traffic(frame))
        return True

    def _write_grid(
        self, topic: str, t_s: float, values: Any, geometry: GridGeometry, dtype: str, k: int
    ) -> None:
        v = np.asarray(values)
        if v.shape != tuple(geometry.shape):
            raise ValueError(f"{topic}: values of shape {v.shape}, geometry {geometry.shape}")
        if k > 1:
            v = T.coarsen(v, k)
            geometry = GridGeometry(geometry.origin_m, geometry.cell_m * k, v.shape)  # type: ignore[arg-type]
        if dtype == "float32":
            self._write_proto(topic, t_s, T.grid_message(t_s, geometry, v.astype("<f4"), dtype))
            return
        codes, scale, offset, nan_code = T.quantise(v, dtype)
        meta = T.GridScale(float(t_s), topic, dtype, scale, offset, nan_code)
        self._write_json(T.GRID_SCALE, t_s, meta.encode())
        self._write_proto(topic, t_s, T.grid_message(t_s, geometry, codes, dtype))

    def write_truth_env(
        self, t_s: float, fields: Mapping[str, Any], geometry: GridGeometry, *, force: bool = False
    ) -> bool:
        """``/truth/environment/<field>`` for each (nx, ny) array in ``fields`` if due; coarsened
        by ``truth_env_coarsen`` and quantised to ``truth_env_dtype``."""
        if not self._take("truth_env", t_s, force):
            return False
        s = self.settings
        for name, values in fields.items():
            self._write_grid(
                T.topic_truth_env(name),
                t_s,
                values,
                geometry,
                s.truth_env_dtype,
                s.truth_env_coarsen,
            )
        return True

    def write_maps(
        self,
        t_s: float,
        layers: Mapping[tuple[str, str], Any],
        geometry: GridGeometry,
        *,
        force: bool = False,
    ) -> bool:
        """``/maps/<task>/<layer>`` for each ``{(task, layer): (nx, ny) array}`` if due; quantised
        to ``maps_dtype`` (scale in ``/maps/meta``). Check :meth:`due` ("maps") before building
        the arrays if that is costly."""
        if not self._take("maps", t_s, force):
            return False
        s = self.settings
        for (task, layer), values in layers.items():
            self._write_grid(
                T.topic_map(task, layer), t_s, values, geometry, s.maps_dtype, s.maps_coarsen
            )
        return True

    def write_final_map(
        self, t_s: float, task: str, layer: str, values: Any, geometry: GridGeometry
    ) -> None:
        """``/maps/final/<task>/<layer>`` at float32 precision (e.g. the S2 traffic map)."""
        if self.settings.final_maps:
            self._write_grid(T.topic_final_map(task, layer), t_s, values, geometry, "float32", 1)

    def write_metrics(self, m: T.MetricsWindow) -> None:
        """``/metrics`` (one per window)."""
        self._write_json(T.METRICS, m.t_s, m.encode())

    def write_event(self, e: T.Event) -> None:
        """``/events``."""
        self._write_json(T.EVENTS, e.t_s, e.encode())

    def write_decision(self, d: T.Decision) -> bool:
        """``/decisions`` (if ``settings.decisions``)."""
        if not self.settings.decisions:
            return False
        self._write_json(T.DECISIONS, d.t_s, d.encode())
        return True

    def write_decision_json(self, t_s: float, record: dict[str, Any]) -> bool:
        """``/decisions`` from a :func:`bridge.log.topics.decision_json` object."""
        if not self.settings.decisions:
            return False
        self._write_json(T.DECISIONS, t_s, T.dumps(record))
        return True


def software_versions(extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """Versions of python, numpy, mcap, protobuf, swarmcity (+ ``extra``, e.g. SUMO's)."""
    from importlib import metadata

    out = {"python": sys.version.split()[0]}
    for dist in (
        "swarmcity",
        "numpy",
        "mcap",
        "mcap-protobuf-support",
        "protobuf",
        "foxglove-schemas-protobuf",
        "eclipse-sumo",
    ):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    out.update(extra or {})
    return out
