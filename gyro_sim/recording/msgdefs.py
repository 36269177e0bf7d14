"""Full ``ros2msg`` message definitions from the installed ``.msg`` files.

The text is built the way rosbag2 Jazzy's ``LocalMessageDefinitionSource``
builds it (rosbag2_cpp, documented in rosbag2's
``docs/message_definition_encoding.md``): the root type's ``.msg`` file as
is, then for each dependency, depth first, in sorted order of the type
names *as written in the field* (``std_msgs/Header``, or the package of
the including file prepended when the field has no package), each
dependency once: a newline, a line of 80 ``=``, ``MSG: <name as written>``
and that type's ``.msg`` text.  Field types are found with the same
pattern rosbag2 uses (a word at the start of a line, an optional array
suffix, then whitespace), so comments and constants are handled alike.

Also here, because it is derived from the same files: the RIHS01 type hash
(from the ``.json`` rosidl installs next to each ``.msg``) and whether a
type starts with a ``builtin_interfaces/Time`` (directly, as
rosgraph_msgs/Clock, or through a leading ``std_msgs/Header``), which lets
the recorder take the publish time from the CDR bytes.
"""

from __future__ import annotations

import json
import re
import struct
from functools import lru_cache
from pathlib import Path
from typing import List, Optional, Set, Tuple

from ..errors import BagError
from ..resources import package_share

__all__ = [
    "SEPARATOR",
    "split_type",
    "msg_file",
    "message_definition",
    "type_hash",
    "has_leading_stamp",
    "leading_stamp_ns",
]

SEPARATOR = "=" * 80 + "\n"

# rosbag2_cpp local_message_definition_source.cpp: the same three patterns.
_TYPE_NAME = re.compile(r"^([a-zA-Z0-9_]+)/(?:msg/|srv/)?([a-zA-Z0-9_]+)$")
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset(
    ("bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
     "int32", "uint32", "int64", "uint64", "string")
)
_MAX_DEPTH = 50  # rosbag2's recursion limit for definitions

_TIME = "builtin_interfaces/Time"
_STAMP = struct.Struct("<iI")
_STAMP_BE = struct.Struct(">iI")


def split_type(type_name: str) -> Tuple[str, str]:
    """``("sensor_msgs", "JointState")`` from ``sensor_msgs/msg/JointState`` or ``sensor_msgs/JointState``."""
    m = _TYPE_NAME.match(type_name)
    if not m:
        raise BagError(f"message type {type_name!r} is not of the form pkg/msg/Type")
    return m.group(1), m.group(2)


def msg_file(type_name: str) -> Path:
    """The installed ``share/<pkg>/msg/<Type>.msg`` of a type."""
    package, name = split_type(type_name)
    share = package_share(package)
    if share is None:
        raise BagError(f"no message definition for {type_name}: package {package} is not installed")
    path = share / "msg" / f"{name}.msg"
    if not path.is_file():
        raise BagError(f"no message definition for {type_name}: {path} does not exist")
    return path


@lru_cache(maxsize=None)
def _msg_text(type_name: str) -> str:
    # Bytes, then decode: rosbag2 copies the file verbatim, so no newline translation.
    return msg_file(type_name).read_bytes().decode("utf-8")


def _dependencies(text: str, package: str) -> List[str]:
    deps: Set[str] = set()
    for m in _FIELD_TYPE.finditer(text):
        field_type = m.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if "/" in field_type else f"{package}/{field_type}")
    # std::set<std::string> order: bytewise, which is code point order for these names.
    return sorted(deps)


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``type_name``, as rosbag2 stores it in an MCAP schema."""
    seen: Set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"definition of {type_name} nests deeper than {_MAX_DEPTH} levels")
        text = _msg_text(name)
        package, _ = split_type(name)
        parts = [text]
        for dep in _dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                parts.append("\n" + SEPARATOR + f"MSG: {dep}\n" + append(dep, depth - 1))
        return "".join(parts)

    return append(type_name, _MAX_DEPTH)


@lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """The RIHS01 type hash rosidl generated for ``type_name`` ("" when unavailable)."""
    package, name = split_type(type_name)
    share = package_share(package)
    if share is None:
        return ""
    try:
        doc = json.loads((share / "msg" / f"{name}.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ""
    full = f"{package}/msg/{name}"
    for entry in doc.get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""


def _first_field_type(text: str) -> Optional[str]:
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        field_type, _, rest = line.partition(" ")
        if "=" in rest:  # a constant, not a field
            continue
        return field_type
    return None


@lru_cache(maxsize=None)
def has_leading_stamp(type_name: str) -> bool:
    """Whether the first field of ``type_name`` is (or starts with) a ``builtin_interfaces/Time``."""
    name = type_name
    for _ in range(_MAX_DEPTH):
        package, short = split_type(name)
        if f"{package}/{short}" == _TIME:
            return True
        try:
            first = _first_field_type(_msg_text(name))
        except BagError:
            return False
        if first is None or first in _PRIMITIVES or "[" in first:
            return False
        name = first if "/" in first else f"{package}/{first}"
    return False


def leading_stamp_ns(data: bytes) -> Optional[int]:
    """The leading ``builtin_interfaces/Time`` of a CDR message, in ns (None if it cannot be read).

    CDR: a 4-byte encapsulation header (byte 1 = 1: little endian), then the
    struct; a leading Time is int32 sec, uint32 nanosec at offset 4, already
    aligned.
    """
    if len(data) < 12:
        return None
    sec, nsec = (_STAMP if data[1] & 1 else _STAMP_BE).unpack_from(data, 4)
    if sec < 0 or nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec
