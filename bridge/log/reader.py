"""Reading a SwarmCity MCAP log back into the records the writer wrote.

Usage::

    with LogReader("run.mcap") as log:
        log.run, log.city, log.settings        # metadata (RunInfo, CityInfo, LogSettings)
        log.topics()                           # {topic: message count}
        for state in log.read("/swarm/state"):  # SwarmState records, in log_time order
            ...
        for msg in log.messages(["/detections", "/maps/*"], start_s=300.0):
            msg.topic, msg.log_time_ns, msg.record
        log.run_end                            # RunEnd or None
        rasters, geometry = log.city_rasters()

Decoded types: ``/truth/traffic`` -> :class:`~bridge.traffic.protocol.TrafficFrame`,
``/swarm/scene`` -> ``foxglove.SceneUpdate`` (protobuf), Grid topics -> :class:`GridSnapshot`
(dequantised with ``/maps/meta``), every other JSON topic -> its record class in
:mod:`bridge.log.topics`. A file that is not MCAP, not a SwarmCity log, or of another major format
version raises :class:`~swarmcity.errors.LogFormatError`. A truncated log (no summary: killed
mid-write, copy cut short) is read up to its last complete chunk, with a ``UserWarning`` saying
what was recovered.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, NamedTuple

from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import SeekingReader
from mcap.records import Attachment as McapAttachment
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from bridge.log import topics as T
from bridge.log.settings import LogSettings
from bridge.traffic.protocol import TrafficFrame
from swarmcity.config import from_mapping
from swarmcity.errors import InputError, LogFormatError
from swarmcity.grid import GridGeometry

MCAP_MAGIC = b"\x89MCAP0\r\n"


class LogMessage(NamedTuple):
    """One decoded message: topic, log time (simulated ns) and the decoded record."""

    topic: str
    log_time_ns: int
    record: Any


@dataclass
class _Scan:
    """What a linear scan of a truncated file recovered."""

    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, McapAttachment]
    counts: dict[str, int]
    n_chunks: int
    n_messages: int
    last_log_time_ns: int


class LogReader:
    """Read a SwarmCity MCAP log (see the module docstring)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        try:
            self._fh: IO[bytes] = open(self.path, "rb")
        except FileNotFoundError:
            raise InputError(f"{self.path}: log file not found") from None
        except OSError as exc:
            raise InputError(f"{self.path}: cannot open the log: {exc}") from None
        try:
            self._open()
        except BaseException:
            self._fh.close()
            raise

    def _open(self) -> None:
        head = self._fh.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise LogFormatError(
                f"{self.path}: not an MCAP file (it does not start with the MCAP magic bytes)"
            )
        self._scan: _Scan | None = None
        self._seeking: SeekingReader | None = None
        self._fh.seek(-len(MCAP_MAGIC), os.SEEK_END)
        tail = self._fh.read(len(MCAP_MAGIC))
        summary = None
        if tail == MCAP_MAGIC:
            try:
                self._fh.seek(0)
                self._seeking = SeekingReader(self._fh)
                summary = self._seeking.get_summary()
            except Exception:
                summary = None
        if summary is None:
            self._seeking = None
            self._scan = self._scan_truncated()
            meta = self._scan.metadata
            self._counts = dict(self._scan.counts)
        else:
            assert self._seeking is not None
            meta = {m.name: dict(m.metadata) for m in self._seeking.iter_metadata()}
            stats = summary.statistics
            self._counts = {}
            for cid, ch in summary.channels.items():
                n = stats.channel_message_counts.get(cid, 0) if stats else 0
                self._counts[ch.topic] = self._counts.get(ch.topic, 0) + n
        if "swarmcity" not in meta:
            raise LogFormatError(
                f"{self.path}: an MCAP file, but not a SwarmCity log (no "
                "'swarmcity' metadata record)"
            )
        self._metadata = meta
        self.run = T.RunInfo.from_metadata(meta["swarmcity"])
        major = self.run.format_version.split(".")[0]
        if major != T.FORMAT_VERSION.split(".")[0]:
            raise LogFormatError(
                f"{self.path}: log format version {self.run.format_version or '(none)'} is not "
                f"compatible with this reader (format {T.FORMAT_VERSION}); use the SwarmCity "
                "version that wrote it"
            )
        self.city = T.CityInfo.from_metadata(meta.get("city", {}))
        self.settings: LogSettings = from_mapping(
            LogSettings, self.run.log_settings, source=f"{self.path} (log_settings)"
        )
        self._grid_scales: dict[tuple[str, int], T.GridScale] | None = None
        if self._scan is not None:
            s = self._scan
            warnings.warn(
                f"{self.path}: the log is truncated (no summary; the run was killed mid-write or "
                f"the copy was cut short): recovered {s.n_messages} messages in {s.n_chunks} "
                f"complete chunks, up to simulated time t = {s.last_log_time_ns / 1e9:.1f} s",
                UserWarning,
                stacklevel=2,
            )

    # --- lifecycle ----------------------------------------------------------------------------

    def close(self) -> None:
        """Close the file."""
        self._fh.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def truncated(self) -> bool:
        """Whether the log had no summary and was read up to its last complete chunk."""
        return self._scan is not None

    # --- truncated files ----------------------------------------------------------------------

    def _records(self) -> Iterator[Any]:
        """Top-level records of the file (chunks not broken up), stopping quietly at the first
        incomplete or corrupt record."""
        # A pass of its own over its own handle: passes nest (decoding a Grid message reads the
        # scale records of /maps/meta), and a shared handle rewound by the inner pass would end
        # the outer one early.
        with open(self.path, "rb") as fh:
            yield from self._records_of(fh)

    @staticmethod
    def _records_of(fh: IO[bytes]) -> Iterator[Any]:
        reader = StreamReader(fh, emit_chunks=True)
        it = reader.records
        while True:
            try:
                rec = next(it)
            except StopIteration:
                return
            except Exception:
                return
            if isinstance(rec, Chunk):
                try:
                    inner = breakup_chunk(rec, validate_crc=True)
                except Exception:
                    return
                yield rec, inner
            else:
                yield rec, None
            if isinstance(rec, Footer):
                return

    def _scan_truncated(self) -> _Scan:
        s = _Scan({}, {}, {}, {}, {}, 0, 0, 0)
        topic_of: dict[int, str] = {}
        for rec, inner in self._records():
            for r in inner if inner is not None else [rec]:
                if isinstance(r, Schema):
                    s.schemas[r.id] = r
                elif isinstance(r, Channel):
                    s.channels[r.id] = r
                    topic_of[r.id] = r.topic
                elif isinstance(r, Message):
                    t = topic_of.get(r.channel_id, "?")
                    s.counts[t] = s.counts.get(t, 0) + 1
                    s.n_messages += 1
                    s.last_log_time_ns = max(s.last_log_time_ns, r.log_time)
                elif isinstance(r, Metadata):
                    s.metadata[r.name] = dict(r.metadata)
                elif isinstance(r, McapAttachment):
                    s.attachments[r.name] = r
            if inner is not None:
                s.n_chunks += 1
        return s

    def _iter_truncated(
        self, topics: set[str], start_ns: int | None, end_ns: int | None
    ) -> Iterator[tuple[Channel, Message]]:
        assert self._scan is not None
        channels = self._scan.channels
        for rec, inner in self._records():
            batch = []
            for r in inner if inner is not None else [rec]:
                if isinstance(r, Message):
                    ch = channels.get(r.channel_id)
                    if ch is None or ch.topic not in topics:
                        continue
                    if start_ns is not None and r.log_time < start_ns:
                        continue
                    if end_ns is not None and r.log_time > end_ns:
                        continue
                    batch.append((ch, r))
            batch.sort(key=lambda cm: cm[1].log_time)  # chunks are in time order (one writer)
            yield from batch

    # --- metadata, attachments ----------------------------------------------------------------

    def topics(self) -> dict[str, int]:
        """{topic: number of messages} (of what was recovered, for a truncated log)."""
        return dict(sorted(self._counts.items()))

    def metadata(self) -> dict[str, dict[str, str]]:
        """All MCAP metadata records by name (``swarmcity``, ``city``, ...)."""
        return {k: dict(v) for k, v in self._metadata.items()}

    def attachments(self) -> dict[str, T.Attachment]:
        """Attachments by name (``city_rasters.npz``, ``scenario.toml``, ...)."""
        if self._scan is not None:
            raw = list(self._scan.attachments.values())
        else:
            assert self._seeking is not None
            raw = list(self._seeking.iter_attachments())
        return {a.name: T.Attachment(a.name, a.media_type, bytes(a.data)) for a in raw}

    def attachment(self, name: str) -> bytes:
        """The bytes of one attachment; :class:`LogFormatError` if the log has none by that name."""
        a = self.attachments().get(name)
        if a is None:
            raise LogFormatError(f"{self.path}: no attachment named {name!r}")
        return a.data

    def city_rasters(self) -> tuple[dict[str, Any], GridGeometry]:
        """The city rasters (road, ped, district, area, ...) and their geometry."""
        return T.read_city_rasters(self.attachment(T.CITY_RASTERS))

    @property
    def run_end(self) -> T.RunEnd | None:
        """How the run ended, or None (a truncated log has no ``/run/end``)."""
        ends = list(self.read(T.RUN_END))
        return ends[-1] if ends else None

    # --- messages -----------------------------------------------------------------------------

    def messages(
        self,
        topics: str | Sequence[str] | None = None,
        start_s: float | None = None,
        end_s: float | None = None,
    ) -> Iterator[LogMessage]:
        """Decoded messages of ``topics`` (names or globs such as ``/maps/*``; None = all) with
        ``start_s <= t <= end_s``, in log_time order."""
        wanted = set(T.match_topics(topics, list(self._counts)))
        if not wanted:
            return
        start_ns = None if start_s is None else T.log_time_ns(start_s)
        end_ns = None if end_s is None else T.log_time_ns(end_s)
        if self._scan is not None:
            raw: Iterator[tuple[Channel, Message]] = self._iter_truncated(wanted, start_ns, end_ns)
        else:
            assert self._seeking is not None
            raw = (
                (ch, m)
                for _s, ch, m in self._seeking.iter_messages(
                    topics=sorted(wanted),
                    starting_at=start_ns,
                    ending_at=end_ns,
                    log_time_order=True,
                )
            )
        for ch, m in raw:
            yield LogMessage(ch.topic, m.log_time, self._decode(ch.topic, m))

    def read(
        self, topics: str | Sequence[str], start_s: float | None = None, end_s: float | None = None
    ) -> Iterator[Any]:
        """Decoded records only (see :meth:`messages`)."""
        for m in self.messages(topics, start_s, end_s):
            yield m.record

    def traffic_frames(
        self, start_s: float | None = None, end_s: float | None = None
    ) -> Iterator[TrafficFrame]:
        """The ``/truth/traffic`` frames, in time order."""
        return self.read(T.TRUTH_TRAFFIC, start_s, end_s)

    def _scales(self) -> dict[tuple[str, int], T.GridScale]:
        if self._grid_scales is None:
            self._grid_scales = {}
            for m in self.messages(T.GRID_SCALE):
                self._grid_scales[(m.record.topic, m.log_time_ns)] = m.record
        return self._grid_scales

    def _decode(self, topic: str, m: Message) -> Any:
        data = bytes(m.data)
        if topic == T.TRUTH_TRAFFIC:
            return T.decode_traffic(data)
        rec = T.JSON_RECORDS.get(topic)
        if rec is not None:
            return rec.decode(data)
        if topic == T.SCENE:
            return SceneUpdate.FromString(data)
        if topic.startswith((T.MAPS_PREFIX, T.TRUTH_ENV_PREFIX)):
            geo, arr, dtype = T.grid_from_message(Grid.FromString(data))
            t_s = m.log_time / 1e9
            if dtype == "float32":
                return T.GridSnapshot(t_s, topic, geo, arr)
            sc = self._scales().get((topic, m.log_time))
            if sc is None:
                raise LogFormatError(
                    f"{self.path}: {topic} at t = {t_s} s has no scale record in {T.GRID_SCALE}"
                )
            return T.GridSnapshot(
                sc.t_s, topic, geo, T.dequantise(arr, sc.scale, sc.offset, sc.nan_code)
            )
        return data
