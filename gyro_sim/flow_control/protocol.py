"""The acknowledgement's wire format: ``frame_id`` = ``NAME|COUNT`` (see the package)."""

from __future__ import annotations

from typing import Optional, Tuple

from gyro_sim.topics import ACK

__all__ = ["ACK_TOPIC", "COUNT_SEP", "ack_frame_id", "parse_ack_frame_id", "qualified_name"]

ACK_TOPIC = ACK.name
#: Separates the acknowledger's name from its count in an ack's ``frame_id``.
COUNT_SEP = "|"


def ack_frame_id(name: str, count: int) -> str:
    """An ack's ``frame_id``: ``NAME|COUNT``."""
    return f"{name}{COUNT_SEP}{count}"


def parse_ack_frame_id(frame_id: str) -> Tuple[str, Optional[int]]:
    """``(name, count)`` of an ack; count None for the bare-name format (no count)."""
    name, sep, tail = frame_id.rpartition(COUNT_SEP)
    if sep and tail.isdigit():
        return name, int(tail)
    return frame_id, None


def qualified_name(namespace: str, name: str) -> str:
    """A node's fully qualified name, as its acks carry it (``/`` + name in the root namespace)."""
    return f"{namespace.rstrip('/')}/{name}"
