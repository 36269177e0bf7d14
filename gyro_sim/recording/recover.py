"""Rebuild a valid bag from a recording cut off by SIGKILL, a crash or a full disk.

The writer closes chunks at most ``max_chunk_age_s`` apart, so a killed
recorder leaves magic, header and complete chunks followed by at most one
partial record.  :func:`recover` keeps every intact chunk (a salvage scan
of :class:`~gyro_sim.recording.reader.BagReader`: complete, CRC good),
copies them verbatim into a new file with fresh message indexes, appends
the ``rosbag2`` metadata record and the summary, replaces the damaged
file atomically, and writes ``metadata.yaml`` from the channels' own
metadata (``offered_qos_profiles``, ``topic_type_hash``).  A bag that is
already intact is left as it is (only a missing metadata.yaml is rebuilt).
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Union

from mcap.records import Channel, ChunkIndex, Schema

from ..errors import BagError
from . import mcapio
from .metadata import METADATA_FILE, BagInfo, FileInfo, TopicInfo, parse_metadata, qos_from_yaml, write_metadata
from .reader import BagReader, _Loose
from .writer import closing_bytes, mcap_name

__all__ = ["RecoveryReport", "recover"]


@dataclass(frozen=True)
class RecoveryReport:
    """What :func:`recover` did."""

    path: Path
    recovered: bool  # False: the bag was intact, nothing rewritten
    message_count: int
    counts: Dict[str, int]
    chunks_kept: int
    bytes_dropped: int
    problems: List[str] = field(default_factory=list)

    def summary(self) -> str:
        if not self.recovered:
            return f"{self.path}: intact, {self.message_count} messages; nothing to recover"
        per_topic = ", ".join(f"{t} {n}" for t, n in sorted(self.counts.items()))
        return (
            f"{self.path}: recovered {self.message_count} messages in {self.chunks_kept} chunks "
            f"({per_topic}); dropped {self.bytes_dropped} damaged bytes at the end"
        )


def _storage_file(directory: Path) -> Path:
    meta = directory / METADATA_FILE
    if meta.is_file():
        try:
            info = parse_metadata(meta.read_text(encoding="utf-8"), str(meta))
            if info.relative_file_paths:
                return directory / Path(info.relative_file_paths[0]).name
        except (BagError, OSError, UnicodeDecodeError):
            pass
    return directory / mcap_name(directory)


def recover(path: Union[str, Path]) -> RecoveryReport:
    """Make the bag directory ``path`` readable again, keeping every message of its complete chunks."""
    directory = Path(path)
    if not directory.is_dir():
        raise BagError(f"{directory}: not a bag directory")
    mcap_path = _storage_file(directory)
    if not mcap_path.is_file():
        raise BagError(f"{directory}: no storage file {mcap_path.name} to recover")

    # Intact already?  Then at most metadata.yaml is missing.
    try:
        with BagReader(mcap_path) as intact:
            total = intact.verify()
            counts = intact.counts
            if not (directory / METADATA_FILE).is_file():
                write_metadata(directory, _info_from(intact, mcap_path.name))
            else:
                with BagReader(directory) as whole:
                    whole.verify()
            return RecoveryReport(directory, False, total, counts, len(intact._files[0].items), 0)
    except BagError:
        pass

    with BagReader(mcap_path, salvage=True) as bag:
        f = bag._files[0]
        size = len(f.view)
        out = bytearray(f.view[: bag._header(f)])  # magic + the original header record
        defined: set = set()
        schemas: Dict[int, Schema] = {}
        channels: Dict[int, Channel] = {}
        chunk_indexes: List[ChunkIndex] = []
        counts_by_id: Dict[int, int] = {}
        start_ns: Optional[int] = None
        end_ns = 0
        problems = list(bag.problems)
        kept_bytes = len(out)
        for item in f.items:
            if isinstance(item, _Loose):
                # An unchunked file's message: copy its record as is.
                rec = bytes(f.view[item.start - 22 - 9 : item.end])
                out += _define(item.channel_id, f, defined, schemas, channels)
                out += rec
                kept_bytes += len(rec)
                counts_by_id[item.channel_id] = counts_by_id.get(item.channel_id, 0) + 1
                start_ns = item.log_ns if start_ns is None else min(start_ns, item.log_ns)
                end_ns = max(end_ns, item.log_ns)
                continue
            raw, msgs, in_schemas, in_channels = bag._chunk(f, item)
            for s in in_schemas:
                schemas.setdefault(s.id, s)
            for c in in_channels:
                channels.setdefault(c.id, c)
                defined.add(c.id)
            used = {m[0] for m in msgs}
            if any(cid not in f.channels for cid in used):
                problems.append(f"{mcap_path}: dropped the chunk at offset {item}: messages on undefined channels")
                continue
            for cid in sorted(used - defined):
                out += _define(cid, f, defined, schemas, channels)
            (length,) = mcapio._U64_AT(f.view, item + 1)
            record = bytes(f.view[item : item + 9 + length])
            index: Dict[int, List[int]] = {}
            for cid, log_ns, _pub, start, _end in msgs:
                index.setdefault(cid, []).extend((log_ns, start - 22 - 9))
                counts_by_id[cid] = counts_by_id.get(cid, 0) + 1
            c_start, c_end = mcapio._CHUNK_FIXED.unpack_from(f.view, item + 9)[:2]
            compression, compressed_size = _chunk_compression(f.view, item)
            data, entry = mcapio.indexed_chunk(record, index, len(out), c_start, c_end, compression,
                                               compressed_size, len(raw))
            out += data
            kept_bytes += len(data)
            chunk_indexes.append(entry)
            if msgs:
                start_ns = c_start if start_ns is None else min(start_ns, c_start)
                end_ns = max(end_ns, c_end)
        # Channels known only from an intact summary still describe the bag's topics.
        for cid in f.channels:
            if cid not in channels:
                out += _define(cid, f, defined, schemas, channels)
        info = _bag_info(f, channels, schemas, counts_by_id, start_ns, end_ns, mcap_path.name, bag)
        data_crc = zlib.crc32(out)
        out += closing_bytes(
            len(out), data_crc, b"", info, list(schemas.values()), list(channels.values()), chunk_indexes,
            {cid: n for cid, n in counts_by_id.items() if n}, end_ns, True,
        )
        dropped = max(0, size - kept_bytes)

    tmp = mcap_path.with_name(mcap_path.name + ".recovering")
    try:
        with open(tmp, "wb") as fh:
            fh.write(out)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, mcap_path)
    except OSError as exc:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise BagError(f"cannot rewrite {mcap_path}: {exc.strerror or exc}") from None
    write_metadata(directory, info)
    counts = {t.name: t.message_count for t in info.topics}
    return RecoveryReport(directory, True, info.message_count, counts, len(chunk_indexes), dropped, problems)


def _define(cid: int, f, defined: set, schemas: Dict[int, Schema], channels: Dict[int, Channel]) -> bytes:
    """Loose Schema/Channel records for a channel whose defining chunk was lost."""
    if cid in defined or cid not in f.channels:
        return b""
    c = f.channels[cid]
    out = b""
    if c.schema_id and c.schema_id not in schemas and c.schema_id in f.schemas:
        schemas[c.schema_id] = f.schemas[c.schema_id]
        out += mcapio.record_bytes(f.schemas[c.schema_id])
    channels[cid] = c
    defined.add(cid)
    return out + mcapio.record_bytes(c)


def _chunk_compression(view, offset: int):
    pos = offset + 9 + mcapio._CHUNK_FIXED.size
    (n,) = mcapio._U32_AT(view, pos)
    name = bytes(view[pos + 4 : pos + 4 + n]).decode("ascii")
    (size,) = mcapio._U64_AT(view, pos + 4 + n)
    return name, size


def _bag_info(f, channels, schemas, counts_by_id, start_ns, end_ns, file_name: str, bag: BagReader) -> BagInfo:
    old = bag.metadata
    if old is None and f.metadata_yaml:
        try:
            old = parse_metadata("rosbag2_bagfile_information:\n" + _indent(f.metadata_yaml), "rosbag2 metadata record")
        except BagError:
            old = None
    topics = []
    for cid, c in channels.items():
        s = schemas.get(c.schema_id)
        try:
            qos = qos_from_yaml(c.metadata.get("offered_qos_profiles", ""))
        except BagError:
            qos = ()
        topics.append(TopicInfo(c.topic, s.name if s else "", c.message_encoding, qos,
                                c.metadata.get("topic_type_hash", ""), counts_by_id.get(cid, 0)))
    total = sum(counts_by_id.values())
    start = start_ns if start_ns is not None else 0
    duration = end_ns - start if total else 0
    return BagInfo(
        duration_ns=duration,
        starting_time_ns=start,
        message_count=total,
        topics=tuple(topics),
        relative_file_paths=(file_name,),
        files=(FileInfo(file_name, start, duration, total),),
        custom_data=dict(old.custom_data) if old is not None else {},
    )


def _info_from(reader: BagReader, file_name: str) -> BagInfo:
    f = reader._files[0]
    stats = f.statistics
    total = reader.message_count
    start = stats.message_start_time if stats and total else 0
    duration = (stats.message_end_time - start) if stats and total else 0
    return BagInfo(
        duration_ns=duration,
        starting_time_ns=start,
        message_count=total,
        topics=tuple(reader.topics.values()),
        relative_file_paths=(file_name,),
        files=(FileInfo(file_name, start, duration, total),),
    )


def _indent(text: str) -> str:
    return "".join("  " + line + "\n" for line in text.splitlines())
