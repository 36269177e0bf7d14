"""The QoS profiles of :mod:`gyro_sim.topics`' kinds, chosen on purpose.

* ``data``: every per-sample topic; reliable, keep last :data:`~gyro_sim.topics.DATA_DEPTH`
  (deeper than the largest ``ack_window``, see :mod:`gyro_sim.flow_control`);
* ``latched``: configuration and verdict flag; transient local, depth 1, so a
  late subscriber still gets the last one;
* ``ack``: the flow-control acknowledgements;
* ``status``: diagnostics and markers, as ROS tools expect them (depth 10).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from gyro_sim.topics import ACK_KIND, DATA, DATA_DEPTH, LATCHED, STATUS, Topic

__all__ = ["DATA_QOS", "LATCHED_QOS", "ACK_QOS", "STATUS_QOS", "profile"]

DATA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DATA_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
ACK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)

_PROFILES = {DATA: DATA_QOS, LATCHED: LATCHED_QOS, ACK_KIND: ACK_QOS, STATUS: STATUS_QOS}


def profile(topic: Topic) -> QoSProfile:
    """The profile a publisher of ``topic`` offers (and a subscriber of it requests)."""
    return _PROFILES[topic.qos]
