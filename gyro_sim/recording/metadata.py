"""rosbag2 bag metadata (``metadata.yaml``, version 9) and offered-QoS YAML.

Written the way rosbag2 Jazzy writes it (rosbag2_storage ``yaml.hpp`` and
``qos.cpp`` through yaml-cpp): the keys in rosbag2's order, block style
with sequences indented under their key, ``""`` for empty strings,
``custom_data: ~`` when empty.  Version 9 stores ``offered_qos_profiles``
in ``metadata.yaml`` as a YAML *sequence* of maps with policy names
(``keep_last``, ``reliable``, ``transient_local``, ``automatic`` ...) and
durations as ``{sec, nsec}``; the MCAP channel metadata entry
``offered_qos_profiles`` holds the same sequence dumped to a *string*.
The infinite duration is rmw's ``RMW_DURATION_INFINITE``, ``sec: 9223372036,
nsec: 854775807``.

Reading accepts versions 4-9 (version <= 8 kept the QoS as a string with
integer policies) so bags from older rosbag2 releases open too.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import yaml

from ..errors import BagError, read_text

__all__ = [
    "METADATA_FILE",
    "VERSION",
    "DURATION_INFINITE",
    "QosProfile",
    "TopicInfo",
    "FileInfo",
    "BagInfo",
    "qos_to_yaml",
    "qos_from_yaml",
    "dump_metadata",
    "dump_serialized_metadata",
    "parse_metadata",
    "load_metadata",
    "write_metadata",
]

METADATA_FILE = "metadata.yaml"
VERSION = 9

#: rmw's RMW_DURATION_INFINITE as rosbag2 serialises it: (sec, nsec).
DURATION_INFINITE: Tuple[int, int] = (9223372036, 854775807)

# rmw_qos_*_policy_to_str names, index = the rmw enum value (what version <= 8 stored).
_HISTORY = ("system_default", "keep_last", "keep_all", "unknown")
_RELIABILITY = ("system_default", "reliable", "best_effort", "unknown", "best_available")
_DURABILITY = ("system_default", "transient_local", "volatile", "unknown", "best_available")
_LIVELINESS = ("system_default", "automatic", "manual_by_node", "manual_by_topic", "unknown", "best_available")


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile, as rosbag2 records it (times as ``(sec, nsec)``)."""

    history: str = "unknown"
    depth: int = 0
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline: Tuple[int, int] = DURATION_INFINITE
    lifespan: Tuple[int, int] = DURATION_INFINITE
    liveliness: str = "automatic"
    liveliness_lease_duration: Tuple[int, int] = DURATION_INFINITE
    avoid_ros_namespace_conventions: bool = False

    def as_dict(self) -> Dict[str, Any]:
        return {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": {"sec": self.deadline[0], "nsec": self.deadline[1]},
            "lifespan": {"sec": self.lifespan[0], "nsec": self.lifespan[1]},
            "liveliness": self.liveliness,
            "liveliness_lease_duration": {
                "sec": self.liveliness_lease_duration[0],
                "nsec": self.liveliness_lease_duration[1],
            },
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }


@dataclass(frozen=True)
class TopicInfo:
    """``topics_with_message_count[]``: a topic's metadata and how many messages it has."""

    name: str
    type: str
    serialization_format: str = "cdr"
    offered_qos_profiles: Tuple[QosProfile, ...] = ()
    type_description_hash: str = ""
    message_count: int = 0


@dataclass(frozen=True)
class FileInfo:
    """``files[]``: one storage file."""

    path: str
    starting_time_ns: int
    duration_ns: int
    message_count: int


@dataclass(frozen=True)
class BagInfo:
    """``rosbag2_bagfile_information``."""

    storage_identifier: str = "mcap"
    duration_ns: int = 0
    starting_time_ns: int = 0
    message_count: int = 0
    topics: Tuple[TopicInfo, ...] = ()
    compression_format: str = ""
    compression_mode: str = ""
    relative_file_paths: Tuple[str, ...] = ()
    files: Tuple[FileInfo, ...] = ()
    custom_data: Mapping[str, str] = field(default_factory=dict)
    ros_distro: str = "jazzy"
    version: int = VERSION

    def topic(self, name: str) -> Optional[TopicInfo]:
        return next((t for t in self.topics if t.name == name), None)

    def with_counts(self, counts: Mapping[str, int]) -> "BagInfo":
        return replace(self, topics=tuple(replace(t, message_count=counts.get(t.name, 0)) for t in self.topics))


# --- emitting (yaml-cpp's block layout) -------------------------------------------------------

_PLAIN = re.compile(r"^[A-Za-z_/][A-Za-z0-9_./:+-]*$")
_YAML_WORDS = {"true", "false", "yes", "no", "on", "off", "null", "y", "n", "~"}


def _scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    text = str(value)
    if text and _PLAIN.match(text) and text.lower() not in _YAML_WORDS:
        return text
    # A JSON string is a valid YAML double-quoted scalar; yaml-cpp also writes "" for empty.
    return json.dumps(text, ensure_ascii=False)


def _emit(value: Any, indent: int, lines: List[str], key: Optional[str] = None) -> None:
    """Append ``value`` as yaml-cpp would emit it (under ``key`` when given)."""
    pad = " " * indent
    block = isinstance(value, (Mapping, list, tuple))
    if block and key is not None:
        # A key opens a block: its items follow indented, an empty one is written flow style.
        if not value:
            lines.append(f"{pad}{key}: {'{}' if isinstance(value, Mapping) else '[]'}")
            return
        lines.append(f"{pad}{key}:")
        indent += 2
    if isinstance(value, Mapping):
        for k, v in value.items():
            _emit(v, indent, lines, k)
    elif block:
        pad = " " * indent
        for item in value:
            sub: List[str] = []
            _emit(item, 0, sub)
            # First line of each item follows "- ", the rest align under it.
            lines.append(f"{pad}- {sub[0]}")
            lines.extend(f"{pad}  {s}" for s in sub[1:])
    elif value is None:
        lines.append(f"{pad}{key}: ~" if key is not None else f"{pad}~")
    else:
        lines.append(f"{pad}{key}: {_scalar(value)}" if key is not None else f"{pad}{_scalar(value)}")


def qos_to_yaml(profiles: Sequence[QosProfile]) -> str:
    """The channel-metadata string rosbag2 stores: ``YAML::Dump`` of the profile sequence."""
    if not profiles:
        return ""
    lines: List[str] = []
    _emit([p.as_dict() for p in profiles], 0, lines)
    return "\n".join(lines)


def _info_node(info: BagInfo) -> Dict[str, Any]:
    return {
        "version": info.version,
        "storage_identifier": info.storage_identifier,
        "duration": {"nanoseconds": info.duration_ns},
        "starting_time": {"nanoseconds_since_epoch": info.starting_time_ns},
        "message_count": info.message_count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": [p.as_dict() for p in t.offered_qos_profiles],
                    "type_description_hash": t.type_description_hash,
                },
                "message_count": t.message_count,
            }
            for t in info.topics
        ],
        "compression_format": info.compression_format,
        "compression_mode": info.compression_mode,
        "relative_file_paths": list(info.relative_file_paths),
        "files": [
            {
                "path": f.path,
                "starting_time": {"nanoseconds_since_epoch": f.starting_time_ns},
                "duration": {"nanoseconds": f.duration_ns},
                "message_count": f.message_count,
            }
            for f in info.files
        ],
        # yaml-cpp writes an empty map node as null.
        "custom_data": dict(info.custom_data) or None,
        "ros_distro": info.ros_distro,
    }


def dump_serialized_metadata(info: BagInfo) -> str:
    """The ``serialized_metadata`` value of the MCAP ``rosbag2`` metadata record."""
    lines: List[str] = []
    _emit(_info_node(info), 0, lines)
    return "\n".join(lines)


def dump_metadata(info: BagInfo) -> str:
    """The text of ``metadata.yaml``."""
    lines: List[str] = []
    _emit({"rosbag2_bagfile_information": _info_node(info)}, 0, lines)
    return "\n".join(lines) + "\n"


def write_metadata(directory: Path, info: BagInfo) -> Path:
    """Write ``DIR/metadata.yaml`` atomically (a reader never sees half a file)."""
    path = Path(directory) / METADATA_FILE
    tmp = path.with_name(METADATA_FILE + ".tmp")
    try:
        tmp.write_text(dump_metadata(info), encoding="utf-8")
        tmp.replace(path)
    except OSError as exc:
        raise BagError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path


# --- parsing ----------------------------------------------------------------------------------


def _policy(value: Any, names: Tuple[str, ...], what: str) -> str:
    if isinstance(value, bool):
        raise ValueError(f"{what} {value!r} is not a policy")
    if isinstance(value, int):
        if 0 <= value < len(names):
            return names[value]
        raise ValueError(f"{what} {value} is out of range")
    text = str(value).lower()
    if text not in names:
        raise ValueError(f"unknown {what} {value!r}")
    return text


def _duration(node: Any, what: str) -> Tuple[int, int]:
    if not isinstance(node, Mapping):
        raise ValueError(f"{what} is not a {{sec, nsec}} map")
    return int(node["sec"]), int(node["nsec"])


def _qos_list(node: Any) -> Tuple[QosProfile, ...]:
    if node in (None, "", []):
        return ()
    if isinstance(node, str):
        node = yaml.safe_load(node)
    if not isinstance(node, list):
        raise ValueError("offered_qos_profiles is not a sequence")
    out = []
    for item in node:
        if not isinstance(item, Mapping):
            raise ValueError("an offered QoS profile is not a map")
        out.append(
            QosProfile(
                history=_policy(item["history"], _HISTORY, "history"),
                depth=int(item["depth"]),
                reliability=_policy(item["reliability"], _RELIABILITY, "reliability"),
                durability=_policy(item["durability"], _DURABILITY, "durability"),
                deadline=_duration(item["deadline"], "deadline"),
                lifespan=_duration(item["lifespan"], "lifespan"),
                liveliness=_policy(item["liveliness"], _LIVELINESS, "liveliness"),
                liveliness_lease_duration=_duration(item["liveliness_lease_duration"], "liveliness_lease_duration"),
                avoid_ros_namespace_conventions=bool(item["avoid_ros_namespace_conventions"]),
            )
        )
    return tuple(out)


def qos_from_yaml(text: str) -> Tuple[QosProfile, ...]:
    """Parse an ``offered_qos_profiles`` string (version 9 names or version <= 8 integers)."""
    try:
        return _qos_list(text)
    except (KeyError, TypeError, ValueError, yaml.YAMLError) as exc:
        raise BagError(f"offered_qos_profiles is not valid: {_reason(exc)}") from None


def _reason(exc: BaseException) -> str:
    if isinstance(exc, KeyError):
        return f"missing key {exc.args[0]!r}"
    return " ".join(str(exc).split()) or type(exc).__name__


def parse_metadata(text: str, where: str = METADATA_FILE) -> BagInfo:
    """A :class:`BagInfo` from ``metadata.yaml`` text; BagError naming ``where`` otherwise."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise BagError(f"{where}: not valid YAML ({_reason(exc)})") from None
    if not isinstance(doc, Mapping) or not isinstance(doc.get("rosbag2_bagfile_information"), Mapping):
        raise BagError(f"{where}: no rosbag2_bagfile_information map")
    node = doc["rosbag2_bagfile_information"]
    try:
        version = int(node["version"])
        if not 4 <= version <= VERSION:
            raise ValueError(f"version {version} is not supported (4 to {VERSION})")
        topics = tuple(
            TopicInfo(
                name=str(t["topic_metadata"]["name"]),
                type=str(t["topic_metadata"]["type"]),
                serialization_format=str(t["topic_metadata"]["serialization_format"]),
                offered_qos_profiles=_qos_list(t["topic_metadata"].get("offered_qos_profiles")),
                type_description_hash=str(t["topic_metadata"].get("type_description_hash", "") or ""),
                message_count=int(t["message_count"]),
            )
            for t in (node["topics_with_message_count"] or [])
        )
        files = tuple(
            FileInfo(
                path=str(f["path"]),
                starting_time_ns=int(f["starting_time"]["nanoseconds_since_epoch"]),
                duration_ns=int(f["duration"]["nanoseconds"]),
                message_count=int(f["message_count"]),
            )
            for f in (node.get("files") or [])
        )
        custom = node.get("custom_data") or {}
        if not isinstance(custom, Mapping):
            raise ValueError("custom_data is not a map")
        info = BagInfo(
            storage_identifier=str(node["storage_identifier"]),
            duration_ns=int(node["duration"]["nanoseconds"]),
            starting_time_ns=int(node["starting_time"]["nanoseconds_since_epoch"]),
            message_count=int(node["message_count"]),
            topics=topics,
            compression_format=str(node.get("compression_format", "") or ""),
            compression_mode=str(node.get("compression_mode", "") or ""),
            relative_file_paths=tuple(str(p) for p in (node["relative_file_paths"] or [])),
            files=files,
            custom_data={str(k): str(v) for k, v in custom.items()},
            ros_distro=str(node.get("ros_distro", "") or ""),
            version=version,
        )
    except (KeyError, TypeError, ValueError, AttributeError, yaml.YAMLError) as exc:
        raise BagError(f"{where}: invalid bag metadata: {_reason(exc)}") from None
    if info.message_count != sum(t.message_count for t in info.topics):
        raise BagError(
            f"{where}: message_count {info.message_count} is not the sum of the topics' counts "
            f"({sum(t.message_count for t in info.topics)})"
        )
    return info


def load_metadata(directory: Path) -> BagInfo:
    """Read and check ``DIR/metadata.yaml``."""
    path = Path(directory) / METADATA_FILE
    missing = f"{path}: missing (not a finished bag; gyro_record --recover {directory} rebuilds it)"
    return parse_metadata(read_text(path, BagError, missing), str(path))
