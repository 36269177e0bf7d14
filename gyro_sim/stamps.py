"""Sim-time stamps as integer nanoseconds, to and from ``builtin_interfaces/Time`` fields (pure)."""

from __future__ import annotations

from typing import Any

__all__ = ["stamp_ns", "to_time"]


def stamp_ns(stamp: Any) -> int:
    """A ``builtin_interfaces/Time`` (anything with ``sec`` and ``nanosec``) as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def to_time(t_ns: int, msg: Any) -> None:
    """Fill a ``builtin_interfaces/Time`` ``msg`` from nanoseconds."""
    msg.sec, msg.nanosec = divmod(int(t_ns), 1_000_000_000)
