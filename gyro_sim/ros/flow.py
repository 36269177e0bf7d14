"""Lossless flow control over rclpy: the bookkeeping of :mod:`gyro_sim.flow_control`, wired to a node.

:class:`Acker` (a subscriber's acknowledgements) publishes what its
:class:`~gyro_sim.flow_control.counter.AckCounter` decides, from a wall-clock timer;
:class:`AckTracker` (the simulator's and the player's side) feeds the acks on
``gyro/ack`` (in the node's namespace) to an :class:`~gyro_sim.flow_control.ledger.AckLedger` and lets it read
the node's graph (:class:`NodeGraph`).  :func:`subscribe_draining` takes a burst of
samples per executor wait.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import Header

from gyro_sim.flow_control.counter import AckCounter
from gyro_sim.flow_control.ledger import REPORT_AFTER_S, AckLedger
from gyro_sim.flow_control.protocol import ACK_TOPIC, ack_frame_id, qualified_name
from gyro_sim.ros import internals
from gyro_sim.ros.qos import ACK_QOS
from gyro_sim.stamps import stamp_ns, to_time

__all__ = ["Acker", "AckTracker", "NodeGraph", "subscribe_draining", "DRAIN_LIMIT", "UNKNOWN_NODE"]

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


class NodeGraph:
    """An rclpy node's graph as the flow control reads it (:class:`gyro_sim.flow_control.adapter.Graph`).

    ``writers``: our own publisher on each topic whose matched subscriptions are asked for
    (a writer made later is added to it)."""

    def __init__(self, node: Node, writers: Optional[Mapping[str, Any]] = None):
        self._node = node
        self.writers: Dict[str, Any] = dict(writers or {})

    def publishers(self, topic: str) -> List[Optional[str]]:
        return [None if info.node_name == UNKNOWN_NODE else qualified_name(info.node_namespace, info.node_name)
                for info in self._node.get_publishers_info_by_topic(topic)]

    def subscribers(self, topic: str) -> List[str]:
        return [qualified_name(info.node_namespace, info.node_name)
                for info in self._node.get_subscriptions_info_by_topic(topic)]

    def matched(self, topic: str) -> int:
        return self.writers[topic].get_subscription_count()


class Acker:
    """The subscriber's side: call :meth:`processed` after handling each sample.

    Acks go out as :class:`~gyro_sim.flow_control.counter.AckCounter` decides: every
    ``every`` samples and, from a wall-clock timer, whenever a processed sample has not been
    acked yet.  ``ready()`` says whether the subscriptions whose samples are acknowledged
    have matched a publisher; each time they match a new one, the acker says "ready".
    """

    def __init__(self, node: Node, every: int = 25, flush_period_s: float = 0.02,
                 ready: Optional[Callable[[], Sequence[int]]] = None):
        """``ready()``: the publisher count of each acknowledged subscription (None: always ready)."""
        self._pub = node.create_publisher(Header, ACK_TOPIC, ACK_QOS)
        self._name = node.get_fully_qualified_name()
        self._counter = AckCounter(every)
        self._ready = ready
        # A wall-clock timer: acks must flow even when sim time stands still.
        self._timer = node.create_timer(flush_period_s, self._flush, clock=Clock(clock_type=ClockType.STEADY_TIME))

    @property
    def count(self) -> int:
        """Samples processed in this run (since the stamps last went back)."""
        return self._counter.count

    def processed(self, t_ns: int, count: Optional[int] = None) -> None:
        """The sample stamped ``t_ns`` is handled (:meth:`AckCounter.processed`)."""
        if self._counter.processed(t_ns, count):
            self._flush()

    def _flush(self) -> None:
        due = self._counter.due(None if self._ready is None else self._ready())
        if due is not None:
            msg = Header()
            msg.frame_id = ack_frame_id(self._name, due[1])
            to_time(due[0], msg.stamp)
            self._pub.publish(msg)


class AckTracker(AckLedger):
    """The simulator's side (:class:`~gyro_sim.flow_control.ledger.AckLedger`), fed from ``gyro/ack``
    on ``node``, reading ``graph`` (the node's, by default) and logging to the node's logger."""

    def __init__(self, node: Node, dt_ns: Optional[float] = None, graph_period_s: float = 0.1,
                 absent_grace_s: float = 1.0, timeout_s: float = 0.0, report_after_s: float = REPORT_AFTER_S,
                 graph: Optional[NodeGraph] = None):
        super().__init__(graph or NodeGraph(node), node.get_logger(), time.monotonic_ns, dt_ns=dt_ns,
                         graph_period_s=graph_period_s, absent_grace_s=absent_grace_s, timeout_s=timeout_s,
                         report_after_s=report_after_s, ack_topic=node.resolve_topic_name(ACK_TOPIC))
        # the instrument's own gyro/ack: in a namespace, that instrument's acknowledgers only
        node.create_subscription(Header, ACK_TOPIC, self._on_ack_msg, ACK_QOS)

    def _on_ack_msg(self, msg: Header) -> None:
        self.on_ack(msg.frame_id, stamp_ns(msg.stamp))
