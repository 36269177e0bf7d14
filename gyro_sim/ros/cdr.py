"""The size of a message in CDR (XCDR1, little endian), from its rosidl field types.

:func:`gyro_sim.ros.internals.serialize` uses it to cut ``serialize_message``'s
buffer to what was serialized.
"""

from __future__ import annotations

import functools
from typing import Any, Sequence, Tuple

__all__ = ["cdr_size"]


#: XCDR1 primitive sizes (= their alignment), by rosidl type name
_PRIMITIVE_SIZES = {"boolean": 1, "octet": 1, "char": 1, "uint8": 1, "int8": 1, "int16": 2, "uint16": 2,
                    "int32": 4, "uint32": 4, "float": 4, "int64": 8, "uint64": 8, "double": 8}


def cdr_size(msg: Any) -> int:
    """Bytes of ``msg`` in CDR (XCDR1, little endian), with its 4-byte encapsulation header."""
    return 4 + _message_end(msg, 0)


def _align(pos: int, n: int) -> int:
    return pos + (-pos % n)


@functools.lru_cache(maxsize=None)
def _fields(cls: type) -> Tuple[Tuple[str, str], ...]:
    return tuple(cls.get_fields_and_field_types().items())


def _message_end(msg: Any, pos: int) -> int:
    for name, typ in _fields(type(msg)):
        pos = _field_end(typ, getattr(msg, name), pos)
    return pos


def _field_end(typ: str, value: Any, pos: int) -> int:
    if typ.startswith("sequence<"):  # sequence<T> or sequence<T, N>: a uint32 count, then the elements
        return _elements_end(typ[len("sequence<"):-1].split(",")[0], value, _align(pos, 4) + 4)
    if typ.endswith("]"):  # T[N]: the elements only
        return _elements_end(typ[:typ.index("[")], value, pos)
    return _element_end(typ, value, pos)


def _elements_end(typ: str, values: Sequence[Any], pos: int) -> int:
    size = _PRIMITIVE_SIZES.get(typ)
    if size is not None:  # Fast CDR aligns a primitive array only when it has elements
        return _align(pos, size) + size * len(values) if len(values) else pos
    for value in values:
        pos = _element_end(typ, value, pos)
    return pos


def _element_end(typ: str, value: Any, pos: int) -> int:
    size = _PRIMITIVE_SIZES.get(typ)
    if size is not None:
        return _align(pos, size) + size
    if typ == "string" or typ.startswith("string<"):  # uint32 length with the NUL, bytes, NUL
        return _align(pos, 4) + 4 + len(value.encode()) + 1
    if "/" in typ:
        return _message_end(value, pos)
    raise ValueError(f"no CDR size for field type {typ!r}")
