"""Reading a bag directory (or one ``.mcap``) with validation, or its intact part.

Strict mode (the default) refuses anything that is not a finished,
consistent bag, with a BagError naming the file and the problem:
missing/invalid ``metadata.yaml``, missing storage file, bad magic,
no footer (truncated: the recorder was killed), summary or data-section
CRC mismatch, chunk CRC/size mismatch, index pointing outside the file,
counts that disagree between metadata.yaml and the MCAP statistics.

``salvage=True`` reads what is intact instead: a linear scan of the data
section that keeps every complete chunk whose CRC holds (and loose
messages), skips damaged chunks when the record framing still allows,
stops where the file is cut off, and lists what it skipped in
:attr:`BagReader.problems`.

Every loop advances through a bounded buffer (the file is memory-mapped)
and sizes are checked before anything is allocated, so a corrupt file
ends in a result or a BagError, never a hang.
"""

from __future__ import annotations

import mmap
import os
import struct
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Dict, Iterable, Iterator, List, NamedTuple, Optional, Tuple, Union

from mcap.opcode import Opcode
from mcap.records import Channel, Schema, Statistics

from ..errors import BagError
from . import mcapio
from .metadata import METADATA_FILE, BagInfo, TopicInfo, load_metadata, qos_from_yaml
from .writer import mcap_name

__all__ = ["BagMessage", "BagReader", "open_bag"]

_FOOTER_LEN = 9 + 20  # opcode + length + summary_start, summary_offset_start, summary_crc
_UNFINISHED = "the recorder did not finish; gyro_record --recover DIR rebuilds it, salvage reads the intact part"


def _summary_bounds(v: memoryview, check_crc: bool) -> Tuple[int, int]:
    """``(summary start, footer offset)`` from the Footer at the end of the file ``v``.

    ValueError, with the user's one-line reason, when the footer is missing,
    malformed, points outside the file or (``check_crc``) fails its summary
    CRC.  The strict open turns the reason into a BagError; a salvage scan
    only uses an intact summary as a help, so it takes any ValueError as
    "no summary".
    """
    n = len(v)
    if n < 8 + 9 + _FOOTER_LEN + 8 or bytes(v[n - 8 :]) != mcapio.MAGIC:
        raise ValueError(f"truncated (no MCAP footer at the end; {_UNFINISHED})")
    foot = n - 8 - _FOOTER_LEN
    opcode, length = mcapio.RECORD_HEAD.unpack_from(v, foot)
    if opcode != Opcode.FOOTER or length != 20:
        raise ValueError(f"corrupt footer ({_UNFINISHED})")
    footer = mcapio.read_record(Opcode.FOOTER, bytes(v[foot + 9 : foot + _FOOTER_LEN]))
    start, offsets_start = footer.summary_start, footer.summary_offset_start
    if not 8 < start <= foot or not (offsets_start == 0 or start <= offsets_start <= foot):
        raise ValueError(f"footer points outside the file (summary at {start})")
    # The summary CRC covers the summary and the footer's fields before the CRC itself.
    if check_crc and footer.summary_crc:
        if zlib.crc32(v[foot : foot + 9 + 16], zlib.crc32(v[start:foot])) != footer.summary_crc:
            raise ValueError("summary CRC mismatch (the file is corrupt; salvage reads the intact part)")
    return start, foot
_CHUNK_FIXED_LEN = 8 + 8 + 8 + 4
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_KNOWN_OPCODES = {int(o) for o in Opcode}


class BagMessage(NamedTuple):
    """One recorded message: serialized CDR bytes and its two times."""

    topic: str
    type: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


@dataclass
class _Loose:
    """A message record outside any chunk (unchunked files)."""

    channel_id: int
    log_ns: int
    pub_ns: int
    start: int
    end: int


@dataclass
class _File:
    path: Path
    buf: mmap.mmap
    view: memoryview
    schemas: Dict[int, Schema] = field(default_factory=dict)
    channels: Dict[int, Channel] = field(default_factory=dict)
    statistics: Optional[Statistics] = None
    # Data section in file order: chunk offsets (int) or loose messages.
    items: List[Union[int, _Loose]] = field(default_factory=list)
    counts: Dict[int, int] = field(default_factory=dict)
    metadata_yaml: Optional[str] = None  # the rosbag2 metadata record, if found


class BagReader:
    """Open a bag for reading; use as a context manager or call :meth:`close`."""

    def __init__(self, path: Union[str, Path], *, salvage: bool = False, validate_crcs: bool = True) -> None:
        self.path = Path(path)
        self.salvage = salvage
        self.validate_crcs = validate_crcs
        self.problems: List[str] = []
        self.metadata: Optional[BagInfo] = None
        self._files: List[_File] = []
        try:
            self._open()
        except BaseException:
            self.close()
            raise

    # --- public API ---------------------------------------------------------------------------

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for f in self._files:
            f.view.release()
            f.buf.close()
        self._files = []

    @property
    def files(self) -> List[Path]:
        return [f.path for f in self._files]

    @property
    def topics(self) -> Dict[str, TopicInfo]:
        """Topics with their type, offered QoS, type hash and readable message count."""
        return {t.name: t for t in self._topic_infos}

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self._topic_infos)

    @property
    def counts(self) -> Dict[str, int]:
        return {t.name: t.message_count for t in self._topic_infos}

    def messages(self, topics: Optional[Iterable[str]] = None) -> Iterator[BagMessage]:
        """Messages in file order (the order they were recorded), optionally of some topics only."""
        wanted = None if topics is None else set(topics)
        for f in self._files:
            yielded = 0
            names = {cid: (c.topic, self._type_of(f, c)) for cid, c in f.channels.items()}
            keep = {cid for cid, (topic, _) in names.items() if wanted is None or topic in wanted}
            for item in f.items:
                if isinstance(item, _Loose):
                    if item.channel_id in keep:
                        topic, type_name = names[item.channel_id]
                        data = bytes(f.view[item.start : item.end])
                        yield BagMessage(topic, type_name, data, item.log_ns, item.pub_ns)
                    yielded += 1
                    continue
                try:
                    raw, msgs, schemas, channels = self._chunk(f, item)
                except ValueError as exc:
                    # Strict opening checked every CRC; this is a file changed
                    # under us, or a salvage chunk that went bad since the scan.
                    raise BagError(f"{f.path}: chunk at offset {item}: {exc}") from None
                for ch in channels:
                    if ch.id not in names:
                        f.channels[ch.id] = ch
                        names[ch.id] = (ch.topic, self._type_of(f, ch))
                        if wanted is None or ch.topic in wanted:
                            keep.add(ch.id)
                for cid, log_ns, pub_ns, start, end in msgs:
                    if cid in keep:
                        topic, type_name = names[cid]
                        yield BagMessage(topic, type_name, raw[start:end], log_ns, pub_ns)
                yielded += len(msgs)
            if not self.salvage and f.statistics is not None and yielded != f.statistics.message_count:
                raise BagError(
                    f"{f.path}: the statistics list {f.statistics.message_count} messages but the chunks hold {yielded}"
                )

    def verify(self) -> int:
        """Read every chunk (CRC, sizes, framing) without decoding; returns the message count."""
        total = 0
        for f in self._files:
            for item in f.items:
                if isinstance(item, _Loose):
                    total += 1
                    continue
                try:
                    total += len(self._chunk(f, item)[1])
                except ValueError as exc:
                    raise BagError(f"{f.path}: chunk at offset {item}: {exc}") from None
        return total

    # --- opening ------------------------------------------------------------------------------

    def _open(self) -> None:
        if self.path.is_dir():
            mcap_paths = self._dir_files()
        elif self.path.is_file():
            mcap_paths = [self.path]
        else:
            raise BagError(f"{self.path}: no such bag (neither a bag directory nor an .mcap file)")
        for p in mcap_paths:
            self._files.append(self._open_file(p))
        self._topic_infos = self._build_topics()

    def _dir_files(self) -> List[Path]:
        meta = self.path / METADATA_FILE
        if self.salvage:
            if meta.is_file():
                try:
                    self.metadata = load_metadata(self.path)
                except BagError as exc:
                    self.problems.append(str(exc))
            if self.metadata is not None and self.metadata.relative_file_paths:
                names = [Path(p).name for p in self.metadata.relative_file_paths]
            else:
                names = [mcap_name(self.path)] if (self.path / mcap_name(self.path)).is_file() else sorted(
                    p.name for p in self.path.glob("*.mcap")
                )
            paths = [self.path / n for n in names if (self.path / n).is_file()]
            if not paths:
                raise BagError(f"{self.path}: no .mcap file to salvage")
            return paths
        self.metadata = load_metadata(self.path)
        if self.metadata.storage_identifier != "mcap":
            raise BagError(f"{meta}: storage_identifier is {self.metadata.storage_identifier!r}; "
                           "only mcap is supported")
        if self.metadata.compression_mode not in ("", "none", "NONE"):
            raise BagError(f"{meta}: compression_mode {self.metadata.compression_mode!r} "
                           "(whole-file compression) is not supported")
        if not self.metadata.relative_file_paths:
            raise BagError(f"{meta}: relative_file_paths is empty")
        paths = [self.path / Path(p).name for p in self.metadata.relative_file_paths]
        missing = [str(p) for p in paths if not p.is_file()]
        if missing:
            raise BagError(f"{meta}: storage file {', '.join(missing)} is missing")
        return paths

    def _open_file(self, path: Path) -> _File:
        try:
            fd = os.open(path, os.O_RDONLY)
        except OSError as exc:
            raise BagError(f"cannot open {path}: {exc.strerror or exc}") from None
        try:
            size = os.fstat(fd).st_size
            if size == 0:
                raise BagError(f"{path}: the file is empty")
            buf = mmap.mmap(fd, 0, access=mmap.ACCESS_READ)
        except OSError as exc:
            raise BagError(f"cannot read {path}: {exc.strerror or exc}") from None
        finally:
            os.close(fd)
        f = _File(path, buf, memoryview(buf))
        try:
            if len(buf) < 8 and mcapio.MAGIC.startswith(bytes(f.view)):
                raise BagError(f"{path}: truncated ({len(buf)} bytes, shorter than the MCAP magic)")
            if len(buf) < 8 or bytes(f.view[:8]) != mcapio.MAGIC:
                raise BagError(f"{path}: not an MCAP file (bad magic at the start)")
            if self.salvage:
                self._scan(f)
            else:
                self._index(f)
        except BaseException:
            f.view.release()
            buf.close()
            raise
        return f

    def _index(self, f: _File) -> None:
        """Strict: footer, summary, CRCs and chunk index sanity."""
        v, path = f.view, f.path
        try:
            start, foot = _summary_bounds(v, self.validate_crcs)
        except ValueError as exc:
            raise BagError(f"{path}: {exc}") from None
        try:
            parts = mcapio.parse_summary(v, start, foot)
        except ValueError as exc:
            raise BagError(f"{path}: corrupt summary: {exc}") from None
        self._header(f)
        # DataEnd sits right before the summary; its CRC covers everything before it.
        de = start - 13
        if de < 8 or mcapio.RECORD_HEAD.unpack_from(v, de) != (Opcode.DATA_END, 4):
            raise BagError(f"{path}: no DataEnd record before the summary (corrupt)")
        data_crc = int.from_bytes(v[de + 9 : de + 13], "little")
        if self.validate_crcs and data_crc and zlib.crc32(v[:de]) != data_crc:
            raise BagError(f"{path}: data section CRC mismatch (the file is corrupt; salvage reads the intact part)")
        if parts.statistics is None:
            raise BagError(f"{path}: the summary has no statistics record")
        f.schemas, f.channels, f.statistics = parts.schemas, parts.channels, parts.statistics
        for cid in f.statistics.channel_message_counts:
            if cid not in f.channels:
                raise BagError(f"{path}: statistics count messages on channel {cid}, which the summary does not define")
        f.counts = dict(f.statistics.channel_message_counts)
        for ci in sorted(parts.chunks, key=lambda c: c.chunk_start_offset):
            if not (8 <= ci.chunk_start_offset and ci.chunk_start_offset + ci.chunk_length <= de):
                raise BagError(f"{path}: a chunk index points outside the data section "
                               f"(offset {ci.chunk_start_offset})")
            if ci.uncompressed_size > mcapio.MAX_CHUNK_BYTES:
                raise BagError(f"{path}: chunk at offset {ci.chunk_start_offset} claims {ci.uncompressed_size} bytes")
            f.items.append(ci.chunk_start_offset)
        if not parts.chunks and f.statistics.message_count:
            # An unchunked file: its messages are loose records in the data section.
            self._scan(f, strict=True, end=de)
        for m in parts.metadata_indexes:
            if m.name == "rosbag2" and 0 < m.offset and m.offset + m.length <= de:
                f.metadata_yaml = self._metadata_record(f, m.offset)

    def _header(self, f: _File) -> int:
        v = f.view
        if len(v) < 17:
            raise BagError(f"{f.path}: truncated before the header record")
        opcode, length = mcapio.RECORD_HEAD.unpack_from(v, 8)
        if opcode != Opcode.HEADER:
            raise BagError(f"{f.path}: no MCAP header record after the magic (corrupt)")
        if length > len(v) - 17:
            raise BagError(f"{f.path}: truncated inside the header record")
        try:
            header = mcapio.read_record(Opcode.HEADER, bytes(v[17 : 17 + length]))
        except ValueError as exc:
            raise BagError(f"{f.path}: corrupt header record: {exc}") from None
        if header.profile != "ros2" and not self.salvage:
            raise BagError(f"{f.path}: MCAP profile is {header.profile!r}, not 'ros2' (not a rosbag2 file)")
        return 17 + length

    def _metadata_record(self, f: _File, offset: int) -> Optional[str]:
        v = f.view
        opcode, length = mcapio.RECORD_HEAD.unpack_from(v, offset)
        if opcode != Opcode.METADATA or offset + 9 + length > len(v):
            return None
        try:
            rec = mcapio.read_record(Opcode.METADATA, bytes(v[offset + 9 : offset + 9 + length]))
        except ValueError:
            return None
        return rec.metadata.get("serialized_metadata") if rec.name == "rosbag2" else None

    def _scan(self, f: _File, strict: bool = False, end: Optional[int] = None) -> None:
        """Walk the data section record by record (salvage, or an unchunked strict file)."""
        v, path = f.view, f.path
        n = len(v) if end is None else end
        pos = self._header(f)
        summary = self._summary_if_intact(f) if not strict else None
        while pos < n:
            if pos + 9 > n:
                self.problems.append(f"{path}: cut off inside a record header at offset {pos}")
                break
            opcode, length = mcapio.RECORD_HEAD.unpack_from(v, pos)
            body = pos + 9
            if length > n - body:
                what = "cut off" if opcode in _KNOWN_OPCODES else "corrupt record framing"
                kind = Opcode(opcode).name if opcode in _KNOWN_OPCODES else f"opcode {opcode}"
                self.problems.append(f"{path}: {what} at offset {pos} "
                                     f"({kind} record of {length} bytes; {n - body} left)")
                if strict:
                    raise BagError(self.problems[-1])
                break
            nxt = body + length
            if opcode == Opcode.DATA_END:
                break
            try:
                if opcode == Opcode.CHUNK:
                    _, msgs, schemas, channels = self._chunk(f, pos)
                    for s in schemas:
                        f.schemas.setdefault(s.id, s)
                    for c in channels:
                        f.channels.setdefault(c.id, c)
                    self._count(f, msgs, summary, pos)
                    f.items.append(pos)
                elif opcode == Opcode.MESSAGE:
                    if length < 22:
                        raise ValueError("message record too short")
                    cid, _seq, log_ns, pub_ns = mcapio._MESSAGE_FIELDS.unpack_from(v, body)
                    if cid in f.channels:
                        f.items.append(_Loose(cid, log_ns, pub_ns, body + 22, nxt))
                        f.counts[cid] = f.counts.get(cid, 0) + 1
                    else:
                        raise ValueError(f"message on undefined channel {cid}")
                elif opcode == Opcode.SCHEMA:
                    s = mcapio.read_record(opcode, bytes(v[body:nxt]))
                    f.schemas.setdefault(s.id, s)
                elif opcode == Opcode.CHANNEL:
                    c = mcapio.read_record(opcode, bytes(v[body:nxt]))
                    f.channels.setdefault(c.id, c)
                elif opcode == Opcode.METADATA:
                    rec = mcapio.read_record(opcode, bytes(v[body:nxt]))
                    if rec.name == "rosbag2":
                        f.metadata_yaml = rec.metadata.get("serialized_metadata")
                elif opcode == Opcode.HEADER or opcode == Opcode.FOOTER:
                    raise ValueError(f"unexpected {Opcode(opcode).name} record in the data section")
                # Message indexes, attachments and unknown records: nothing to read.
            except ValueError as exc:
                self.problems.append(f"{path}: skipped damaged record at offset {pos}: {exc}")
                if strict:
                    raise BagError(self.problems[-1]) from None
            pos = nxt
        if summary is not None:
            for cid, c in summary.channels.items():
                f.channels.setdefault(cid, c)
            for sid, s in summary.schemas.items():
                f.schemas.setdefault(sid, s)

    def _count(self, f: _File, msgs, summary, pos: int) -> None:
        unknown = 0
        for m in msgs:
            cid = m[0]
            if cid in f.channels or (summary is not None and cid in summary.channels):
                f.counts[cid] = f.counts.get(cid, 0) + 1
            else:
                unknown += 1
        if unknown:
            # Their channel was defined in a damaged chunk; messages() skips them.
            self.problems.append(f"{f.path}: {unknown} messages in the chunk at offset {pos} are on undefined channels")

    def _summary_if_intact(self, f: _File) -> Optional[mcapio.SummaryParts]:
        """Channels and schemas of an intact summary help a salvage scan past a damaged chunk."""
        try:
            start, foot = _summary_bounds(f.view, check_crc=True)
            return mcapio.parse_summary(f.view, start, foot)
        except ValueError:
            return None

    def _chunk(self, f: _File, offset: int):
        """Decompress and check the chunk record at ``offset``; ValueError when damaged."""
        v = f.view
        n = len(v)
        if offset + 9 + _CHUNK_FIXED_LEN + 4 > n:
            raise ValueError("cut off")
        opcode, length = mcapio.RECORD_HEAD.unpack_from(v, offset)
        if opcode != Opcode.CHUNK:
            raise ValueError(f"expected a chunk record, found opcode {opcode}")
        body = offset + 9
        end = body + length
        if end > n:
            raise ValueError("cut off")
        start_ns, end_ns, size, crc = mcapio._CHUNK_FIXED.unpack_from(v, body)
        pos = body + _CHUNK_FIXED_LEN
        (name_len,) = _U32.unpack_from(v, pos)
        pos += 4
        if name_len > 16 or pos + name_len + 8 > end:
            raise ValueError("corrupt chunk header")
        try:
            compression = bytes(v[pos : pos + name_len]).decode("ascii")
        except UnicodeDecodeError:
            raise ValueError("corrupt compression name") from None
        pos += name_len
        (data_len,) = _U64.unpack_from(v, pos)
        pos += 8
        if pos + data_len != end:
            raise ValueError("chunk data length does not match the record length")
        try:
            raw = mcapio.decompress(compression, v[pos:end], size)
        except ValueError:
            raise
        except Exception as exc:  # zstd/lz4 errors on corrupt frames
            raise ValueError(f"cannot decompress ({type(exc).__name__}: {' '.join(str(exc).split())})") from None
        if self.validate_crcs and crc and zlib.crc32(raw) != crc:
            raise ValueError("CRC mismatch (corrupt data)")
        msgs, schemas, channels = mcapio.parse_chunk_records(raw)
        for m in msgs:
            if not start_ns <= m[1] <= end_ns:
                raise ValueError("a message's log time lies outside the chunk's time range")
        return raw, msgs, schemas, channels

    # --- topics -------------------------------------------------------------------------------

    def _type_of(self, f: _File, channel: Channel) -> str:
        s = f.schemas.get(channel.schema_id)
        return s.name if s is not None else ""

    def _build_topics(self) -> List[TopicInfo]:
        counts: Dict[str, int] = {}
        found: Dict[str, TopicInfo] = {}
        for f in self._files:
            for cid, c in f.channels.items():
                counts[c.topic] = counts.get(c.topic, 0) + f.counts.get(cid, 0)
                if c.topic not in found:
                    try:
                        qos = qos_from_yaml(c.metadata.get("offered_qos_profiles", ""))
                    except BagError:
                        qos = ()
                    found[c.topic] = TopicInfo(
                        c.topic, self._type_of(f, c), c.message_encoding, qos, c.metadata.get("topic_type_hash", ""), 0
                    )
        meta = self.metadata
        if meta is not None and not self.salvage:
            where = self.path / METADATA_FILE
            for t in meta.topics:
                have = counts.get(t.name, 0)
                if t.name in found and found[t.name].type != t.type:
                    raise BagError(f"{where}: {t.name} is {t.type} but {self._files[0].path.name} "
                                   f"records {found[t.name].type}")
                if have != t.message_count:
                    raise BagError(
                        f"{where}: says {t.message_count} messages on {t.name}, the storage file has {have}"
                    )
            extra = sorted(set(counts) - {t.name for t in meta.topics} - {k for k, c in counts.items() if c == 0})
            if extra:
                raise BagError(f"{where}: topics {', '.join(extra)} are in the storage file but not in the metadata")
            # metadata.yaml is authoritative for what the MCAP does not say.
            return [replace(t, message_count=counts.get(t.name, 0)) for t in meta.topics]
        out = []
        for name, t in found.items():
            if meta is not None and meta.topic(name) is not None:
                m = meta.topic(name)
                t = replace(t, offered_qos_profiles=t.offered_qos_profiles or m.offered_qos_profiles,
                            type_description_hash=t.type_description_hash or m.type_description_hash)
            out.append(replace(t, message_count=counts.get(name, 0)))
        return out


def open_bag(path: Union[str, Path], *, salvage: bool = False) -> BagReader:
    """Open a bag directory or ``.mcap`` file (strict unless ``salvage``)."""
    return BagReader(path, salvage=salvage)
