"""The size of a message in CDR (XCDR1, little endian), from its rosidl field types.

:func:`gyro_sim.ros.internals.serialize` uses it to cut ``serialize_message``'s
buffer to what was serialized.  It runs for every message of the in-process
bus (five per simulated sample in ``gyro_stack``), so each message class's
field types are read once, into a plan of one step per field, and a class
with no string or sequence anywhere in it (``Clock``, ``Float64``, ``Time``)
has a size that depends only on where it starts modulo 8 (no alignment is
wider), worked out once for each.
"""

from __future__ import annotations

from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

__all__ = ["cdr_size"]


#: XCDR1 primitive sizes (= their alignment), by rosidl type name
_PRIMITIVE_SIZES = {"boolean": 1, "octet": 1, "char": 1, "uint8": 1, "int8": 1, "int16": 2, "uint16": 2,
                    "int32": 4, "uint32": 4, "float": 4, "int64": 8, "uint64": 8, "double": 8}

#: a field's step: (attribute, its end given its value and where it starts)
_Step = Tuple[str, Callable[[Any, int], int]]
#: per message class: its steps, and whether its size is fixed (no string or sequence in it)
_PLANS: Dict[type, Tuple[List[_Step], bool]] = {}
#: sizes of the fixed classes, by (class, start modulo 8)
_FIXED: Dict[Tuple[type, int], int] = {}


def cdr_size(msg: Any) -> int:
    """Bytes of ``msg`` in CDR (XCDR1, little endian), with its 4-byte encapsulation header."""
    return 4 + _message_end(msg, 0)


def _align(pos: int, n: int) -> int:
    return pos + (-pos % n)


def _plan_of(msg: Any) -> Tuple[List[_Step], bool]:
    """``msg``'s class's plan (:data:`_PLANS`), made from ``msg`` the first time."""
    plan = _PLANS.get(type(msg))
    if plan is None:
        plan = _PLANS[type(msg)] = _plan(msg)
    return plan


def _message_end(msg: Any, pos: int) -> int:
    cls = type(msg)
    steps, fixed = _plan_of(msg)
    if fixed:
        key = (cls, pos % 8)
        size = _FIXED.get(key)
        if size is None:
            size = _FIXED[key] = _walk(steps, msg, pos) - pos
        return pos + size
    return _walk(steps, msg, pos)


def _walk(steps: List[_Step], msg: Any, pos: int) -> int:
    for name, end in steps:
        pos = end(getattr(msg, name), pos)
    return pos


def _plan(msg: Any) -> Tuple[List[_Step], bool]:
    """The steps of ``msg``'s class, and whether its size is fixed (nested classes seen in ``msg``)."""
    steps: List[_Step] = []
    fixed = True
    for name, typ in type(msg).get_fields_and_field_types().items():
        if typ.startswith("sequence<"):  # sequence<T> or sequence<T, N>: a uint32 count, then the elements
            elements = _elements_step(typ[len("sequence<"):-1].split(",")[0])
            steps.append((name, lambda v, pos, f=elements: f(v, _align(pos, 4) + 4)))
            fixed = False
        elif typ.endswith("]"):  # T[N]: the elements only
            element, values = typ[:typ.index("[")], getattr(msg, name)
            steps.append((name, _elements_step(element)))
            fixed = fixed and _element_fixed(element, values[0] if len(values) else None)
        else:
            steps.append((name, _element_step(typ)))
            fixed = fixed and _element_fixed(typ, getattr(msg, name))
    return steps, fixed


def _element_fixed(typ: str, value: Optional[Any]) -> bool:
    if typ in _PRIMITIVE_SIZES:
        return True
    if "/" in typ and value is not None:
        return _plan_of(value)[1]
    return False  # a string, or a message array without an element to look at


def _element_step(typ: str) -> Callable[[Any, int], int]:
    size = _PRIMITIVE_SIZES.get(typ)
    if size is not None:
        return lambda _v, pos: _align(pos, size) + size
    if typ == "string" or typ.startswith("string<"):  # uint32 length with the NUL, bytes, NUL
        return lambda v, pos: _align(pos, 4) + 4 + len(v.encode()) + 1
    if "/" in typ:
        return _message_end
    raise ValueError(f"no CDR size for field type {typ!r}")


def _elements_step(typ: str) -> Callable[[Sequence[Any], int], int]:
    size = _PRIMITIVE_SIZES.get(typ)
    if size is not None:  # Fast CDR aligns a primitive array only when it has elements
        return lambda values, pos: _align(pos, size) + size * len(values) if len(values) else pos
    element = _element_step(typ)

    def end(values: Sequence[Any], pos: int) -> int:
        for value in values:
            pos = element(value, pos)
        return pos
    return end
