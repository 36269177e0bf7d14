"""Every topic of the stack in one table: name, type, QoS, publisher, meaning.

The names an instrument owns are relative (``gyro/gimbal``): a node started in
a namespace (``--ros-args -r __ns:=/esg1``) has them there (``/esg1/gyro/gimbal``),
as ROS 2 resolves them, so several instruments share one graph.  ``/clock`` and
``/diagnostics`` stay global, as ROS conventions have them.  :func:`resolve`
expands a name in a namespace as rcl does (remapping aside), and
:func:`instrument_namespaces` finds the instruments among a bag's topic names.

Pure Python.  The nodes take their names and QoS from here
(:mod:`gyro_sim.ros.qos` turns a :class:`Qos` kind into an rclpy profile),
the recorder its pre-subscriptions and the topics it acknowledges over,
replay its per-sample topics, and the README its topic table
(:mod:`gyro_sim.app.docs`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Iterable, List, Optional, Tuple

__all__ = [
    "DATA_DEPTH",
    "MAX_ACK_WINDOW",
    "Topic",
    "TOPICS",
    "BY_NAME",
    "CLOCK",
    "GIMBAL",
    "GIMBAL_TRUTH",
    "SPIN_AXIS",
    "CONFIG",
    "ACK",
    "CONE_ANGLE",
    "CONE_ANGLE_MEAN",
    "CONVERGED",
    "DIAGNOSTICS",
    "MARKERS",
    "PER_SAMPLE",
    "PRESUBSCRIBED",
    "QOS_TEXT",
    "GYRO_PREFIX",
    "full_name",
    "namespace_of",
    "instrument_namespaces",
    "status_name",
]

#: Queue depth of every per-sample topic.
DATA_DEPTH = 1000
#: The largest ``ack_window``: it must stay below the queue depth, so that a
#: subscriber that acknowledges can never have a sample overwritten in its queue.
MAX_ACK_WINDOW = DATA_DEPTH - 100

#: What every topic an instrument owns starts with (relative: under the nodes' namespace).
GYRO_PREFIX = "gyro/"

#: QoS kinds (see :mod:`gyro_sim.ros.qos` for the profiles)
DATA, LATCHED, ACK_KIND, STATUS = "data", "latched", "ack", "status"

#: How the README describes each kind.
QOS_TEXT = {
    DATA: f"reliable, volatile, depth {DATA_DEPTH}",
    LATCHED: "reliable, transient local",
    ACK_KIND: "reliable, volatile",
    STATUS: "reliable, depth 10",
}


@dataclass(frozen=True)
class Topic:
    name: str
    #: ROS type name, ``pkg/msg/Name``
    type: str
    #: QoS kind: ``data`` (per sample), ``latched``, ``ack`` or ``status``
    qos: str
    #: the nodes that publish it
    publishers: Tuple[str, ...]
    #: what it carries, for the README
    description: str
    #: one message per simulator sample: what the acknowledging recorder
    #: counts, and what replay paces by
    per_sample: bool = False
    #: published only in some configurations (the README's live-graph test runs one that has it)
    optional: bool = False

    @property
    def qos_text(self) -> str:
        return QOS_TEXT[self.qos]


CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", DATA, ("gyro_sim",),
              "sim time; one simulator per graph publishes it (`publish_clock`)", per_sample=True)
GIMBAL = Topic("gyro/gimbal", "sensor_msgs/msg/JointState", DATA, ("gyro_sim",),
               "`alpha1, alpha2` (gyrocompass: `alpha, beta`): the measured angles, position rad, velocity rad/s "
               "(empty with `publish_velocity: false`); a dropped sample is not published", per_sample=True)
GIMBAL_TRUTH = Topic("gyro/gimbal_truth", "sensor_msgs/msg/JointState", DATA, ("gyro_sim",),
                     "only while a sensor term is on: the true angles and rates of every sample, same stamps "
                     "as `gyro/gimbal`", per_sample=True, optional=True)
SPIN_AXIS = Topic("gyro/spin_axis", "geometry_msgs/msg/Vector3Stamped", DATA, ("gyro_sim",),
                  "unit spin axis; frame `earth` (gyroscope) or `enu` (gyrocompass)", per_sample=True)
CONFIG = Topic("gyro/config", "std_msgs/msg/String", LATCHED, ("gyro_sim",),
               "YAML of the full parameter set, itself a ROS params file")
ACK = Topic("gyro/ack", "std_msgs/msg/Header", ACK_KIND, ("gyro_monitor", "gyro_record"),
            "flow control: stamp = last sample fully handled, frame_id = `node|count` (samples processed "
            "this run; `node|0` at stamp 0: ready)")
CONE_ANGLE = Topic("gyro/cone_angle", "std_msgs/msg/Float64", DATA, ("gyro_monitor",),
                   "instantaneous rho, rad (gyrocompass: distance to the attractor)")
CONE_ANGLE_MEAN = Topic("gyro/cone_angle_mean", "std_msgs/msg/Float64", DATA, ("gyro_monitor",),
                        "rho averaged over the last complete revolution, rad")
CONVERGED = Topic("gyro/converged", "std_msgs/msg/Bool", LATCHED, ("gyro_monitor",), "the convergence flag")
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", STATUS, ("gyro_monitor", "gyro_record"),
                    "verdict as level + message; key/values in degrees; recorder counts; each status named by its node "
                    "(`gyro_monitor`, `gyro_record`; in a namespace the fully qualified name, `/esg1/gyro_monitor`)")
MARKERS = Topic("gyro/markers", "visualization_msgs/msg/MarkerArray", STATUS, ("gyro_monitor",),
                "spin axis, Earth axis, predicted cones (frame `earth`)")

TOPICS: Tuple[Topic, ...] = (CLOCK, GIMBAL, GIMBAL_TRUTH, SPIN_AXIS, CONFIG, ACK, CONE_ANGLE, CONE_ANGLE_MEAN,
                             CONVERGED, DIAGNOSTICS, MARKERS)
BY_NAME: Dict[str, Topic] = {t.name: t for t in TOPICS}

#: The simulator's per-sample topics (as the table names them: relative but /clock).
PER_SAMPLE: Tuple[str, ...] = tuple(t.name for t in TOPICS if t.per_sample)
#: Volatile topics of known type the recorder subscribes to before their publisher
#: exists, so that a simulator or monitor started after it loses no early message.
#: (Latched topics wait for their publisher: a transient-local reader would not
#: match a volatile writer.)
PRESUBSCRIBED: Dict[str, str] = {t.name: t.type for t in TOPICS if t.qos == DATA}


def full_name(name: str, namespace: str = "/") -> str:
    """``name`` as a node in ``namespace`` resolves it (no remapping): a global name stays,
    a relative one goes under the namespace (``gyro/gimbal`` in ``/esg1``: ``/esg1/gyro/gimbal``)."""
    if name.startswith("/"):
        return name
    return namespace.rstrip("/") + "/" + name


def namespace_of(topic: str, relative: str) -> Optional[str]:
    """The namespace in which ``relative`` resolves to the fully qualified ``topic`` (None: in none)."""
    if topic == "/" + relative:
        return "/"
    if topic.endswith("/" + relative):
        return topic[:-len(relative) - 1]
    return None


def instrument_namespaces(topic_names: Iterable[str]) -> List[str]:
    """The namespaces of the instruments among ``topic_names`` (fully qualified): one per
    ``gyro/gimbal`` or ``gyro/config`` topic, sorted."""
    found = set()
    for name in topic_names:
        for own in (GIMBAL.name, CONFIG.name):
            ns = namespace_of(name, own)
            if ns is not None:
                found.add(ns)
    return sorted(found)


def status_name(namespace: str, node: str) -> str:
    """The name of a node's ``/diagnostics`` status: its name in the root namespace (as
    always), else its fully qualified name (``/esg1/gyro_monitor``), so that two instruments'
    statuses are told apart."""
    return node if namespace in ("", "/") else namespace.rstrip("/") + "/" + node
