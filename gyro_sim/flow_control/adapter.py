"""What the flow control needs from its surroundings: the graph and a log, as plain values.

:class:`gyro_sim.ros.flow.NodeGraph` is the graph of an rclpy node, and an rclpy
logger is a :class:`Log`; the tests pass plain objects.
"""

from __future__ import annotations

from typing import List, Optional, Protocol

__all__ = ["Graph", "Log"]


class Graph(Protocol):
    """The ROS graph as the flow control reads it; names are fully qualified node names."""

    def publishers(self, topic: str) -> List[Optional[str]]:
        """The node of each publisher on ``topic``; None for one whose node name is not discovered yet."""

    def subscribers(self, topic: str) -> List[str]:
        """The node of each subscription the graph lists on ``topic`` (one entry per subscription)."""

    def matched(self, topic: str) -> int:
        """How many subscriptions our own writer on ``topic`` has matched."""


class Log(Protocol):
    """Where the flow control says what it does (an rclpy logger is one)."""

    def info(self, message: str) -> object: ...

    def warning(self, message: str) -> object: ...
