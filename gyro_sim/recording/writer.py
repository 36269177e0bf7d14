"""Writing a bag: ``DIR/metadata.yaml`` + ``DIR/<DIR name>_0.mcap`` in rosbag2's Jazzy layout.

What rosbag2_storage_mcap (Jazzy) writes, and so do we: profile ``ros2``;
one Schema per type (encoding ``ros2msg``, the full definition with
dependencies, see :mod:`.msgdefs`); one Channel per topic (message encoding
``cdr``, metadata ``offered_qos_profiles`` = the QoS YAML string and
``topic_type_hash`` = RIHS01); Message records with log time = receive
time and publish time = send time / header stamp, sequence 0; chunks with
message indexes; at the end a Metadata record named ``rosbag2`` whose
``serialized_metadata`` is the bag metadata as YAML, then the summary.

Unlike rosbag2's defaults (uncompressed, no chunk CRC) chunks are zstd
compressed and CRC'd, and they are closed by size *and* by age: a chunk
holding data older than ``max_chunk_age_s`` of wall time is closed and
flushed to the OS on the next :meth:`BagWriter.write` or
:meth:`BagWriter.flush_due`.  So after a SIGKILL everything but the last
open chunk is on disk and :func:`gyro_sim.recording.recover.recover`
rebuilds the summary.

The ``mcap`` package's ``Writer`` can close a chunk on demand
(``flush()``), but it costs ~4.8 us per message against rosbags' ~3.3 us
(bench/bench_recording.py), and after a failed write its statistics and
indexes would describe bytes that never reached the disk.  So this writer
packs Message records itself and keeps, for every byte range, whether it
reached the file: a failed write truncates back to the last complete chunk.
"""

from __future__ import annotations

import os
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Mapping, Optional, Sequence, Union

from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Header, Metadata, MetadataIndex, Schema, Statistics

from .. import __version__ as _gyro_version
from ..errors import BagError
from . import mcapio
from .metadata import (
    BagInfo,
    FileInfo,
    QosProfile,
    TopicInfo,
    dump_serialized_metadata,
    qos_from_yaml,
    qos_to_yaml,
    write_metadata,
)
from .msgdefs import message_definition, type_hash

__all__ = ["BagWriter", "DEFAULT_CHUNK_BYTES", "DEFAULT_CHUNK_AGE_S", "mcap_name", "closing_bytes"]

DEFAULT_CHUNK_BYTES = 1024 * 1024
DEFAULT_CHUNK_AGE_S = 1.0
_NEVER = float("inf")
_U64 = (1 << 64) - 1

_MSG_PACK = mcapio.MESSAGE_HEAD.pack


def mcap_name(directory: Path) -> str:
    """rosbag2's storage file name: ``<DIR name>_0.mcap``."""
    return f"{Path(directory).name}_0.mcap"


@dataclass
class _Topic:
    name: str
    type: str
    channel_id: int
    qos_yaml: str
    qos: tuple
    type_hash: str
    serialization_format: str
    committed: int = 0  # messages on disk (in closed chunks)


class BagWriter:
    """Context manager writing one bag directory; not thread-safe (one node callback group).

    ``compression``: "zstd" (default), "lz4" or "none"; ``crc``: chunk,
    data-section and summary CRCs (default on); ``custom_data`` goes to
    metadata.yaml's ``custom_data``.
    """

    def __init__(
        self,
        path: Union[str, Path],
        *,
        compression: str = "zstd",
        compression_level: Optional[int] = None,
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
        max_chunk_age_s: float = DEFAULT_CHUNK_AGE_S,
        crc: bool = True,
        custom_data: Optional[Mapping[str, str]] = None,
        fsync: bool = False,
    ) -> None:
        self.path = Path(path)
        name = "" if compression == "none" else compression
        if name not in mcapio.COMPRESSIONS:
            raise BagError(f"unknown chunk compression {compression!r}; use zstd, lz4 or none")
        if chunk_bytes < 1:
            raise BagError(f"chunk_bytes must be positive, not {chunk_bytes}")
        if not max_chunk_age_s > 0:
            raise BagError(f"max_chunk_age_s must be positive, not {max_chunk_age_s}")
        if self.path.exists():
            raise BagError(f"{self.path} exists already; a bag is never overwritten, choose a new directory")
        self._compression = name
        self._compress = mcapio.compressor(name, compression_level)
        self._chunk_bytes = chunk_bytes
        self._max_age_s = float(max_chunk_age_s)
        self._crc = crc
        self._fsync = fsync
        self._custom = dict(custom_data or {})
        for k, v in self._custom.items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise BagError(f"custom_data must map strings to strings, not {k!r}: {v!r}")
        try:
            self.path.mkdir(parents=True)
        except FileExistsError:
            raise BagError(f"{self.path} exists already; a bag is never overwritten, choose a new directory") from None
        except OSError as exc:
            raise BagError(f"cannot create bag directory {self.path}: {exc.strerror or exc}") from None
        self.mcap_path = self.path / mcap_name(self.path)
        try:
            self._fd: Optional[int] = os.open(self.mcap_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except OSError as exc:
            raise BagError(f"cannot create {self.mcap_path}: {exc.strerror or exc}") from None
        self._topics: Dict[str, _Topic] = {}
        # What write() looks topics up in: emptied once finished or broken,
        # so the hot path needs no extra state check.
        self._live = self._topics
        self._schemas: Dict[str, Schema] = {}
        self._channels: Dict[int, Channel] = {}
        self._chunk_indexes: List[ChunkIndex] = []
        self._offset = 0  # file bytes known to be written
        self._data_crc = 0
        self._start_ns: Optional[int] = None
        self._end_ns = 0
        self._error: Optional[str] = None
        self._finished = False
        self._info: Optional[BagInfo] = None
        self._new_chunk()
        header = mcapio.MAGIC + mcapio.record_bytes(Header("ros2", f"gyro_sim {_gyro_version}; mcap python"))
        self._commit(header)

    # --- public API ---------------------------------------------------------------------------

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            self.finish()
        except BagError:
            if exc_type is None:
                raise
            # The exception already in flight (usually the same write error) wins.

    @property
    def counts(self) -> Dict[str, int]:
        """Messages per topic accepted so far (closed chunks plus the open one)."""
        open_counts = {cid: len(flat) // 2 for cid, flat in self._index.items()}
        return {t.name: t.committed + open_counts.get(t.channel_id, 0) for t in self._topics.values()}

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    @property
    def topics(self) -> List[str]:
        return list(self._topics)

    def add_topic(
        self,
        name: str,
        type_name: str,
        qos_profiles: Union[str, Sequence[QosProfile]] = "",
        *,
        definition: Optional[str] = None,
        type_description_hash: Optional[str] = None,
        serialization_format: str = "cdr",
    ) -> int:
        """Register a topic (``qos_profiles``: the offered QoS YAML string or profiles); returns its channel id.

        ``definition`` defaults to the full ros2msg text from the installed
        ``.msg`` files; adding a known topic again with the same type is a no-op.
        """
        self._check_open()
        if name in self._topics:
            known = self._topics[name]
            if known.type != type_name:
                raise BagError(f"topic {name} is already recorded as {known.type}, not {type_name}")
            return known.channel_id
        if isinstance(qos_profiles, str):
            qos = qos_from_yaml(qos_profiles)
            qos_yaml = qos_profiles
        else:
            qos = tuple(qos_profiles)
            qos_yaml = qos_to_yaml(qos)
        schema = self._schemas.get(type_name)
        if schema is None:
            text = message_definition(type_name) if definition is None else definition
            schema = Schema(id=len(self._schemas) + 1, name=type_name, encoding="ros2msg", data=text.encode())
            self._schemas[type_name] = schema
            self._buf += mcapio.record_bytes(schema)
        digest = type_hash(type_name) if type_description_hash is None else type_description_hash
        channel = Channel(
            id=len(self._channels) + 1,
            topic=name,
            message_encoding=serialization_format,
            schema_id=schema.id,
            metadata={"offered_qos_profiles": qos_yaml, "topic_type_hash": digest},
        )
        self._channels[channel.id] = channel
        self._buf += mcapio.record_bytes(channel)
        self._topics[name] = _Topic(name, type_name, channel.id, qos_yaml, qos, digest, serialization_format)
        return channel.id

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: Optional[int] = None) -> None:
        """Append one serialized message (``publish_time_ns`` defaults to ``log_time_ns``)."""
        try:
            t = self._live[topic]
        except KeyError:
            self._check_open()
            raise BagError(f"topic {topic} was not added to the bag (add_topic first)") from None
        if publish_time_ns is None:
            publish_time_ns = log_time_ns
        try:
            head = _MSG_PACK(Opcode.MESSAGE, 22 + len(data), t.channel_id, 0, log_time_ns, publish_time_ns)
        except Exception:  # struct.error for negative/huge times, TypeError for non-bytes
            self._check_open()
            raise BagError(
                f"cannot write to {topic}: times must be integers in [0, 2^64) ns and data bytes "
                f"(got log {log_time_ns!r}, publish {publish_time_ns!r}, {type(data).__name__})"
            ) from None
        buf = self._buf
        index = self._index.get(t.channel_id)
        if index is None:
            index = self._index[t.channel_id] = []
        index.append(log_time_ns)
        index.append(len(buf))
        buf += head
        buf += data
        if len(buf) >= self._chunk_bytes:
            self._close_chunk()
        else:
            now = time.monotonic()
            if now >= self._deadline:
                self._close_chunk()
            elif self._deadline == _NEVER:
                self._deadline = now + self._max_age_s

    def flush_due(self) -> bool:
        """Close the open chunk if it holds data older than ``max_chunk_age_s``; True if it did."""
        if self._finished or self._error is not None or not self._index:
            return False
        if time.monotonic() >= self._deadline:
            self._close_chunk()
            return True
        return False

    def flush(self) -> None:
        """Close the open chunk now (if it has messages) and hand it to the OS."""
        if self._index and not self._finished and self._error is None:
            self._close_chunk()

    def finish(self) -> BagInfo:
        """Close the last chunk, write the summary and metadata.yaml; safe to call twice.

        After a write error the file is cut back to its last complete chunk
        and finished from there when the disk allows; the BagError from the
        failed write has already told the caller.
        """
        if self._finished:
            assert self._info is not None
            return self._info
        self._finished = True
        self._live = {}
        try:
            if self._error is None and self._index:
                try:
                    self._close_chunk()
                except BagError:
                    pass  # recorded in self._error; finish from the last complete chunk
            info = self._bag_info()
            if self._fd is not None:
                tail = self._tail_bytes(info)
                try:
                    self._write_all(tail)
                    if self._fsync:
                        os.fsync(self._fd)
                except OSError as exc:
                    self._truncate_to_good()
                    self._error = self._error or f"cannot finish {self.mcap_path}: {exc.strerror or exc}"
            self._info = info
            write_metadata(self.path, info)
        finally:
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None
        if self._error is not None:
            raise BagError(f"{self._error}; the file keeps {info.message_count} messages "
                           f"(gyro_record --recover {self.path})")
        return info

    # --- internals ----------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._finished:
            raise BagError(f"bag {self.path} is finished; no more writes")
        if self._error is not None:
            raise BagError(f"bag {self.path} cannot be written any more: {self._error}")

    def _new_chunk(self) -> None:
        self._buf = bytearray()
        self._index: Dict[int, List[int]] = {}
        self._deadline = _NEVER

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        assert self._fd is not None
        while view:
            n = os.write(self._fd, view)
            view = view[n:]

    def _truncate_to_good(self) -> None:
        try:
            assert self._fd is not None
            os.ftruncate(self._fd, self._offset)
            os.lseek(self._fd, self._offset, os.SEEK_SET)
        except OSError:
            pass

    def _commit(self, data: bytes) -> None:
        """Write bytes at the end of what is known good; on failure cut back and raise BagError."""
        try:
            self._write_all(data)
        except OSError as exc:
            self._truncate_to_good()
            self._live = {}
            self._error = f"cannot write {self.mcap_path}: {exc.strerror or exc}"
            raise BagError(f"{self._error}; what was written before stays readable") from None
        self._offset += len(data)
        if self._crc:
            self._data_crc = zlib.crc32(data, self._data_crc)

    def _close_chunk(self) -> None:
        raw = bytes(self._buf)
        index = self._index
        # Log times are mostly increasing, but receive times of different
        # topics can interleave: take the true bounds from the index.
        times = [t for flat in index.values() for t in flat[0::2]]
        start_ns, end_ns = min(times), max(times)
        compressed = self._compress(raw)
        chunk = mcapio.chunk_record(raw, compressed, self._compression, start_ns, end_ns, self._crc)
        data, entry = mcapio.indexed_chunk(chunk, index, self._offset, start_ns, end_ns, self._compression,
                                           len(compressed), len(raw))
        self._new_chunk()
        self._commit(data)
        self._chunk_indexes.append(entry)
        for t in self._topics.values():
            flat = index.get(t.channel_id)
            if flat:
                t.committed += len(flat) // 2
        self._start_ns = start_ns if self._start_ns is None else min(self._start_ns, start_ns)
        self._end_ns = max(self._end_ns, end_ns)

    def _bag_info(self) -> BagInfo:
        counts = {t.name: t.committed for t in self._topics.values()}
        total = sum(counts.values())
        start = self._start_ns if self._start_ns is not None else 0
        duration = self._end_ns - start if total else 0
        name = self.mcap_path.name
        return BagInfo(
            duration_ns=duration,
            starting_time_ns=start,
            message_count=total,
            topics=tuple(
                TopicInfo(t.name, t.type, t.serialization_format, t.qos, t.type_hash, t.committed)
                for t in self._topics.values()
            ),
            relative_file_paths=(name,),
            files=(FileInfo(name, start, duration, total),),
            custom_data=self._custom,
        )

    def _tail_bytes(self, info: BagInfo) -> bytes:
        """Loose schema/channel records, the rosbag2 metadata record and the summary."""
        prefix = b""
        if self._buf and not self._index:
            # Topics added after the last message: their records go outside
            # any chunk so the data section still defines every channel.
            prefix = bytes(self._buf)
        return closing_bytes(
            self._offset,
            self._data_crc,
            prefix,
            info,
            list(self._schemas.values()),
            list(self._channels.values()),
            self._chunk_indexes,
            {t.channel_id: t.committed for t in self._topics.values() if t.committed},
            self._end_ns,
            self._crc,
        )


def closing_bytes(
    offset: int,
    data_crc: int,
    prefix: bytes,
    info: BagInfo,
    schemas: Sequence[Schema],
    channels: Sequence[Channel],
    chunk_indexes: Sequence[ChunkIndex],
    channel_counts: Mapping[int, int],
    end_ns: int,
    crc: bool,
) -> bytes:
    """Everything after the last chunk: ``prefix`` (loose records), the ``rosbag2``
    metadata record (rosbag2_storage_mcap's ``update_metadata``: name ``rosbag2``, key
    ``serialized_metadata``), DataEnd, summary, footer.  ``offset``/``data_crc``: where
    the data section stands so far."""
    meta_offset = offset + len(prefix)
    meta = mcapio.record_bytes(Metadata(name="rosbag2",
                                        metadata={"serialized_metadata": dump_serialized_metadata(info)}))
    head = prefix + meta
    stats = Statistics(
        message_count=info.message_count,
        schema_count=len(schemas),
        channel_count=len(channels),
        attachment_count=0,
        metadata_count=1,
        chunk_count=len(chunk_indexes),
        message_start_time=info.starting_time_ns,
        message_end_time=end_ns,
        channel_message_counts=dict(channel_counts),
    )
    tail = mcapio.summary_tail(
        offset + len(head),
        zlib.crc32(head, data_crc) if crc else 0,
        schemas,
        channels,
        stats,
        chunk_indexes,
        [MetadataIndex(offset=meta_offset, length=len(meta), name="rosbag2")],
        crc,
    )
    return head + tail
