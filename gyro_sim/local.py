"""Direct delivery between nodes that share one process (``gyro_stack``).

rclpy has no intra-process communication: nodes in one process that talk
over DDS still serialize every message, hand it to the middleware and take
it back, one executor callback per delivery, all on one core.  A
:class:`LocalBus` does for them what rclcpp's intra-process manager does:
a publisher made through the bus sends every message over DDS as usual (so
``ros2 topic echo``, PlotJuggler, Foxglove and a second recorder see the
same topics) and hands it, in the same call, to the in-process listeners:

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
(:mod:`gyro_sim.flow`).
"""

from __future__ import annotations

import functools
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

__all__ = ["LocalBus", "LocalPublisher", "publisher_factory", "serialize", "cdr_size"]

MessageCallback = Callable[[Any], None]
SerializedCallback = Callable[[str, bytes], None]


#: XCDR1 primitive sizes (= their alignment), by rosidl type name
_PRIMITIVE_SIZES = {"boolean": 1, "octet": 1, "char": 1, "uint8": 1, "int8": 1, "int16": 2, "uint16": 2,
                    "int32": 4, "uint32": 4, "float": 4, "int64": 8, "uint64": 8, "double": 8}


def serialize(msg: Any) -> bytes:
    """``msg`` as the CDR bytes a DDS subscription would take.

    ``rclpy.serialization.serialize_message`` returns rmw_fastrtps' size
    *estimate* of the buffer, which can exceed what it serialized (a
    JointState by 4 bytes, a Bool by 3): readers that check the size, like
    rosbags, refuse such a message.  The serialization itself is the front
    :func:`cdr_size` bytes.
    """
    from rclpy.serialization import serialize_message

    return serialize_message(msg)[:cdr_size(msg)]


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
            self._pub.publish(data)  # rclpy publishes bytes as they are: one serialization in all
            if self._latched:
                # what DDS's transient local does for a late subscriber; depth 1 (flow.LATCHED_QOS)
                self._bus._latched[self.topic_name] = (msg, data)
            for callback in serialized:
                callback(self.topic_name, data)  # recorded before what the listeners make of it
        else:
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
