"""Direct delivery between nodes that share one process (``gyro_stack``).

rclpy has no intra-process communication: nodes in one process that talk
over DDS still serialize every message, hand it to the middleware and take
it back, one executor callback per delivery, all on one core.  A
:class:`LocalBus` does for them what rclcpp's intra-process manager does:
a publisher made through the bus sends every message over DDS as usual (so
``ros2 topic echo``, PlotJuggler, Foxglove and a second recorder see the
same topics) and hands it, in the same call, to the in-process listeners.
A message of a volatile topic that no DDS subscription has matched yet is
not handed to DDS at all: DDS would send it to no one, since a subscription
of a volatile topic that matches later gets only what is written after it
(that hand-over was a fifth of ``gyro_stack``'s CPU time in a run without a
bag and without outside subscribers).  The bus's listeners are:

* :meth:`LocalBus.subscribe`: a callback that gets the message object, as a
  DDS subscription callback would (it must not keep the object: the
  simulator reuses its messages);
* :meth:`LocalBus.subscribe_serialized`: a callback that gets every bus
  topic's CDR bytes, serialized once and published as they are (a
  recorder).

A listener that subscribes late gets the last message of each latched
(transient local) topic at once, as a DDS subscription would.

Delivery is synchronous, so nothing can be lost or fall behind between the
nodes on the bus and no flow control is needed among them; subscribers in
other processes are flow-controlled by ``/gyro/ack`` as before
(:mod:`gyro_sim.flow_control`).
"""

from __future__ import annotations

import functools
from typing import Any, Callable, Dict, List, Optional, Tuple

from gyro_sim.ros.internals import serialize

__all__ = ["LocalBus", "LocalPublisher", "publisher_factory"]

MessageCallback = Callable[[Any], None]
SerializedCallback = Callable[[str, bytes], None]


class LocalPublisher:
    """An rclpy publisher that also delivers to the :class:`LocalBus` it was made by."""

    def __init__(self, bus: "LocalBus", publisher: Any, latched: bool):
        self._bus = bus
        self._pub = publisher
        self._latched = latched
        self.topic_name: str = publisher.topic_name
        self.msg_type = publisher.msg_type

    def publish(self, msg: Any) -> None:
        serialized = self._bus._serialized
        if serialized or self._latched:
            data = serialize(msg)
            if self._latched or self._pub.get_subscription_count():
                self._pub.publish(data)  # rclpy publishes bytes as they are: one serialization in all
            if self._latched:
                # what DDS's transient local does for a late subscriber; depth 1 (flow.LATCHED_QOS)
                self._bus._latched[self.topic_name] = (msg, data)
            for callback in serialized:
                callback(self.topic_name, data)  # recorded before what the listeners make of it
        elif self._pub.get_subscription_count():
            self._pub.publish(msg)
        for callback in self._bus._listeners.get(self.topic_name, ()):
            callback(msg)

    def get_subscription_count(self) -> int:
        return self._pub.get_subscription_count()

    def wait_for_all_acked(self, timeout: Any) -> bool:
        return self._pub.wait_for_all_acked(timeout)


def publisher_factory(node: Any, bus: "Optional[LocalBus]") -> Callable[..., Any]:
    """``create(msg_type, topic, qos)`` for ``node``: its own ``create_publisher``, or,
    with a ``bus``, one whose publishers deliver to the bus too."""
    if bus is None:
        return node.create_publisher
    return functools.partial(bus.create_publisher, node)


class LocalBus:
    """The in-process topics of one process's nodes (see the module's docstring)."""

    def __init__(self) -> None:
        self._listeners: Dict[str, List[MessageCallback]] = {}
        self._serialized: List[SerializedCallback] = []
        self._types: Dict[str, Any] = {}
        self._latched: Dict[str, Tuple[Any, bytes]] = {}

    def create_publisher(self, node: Any, msg_type: Any, topic: str, qos: Any) -> LocalPublisher:
        """``node.create_publisher(msg_type, topic, qos)``, delivering to this bus too."""
        from rclpy.qos import DurabilityPolicy

        rclpy_pub = node.create_publisher(msg_type, topic, qos)
        latched = rclpy_pub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        pub = LocalPublisher(self, rclpy_pub, latched)
        known = self._types.setdefault(pub.topic_name, msg_type)
        if known is not msg_type:
            raise ValueError(f"{pub.topic_name}: published as {known.__name__} and as {msg_type.__name__}")
        return pub

    def subscribe(self, node: Any, topic: str, callback: MessageCallback) -> None:
        """``callback(msg)`` for every message published on ``topic`` through this bus;
        ``topic`` is resolved (expanded and remapped) as ``node`` would resolve it."""
        topic = node.resolve_topic_name(topic)
        self._listeners.setdefault(topic, []).append(callback)
        if topic in self._latched:
            callback(self._latched[topic][0])

    def subscribe_serialized(self, callback: SerializedCallback) -> None:
        """``callback(topic, data)`` for every message published through this bus."""
        self._serialized.append(callback)
        for topic, (_msg, data) in list(self._latched.items()):
            callback(topic, data)

    def msg_type(self, topic: str) -> Any:
        """The message class published on ``topic`` through this bus."""
        return self._types[topic]

    def carries(self, topic: str) -> bool:
        """Whether a publisher of this bus publishes ``topic`` (fully qualified name)."""
        return topic in self._types
