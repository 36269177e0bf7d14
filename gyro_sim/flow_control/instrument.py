"""Flow control per instrument: which acknowledgements reach which simulator, and over which topics.

Several instruments share a graph, each under its own namespace (:mod:`gyro_sim.topics`):
an acknowledger publishes on its own namespace's ``gyro/ack``, and a simulator listens
on its own, so a monitor or recorder in ``/esg1`` holds back ``/esg1``'s simulator
only, never ``/esg2``'s.  What an acknowledgement covers is the instrument's own
per-sample topics: the relative ones of the table, resolved where the acknowledger
is.  ``/clock`` is one message per sample too, but global: with several instruments
it is one simulator's (``publish_clock``), and a recorder that waited for it would
be paced by, and after its end stalled on, another instrument's clock.  So it is
recorded like any topic and counts for nothing here.
"""

from __future__ import annotations

from typing import Callable, FrozenSet, Iterable

__all__ = ["acknowledged_topics", "counts_for_flow_control"]


def counts_for_flow_control(table_name: str) -> bool:
    """Whether a per-sample topic of the table (``gyro/gimbal``, ``/clock``) is one an
    acknowledgement covers: an instrument's own, relative name; no global one."""
    return not table_name.startswith("/")


def acknowledged_topics(per_sample: Iterable[str], resolve: Callable[[str], str]) -> FrozenSet[str]:
    """The fully qualified topics an acknowledger's acks cover: of the table's ``per_sample``
    names, the instrument's own, each as ``resolve`` (the acknowledger's namespace and
    remapping: an rclpy node's ``resolve_topic_name``) makes it."""
    return frozenset(resolve(name) for name in per_sample if counts_for_flow_control(name))
