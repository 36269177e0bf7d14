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
``frame_id`` is ``NAME|COUNT``: the acknowledging node's fully qualified
name and how many samples of this run it has processed; ``stamp`` is the
sim time of the last sample it has completely handled.  Before its first
sample an acknowledger says ``NAME|0`` with stamp 0 ("ready") once its
data subscriptions have matched a publisher.  A bare ``NAME`` (no count,
the format before counts) is still accepted for flow control and judged by
its last stamp only; but such an acknowledger never says "ready", so a
simulator that counts it among those present at the start waits for it.

The simulator waits, before the first sample, for ``wait_for_ackers`` of
them, each ready, each reading the per-sample topics and every reader the
graph lists there matched by the simulator's writer (:meth:`AckTracker.ready`):
a volatile writer sends nothing to a reader it has not matched yet, and a
count of matched readers alone (which a non-acknowledging probe inflates)
let an acknowledger miss the first samples and still ack the last one.
One that joins a run under way is waited for from its first
acknowledgement on.

The counts make a lost sample visible: the simulator knows what it
published, so at the end of a run :meth:`AckTracker.short` names every
acknowledger whose count falls short of the samples published (a late
joiner's: of those after the sample published when its first ack came,
from when it is waited for and no sample queued for it can be overwritten;
what it missed before shows in its own gap count).  An acknowledger
that holds the simulator back for ``ack_timeout_s`` without a new ack is
dropped (:meth:`AckTracker.hold`): the run goes on
without it, and its next ack takes it back.

Tools that do not acknowledge (``ros2 topic echo``, PlotJuggler, Foxglove)
do not slow the simulator and see whatever their queues keep.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import Header

from gyro_sim.ros import internals
from gyro_sim.ros.qos import ACK_QOS
from gyro_sim.stamps import stamp_ns, to_time
from gyro_sim.topics import ACK

__all__ = ["ACK_TOPIC", "Acker", "AckTracker", "AckerState", "ack_frame_id", "parse_ack_frame_id", "stamp_ns",
           "to_time", "subscribe_draining", "DRAIN_LIMIT"]

ACK_TOPIC = ACK.name
#: How long an acknowledger may hold the simulator back without a new ack before it is named, s.
REPORT_AFTER_S = 1.0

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


#: Separates the acknowledger's name from its count in an ack's ``frame_id``.
COUNT_SEP = "|"


def ack_frame_id(name: str, count: int) -> str:
    """An ack's ``frame_id``: ``NAME|COUNT``."""
    return f"{name}{COUNT_SEP}{count}"


def parse_ack_frame_id(frame_id: str) -> Tuple[str, Optional[int]]:
    """``(name, count)`` of an ack; count None for the bare-name format (no count)."""
    name, sep, tail = frame_id.rpartition(COUNT_SEP)
    if sep and tail.isdigit():
        return name, int(tail)
    return frame_id, None


class Acker:
    """The subscriber's side: call :meth:`processed` after handling each sample.

    Acks go out every ``every`` samples and, from a timer, whenever a
    processed sample has not been acked yet (so the last ones of a run are
    acked too).  ``ready()`` says whether the subscriptions whose samples
    are acknowledged have matched a publisher; each time they match a new
    one (a simulator started, or restarted), the acker says "ready"
    (count 0, stamp 0), and repeats it until a sample comes, so that a
    simulator waits for it before its first sample (see the module).
    """

    def __init__(self, node: Node, every: int = 25, flush_period_s: float = 0.02,
                 ready: Optional[Callable[[], Sequence[int]]] = None):
        """``ready()``: the publisher count of each acknowledged subscription (None: always ready)."""
        self._node = node
        self._pub = node.create_publisher(Header, ACK_TOPIC, ACK_QOS)
        self._name = node.get_fully_qualified_name()
        self._every = every
        self._pending = 0
        self._last_ns: Optional[int] = None
        #: samples processed in this run (since the stamps last went back)
        self.count = 0
        self._ready = ready
        self._publishers: Tuple[int, ...] = ()
        self._hello = True  # say "ready" (at once when there is nothing to wait for)
        # A wall-clock timer: acks must flow even when sim time stands still.
        from rclpy.clock import Clock, ClockType

        self._timer = node.create_timer(flush_period_s, self._flush, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def processed(self, t_ns: int, count: Optional[int] = None) -> None:
        """The sample stamped ``t_ns`` is handled.  ``count``: how many samples of this run the
        subscriber has processed, if it counts them itself (the recorder: the least over its
        topics); else this acker counts one per new stamp, from 1 again when the stamps go
        back (a restarted simulator)."""
        if count is not None:
            self.count = count
        elif self._last_ns is None or t_ns > self._last_ns:
            self.count += 1
        elif t_ns < self._last_ns:
            self.count = 1
        self._last_ns = t_ns
        self._hello = False
        self._pending += 1
        if self._pending >= self._every:
            self._flush()

    def _send(self, t_ns: int, count: int) -> None:
        msg = Header()
        msg.frame_id = ack_frame_id(self._name, count)
        to_time(t_ns, msg.stamp)
        self._pub.publish(msg)

    def _check_ready(self) -> None:
        if self._ready is None:
            return
        counts = tuple(self._ready())
        if all(n > 0 for n in counts):
            if len(counts) != len(self._publishers) or any(n > m for n, m in zip(counts, self._publishers)):
                self._hello = True  # a publisher matched anew: perhaps a new run
        self._publishers = counts

    def _flush(self) -> None:
        self._check_ready()
        if self._pending == 0 or self._last_ns is None:
            if self._hello and all(n > 0 for n in self._publishers):
                self._send(0, 0)
            return
        self._send(self._last_ns, self.count)
        self._pending = 0


@dataclass
class AckerState:
    """What the simulator knows of one acknowledger."""

    #: the last stamp it acked (None: nothing of this run)
    acked_ns: Optional[int] = None
    #: samples of this run it says it processed (None: bare-name acks)
    count: Optional[int] = None
    #: it said "ready" (or acked a sample of this run)
    ready: bool = False
    #: the sample index and its count at the ack its span starts after (0, 0: waited for from the
    #: start; a late joiner is judged from its first ack at or after ``mark``, see AckTracker._on_ack)
    first: int = 0
    base: int = 0
    #: a late joiner: the sample published when its first ack came (None: not a late joiner)
    mark: Optional[int] = None
    #: a late joiner: ``first`` and ``base`` are set (it has acked sample ``mark`` or later)
    based: bool = False
    #: monotonic ns of its last ack that said something new
    progress_ns: int = 0
    #: monotonic ns since which it holds the simulator back (None: it does not)
    holding_ns: Optional[int] = None
    #: dropped after ack_timeout_s: not waited for until its next ack
    dropped: bool = False
    #: why it was dropped (and when taken back), for the final report
    dropped_why: str = ""


class AckTracker:
    """The simulator's side: how far the slowest acknowledging subscriber is, whom it waits for,
    and who fell short."""

    def __init__(self, node: Node, dt_ns: Optional[float] = None, graph_period_s: float = 0.1,
                 absent_grace_s: float = 1.0, timeout_s: float = 0.0, report_after_s: float = REPORT_AFTER_S):
        """``dt_ns``: the sample period (stamp ``i * dt_ns`` is sample ``i``; needed by :meth:`short`
        and :meth:`hold`'s report, not by :meth:`slowest_ns`); ``timeout_s``: drop an
        acknowledger that holds the run back this long without a new ack (0: never)."""
        self._node = node
        self._dt_ns = float(dt_ns) if dt_ns else 0.0
        self._state: Dict[str, AckerState] = {}
        self._expected: frozenset = frozenset()
        self._founding: Optional[frozenset] = None
        self._last_seen_ns: Dict[str, int] = {}
        self._graph_period_ns = int(graph_period_s * 1e9)
        self._absent_grace_ns = int(absent_grace_s * 1e9)
        self._graph_checked_ns = -self._graph_period_ns
        self._timeout_ns = int(timeout_s * 1e9)
        self._report_after_ns = int(report_after_s * 1e9)
        #: the acknowledgers whose wait was last reported (so it is said once)
        self._reported: frozenset = frozenset()
        #: the last stamp published, as the simulator last said (slowest_ns, hold)
        self._published_ns = 0
        node.create_subscription(Header, ACK_TOPIC, self._on_ack, ACK_QOS)

    def index(self, t_ns: int) -> int:
        """The sample index of stamp ``t_ns``."""
        return int(round(t_ns / self._dt_ns)) if self._dt_ns else 0

    def _on_ack(self, msg: Header) -> None:
        name, count = parse_ack_frame_id(msg.frame_id)
        t_ns = stamp_ns(msg.stamp)
        now = time.monotonic_ns()
        self._last_seen_ns[name] = now
        st = self._state.setdefault(name, AckerState())
        if t_ns == 0:  # "ready": its readers have matched a (new) publisher
            # Its acks, not this, say how far it is: a recorder says it again mid-run when a topic
            # gains a publisher (/gyro/gimbal_truth); an ack from an earlier run counts as nothing
            # anyway (later than what was published, see slowest_ns).
            st.ready, st.progress_ns = True, now
            return
        if st.acked_ns is None and self._dt_ns and self._founding is not None and name not in self._founding:
            # A late joiner: waited for from this ack on.  Until the simulator heard from it, the
            # run was not held for it and may have overwritten samples in its queue, up to the
            # one published now (the mark); after that, never more than ack_window are queued
            # for it.  So it is judged from its first ack of the mark or later.
            st.mark = self.index(self._published_ns)
        if st.mark is not None and not st.based and self.index(t_ns) >= st.mark:
            st.first, st.base, st.based = self.index(t_ns), count or 0, True
        if st.acked_ns != t_ns or st.count != count:
            st.progress_ns = now
        st.acked_ns, st.count, st.ready = t_ns, count, True
        if st.dropped:
            st.dropped = False
            st.holding_ns = None
            st.dropped_why += f", taken back at sample {self.index(t_ns)}"
            self._node.get_logger().warning(
                f"{name} acknowledges again (sample {self.index(t_ns)}): waited for from now on")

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

    def ready(self, publishers: Mapping[str, Any], every_reader: bool = True) -> bool:
        """Before the first sample: every acknowledger on the graph has said "ready", each of
        ``publishers`` (topic -> the simulator's publisher) has matched every reader the graph
        shows on its topic, and every acknowledger is among those readers.  A volatile writer sends nothing to a
        reader it has not matched yet: without this, a run could start while an acknowledger's
        reader was still unmatched (a probe's reader made the matched count look complete) and
        that acknowledger missed the first samples, yet acked the last one.  ``every_reader``
        False: only the acknowledgers' readiness (the simulator's own count of their matched
        readers decides the rest), for a plain reader that never matches (incompatible QoS)."""
        ackers = self.ackers()
        if not all(self._state.get(n, AckerState()).ready for n in ackers):
            return False
        readers: set = set()
        for topic, pub in publishers.items():
            infos = self._node.get_subscriptions_info_by_topic(topic)
            readers |= {f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos}
            if every_reader and pub.get_subscription_count() < len(infos):
                return False
        return ackers <= readers  # each reads at least one of them (a recorder may record only some)

    def begin(self) -> None:
        """The run starts now: the acknowledgers on the graph now are waited for from the first sample.

        One that appears later (a monitor or recorder started late) has missed
        the start anyway; it is waited for from its first acknowledgement on,
        instead of stalling the run for samples it never got.
        """
        self._founding = self.ackers()

    def slowest_ns(self, published_ns: int) -> Optional[int]:
        """The least stamp acked by every acker that is waited for (None when there is none).

        An ack later than what was published comes from an earlier run (a
        restarted simulator) and counts as nothing acked yet; a dropped
        acknowledger (:meth:`hold`) is not waited for.
        """
        least: Optional[int] = None
        for name, t in self._waited_for(published_ns).items():
            least = t if least is None else min(least, t)
        return least

    def _waited_for(self, published_ns: int) -> Dict[str, int]:
        """Each acknowledger waited for, and the stamp it has acked (0: nothing yet)."""
        self._published_ns = published_ns
        ackers = self.ackers()
        # before begin(), every acknowledger on the graph is waited for
        founding = ackers if self._founding is None else self._founding
        out: Dict[str, int] = {}
        for name in ackers:
            st = self._state.get(name)
            if st is not None and st.dropped:
                continue
            t = None if st is None else st.acked_ns
            if t is None or t > published_ns:
                if name not in founding:
                    continue  # a late joiner: not waited for before it acknowledges
                t = 0
            out[name] = t
        return out

    def hold(self, need_ns: int, published_ns: int) -> None:
        """The simulator cannot go on until every acknowledger has acked ``need_ns``.

        Those that have not are holding it back: after ``report_after_s`` without
        a new ack they are named, once per wait; after ``timeout_s`` (if not 0)
        each is dropped, with a warning, until it acknowledges again.  Called at
        every step; cheap when nobody holds the run back.
        """
        now = time.monotonic_ns()
        holding = []
        for name, t in self._waited_for(published_ns).items():
            st = self._state.setdefault(name, AckerState())
            if t >= need_ns:
                st.holding_ns = None
                continue
            if st.holding_ns is None:
                st.holding_ns = now
            if now - max(st.holding_ns, st.progress_ns) >= self._report_after_ns:
                holding.append(name)
            if self._timeout_ns and now - max(st.holding_ns, st.progress_ns) >= self._timeout_ns:
                st.dropped = True
                st.dropped_why = (f"no acknowledgement for {self._timeout_ns / 1e9:g} s "
                                  f"at sample {self.index(published_ns)}")
                self._node.get_logger().warning(
                    f"dropping {name}: {st.dropped_why} (acked sample {self.index(t)}); going on without it")
        # Reset to nobody whenever no one has stalled yet: every new stall starts so (it takes
        # report_after_s), so each is named once, a second freeze again.
        waiting = frozenset(n for n in holding if not self._state[n].dropped)
        if waiting and waiting != self._reported:
            self._node.get_logger().info(
                f"waiting for acknowledgements at sample {self.index(published_ns)} from: " + ", ".join(
                    f"{n} (acked sample {self.index(self._state[n].acked_ns or 0)})"
                    for n in sorted(waiting)))
        self._reported = waiting

    def short(self, published: int, measured: Optional[Callable[[int], int]] = None) -> Dict[str, Dict[str, Any]]:
        """The acknowledgers that did not process every sample of their span, or were dropped on
        the way, by name: ``short`` (samples, 0 for one dropped that caught up), ``processed``,
        ``expected``, ``acked`` (last sample index) and ``dropped`` (why, if it was).  One with
        bare-name acks (no count) is judged by its last acked stamp only.  ``measured(i)``: how
        many of samples 1..i were published on /gyro/gimbal (the sensor model drops some; the
        counts are of those), all of them by default."""
        measured = measured or (lambda i: i)
        out: Dict[str, Dict[str, Any]] = {}
        founding = self._founding or frozenset()
        for name, st in sorted(self._state.items()):
            if name not in founding and st.acked_ns is None:
                continue  # never part of this run
            acked = self.index(st.acked_ns) if st.acked_ns is not None else 0
            if st.mark is not None and not st.based:  # a late joiner that never acked its mark
                first, by_count = st.mark, False
            else:
                first, by_count = st.first, st.count is not None
            expected = measured(published) - measured(first)
            processed = (st.count - st.base) if by_count else max(0, measured(acked) - measured(first))
            if processed < expected or st.dropped_why:
                out[name] = {"short": max(0, expected - processed), "processed": processed, "expected": expected,
                             "acked": acked, "dropped": st.dropped_why or None}
        return out

    @staticmethod
    def describe(name: str, gap: Mapping[str, Any]) -> str:
        """One log line for an entry of :meth:`short`."""
        text = (f"{name} is short by {gap['short']} of {gap['expected']} samples" if gap["short"]
                else f"{name} processed every sample after all")
        text += f" (processed {gap['processed']}, acked up to sample {gap['acked']}"
        return text + (f"; dropped: {gap['dropped']})" if gap["dropped"] else ")")

    def dropped(self) -> List[str]:
        """Acknowledgers dropped now (not waited for until they ack again)."""
        return sorted(n for n, st in self._state.items() if st.dropped)

    def forget(self) -> None:
        self._state.clear()
