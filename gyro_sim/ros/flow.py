"""Lossless flow control between the simulator and its subscribers.

DDS acknowledgement is not delivery: a reliable writer's samples are acked
once they sit in the reader's cache, long before a Python callback has
taken them, and a keep-last cache overwrites what was not taken in time.
So the subscribers that must see every sample (the monitor and the
recorder) say what they have *processed*, and the simulator never runs
more than ``ack_window`` samples ahead of the slowest of them.  Because the
window is smaller than the topics' queue depth (:data:`gyro_sim.topics.DATA_DEPTH`), no
sample can be overwritten in any acknowledging subscriber's queue.

Protocol, topic ``/gyro/ack`` (std_msgs/Header, reliable, volatile):
``frame_id`` is the acknowledging node's fully qualified name and ``stamp``
the sim time of the last sample it has completely handled.  The simulator
waits for every node that has a publisher on ``/gyro/ack`` when the run
starts (``wait_for_ackers`` holds the start until enough are there), so a
monitor that is still starting holds the simulator back instead of missing
samples; one that joins a run under way is waited for from its first
acknowledgement on.
Tools that do not acknowledge (``ros2 topic echo``, PlotJuggler, Foxglove)
do not slow the simulator and see whatever their queues keep.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Dict, Optional

from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import Header

from gyro_sim.ros import internals
from gyro_sim.ros.qos import ACK_QOS
from gyro_sim.stamps import stamp_ns, to_time
from gyro_sim.topics import ACK

__all__ = ["ACK_TOPIC", "Acker", "AckTracker", "stamp_ns", "to_time", "subscribe_draining", "DRAIN_LIMIT"]

ACK_TOPIC = ACK.name

#: What the graph reports for a publisher whose participant's node names are not
#: discovered yet (rmw's placeholder); its acks would carry the real name.
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


#: Messages one callback may take from its subscription's queue at most (see :func:`subscribe_draining`).
DRAIN_LIMIT = 200


def subscribe_draining(node: Node, msg_type: Any, topic: str, callback: Callable[[Any, Any], None],
                       qos: QoSProfile, raw: bool = False) -> Any:
    """``node.create_subscription`` whose callback, after each message, also takes what is already
    queued on the subscription (up to :data:`DRAIN_LIMIT`) and hands each to ``callback(msg, info)``.

    An executor builds a wait set for every message it takes, which costs far more than the take
    (about half of a busy subscriber's time here); a per-sample stream arrives in bursts (the
    simulator publishes up to ``ack_window`` ahead), so one wait can serve many messages.  Order
    is kept: it is the one queue, taken front first, as the executor takes it (``take_message``).
    """
    sub = None

    def on_message(msg: Any, info: Any) -> None:
        callback(msg, info)
        for _ in range(DRAIN_LIMIT):
            taken = internals.take_message(sub)
            if taken is None:
                return
            callback(*taken)

    sub = node.create_subscription(msg_type, topic, on_message, qos, raw=raw)
    return sub


class Acker:
    """The subscriber's side: call :meth:`processed` after handling each sample.

    Acks go out every ``every`` samples and, from a timer, whenever a
    processed sample has not been acked yet (so the last ones of a run are
    acked too).
    """

    def __init__(self, node: Node, every: int = 25, flush_period_s: float = 0.02):
        self._node = node
        self._pub = node.create_publisher(Header, ACK_TOPIC, ACK_QOS)
        self._name = node.get_fully_qualified_name()
        self._every = every
        self._pending = 0
        self._last_ns: Optional[int] = None
        # A wall-clock timer: acks must flow even when sim time stands still.
        from rclpy.clock import Clock, ClockType

        self._timer = node.create_timer(flush_period_s, self._flush, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def processed(self, t_ns: int) -> None:
        self._last_ns = t_ns
        self._pending += 1
        if self._pending >= self._every:
            self._flush()

    def _flush(self) -> None:
        if self._pending == 0 or self._last_ns is None:
            return
        msg = Header()
        msg.frame_id = self._name
        to_time(self._last_ns, msg.stamp)
        self._pub.publish(msg)
        self._pending = 0


class AckTracker:
    """The simulator's side: how far the slowest acknowledging subscriber is."""

    def __init__(self, node: Node, graph_period_s: float = 0.1, absent_grace_s: float = 1.0):
        self._node = node
        self._acked: Dict[str, int] = {}
        self._expected: frozenset = frozenset()
        self._founding: Optional[frozenset] = None
        self._last_seen_ns: Dict[str, int] = {}
        self._graph_period_ns = int(graph_period_s * 1e9)
        self._absent_grace_ns = int(absent_grace_s * 1e9)
        self._graph_checked_ns = -self._graph_period_ns
        node.create_subscription(Header, ACK_TOPIC, self._on_ack, ACK_QOS)

    def _on_ack(self, msg: Header) -> None:
        self._acked[msg.frame_id] = stamp_ns(msg.stamp)
        self._last_seen_ns[msg.frame_id] = time.monotonic_ns()

    def ackers(self) -> frozenset:
        """Fully qualified names of the nodes that publish on /gyro/ack (graph cached briefly).

        A node stays expected until it has been missing from the graph (and
        silent) for ``absent_grace_s``: graph queries can miss a participant
        for a moment, and dropping a live acknowledger would let the
        simulator run past it.
        """
        now = time.monotonic_ns()
        if now - self._graph_checked_ns >= self._graph_period_ns:
            for info in self._node.get_publishers_info_by_topic(ACK_TOPIC):
                if info.node_name == UNKNOWN_NODE:
                    continue  # discovered before its node's name: not an acknowledger we can match yet
                ns = info.node_namespace.rstrip("/")
                self._last_seen_ns[f"{ns}/{info.node_name}"] = now
            expected = frozenset(n for n, t in self._last_seen_ns.items() if now - t <= self._absent_grace_ns)
            if expected != self._expected:
                self._node.get_logger().info(
                    "acknowledging subscribers: " + (", ".join(sorted(expected)) or "none"))
            self._expected = expected
            self._graph_checked_ns = now
        return self._expected

    def begin(self) -> None:
        """The run starts now: the acknowledgers on the graph now are waited for from the first sample.

        One that appears later (a monitor or recorder started late) has missed
        the start anyway; it is waited for from its first acknowledgement on,
        instead of stalling the run for samples it never got.
        """
        self._founding = self.ackers()

    def slowest_ns(self, published_ns: int) -> Optional[int]:
        """The least stamp acked by every acker (None when there is no acker).

        An ack later than what was published comes from an earlier run (a
        restarted simulator) and counts as nothing acked yet.
        """
        ackers = self.ackers()
        if not ackers:
            return None
        # before begin(), every acknowledger on the graph is waited for
        founding = ackers if self._founding is None else self._founding
        least = published_ns
        for name in ackers:
            t = self._acked.get(name)
            if t is None or t > published_ns:
                if name not in founding:
                    continue  # a late joiner: not waited for before it acknowledges
                t = 0
            least = min(least, t)
        return least

    def forget(self) -> None:
        self._acked.clear()
