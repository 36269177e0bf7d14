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
