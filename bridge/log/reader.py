"""Reading a SwarmCity MCAP log back into the records the writer wrote.

Usage::

    with LogReader("run.mcap") as log:
        log.run, log.city, log.settings        # metadata (RunInfo, CityInfo, LogSettings)
        log.topics()                           # {topic: message count}
        for state in log.read("/swarm/state"):  # SwarmState records, in log_time order
            ...
        for msg in log.messages(["/detections", "/maps/*"], start_s=300.0):
            msg.topic, msg.log_time_ns, msg.record
        for topic, log_time_ns, payload in log.raw(["/detections"]):   # undecoded bytes
            ...
        log.run_end                            # RunEnd or None
        rasters, geometry = log.city_rasters()

Decoded types: ``/truth/traffic`` -> :class:`~bridge.traffic.protocol.TrafficFrame`,
``/swarm/scene`` -> ``foxglove.SceneUpdate`` (protobuf), Grid topics -> :class:`GridSnapshot`
(dequantised with ``/maps/meta``), every other JSON topic -> its record class in
:mod:`bridge.log.topics`. A file that is not MCAP, not a SwarmCity log, or of another major format
version raises :class:`~swarmcity.errors.LogFormatError`.

Damage is survived, with a ``UserWarning`` saying what was lost (records are framed by
:mod:`bridge.log.scan`, never by a library that would raise from deep inside):

- a truncated log (no summary: killed mid-write, copy cut short) is read up to its last
  complete chunk;
- a chunk whose decompression or CRC fails is skipped (the warning names its simulated time
  range) and reading goes on with the next one;
- a damaged summary is ignored and the data section is read linearly instead.

Only a file with nothing usable left (no ``swarmcity`` metadata record readable) is a
:class:`LogFormatError`.
"""

from __future__ import annotations

import heapq
import mmap
import os
import warnings
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, NamedTuple

from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import SeekingReader

from bridge.log import scan as S
from bridge.log import topics as T
from bridge.log.settings import LogSettings
from bridge.traffic.protocol import TrafficFrame
from swarmcity.config import from_mapping
from swarmcity.errors import InputError, LogFormatError
from swarmcity.grid import GridGeometry

MCAP_MAGIC = S.MAGIC


class LogMessage(NamedTuple):
    """One decoded message: topic, log time (simulated ns) and the decoded record."""

    topic: str
    log_time_ns: int
    record: Any


def _t(ns: int) -> str:
    return f"{ns / 1e9:.1f}"


class LogReader:
    """Read a SwarmCity MCAP log (see the module docstring)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        try:
            self._fh = open(self.path, "rb")
        except FileNotFoundError:
            raise InputError(f"{self.path}: log file not found") from None
        except IsADirectoryError:
            raise InputError(f"{self.path}: is a directory, not a log file") from None
        except OSError as exc:
            raise InputError(f"{self.path}: cannot open the log: {exc}") from None
        self._mm: Any = None
        self._warned: set[int] = set()
        try:
            self._open()
        except BaseException:
            self.close()
            raise

    def _open(self) -> None:
        head = self._fh.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise LogFormatError(
                f"{self.path}: not an MCAP file (it does not start with the MCAP magic bytes)"
            )
        self._mm = mmap.mmap(self._fh.fileno(), 0, access=mmap.ACCESS_READ)
        self._tail_ok = self._mm[-len(MCAP_MAGIC) :] == MCAP_MAGIC
        self._scan: S.Scan | None = None
        self._seeking: SeekingReader | None = None
        notes: list[str] = []
        if not self._open_summary():
            self._seeking = None
            self._scan = s = S.scan(self._mm)
            self._channels = dict(s.channels)
            self._chunks = list(s.chunks)
            self._metadata = s.metadata
            self._attachments = s.attachments
            self._counts = {}
            for cid, n in s.counts.items():
                ch = self._channels.get(cid)
                if ch is not None:
                    self._counts[ch.topic] = self._counts.get(ch.topic, 0) + n
            for lo, hi, why in s.bad:
                notes.append(f"a damaged chunk (t = {_t(lo)}-{_t(hi)} s) was skipped: {why}")
            notes += [f"a damaged {why} was skipped" for why in s.bad_other]
        meta = self._metadata
        if "swarmcity" not in meta:
            raise LogFormatError(
                f"{self.path}: an MCAP file, but not a SwarmCity log (no readable "
                "'swarmcity' metadata record)"
            )
        try:
            self.run = T.RunInfo.from_metadata(meta["swarmcity"])
            self.city = T.CityInfo.from_metadata(meta.get("city", {}))
        except (ValueError, KeyError, TypeError) as exc:
            raise LogFormatError(f"{self.path}: damaged run metadata ({exc})") from None
        major = self.run.format_version.split(".")[0]
        if major != T.FORMAT_VERSION.split(".")[0]:
            raise LogFormatError(
                f"{self.path}: log format version {self.run.format_version or '(none)'} is not "
                f"compatible with this reader (format {T.FORMAT_VERSION}); use the SwarmCity "
                "version that wrote it"
            )
        self.settings: LogSettings = from_mapping(
            LogSettings, self.run.log_settings, source=f"{self.path} (log_settings)"
        )
        self._grid_scales: dict[tuple[str, int], T.GridScale] | None = None
        self._topic_ids: dict[str, set[int]] = {}
        for cid, ch in self._channels.items():
            self._topic_ids.setdefault(ch.topic, set()).add(cid)
        s = self._scan
        if self.truncated and s is not None:
            notes.insert(
                0,
                f"the log is truncated (no summary; the run was killed mid-write or the copy "
                f"was cut short): recovered {s.n_messages} messages in {len(s.chunks)} "
                f"complete chunks, up to simulated time t = {s.last_log_time_ns / 1e9:.1f} s",
            )
        elif s is not None:
            notes.insert(0, "the summary section is damaged: the data section was read linearly")
        for n in notes:
            warnings.warn(f"{self.path}: {n}", UserWarning, stacklevel=3)

    def _open_summary(self) -> bool:
        """Index the file from its summary; False if there is none or it is damaged."""
        mm = self._mm
        if len(mm) < 2 * len(MCAP_MAGIC) + 9 or not self._tail_ok:
            return False
        try:
            self._fh.seek(0)
            seeking = SeekingReader(self._fh)
            summary = seeking.get_summary()
            if summary is None:
                return False
            channels = {
                cid: S.ChannelRec(cid, ch.schema_id, ch.topic, ch.message_encoding)
                for cid, ch in summary.channels.items()
            }
            chunks = sorted(
                (
                    S.ChunkRef(
                        ci.chunk_start_offset,
                        ci.message_start_time,
                        ci.message_end_time,
                        frozenset(ci.message_index_offsets),
                    )
                    for ci in summary.chunk_indexes
                ),
                key=lambda c: (c.start_ns, c.offset),
            )
            metadata: dict[str, dict[str, str]] = {}
            for mi in summary.metadata_indexes:
                op, body, end = S.record_at(mm, mi.offset)
                if op != S.OP_METADATA:
                    return False
                name, m = S.parse_metadata(mm, body, end)
                metadata[name] = m
            attachments: dict[str, S.AttachmentRec] = {}
            for ai in summary.attachment_indexes:
                op, body, end = S.record_at(mm, ai.offset)
                if op != S.OP_ATTACHMENT:
                    return False
                a = S.parse_attachment(mm, body, end)
                attachments[a.name] = a
            stats = summary.statistics
            counts: dict[str, int] = {}
            for cid, ch in channels.items():
                n = stats.channel_message_counts.get(cid, 0) if stats else 0
                counts[ch.topic] = counts.get(ch.topic, 0) + n
        except Exception:  # any damage in the summary: read the data section instead
            return False
        self._seeking = seeking
        self._channels, self._chunks = channels, chunks
        self._metadata, self._attachments, self._counts = metadata, attachments, counts
        return True

    # --- lifecycle ----------------------------------------------------------------------------

    def close(self) -> None:
        """Close the file."""
        if self._mm is not None:
            try:
                self._mm.close()
            except BufferError:  # views still alive (a caller kept raw payloads): leave it
                pass
            self._mm = None
        self._fh.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def truncated(self) -> bool:
        """Whether the log was cut short (no summary: read up to its last complete chunk)."""
        return self._scan is not None and not (self._scan.complete and self._tail_ok)

    @property
    def recovered_to_s(self) -> float | None:
        """Latest message time of a truncated log, seconds (None if the log is complete)."""
        if self._scan is None or not self.truncated:
            return None
        return self._scan.last_log_time_ns / 1e9

    # --- raw messages -------------------------------------------------------------------------

    def raw(
        self,
        topics: str | Sequence[str] | None = None,
        start_s: float | None = None,
        end_s: float | None = None,
    ) -> Iterator[tuple[str, int, memoryview]]:
        """Undecoded messages ``(topic, log_time_ns, payload)`` of ``topics`` (names or globs;
        None = all) with ``start_s <= t <= end_s``, in log_time order (ties in file order).

        One pass over the chunks that hold a wanted channel; a chunk that cannot be decoded is
        skipped with a warning naming its time range. Payloads are views into the decompressed
        chunk: copy them (``bytes(p)``) to keep them past the iteration.
        """
        wanted = set(T.match_topics(topics, list(self._counts)))
        ids = {cid: self._channels[cid].topic for t in wanted for cid in self._topic_ids.get(t, ())}
        if not ids:
            return
        lo = None if start_s is None else T.log_time_ns(start_s)
        hi = None if end_s is None else T.log_time_ns(end_s)
        refs = [
            ref
            for ref in self._chunks
            if (ref.channel_ids is None or not ref.channel_ids.isdisjoint(ids))
            and not ((hi is not None and ref.start_ns > hi) or (lo is not None and ref.end_ns < lo))
        ]
        mm = self._mm

        def decoded(ref: S.ChunkRef) -> bytes | S.ChunkError:
            try:
                return S.read_chunk(mm, ref.offset)
            except S.ChunkError as exc:
                return exc

        heap: list[tuple[int, int, str, memoryview]] = []
        seq = 0
        # the next chunk is decompressed and CRC-checked in a thread (zstd and zlib release the
        # GIL) while this one's messages are handed out
        with ThreadPoolExecutor(max_workers=1) as pool:
            ahead = pool.submit(decoded, refs[0]) if refs else None
            for k, ref in enumerate(refs):
                assert ahead is not None
                data = ahead.result()
                ahead = pool.submit(decoded, refs[k + 1]) if k + 1 < len(refs) else None
                # every message read so far that precedes this chunk's start is final
                while heap and heap[0][0] < ref.start_ns:
                    t, _k, topic, payload = heapq.heappop(heap)
                    yield topic, t, payload
                try:
                    if isinstance(data, S.ChunkError):
                        raise data
                    _sch, _chs, msgs = S.chunk_messages(data)
                except S.ChunkError as exc:
                    self._warn_chunk(ref, str(exc))
                    continue
                for cid, t, payload in msgs:
                    topic = ids.get(cid)
                    if topic is None or (lo is not None and t < lo) or (hi is not None and t > hi):
                        continue
                    heapq.heappush(heap, (t, seq, topic, payload))
                    seq += 1
        while heap:
            t, _k, topic, payload = heapq.heappop(heap)
            yield topic, t, payload

    def _warn_chunk(self, ref: S.ChunkRef, why: str) -> None:
        if ref.offset in self._warned:
            return
        self._warned.add(ref.offset)
        warnings.warn(
            f"{self.path}: a damaged chunk (t = {_t(ref.start_ns)}-{_t(ref.end_ns)} s) was "
            f"skipped: {why}",
            UserWarning,
            stacklevel=3,
        )

    # --- metadata, attachments ----------------------------------------------------------------

    def topics(self) -> dict[str, int]:
        """{topic: number of messages} (of what was recovered, for a truncated log)."""
        return dict(sorted(self._counts.items()))

    def metadata(self) -> dict[str, dict[str, str]]:
        """All MCAP metadata records by name (``swarmcity``, ``city``, ...)."""
        return {k: dict(v) for k, v in self._metadata.items()}

    def attachments(self) -> dict[str, T.Attachment]:
        """Attachments by name (``city_rasters.npz``, ``scenario.toml``, ...); damaged ones are
        left out (their CRC does not match)."""
        return {
            a.name: T.Attachment(a.name, a.media_type, a.data) for a in self._attachments.values()
        }

    def attachment(self, name: str) -> bytes:
        """The bytes of one attachment; :class:`LogFormatError` if the log has none by that name."""
        a = self._attachments.get(name)
        if a is None:
            raise LogFormatError(f"{self.path}: no (readable) attachment named {name!r}")
        return a.data

    def city_rasters(self) -> tuple[dict[str, Any], GridGeometry]:
        """The city rasters (road, ped, district, area, ...) and their geometry."""
        try:
            return T.read_city_rasters(self.attachment(T.CITY_RASTERS))
        except LogFormatError:
            raise
        except Exception as exc:  # a damaged npz (zipfile, numpy errors)
            raise LogFormatError(
                f"{self.path}: damaged {T.CITY_RASTERS} attachment: {exc}"
            ) from None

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
        ``start_s <= t <= end_s``, in log_time order (see :meth:`raw`)."""
        for topic, t, data in self.raw(topics, start_s, end_s):
            yield LogMessage(topic, t, self.decode(topic, t, data))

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

    def decode(self, topic: str, log_time_ns: int, payload: Any) -> Any:
        """The record of one raw message of ``topic`` (see the module docstring for types)."""
        data = bytes(payload)
        if topic == T.TRUTH_TRAFFIC:
            return T.decode_traffic(data)
        rec = T.JSON_RECORDS.get(topic)
        if rec is not None:
            return rec.decode(data)
        if topic == T.SCENE:
            return SceneUpdate.FromString(data)
        if topic.startswith((T.MAPS_PREFIX, T.TRUTH_ENV_PREFIX)):
            return self.grid(topic, log_time_ns, data)
        return data

    def grid(
        self,
        topic: str,
        log_time_ns: int,
        payload: Any,
        scales: Mapping[tuple[str, int], T.GridScale] | None = None,
    ) -> T.GridSnapshot:
        """A Grid message as a :class:`GridSnapshot` (dequantised with its ``/maps/meta``).

        ``scales``: the ``/maps/meta`` records by (grid topic, log time ns), if the caller read
        them in its own pass; by default the reader reads them all once (a pass over the log).
        """
        geo, arr, dtype = T.grid_from_message(Grid.FromString(bytes(payload)))
        t_s = log_time_ns / 1e9
        if dtype == "float32":
            return T.GridSnapshot(t_s, topic, geo, arr)
        sc = (self._scales() if scales is None else scales).get((topic, log_time_ns))
        if sc is None:
            raise LogFormatError(
                f"{self.path}: {topic} at t = {t_s} s has no scale record in {T.GRID_SCALE}"
            )
        return T.GridSnapshot(
            sc.t_s, topic, geo, T.dequantise(arr, sc.scale, sc.offset, sc.nan_code)
        )
