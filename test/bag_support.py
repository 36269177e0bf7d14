"""Sample messages for the bag tests, serialized by rosbags (an independent CDR implementation)."""

from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np
from rosbags.typesys import Stores, get_typestore

from gyro_sim.recording import BagWriter, QosProfile

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_T = TYPESTORE.types

DATA_QOS = [QosProfile(history="unknown", depth=0, reliability="reliable", durability="volatile")]
LATCHED_QOS = [QosProfile(history="unknown", depth=0, reliability="reliable", durability="transient_local")]

TOPICS = {
    "/clock": ("rosgraph_msgs/msg/Clock", DATA_QOS),
    "/gyro/gimbal": ("sensor_msgs/msg/JointState", DATA_QOS),
    "/gyro/config": ("std_msgs/msg/String", LATCHED_QOS),
}

DT_NS = 240_000_000_000  # one sample of 360 per sidereal day, roughly (any positive step serves)


def stamp(t_ns: int):
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return _T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)


def clock(t_ns: int) -> bytes:
    return TYPESTORE.serialize_cdr(_T["rosgraph_msgs/msg/Clock"](clock=stamp(t_ns)), "rosgraph_msgs/msg/Clock")


def gimbal(t_ns: int, i: int) -> bytes:
    msg = _T["sensor_msgs/msg/JointState"](
        header=_T["std_msgs/msg/Header"](stamp=stamp(t_ns), frame_id="base"),
        name=["alpha1", "alpha2"],
        position=np.array([0.001 * i, -0.5 + 1e-4 * i]),
        velocity=np.array([1e-3, 2e-3]),
        effort=np.array([], dtype=np.float64),
    )
    return TYPESTORE.serialize_cdr(msg, "sensor_msgs/msg/JointState")


def config(text: str) -> bytes:
    return TYPESTORE.serialize_cdr(_T["std_msgs/msg/String"](data=text), "std_msgs/msg/String")


Record = Tuple[str, bytes, int, int]  # topic, data, log_time_ns, publish_time_ns


def sample_stream(n: int, log0_ns: int = 1_700_000_000_000_000_000) -> List[Record]:
    """A config message, then ``n`` samples on /clock and /gyro/gimbal (stamps i * DT_NS, never zero)."""
    out: List[Record] = [("/gyro/config", config("gyro_sim:\n  m21: 0.1\n"), log0_ns, log0_ns)]
    for i in range(1, n + 1):
        t = i * DT_NS
        log = log0_ns + i * 1_000_000
        out.append(("/clock", clock(t), log, t))
        out.append(("/gyro/gimbal", gimbal(t, i), log + 1000, t))
    return out


def write_bag(path: Path, records: List[Record], **options) -> Dict[str, int]:
    """Write ``records`` with BagWriter; returns the per-topic counts it reports."""
    with BagWriter(path, **options) as w:
        for name, (type_name, qos) in TOPICS.items():
            w.add_topic(name, type_name, qos)
        for topic, data, log, pub in records:
            w.write(topic, data, log, pub)
        counts = w.counts
    return counts


def every_sample_missing(bag: Path, topics, total: int, dt_s: float) -> List[str]:
    """Per topic of ``topics`` whose recorded publish stamps in ``bag`` are not exactly samples
    1..``total`` (stamp ``i * dt_s``), one line: how many it holds and the first difference.
    (A count and an index say more than pytest's diff of a thousand stamps, and take no minutes.)"""
    from gyro_sim.model.stepper import sample_stamp_ns
    from gyro_sim.recording import BagReader

    want = [sample_stamp_ns(i, dt_s) for i in range(1, total + 1)]
    with BagReader(bag) as reader:
        stamps: Dict[str, List[int]] = {t: [] for t in topics}
        for msg in reader.messages(list(topics)):
            stamps[msg.topic].append(msg.publish_time_ns)
    lines = []
    for topic in topics:
        got = sorted(stamps[topic])
        if got != want:
            first = next((i for i, (a, b) in enumerate(zip(got, want)) if a != b), min(len(got), len(want)))
            lines.append(f"{topic}: {len(got)} of {total} samples recorded, first difference at index {first}")
    return lines
