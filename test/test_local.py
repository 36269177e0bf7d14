"""gyro_sim.ros.local's serialization: the bytes a DDS subscription takes, byte count for byte count.

The example bags were recorded over DDS (gyro_record's raw subscriptions), so
their messages are what rmw_fastrtps puts on the wire; each is decoded with
rclpy, serialized again by :func:`gyro_sim.ros.internals.serialize`, and must come back
at the same size, accepted by rosbags' size-checking decoder, and equal.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest
from support import wait_until

from gyro_sim.ros.cdr import cdr_size
from gyro_sim.ros.internals import serialize
from gyro_sim.ros.messages import message_class

BAGS = sorted(p.parent for p in (Path(__file__).resolve().parent.parent / "bags").glob("*/metadata.yaml"))
PER_TOPIC = 200


@pytest.mark.parametrize("bag", BAGS, ids=[b.name for b in BAGS])
def test_serialize_gives_what_dds_delivered(bag):
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.highlevel import AnyReader

    seen, estimated_over = Counter(), Counter()
    with AnyReader([bag]) as reader:
        for conn, _t, raw in reader.messages():
            if seen[conn.topic] >= PER_TOPIC:
                continue
            seen[conn.topic] += 1
            cls = message_class(conn.msgtype)
            msg = deserialize_message(raw, cls)
            data = serialize(msg)
            assert len(data) == cdr_size(msg) == len(raw), (conn.topic, len(data), len(raw))
            reader.deserialize(data, conn.msgtype)  # rosbags refuses a size mismatch
            assert deserialize_message(data, cls) == msg
            estimated_over[conn.msgtype] += len(serialize_message(msg)) > len(raw)
    assert {"/clock", "/gyro/gimbal", "/gyro/spin_axis", "/gyro/cone_angle", "/gyro/config"} <= set(seen)
    # what serialize() is for: rclpy's own serialize_message overshoots for some types
    assert estimated_over["sensor_msgs/msg/JointState"] > 0


def test_a_field_type_without_a_cdr_size_is_refused_by_name():
    class Wide:  # no message of this stack has a wstring; the size walk says so instead of guessing
        @staticmethod
        def get_fields_and_field_types():
            return {"text": "wstring"}

        text = "x"

    with pytest.raises(ValueError, match="'wstring'"):
        cdr_size(Wide())


def test_sizes_of_messages_whose_fields_start_anywhere():
    """Strings of every length before nested fixed-size messages (a Marker's Pose of doubles, its
    Points, a Header's Time): each fixed part starts at every offset modulo 8, and each size is
    the one rosbags' decoder (which refuses a wrong size) and rclpy take back."""
    import random

    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import Point
    from rclpy.serialization import deserialize_message
    from rosbags.typesys import Stores, get_typestore
    from visualization_msgs.msg import Marker, MarkerArray

    store = get_typestore(Stores.ROS2_JAZZY)
    rng = random.Random(5)

    def text(n):
        return "x" * rng.randint(0, n)

    for _ in range(200):
        markers = MarkerArray(markers=[Marker(ns=text(9), text=text(5), points=[Point(x=1.0)] * rng.randint(0, 3))
                                       for _ in range(rng.randint(0, 3))])
        for m in markers.markers:
            m.header.frame_id = text(7)
        diag = DiagnosticArray(status=[
            DiagnosticStatus(name=text(6), level=bytes([rng.randint(0, 3)]),
                             values=[KeyValue(key=text(6), value=text(11)) for _ in range(rng.randint(0, 4))])
            for _ in range(rng.randint(0, 3))])
        for msg, msgtype in ((markers, "visualization_msgs/msg/MarkerArray"),
                             (diag, "diagnostic_msgs/msg/DiagnosticArray")):
            data = serialize(msg)
            assert len(data) == cdr_size(msg)
            store.deserialize_cdr(data, msgtype)
            assert deserialize_message(data, type(msg)) == msg


class _Counting:
    """A real rclpy publisher, counting what is handed to it."""

    def __init__(self, pub):
        self.pub, self.handed = pub, 0

    def publish(self, msg):
        self.handed += 1
        self.pub.publish(msg)

    def __getattr__(self, name):
        return getattr(self.pub, name)


@pytest.mark.ros
@pytest.mark.parametrize("recorded", [False, True], ids=["no recorder", "a recorder on the bus"])
def test_a_volatile_topic_goes_to_dds_only_once_a_subscription_has_matched(rclpy_node, recorded):
    """The bus's listeners get every message; DDS gets those of a volatile topic only while a DDS
    subscription is matched (which receives them all), and every one of a latched topic."""
    from std_msgs.msg import Float64

    from gyro_sim.ros.local import LocalBus
    from gyro_sim.ros.qos import DATA_QOS, LATCHED_QOS

    bus = LocalBus()
    data = bus.create_publisher(rclpy_node, Float64, "local_test/data", DATA_QOS)
    latched = bus.create_publisher(rclpy_node, Float64, "local_test/latched", LATCHED_QOS)
    data._pub, latched._pub = _Counting(data._pub), _Counting(latched._pub)
    heard, recorded_topics, received = [], [], []
    bus.subscribe(rclpy_node, "local_test/data", lambda m: heard.append(m.data))
    if recorded:
        bus.subscribe_serialized(lambda topic, _data: recorded_topics.append(topic))
    for i in range(5):
        data.publish(Float64(data=float(i)))
        latched.publish(Float64(data=float(i)))
    assert (data._pub.handed, latched._pub.handed) == (0, 5)
    sub = rclpy_node.create_subscription(Float64, "local_test/data", lambda m: received.append(m.data), DATA_QOS)
    wait_until(rclpy_node, lambda: data.get_subscription_count() == 1, 30, "the subscription to match")
    for i in range(5, 10):
        data.publish(Float64(data=float(i)))
    wait_until(rclpy_node, lambda: len(received) == 5, 30, "the matched subscription's five messages")
    assert data._pub.handed == 5 and received == [5.0, 6.0, 7.0, 8.0, 9.0]
    assert heard == [float(i) for i in range(10)]
    assert recorded_topics.count(data.topic_name) == (10 if recorded else 0)
    rclpy_node.destroy_subscription(sub)
