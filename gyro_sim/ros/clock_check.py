"""One ``/clock`` per graph: a simulator that publishes it says so, once, when it finds another publisher.

Several instruments may share one graph, each under its own namespace
(:mod:`gyro_sim.topics`), but ``/clock`` is global: one simulator publishes
it, the others run with ``publish_clock: false`` and keep their samples' own
stamps.  Two clocks interleave two instruments' times on ``/clock`` and every
node on sim time sees its clock jump; the simulator cannot tell which one is
meant, so it goes on and warns, once, naming the other publisher(s).
"""

from __future__ import annotations

import time
from typing import Any, List

from gyro_sim.ros.flow import NodeGraph
from gyro_sim.topics import CLOCK

__all__ = ["ClockCheck", "CHECK_PERIOD_S", "other_clock_publishers"]

#: How often the graph is asked for /clock's publishers, wall s.
CHECK_PERIOD_S = 1.0


def other_clock_publishers(publishers: List[Any], own: str) -> List[str]:
    """The publishers of /clock on the graph (node names, None while unknown) other than ``own``,
    sorted; one named ``own`` appears once per writer, so a second writer of the same name counts too."""
    names = [n for n in publishers if n is not None]
    others = sorted(n for n in names if n != own)
    if names.count(own) > 1:  # a second node of the same name (another simulator in the same namespace)
        others.append(own)
    return others


class ClockCheck:
    """Call :meth:`poll` often; it looks at the graph every :data:`CHECK_PERIOD_S` and warns once."""

    def __init__(self, node: Any, graph: NodeGraph, period_s: float = CHECK_PERIOD_S):
        self._node, self._graph, self._period_s = node, graph, period_s
        self._own = node.get_fully_qualified_name()
        self._next_s = time.monotonic()
        #: whom it warned about (empty: nobody yet)
        self.warned: List[str] = []

    def poll(self) -> None:
        now = time.monotonic()
        if self.warned or now < self._next_s:
            return
        self._next_s = now + self._period_s
        others = other_clock_publishers(self._graph.publishers(CLOCK.name), self._own)
        if others:
            self.warned = others
            self._node.get_logger().warning(
                f"another {CLOCK.name} publisher is on the graph: {', '.join(others)}; give every simulator but "
                "one publish_clock:=false (each instrument keeps its samples' own stamps)")
