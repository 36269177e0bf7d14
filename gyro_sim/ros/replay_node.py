"""``gyro_replay``: play a bag back onto its topics.

    gyro_replay DIR [--rate R] [--start-offset S] [--loop] [--topics T ...] [--salvage]
                    [--delay S] [--wait-for-ackers N] [--namespace NS] [--remap FROM:=TO ...]

Messages go out in recorded order, as the recorded bytes (no
re-serialisation), at the recorded receive timing scaled by ``--rate``
(0 = as fast as possible), each topic with the QoS its publishers offered
(reliable/best effort, transient local for gyro/config), onto the names
they were recorded on; ``--namespace NS`` plays the bag's instrument under
NS instead (``/esg1/gyro/gimbal`` as ``/NS/gyro/gimbal``; ``/diagnostics``
stays), and ``--remap FROM:=TO`` renames a topic, as ``ros2 bag play
--remap`` does.  ``/clock`` goes out from the stamps of the instrument's own
per-sample messages (a recorded ``/clock``, perhaps another instrument's, is
not played), so a monitor on sim time follows the bag.  A driver's bag, with no
topic of this project's, has its JointState topic for them: the one
``gyro_monitor --bag DIR --params FILE`` reads (:func:`sample_topic`).

Lossless for acknowledging subscribers (:mod:`gyro_sim.flow_control`), at any
rate: like the simulator, the player (in the instrument's namespace) tracks
every node publishing on its gyro/ack and never runs more than
``ACK_WINDOW`` samples ahead of the slowest.  The bag is opened and checked completely before DDS starts: a
truncated or corrupt bag is one line on stderr and exit 2 (``--salvage``
plays its intact part instead).
"""

from __future__ import annotations

import sys
import time
from collections import deque
from pathlib import Path
from typing import Deque, Dict, List, Optional, Sequence

from gyro_sim.cli import ArgumentParser, check_params_files, ros_args_split, run, stop_signals
from gyro_sim.errors import BagError
from gyro_sim.flow_control.instrument import acknowledged_topics
from gyro_sim.recording.instrument import instrument_namespace, normalise_namespace
from gyro_sim.recording.metadata import TopicInfo
from gyro_sim.recording.msgdefs import has_leading_stamp, leading_stamp_ns
from gyro_sim.recording.reader import BagReader
from gyro_sim.ros.messages import message_class
from gyro_sim.ros.spinning import teardown
from gyro_sim.topics import CLOCK, GIMBAL, GYRO_PREFIX, full_name, instrument_namespaces
from gyro_sim.topics import PER_SAMPLE as PER_SAMPLE_TOPICS

__all__ = ["main", "parse_args", "sample_topic", "ACK_WINDOW", "PER_SAMPLE_TOPICS"]

PROG = "gyro_replay"
#: Samples the player may run ahead of the slowest acknowledging subscriber;
#: the simulator's default ack_window, below flow.DATA_DEPTH.
ACK_WINDOW = 200
#: After the last message: how long acknowledging subscribers get to catch up.
DRAIN_TIMEOUT_S = 10.0


def parse_args(argv: Sequence[str]):
    parser = ArgumentParser(prog=PROG, description="Play a rosbag2 MCAP bag back onto its topics, republishing /clock.")
    parser.add_argument("bag", metavar="DIR", type=Path, help="bag directory (or its .mcap file)")
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed; 0 = as fast as possible (default 1)")
    parser.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                        help="start S seconds into the bag (latched topics still get their last message)")
    parser.add_argument("--loop", action="store_true", help="play again from the start when done")
    parser.add_argument("--topics", nargs="+", metavar="T", help="play only these topics")
    parser.add_argument("--salvage", action="store_true", help="play the intact part of a truncated or corrupt bag")
    parser.add_argument("--delay", type=float, default=1.0, metavar="S",
                        help="wait S seconds for subscribers to be discovered before playing (default 1; less once "
                             "--wait-for-ackers are found), then until every subscriber on the graph is matched "
                             "(at most 1 s more; acknowledging subscribers however long), as the simulator's "
                             "discovery_wait_s")
    parser.add_argument("--wait-for-ackers", type=int, default=0, metavar="N",
                        help="do not start before N acknowledging subscribers (on the instrument's gyro/ack) are on "
                             "the graph, each ready and matched (as the simulator's wait_for_ackers)")
    parser.add_argument("--namespace", metavar="NS",
                        help="play the bag's instrument under namespace NS instead of its recorded one")
    parser.add_argument("--remap", nargs="+", metavar="FROM:=TO", default=[],
                        help="play topic FROM (as recorded, or as --namespace renames it) as TO")
    args = parser.parse_args(argv)
    args.remaps = {}
    for rule in args.remap:
        old, sep, new = rule.partition(":=")
        if not sep or not old.startswith("/") or not new.startswith("/"):
            parser.error(f"--remap {rule!r}: expected FROM:=TO with absolute topic names, like /gyro/gimbal:=/a/gimbal")
        args.remaps[old] = new
    if args.wait_for_ackers < 0:
        parser.error(f"--wait-for-ackers must be >= 0, not {args.wait_for_ackers}")
    for name in ("rate", "start_offset", "delay"):
        value = getattr(args, name)
        if not (value >= 0.0 and value != float("inf")):
            parser.error(f"--{name.replace('_', '-')} must be a finite number >= 0, not {value}")
    return args


def _open(args) -> BagReader:
    """Open and fully check the bag (before DDS starts: errors are one line, exit 2)."""
    reader = BagReader(args.bag, salvage=args.salvage)
    try:
        reader.verify()
        if args.topics:
            missing = [t for t in args.topics if t not in reader.topics]
            if missing:
                raise BagError(f"{args.bag}: no topic {', '.join(missing)} in the bag "
                               f"(it has {', '.join(reader.topics)})")
        # the instrument played: the bag's only one, or the only one among --topics
        args.source_ns = instrument_namespace(args.topics or reader.topics, None, str(args.bag),
                                              hint="play one instrument's topics with --topics")
        args.driver_topic = sample_topic(reader.topics, [t for t in (args.topics or reader.topics) if t != CLOCK.name],
                                         str(args.bag), required=args.wait_for_ackers > 0)
        if args.salvage and reader.problems:
            print(f"{PROG}: salvaging {args.bag}: {reader.message_count} intact messages; "
                  + "; ".join(reader.problems), file=sys.stderr)
    except BaseException:
        reader.close()
        raise
    return reader


def sample_topic(topics: Dict[str, TopicInfo], selected: Sequence[str], source: str, required: bool) -> Optional[str]:
    """A driver's bag (no instrument topic of this project's): its samples' topic, the JointState
    topic among ``selected`` that ``gyro_monitor --bag`` reads (:func:`gyro_sim.rigdata.foreign_bag.choose_topic`).
    None for a bag of this project's, one without JointState, or, unless ``required``
    (acknowledgers are waited for), one with several (else the error lists them)."""
    if instrument_namespaces(topics):
        return None
    from gyro_sim.errors import RigDataError
    from gyro_sim.rigdata.foreign_bag import JOINT_STATE, choose_topic  # rosbags and pyarrow: a driver's bag only

    joint_states = [t for t in selected if topics[t].type == JOINT_STATE]
    if not joint_states:
        return None
    try:
        return choose_topic(joint_states, None, source, hint="play one with --topics")
    except RigDataError:
        if required:
            raise
        return None


def played_name(topic: str, source_ns: str, namespace: Optional[str], remaps: Dict[str, str]) -> str:
    """The name ``topic`` (as recorded, by the instrument in namespace ``source_ns``) is played on:
    moved under ``namespace`` (if given) when it is one of the instrument's own, then remapped."""
    own = full_name(GYRO_PREFIX, source_ns)
    if namespace is not None and topic.startswith(own):
        topic = full_name(GYRO_PREFIX, normalise_namespace(namespace)) + topic[len(own):]
    return remaps.get(topic, topic)


def _qos(topic: TopicInfo):
    """The profile to offer: what the recording's publishers offered (rosbag2's adapt_offer_to_recorded_offers)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from gyro_sim.topics import DATA_DEPTH

    offers = topic.offered_qos_profiles
    reliable = not offers or all(p.reliability != "best_effort" for p in offers)
    latched = bool(offers) and all(p.durability == "transient_local" for p in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        # A latched topic keeps its last message for late joiners; data topics get the flow-control depth.
        depth=1 if latched else DATA_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class _Player:
    """Publishing loop; spins the node while it waits, so acks and signals are handled."""

    def __init__(self, node, reader: BagReader, args, stop: List[int]) -> None:
        from rosgraph_msgs.msg import Clock

        from gyro_sim.flow_control.gate import StartGate
        from gyro_sim.ros.flow import AckTracker, NodeGraph
        from gyro_sim.ros.qos import DATA_QOS

        self.node, self.reader, self.args, self.stop = node, reader, args, stop
        # a recorded /clock is not played: /clock comes from the instrument's own samples' stamps
        self.selected = [t for t in (args.topics or reader.topics) if t != CLOCK.name]
        ns = args.source_ns
        #: the instrument's own per-sample topics, as recorded: what sim time and the window follow
        self.per_sample = acknowledged_topics(PER_SAMPLE_TOPICS, lambda t: full_name(t, ns))
        self.gimbal = full_name(GIMBAL.name, ns)
        driver = args.driver_topic
        if driver is not None:  # a driver's bag: its JointState topic stands for gyro/gimbal
            self.per_sample = frozenset({driver})
            self.gimbal = driver
        self.pubs = {}
        for name in self.selected:
            info = reader.topics[name]
            try:
                cls = message_class(info.type)
            except (ImportError, AttributeError, ValueError):
                raise BagError(f"cannot play {name}: message type {info.type!r} is not installed") from None
            self.pubs[name] = node.create_publisher(
                cls, played_name(name, ns, args.namespace, args.remaps), _qos(info))
        # /clock unless --topics leaves it out; when the bag has one, what is played stands for it (and counts)
        self.clock_pub = None if args.topics and CLOCK.name not in args.topics else node.create_publisher(
            Clock, args.remaps.get(CLOCK.name, CLOCK.name), DATA_QOS)
        self._clock_counts = CLOCK.name in reader.topics
        self._clock_msg = Clock()
        self.stamped = {name: has_leading_stamp(reader.topics[name].type) for name in self.selected}
        played = [*self.pubs.values(), *([self.clock_pub] if self.clock_pub is not None else [])]
        #: the graph as the flow control reads it, with our writers on every topic played (each on its played name)
        self.graph = NodeGraph(node, {pub.topic_name: pub for pub in played})
        self.tracker = AckTracker(node, graph=self.graph)
        gimbal_pub = self.pubs.get(self.gimbal)
        self.gate = StartGate(self.tracker, self.graph, node.get_logger(), time.monotonic, t0_s=time.monotonic(),
                              discovery_wait_s=args.delay, wait_for_ackers=args.wait_for_ackers,
                              acked_topic=(gimbal_pub or played[0]).topic_name)
        self.window: Deque[int] = deque()  # stamps of samples published and not yet acked by everyone
        self.last_sample_ns: Optional[int] = None
        #: stamp of the last /gyro/gimbal message played: acknowledgements name /gyro/gimbal stamps, so a
        #: sample the sensor dropped from it (gyro_sim.model.sensor) can never be acknowledged itself
        self.last_measured_ns: Optional[int] = None
        self.published = 0
        #: the last /clock published (sim time, ns)
        self.clock_ns = 0

    def _spin(self, timeout_s: float) -> None:
        from rclpy.executors import SingleThreadedExecutor

        if not hasattr(self, "_executor"):
            self._executor = SingleThreadedExecutor()
            self._executor.add_node(self.node)
        self._executor.spin_once(timeout_sec=timeout_s)

    def wait_for_start(self) -> None:
        """Before the first message: the simulator's start gate (:class:`~gyro_sim.flow_control.gate.StartGate`),
        over every topic played.  ``--delay`` is its discovery wait (shorter once ``--wait-for-ackers`` are
        found); each acknowledger found must have said "ready" (its subscriptions matched our writers) and
        be matched by them.  Being on the graph is not enough: a monitor's ack writer is discovered before
        its sample reader has matched ours, and samples played then never reach it (seen here under load:
        the window filled with samples it never got, and the replay waited for its acks for ever)."""
        topics = sorted(self.graph.writers)
        while not self.stop and not self.gate.check(topics):
            self._spin(0.02)

    def _wait_acks(self, stamp_ns: int) -> None:
        """Before a new sample: hold while ACK_WINDOW samples are unacknowledged."""
        while not self.stop:
            slowest = self.tracker.slowest_ns(self.last_sample_ns or 0)
            if slowest is None:
                self.window.clear()
                return
            while self.window and self.window[0] <= slowest:
                self.window.popleft()
            if len(self.window) < ACK_WINDOW:
                return
            self._spin(0.005)

    def _sleep_until(self, wall_s: float) -> None:
        while not self.stop:
            left = wall_s - time.monotonic()
            if left <= 0:
                return
            self._spin(min(left, 0.05))

    def play_once(self) -> None:
        args = self.args
        msgs = self.reader.messages(self.selected)
        first_log: Optional[int] = None
        offset_ns = int(args.start_offset * 1e9)
        latched_before: Dict[str, bytes] = {}
        t0 = time.monotonic()
        for m in msgs:
            if self.stop:
                return
            if first_log is None:
                first_log = m.log_time_ns
            rel_ns = m.log_time_ns - first_log - offset_ns
            if rel_ns < 0:
                if self.pubs[m.topic].qos_profile.durability.name == "TRANSIENT_LOCAL":
                    latched_before[m.topic] = m.data
                continue
            if latched_before:
                for topic, data in latched_before.items():
                    self.pubs[topic].publish(data)
                latched_before.clear()
            if args.rate > 0:
                self._sleep_until(t0 + rel_ns / 1e9 / args.rate)
            stamp = leading_stamp_ns(m.data) if self.stamped[m.topic] else None
            if stamp is not None and m.topic in self.per_sample:
                if stamp != self.last_sample_ns:
                    self._wait_acks(stamp)
                    if self.stop:
                        return
                    self.window.append(stamp)
                    self.last_sample_ns = stamp
                    # sim time only moves on (the bag interleaves topics: a sample's spin axis may come
                    # after the next sample's gimbal angles)
                    if self.clock_pub is not None and stamp > self.clock_ns:
                        self.clock_ns = stamp
                        self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(stamp, 1_000_000_000)
                        self.clock_pub.publish(self._clock_msg)
                        self.published += self._clock_counts
            self.pubs[m.topic].publish(m.data)
            if m.topic == self.gimbal:
                self.last_measured_ns = stamp
            self.published += 1
            if self.published % 50 == 0:
                self._spin(0.0)  # let acks in without slowing the fast path
        for topic, data in latched_before.items():
            self.pubs[topic].publish(data)

    def drain(self) -> None:
        """Wait (bounded) until every acknowledging subscriber has the last sample, then let DDS deliver."""
        deadline = time.monotonic() + DRAIN_TIMEOUT_S
        last = self.last_measured_ns if self.last_measured_ns is not None else self.last_sample_ns
        while not self.stop and last is not None and time.monotonic() < deadline:
            slowest = self.tracker.slowest_ns(self.last_sample_ns)
            if slowest is None or slowest >= last:
                break
            self._spin(0.01)
        end = time.monotonic() + 0.3
        while not self.stop and time.monotonic() < end:
            self._spin(0.05)


def _replay(args, ros_args: List[str]) -> int:
    reader = _open(args)
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    with stop_signals(restore=False) as stop:
        rclpy.init(args=[PROG, *ros_args], signal_handler_options=SignalHandlerOptions.NO)
        node = None
        try:
            # in the played instrument's namespace: its acknowledgers' gyro/ack is ours
            target = normalise_namespace(args.namespace) if args.namespace is not None else args.source_ns
            node = rclpy.create_node("gyro_replay", namespace=target)
            player = _Player(node, reader, args, stop)
            player.wait_for_start()  # the acknowledgers present then are waited for from the first message
            ackers = sorted(player.tracker.ackers())
            node.get_logger().info(f"playing {reader.message_count} messages at rate {args.rate:g}; "
                                   f"acknowledging subscribers: {', '.join(ackers) or 'none'}")
            while not stop:
                player.play_once()
                if not args.loop:
                    break
                player.tracker.forget()
                player.window.clear()
                player.last_sample_ns = None
                player.clock_ns = 0
            player.drain()
            print(f"{PROG}: {args.bag}: published {player.published} messages")
        finally:
            reader.close()
            teardown([node])
        return 0


def main(argv: Optional[Sequence[str]] = None) -> None:
    own, ros_args = ros_args_split(sys.argv[1:] if argv is None else argv)
    args = parse_args(own)
    check_params_files(PROG, ros_args, "gyro_replay")  # before a bag directory or DDS exists
    run(PROG, lambda: _replay(args, ros_args))


if __name__ == "__main__":
    main()
