"""Low-level, damage-tolerant framing of an MCAP file (used by :mod:`bridge.log.reader`).

The ``mcap`` library reads intact files well, but a flipped byte in a chunk gives a
``ZstdError`` or a ``KeyError`` from deep inside it, and a truncated file ends its record stream
without telling where. This module walks the records itself, over a memory map of the file:

- :func:`scan` walks the top-level records of the data section in file order (a truncated or
  damaged file: it stops at the first record whose framing runs past the end of the file, and
  says so in :attr:`Scan.stopped`).
- :func:`read_chunk` decodes one chunk at a known offset (from a summary's chunk index or from
  the scan): decompression and CRC are checked, and any failure is a :class:`ChunkError`.
- :func:`chunk_messages` splits a decoded chunk into its channel and message records.

Every length read from the file is checked against the bytes that are actually there, so a
damaged length field is an error here, never a huge allocation or an exception from a library.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from typing import Any

import zstandard

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_ATTACHMENT = 0x09
OP_METADATA = 0x0C
OP_DATA_END = 0x0F

_U8 = struct.Struct("<B")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_REC = struct.Struct("<BQ")  # opcode, length
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_MSG_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time

#: Largest uncompressed chunk accepted, bytes (the writer's chunks are a few MB).
MAX_CHUNK_BYTES = 1 << 31


class ChunkError(Exception):
    """A chunk that cannot be decoded (framing, decompression or CRC)."""


class _Buf:
    """Bounds-checked little-endian reads from a buffer."""

    __slots__ = ("b", "end", "pos")

    def __init__(self, b: Any, pos: int = 0, end: int | None = None) -> None:
        self.b = b
        self.pos = pos
        self.end = len(b) if end is None else end

    def need(self, n: int) -> None:
        if n < 0 or self.pos + n > self.end:
            raise ChunkError(f"record runs past its end ({n} bytes wanted at {self.pos})")

    def u16(self) -> int:
        self.need(2)
        v = _U16.unpack_from(self.b, self.pos)[0]
        self.pos += 2
        return int(v)

    def u32(self) -> int:
        self.need(4)
        v = _U32.unpack_from(self.b, self.pos)[0]
        self.pos += 4
        return int(v)

    def u64(self) -> int:
        self.need(8)
        v = _U64.unpack_from(self.b, self.pos)[0]
        self.pos += 8
        return int(v)

    def raw(self, n: int) -> bytes:
        self.need(n)
        v = bytes(self.b[self.pos : self.pos + n])
        self.pos += n
        return v

    def string(self) -> str:
        return self.raw(self.u32()).decode("utf-8")

    def str_map(self) -> dict[str, str]:
        n = self.u32()
        stop = self.pos + n
        self.need(n)
        out: dict[str, str] = {}
        while self.pos < stop:
            k = self.string()
            out[k] = self.string()
        return out


@dataclass(frozen=True)
class SchemaRec:
    """An MCAP schema record."""

    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class ChannelRec:
    """An MCAP channel record."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str


@dataclass(frozen=True)
class AttachmentRec:
    """An MCAP attachment record (CRC checked when read)."""

    name: str
    media_type: str
    data: bytes


@dataclass(frozen=True)
class ChunkRef:
    """Where a chunk is and what it covers: file offset, simulated time range (ns), and the
    channel ids it holds (None = unknown)."""

    offset: int
    start_ns: int
    end_ns: int
    channel_ids: frozenset[int] | None = None


def parse_schema(b: Any, pos: int, end: int) -> SchemaRec:
    """A schema record body at ``pos``."""
    r = _Buf(b, pos, end)
    sid = r.u16()
    name = r.string()
    enc = r.string()
    data = r.raw(r.u32())
    return SchemaRec(sid, name, enc, data)


def parse_channel(b: Any, pos: int, end: int) -> ChannelRec:
    """A channel record body at ``pos``."""
    r = _Buf(b, pos, end)
    cid = r.u16()
    sid = r.u16()
    topic = r.string()
    enc = r.string()
    r.str_map()
    return ChannelRec(cid, sid, topic, enc)


def parse_metadata(b: Any, pos: int, end: int) -> tuple[str, dict[str, str]]:
    """(name, string map) of a metadata record body at ``pos``."""
    r = _Buf(b, pos, end)
    name = r.string()
    return name, r.str_map()


def parse_attachment(b: Any, pos: int, end: int) -> AttachmentRec:
    """An attachment record body at ``pos``; :class:`ChunkError` if its CRC does not match."""
    r = _Buf(b, pos, end)
    r.u64()  # log time
    r.u64()  # create time
    name = r.string()
    media = r.string()
    n = r.u64()
    r.need(n)
    data = bytes(b[r.pos : r.pos + n])
    r.pos += n
    crc = r.u32()
    if crc and zlib.crc32(b[pos : r.pos - 4]) != crc:
        raise ChunkError(f"attachment {name!r}: CRC mismatch")
    return AttachmentRec(name, media, data)


def record_at(b: Any, offset: int) -> tuple[int, int, int]:
    """(opcode, body start, body end) of the record at ``offset``; :class:`ChunkError` if its
    framing runs past the end of the buffer."""
    if offset + 9 > len(b):
        raise ChunkError(f"record header at byte {offset} runs past the end of the file")
    op, n = _REC.unpack_from(b, offset)
    body = offset + 9
    if n > len(b) - body:
        raise ChunkError(f"record at byte {offset} claims {n} bytes, past the end of the file")
    return int(op), body, body + int(n)


def chunk_head(b: Any, offset: int) -> tuple[int, int, int]:
    """(start_ns, end_ns, body end) of the chunk record at ``offset`` (framing only)."""
    op, body, end = record_at(b, offset)
    if op != OP_CHUNK:
        raise ChunkError(f"no chunk record at byte {offset} (opcode {op:#x})")
    if body + _CHUNK_HEAD.size > end:
        raise ChunkError(f"chunk at byte {offset} is too short")
    start, stop, _usize, _crc, _clen = _CHUNK_HEAD.unpack_from(b, body)
    return int(start), int(stop), end


def read_chunk(b: Any, offset: int) -> bytes:
    """The decompressed, CRC-checked records of the chunk at ``offset``."""
    op, body, end = record_at(b, offset)
    if op != OP_CHUNK:
        raise ChunkError(f"no chunk record at byte {offset} (opcode {op:#x})")
    r = _Buf(b, body, end)
    r.need(_CHUNK_HEAD.size)
    _start, _stop, usize, crc, clen = _CHUNK_HEAD.unpack_from(b, r.pos)
    r.pos += _CHUNK_HEAD.size
    compression = r.raw(clen).decode("utf-8", "replace")
    n = r.u64()
    r.need(n)
    data = b[r.pos : r.pos + n]
    if usize > MAX_CHUNK_BYTES:
        raise ChunkError(f"chunk at byte {offset} claims {usize} uncompressed bytes")
    try:
        if compression == "zstd":
            out = zstandard.ZstdDecompressor().decompress(data, max_output_size=usize)
        elif compression == "lz4":
            import lz4.frame  # optional, as in the mcap library

            out = lz4.frame.decompress(bytes(data))
        elif compression == "":
            out = bytes(data)
        else:
            raise ChunkError(f"chunk at byte {offset}: unknown compression {compression!r}")
    except ChunkError:
        raise
    except Exception as exc:
        raise ChunkError(f"chunk at byte {offset}: decompression failed ({exc})") from None
    if len(out) != usize:
        raise ChunkError(f"chunk at byte {offset}: {len(out)} bytes after decompression, "
                         f"{usize} expected")  # fmt: skip
    if crc and zlib.crc32(out) != crc:
        raise ChunkError(f"chunk at byte {offset}: CRC mismatch")
    return out


def chunk_messages(
    data: bytes,
) -> tuple[list[SchemaRec], list[ChannelRec], list[tuple[int, int, memoryview]]]:
    """Schemas, channels and messages ``(channel_id, log_time_ns, payload)`` of decoded chunk
    records (payloads are views into ``data``)."""
    view = memoryview(data)
    schemas: list[SchemaRec] = []
    channels: list[ChannelRec] = []
    msgs: list[tuple[int, int, memoryview]] = []
    pos, n = 0, len(data)
    unpack_rec, unpack_msg = _REC.unpack_from, _MSG_HEAD.unpack_from
    while pos < n:
        if pos + 9 > n:
            raise ChunkError("chunk records end mid-record")
        op, ln = unpack_rec(data, pos)
        body = pos + 9
        end = body + ln
        if end > n:
            raise ChunkError("chunk record runs past the chunk")
        if op == OP_MESSAGE:
            if ln < _MSG_HEAD.size:
                raise ChunkError("message record too short")
            cid, _seq, t, _pt = unpack_msg(data, body)
            msgs.append((cid, t, view[body + _MSG_HEAD.size : end]))
        elif op == OP_CHANNEL:
            channels.append(parse_channel(data, body, end))
        elif op == OP_SCHEMA:
            schemas.append(parse_schema(data, body, end))
        pos = end
    return schemas, channels, msgs


@dataclass
class Scan:
    """What a linear walk over the data section found.

    Attributes:
        schemas, channels: by id (top-level records and those inside readable chunks).
        metadata: metadata records by name.
        attachments: readable attachments by name.
        chunks: every chunk whose framing is intact, in file order.
        bad: (start_ns, end_ns, reason) of chunks that could not be decoded.
        counts: channel id -> messages in the readable chunks.
        n_messages: messages in the readable chunks.
        last_log_time_ns: latest message time in the readable chunks.
        complete: the walk reached the end of the data section (DataEnd or Footer).
        stopped: why the walk stopped early ("" if complete).
    """

    schemas: dict[int, SchemaRec] = field(default_factory=dict)
    channels: dict[int, ChannelRec] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, AttachmentRec] = field(default_factory=dict)
    chunks: list[ChunkRef] = field(default_factory=list)
    bad: list[tuple[int, int, str]] = field(default_factory=list)
    bad_other: list[str] = field(default_factory=list)
    counts: dict[int, int] = field(default_factory=dict)
    n_messages: int = 0
    last_log_time_ns: int = 0
    complete: bool = False
    stopped: str = ""


def scan(b: Any) -> Scan:
    """Walk the top-level records after the magic (see the module docstring)."""
    s = Scan()
    pos = len(MAGIC)
    while True:
        if pos == len(b):
            s.stopped = "the file ends without a data-end record"
            return s
        try:
            op, body, end = record_at(b, pos)
        except ChunkError as exc:
            s.stopped = str(exc)
            return s
        if op in (OP_DATA_END, OP_FOOTER):
            s.complete = True
            return s
        try:
            if op == OP_CHUNK:
                start, stop, _ = chunk_head(b, pos)
                try:
                    sch, chs, msgs = chunk_messages(read_chunk(b, pos))
                except ChunkError as exc:
                    s.bad.append((start, stop, str(exc)))
                else:
                    for sc in sch:
                        s.schemas[sc.id] = sc
                    for ch in chs:
                        s.channels[ch.id] = ch
                    ids = set()
                    for cid, t, _m in msgs:
                        s.counts[cid] = s.counts.get(cid, 0) + 1
                        ids.add(cid)
                        if t > s.last_log_time_ns:
                            s.last_log_time_ns = t
                    s.n_messages += len(msgs)
                    s.chunks.append(ChunkRef(pos, start, stop, frozenset(ids)))
            elif op == OP_SCHEMA:
                sc = parse_schema(b, body, end)
                s.schemas[sc.id] = sc
            elif op == OP_CHANNEL:
                ch = parse_channel(b, body, end)
                s.channels[ch.id] = ch
            elif op == OP_METADATA:
                name, meta = parse_metadata(b, body, end)
                s.metadata[name] = meta
            elif op == OP_ATTACHMENT:
                a = parse_attachment(b, body, end)
                s.attachments[a.name] = a
        except (ChunkError, UnicodeDecodeError) as exc:
            s.bad_other.append(f"record at byte {pos} (opcode {op:#x}): {exc}")
        pos = end
