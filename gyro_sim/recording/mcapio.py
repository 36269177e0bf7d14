"""MCAP record layer shared by the writer, the reader and recovery.

Built on the ``mcap`` package's record classes (``mcap.records``) and their
serialisation (``mcap.data_stream.RecordBuilder``) for everything that is
written once per file or per chunk; only the per-message hot path (Message
records, message indexes) is packed here with :mod:`struct`, because the
record objects cost several microseconds per message (measured in
``bench/bench_recording.py``).

Layout written (MCAP spec, https://mcap.dev/spec): magic, Header, then
Chunk + its MessageIndex records, repeated; at the end the rosbag2
Metadata record, DataEnd, the summary (Schema, Channel, Statistics,
ChunkIndex, MetadataIndex groups and their SummaryOffsets), Footer, magic.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from io import BytesIO
from typing import Callable, Dict, Iterable, List, Optional, Sequence, Tuple

from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from ..errors import BagError

__all__ = [
    "MAGIC",
    "COMPRESSIONS",
    "MAX_CHUNK_BYTES",
    "MESSAGE_HEAD",
    "RECORD_HEAD",
    "SummaryParts",
    "compressor",
    "decompress",
    "record_bytes",
    "message_index_bytes",
    "chunk_record",
    "indexed_chunk",
    "summary_tail",
    "parse_summary",
    "read_record",
    "parse_chunk_records",
]

MAGIC = b"\x89MCAP0\r\n"

#: opcode u8 + length u64, then channel id u16, sequence u32, log time u64, publish time u64.
RECORD_HEAD = struct.Struct("<BQ")
MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = struct.Struct("<HIQQ")
_CHUNK_FIXED = struct.Struct("<QQQI")

#: Compression names as MCAP spells them; "" is none.
COMPRESSIONS = ("zstd", "lz4", "")

#: Largest chunk the reader accepts (uncompressed).  Our writer closes chunks at
#: 1 MiB by default; this bound keeps a corrupt size field from allocating
#: gigabytes before the CRC can reject it.
MAX_CHUNK_BYTES = 256 * 1024 * 1024


def record_bytes(record) -> bytes:
    """One ``mcap.records`` record serialised with its opcode and length."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def compressor(name: str, level: Optional[int] = None) -> Callable[[bytes], bytes]:
    """A bytes -> bytes compressor for chunk data."""
    if name == "zstd":
        import zstandard

        # The frame carries its content size, which the reader checks
        # against the chunk header before allocating.
        return zstandard.ZstdCompressor(level=3 if level is None else level, write_content_size=True).compress
    if name == "lz4":
        import lz4.frame

        lz4_level = 0 if level is None else level
        return lambda data: lz4.frame.compress(data, compression_level=lz4_level, store_size=True)
    if name == "":
        return bytes
    raise BagError(f"unknown chunk compression {name!r}; use one of zstd, lz4, none")


def decompress(name: str, data: bytes, size: int) -> bytes:
    """Chunk data of known uncompressed ``size``; ValueError when it does not fit."""
    if size > MAX_CHUNK_BYTES:
        raise ValueError(f"chunk claims {size} bytes uncompressed (limit {MAX_CHUNK_BYTES})")
    if name == "":
        raw = bytes(data)
    elif name == "zstd":
        import zstandard

        declared = zstandard.frame_content_size(data)
        if declared not in (-1, size):
            raise ValueError(f"zstd frame declares {declared} bytes, chunk header {size}")
        raw = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    elif name == "lz4":
        import lz4.frame

        raw = lz4.frame.decompress(data)
    else:
        raise ValueError(f"unsupported chunk compression {name!r}")
    if len(raw) != size:
        raise ValueError(f"chunk decompressed to {len(raw)} bytes, header says {size}")
    return raw


def message_index_bytes(index: Dict[int, List[int]], start: int) -> Tuple[bytes, Dict[int, int]]:
    """MessageIndex records for one chunk and each one's file offset.

    ``index`` maps a channel id to a flat list ``[log_time, offset, ...]``;
    ``start`` is the file offset where the records will be written.
    """
    parts: List[bytes] = []
    offsets: Dict[int, int] = {}
    pos = start
    for channel_id, flat in index.items():
        n = len(flat)
        rec = struct.pack(f"<BQHI{n}Q", Opcode.MESSAGE_INDEX, 6 + 8 * n, channel_id, 8 * n, *flat)
        offsets[channel_id] = pos
        pos += len(rec)
        parts.append(rec)
    return b"".join(parts), offsets


def chunk_record(data: bytes, compressed: bytes, compression: str, start_ns: int, end_ns: int, crc: bool) -> bytes:
    """A Chunk record around already-compressed ``compressed`` (``data`` is the raw content)."""
    name = compression.encode()
    body_len = _CHUNK_FIXED.size + 4 + len(name) + 8 + len(compressed)
    head = RECORD_HEAD.pack(Opcode.CHUNK, body_len) + _CHUNK_FIXED.pack(
        start_ns, end_ns, len(data), zlib.crc32(data) if crc else 0
    )
    return b"".join((head, struct.pack("<I", len(name)), name, struct.pack("<Q", len(compressed)), compressed))


def indexed_chunk(
    chunk: bytes,
    index: Dict[int, List[int]],
    chunk_start: int,
    start_ns: int,
    end_ns: int,
    compression: str,
    compressed_size: int,
    uncompressed_size: int,
) -> Tuple[bytes, ChunkIndex]:
    """The Chunk record ``chunk`` followed by its MessageIndex records, and the
    summary's ChunkIndex that points at both.

    The writer (closing a chunk) and the recovery (re-emitting an intact one)
    lay a chunk out the same way, so a recovered bag reads like a written one.
    ``chunk_start`` is the file offset where ``chunk`` goes; ``index`` as for
    :func:`message_index_bytes`.
    """
    indexes, offsets = message_index_bytes(index, chunk_start + len(chunk))
    entry = ChunkIndex(
        message_start_time=start_ns,
        message_end_time=end_ns,
        chunk_start_offset=chunk_start,
        chunk_length=len(chunk),
        message_index_offsets=offsets,
        message_index_length=len(indexes),
        compression=compression,
        compressed_size=compressed_size,
        uncompressed_size=uncompressed_size,
    )
    return chunk + indexes, entry


@dataclass
class SummaryParts:
    """Everything the end of an MCAP file is built from (and what a reader recovers)."""

    header: Header = field(default_factory=lambda: Header("ros2", ""))
    schemas: Dict[int, Schema] = field(default_factory=dict)
    channels: Dict[int, Channel] = field(default_factory=dict)
    chunks: List[ChunkIndex] = field(default_factory=list)
    statistics: Optional[Statistics] = None
    metadata_indexes: List[MetadataIndex] = field(default_factory=list)


def summary_tail(
    offset: int,
    data_crc: int,
    schemas: Iterable[Schema],
    channels: Iterable[Channel],
    statistics: Statistics,
    chunks: Sequence[ChunkIndex],
    metadata_indexes: Sequence[MetadataIndex],
    crc: bool,
) -> bytes:
    """DataEnd, summary section, summary offsets, Footer and magic, starting at file ``offset``."""
    data_end = record_bytes(DataEnd(data_crc if crc else 0))
    summary_start = offset + len(data_end)
    parts: List[bytes] = []
    groups: List[SummaryOffset] = []
    pos = summary_start
    for opcode, records in (
        (Opcode.SCHEMA, list(schemas)),
        (Opcode.CHANNEL, list(channels)),
        (Opcode.STATISTICS, [statistics]),
        (Opcode.CHUNK_INDEX, list(chunks)),
        (Opcode.METADATA_INDEX, list(metadata_indexes)),
    ):
        if not records:
            continue
        blob = b"".join(record_bytes(r) for r in records)
        groups.append(SummaryOffset(group_opcode=opcode, group_start=pos, group_length=len(blob)))
        parts.append(blob)
        pos += len(blob)
    summary_offset_start = pos
    parts.extend(record_bytes(g) for g in groups)
    summary = b"".join(parts)
    # The summary CRC covers the summary and the footer's fields before the CRC itself.
    footer_prefix = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start)
    summary_crc = zlib.crc32(footer_prefix, zlib.crc32(summary)) if crc else 0
    footer = record_bytes(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                 summary_crc=summary_crc))
    return data_end + summary + footer + MAGIC


def read_record(opcode: int, body: bytes):
    """Parse one non-message record with ``mcap.records``; ValueError on malformed bytes."""
    from mcap import records as r

    readers = {
        Opcode.HEADER: r.Header.read,
        Opcode.FOOTER: r.Footer.read,
        Opcode.SCHEMA: r.Schema.read,
        Opcode.CHANNEL: r.Channel.read,
        Opcode.CHUNK_INDEX: r.ChunkIndex.read,
        Opcode.STATISTICS: r.Statistics.read,
        Opcode.METADATA: r.Metadata.read,
        Opcode.METADATA_INDEX: r.MetadataIndex.read,
        Opcode.SUMMARY_OFFSET: r.SummaryOffset.read,
        Opcode.DATA_END: r.DataEnd.read,
    }
    stream = ReadDataStream(BytesIO(body))
    try:
        record = readers[opcode](stream)
    except Exception as exc:  # EndOfFile, struct.error, UnicodeDecodeError: all mean "malformed"
        raise ValueError(f"malformed {Opcode(opcode).name} record ({type(exc).__name__})") from None
    # Trailing bytes after the known fields are allowed by the spec (forward compatibility).
    return record


def parse_summary(buf: memoryview, start: int, end: int) -> SummaryParts:
    """Records of the summary section ``buf[start:end]``; ValueError when malformed."""
    parts = SummaryParts()
    pos = start
    while pos < end:
        if pos + 9 > end:
            raise ValueError("summary section ends inside a record header")
        opcode, length = RECORD_HEAD.unpack_from(buf, pos)
        body_start = pos + 9
        if length > end - body_start:
            raise ValueError(f"summary record at offset {pos} runs past the summary")
        body = bytes(buf[body_start : body_start + length])
        pos = body_start + length
        if opcode == Opcode.SCHEMA:
            s = read_record(opcode, body)
            parts.schemas[s.id] = s
        elif opcode == Opcode.CHANNEL:
            c = read_record(opcode, body)
            parts.channels[c.id] = c
        elif opcode == Opcode.STATISTICS:
            parts.statistics = read_record(opcode, body)
        elif opcode == Opcode.CHUNK_INDEX:
            parts.chunks.append(read_record(opcode, body))
        elif opcode == Opcode.METADATA_INDEX:
            parts.metadata_indexes.append(read_record(opcode, body))
        # Summary offsets and unknown records carry nothing we need.
    return parts


def parse_chunk_records(raw: bytes) -> Tuple[List[Tuple[int, int, int, int, int]], List[Schema], List[Channel]]:
    """Messages, schemas and channels of one decompressed chunk.

    Messages come back as ``(channel_id, log_time, publish_time, start, end)``
    with ``raw[start:end]`` the serialised payload and ``start - 22 - 9`` the
    record's offset in the chunk.  ValueError when the framing is broken.
    """
    messages: List[Tuple[int, int, int, int, int]] = []
    schemas: List[Schema] = []
    channels: List[Channel] = []
    pos = 0
    n = len(raw)
    unpack_head = RECORD_HEAD.unpack_from
    unpack_msg = _MESSAGE_FIELDS.unpack_from
    append = messages.append
    while pos < n:
        if pos + 9 > n:
            raise ValueError(f"chunk content ends inside a record header at {pos}")
        opcode, length = unpack_head(raw, pos)
        body = pos + 9
        end = body + length
        if end > n:
            raise ValueError(f"record at {pos} in chunk runs past the chunk end")
        if opcode == Opcode.MESSAGE:
            if length < 22:
                raise ValueError(f"message record at {pos} in chunk is too short")
            cid, _seq, log_ns, pub_ns = unpack_msg(raw, body)
            append((cid, log_ns, pub_ns, body + 22, end))
        elif opcode == Opcode.SCHEMA:
            schemas.append(read_record(opcode, raw[body:end]))
        elif opcode == Opcode.CHANNEL:
            channels.append(read_record(opcode, raw[body:end]))
        pos = end
    return messages, schemas, channels


_U32_STRUCT = struct.Struct("<I")
_U64_STRUCT = struct.Struct("<Q")
#: ``unpack_from`` helpers for one little-endian u32/u64 at a buffer offset.
_U32_AT = _U32_STRUCT.unpack_from
_U64_AT = _U64_STRUCT.unpack_from
