"""``gyro_record``: record topics, as serialized bytes, into a rosbag2-layout MCAP bag.

    gyro_record -o DIR [TOPIC ...]     record TOPICs (default: /clock, /diagnostics and every gyro/* topic
                                       of its namespace: /gyro/* in the root one, /esg1/gyro/* in /esg1)
    gyro_record --recover DIR          rebuild a bag cut off by SIGKILL or a crash

A thin adapter over :class:`~gyro_sim.recording.writer.BagWriter`:
raw subscriptions (no deserialisation), the requested QoS adapted to what
the publishers offer (rosbag2's ``adapt_request_to_offers``: reliable /
transient local only when every publisher offers it), the graph polled so
topics that appear later are recorded too.  Log time = receive time,
publish time = the message's leading header stamp / Time (sim time) or,
for unstamped types, the publisher's send time.

Lossless flow control (:mod:`gyro_sim.flow_control`): the recorder acknowledges on
its namespace's gyro/ack the least, over that instrument's own per-sample topics
(not /clock: :mod:`gyro_sim.flow_control.instrument`) it records and that have a
publisher, of the last stamp written, so its simulator never outruns it.
SIGINT/SIGTERM finish the bag (summary + metadata.yaml) and exit 0, once what
the simulator still sends is in (it leaves the graph when its acknowledgers
have every sample; at most 3 s); per-topic counts go to stdout and to
/diagnostics (status ``gyro_record``; in a namespace its fully qualified name).

In ``gyro_stack`` the recorder writes the topics of its own process's nodes
as they publish them (:mod:`gyro_sim.ros.local`) and needs no acknowledgements;
other processes' publishers on those topics are then not recorded.
"""

from __future__ import annotations

import functools
import sys
import time
from collections import deque
from pathlib import Path
from typing import Callable, Deque, Dict, List, Optional, Sequence, Set

from gyro_sim import topics as table
from gyro_sim.cli import ArgumentParser, check_params_files, ros_args_split, run, stop_signals
from gyro_sim.errors import BagError
from gyro_sim.flow_control.instrument import acknowledged_topics
from gyro_sim.recording.metadata import QosProfile
from gyro_sim.recording.msgdefs import has_leading_stamp, leading_stamp_ns
from gyro_sim.recording.recover import recover
from gyro_sim.recording.writer import BagWriter
from gyro_sim.ros.messages import message_class, type_name_of
from gyro_sim.ros.spinning import Stopping, WindDown, teardown

# Recorder comes from the module's __getattr__ (built once, on first use: it needs rclpy)
__all__ = ["main", "Recorder", "DEFAULT_TOPICS", "GYRO_PREFIX", "PER_SAMPLE_TOPICS", "parse_args"]  # noqa: F822

PROG = "gyro_record"
DEFAULT_TOPICS = (table.CLOCK.name, table.DIAGNOSTICS.name)
GYRO_PREFIX = table.GYRO_PREFIX
#: Flow-control chatter, not data: never recorded by default.
EXCLUDED_BY_DEFAULT = frozenset({table.ACK.name})
#: The simulator's per-sample topics; the recorder acknowledges over its instrument's own (not /clock).
PER_SAMPLE_TOPICS = table.PER_SAMPLE
GRAPH_PERIOD_S = 0.25
FLUSH_PERIOD_S = 0.1  # below the writer's 1 s chunk age, so no chunk stays open much longer
DIAGNOSTICS_PERIOD_S = 1.0


def parse_args(argv: Sequence[str]):
    parser = ArgumentParser(
        prog=PROG,
        description="Record ROS 2 topics into a rosbag2 (Jazzy) MCAP bag: DIR/metadata.yaml and DIR/DIR_0.mcap.",
        epilog="Stop with Ctrl-C or SIGTERM: the bag is finished and every received message is in it.",
    )
    parser.add_argument("-o", "--output", metavar="DIR", type=Path, help="bag directory to create (must not exist)")
    parser.add_argument("topics", nargs="*", metavar="TOPIC",
                        help="absolute topic names (default: /clock, /diagnostics and every gyro/* topic of "
                             "the recorder's namespace)")
    parser.add_argument("--recover", metavar="DIR", type=Path,
                        help="rebuild the summary and metadata.yaml of a bag whose recorder was killed")
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd",
                        help="chunk compression (default: zstd)")
    args = parser.parse_args(argv)
    if args.recover is not None:
        if args.output is not None or args.topics:
            parser.error("--recover DIR takes no -o or topics")
    elif args.output is None:
        parser.error("the bag directory is required: -o DIR")
    for t in args.topics:
        if not t.startswith("/") or "//" in t or t.endswith("/") and t != "/":
            parser.error(f"topic {t!r} is not an absolute topic name like /gyro/gimbal")
    return args


def _duration(d) -> tuple:
    return divmod(int(d.nanoseconds), 1_000_000_000)


def qos_of(profile) -> QosProfile:
    """An rclpy QoSProfile (as the graph reports it) in rosbag2's serialisable form."""
    return QosProfile(
        history=profile.history.name.lower(),
        depth=int(profile.depth),
        reliability=profile.reliability.name.lower(),
        durability=profile.durability.name.lower(),
        deadline=_duration(profile.deadline),
        lifespan=_duration(profile.lifespan),
        liveliness=profile.liveliness.name.lower(),
        liveliness_lease_duration=_duration(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


@functools.lru_cache(maxsize=None)
def _make_node_class():
    """The Node subclass, defined on first use (parsing never needs rclpy), once: every use
    gets the same class."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from gyro_sim.ros.flow import Acker, subscribe_draining
    from gyro_sim.ros.local import publisher_factory
    from gyro_sim.ros.qos import DATA_QOS, LATCHED_QOS, profile
    from gyro_sim.topics import DATA_DEPTH

    class Recorder(Node):
        """Subscribes (raw) to the selected topics and writes every message it takes to the bag."""

        def __init__(self, writer: BagWriter, topics: Optional[Sequence[str]] = None, bus=None) -> None:
            """``bus`` (a :class:`gyro_sim.ros.local.LocalBus`): the topics it carries are written
            from it, as they are published in this process, instead of over DDS."""
            super().__init__("gyro_record")
            self.writer = writer
            self._bus = bus
            self.error: Optional[str] = None
            self._explicit = list(topics) if topics else None
            ns = self.get_namespace()
            #: this instrument's topics, resolved (and remapped) as the recorder resolves them
            self._prefix = table.full_name(GYRO_PREFIX, ns)
            self._excluded = frozenset(self.resolve_topic_name(t) for t in EXCLUDED_BY_DEFAULT)
            # its instrument's own per-sample topics: /clock counts for nothing (gyro_sim.flow_control.instrument)
            self._per_sample = acknowledged_topics(PER_SAMPLE_TOPICS, self.resolve_topic_name)
            self._gimbal = self.resolve_topic_name(table.GIMBAL.name)
            self._subs: Dict[str, object] = {}
            self._types: Dict[str, str] = {}
            self._reliable: Dict[str, bool] = {}
            self._stamped: Dict[str, bool] = {}
            self._last_ns: Dict[str, int] = {}
            #: per-sample messages written per topic in this run (from 1 again when its stamps go back)
            self._sample_counts: Dict[str, int] = {}
            #: per topic, the stamps written that are later than the last acknowledged one
            self._unacked: Dict[str, Deque[int]] = {}
            self._acking: Set[str] = set()
            self._added: Set[str] = set()
            self._skipped: Set[str] = set()
            self._received = 0
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            for name, type_name in table.PRESUBSCRIBED.items():
                name = self.resolve_topic_name(name)
                if self._wanted(name) and not self._local(name):
                    self._subscribe(name, type_name, publishers=[])
            # ready to be waited for once the per-sample topics it acknowledges over (those with a
            # publisher on the graph) have matched one in each of its subscriptions
            self._acker = None if bus is not None else Acker(
                self, ready=lambda: [self._subs[t].get_publisher_count() for t in self._acking] or [0])
            self._diag = publisher_factory(self, bus)(DiagnosticArray, table.DIAGNOSTICS.name,
                                                      profile(table.DIAGNOSTICS))
            self._diag_types = (DiagnosticArray, DiagnosticStatus, KeyValue)
            self.create_timer(GRAPH_PERIOD_S, self._poll_graph, clock=steady)
            self.create_timer(FLUSH_PERIOD_S, self._flush, clock=steady)
            self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics, clock=steady)
            self._poll_graph()
            if bus is not None:
                bus.subscribe_serialized(self._on_local)

        # -- which topics ---------------------------------------------------------------------
        def _local(self, name: str) -> bool:
            return self._bus is not None and self._bus.carries(name)

        def _wanted(self, name: str) -> bool:
            if self._explicit is not None:
                return name in self._explicit
            return (name in DEFAULT_TOPICS or name.startswith(self._prefix)) and name not in self._excluded

        def _request_qos(self, name: str, publishers) -> QoSProfile:
            """rosbag2's adapt_request_to_offers, with our queue depth (flow.py)."""
            if not publishers:
                return DATA_QOS
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
            latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
            base = LATCHED_QOS if latched else DATA_QOS
            return QoSProfile(
                history=base.history,
                depth=DATA_DEPTH,
                reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                durability=base.durability,
            )

        def _subscribe(self, name: str, type_name: str, publishers) -> None:
            try:
                msg_class = message_class(type_name)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warning(f"not recording {name}: message type {type_name} is not installed")
                self._subs[name] = None
                return
            qos = self._request_qos(name, publishers)
            old = self._subs.get(name)
            if old is not None:
                self.destroy_subscription(old)
            self._types[name] = type_name
            self._reliable[name] = qos.reliability == ReliabilityPolicy.RELIABLE
            self._stamped[name] = has_leading_stamp(type_name)
            self._subs[name] = subscribe_draining(self, msg_class, name, self._callback(name), qos, raw=True)

        def _callback(self, name: str) -> Callable:
            def on_message(data: bytes, info) -> None:
                if self._local(name):
                    return  # a publisher in this process made it a bus topic since: it comes from the bus
                self._on_message(name, data, info)

            return on_message

        def _poll_graph(self) -> None:
            for name, types in self.get_topic_names_and_types():
                if not types or not self._wanted(name) or self._local(name):
                    continue
                if name not in self._subs:
                    pubs = self.get_publishers_info_by_topic(name)
                    # A topic seen only through its subscribers: wait for a publisher, whose
                    # offer decides the QoS (a latched /gyro/config needs transient local).
                    if pubs:
                        self._subscribe(name, types[0], pubs)
                elif self._subs[name] is not None and self._reliable.get(name):
                    pubs = self.get_publishers_info_by_topic(name)
                    # A best-effort publisher never matches a reliable reader: follow it down.
                    if any(p.qos_profile.reliability != ReliabilityPolicy.RELIABLE for p in pubs):
                        self.get_logger().info(f"{name}: a publisher is best effort; re-subscribing best effort")
                        self._subscribe(name, self._types[name], pubs)
            # Acknowledge only over per-sample topics that somebody publishes.
            acking = {t for t in self._per_sample if self._subs.get(t) is not None and self.count_publishers(t) > 0}
            if acking != self._acking:
                self._acking = acking
                # A publisher seen (or gone) late changes what is fully recorded; a
                # publisher held back by its window sends nothing until we say so.
                self._ack()

        def source_present(self) -> bool:
            """A publisher of a per-sample topic recorded here is on the graph (a simulator)."""
            return any(self.count_publishers(t) > 0 for t in self._per_sample if self._subs.get(t) is not None)

        # -- recording ------------------------------------------------------------------------
        def _on_local(self, name: str, data: bytes) -> None:
            if not self._wanted(name):
                return
            if name not in self._types:
                self._types[name] = type_name_of(self._bus.msg_type(name))
                self._stamped[name] = has_leading_stamp(self._types[name])
            self._on_message(name, data, None)  # received now

        def _on_message(self, name: str, data: bytes, info) -> None:
            if self.error is not None or name in self._skipped:
                return
            received = info.get("received_timestamp", 0) if isinstance(info, dict) else 0
            log_ns = received if received > 0 else time.time_ns()
            pub_ns = leading_stamp_ns(data) if self._stamped[name] else None
            if pub_ns is None:
                sent = info.get("source_timestamp", 0) if isinstance(info, dict) else 0
                pub_ns = sent if sent > 0 else log_ns
            if name not in self._added:
                # The channel's offered QoS: what the publishers offer now, at the first message.
                pubs = self.get_publishers_info_by_topic(name)
                try:
                    self.writer.add_topic(name, self._types[name], [qos_of(p.qos_profile) for p in pubs])
                except BagError as exc:
                    # No definition for this type here: skip the topic, keep recording the rest.
                    self.get_logger().warning(f"not recording {name}: {exc}")
                    self._skipped.add(name)
                    return
                self._added.add(name)
            try:
                self.writer.write(name, data, log_ns, pub_ns)
            except BagError as exc:
                # ends the recording; whoever runs the recorder prints it, once (gyro_record: error: ...)
                self.error = str(exc)
                return
            self._received += 1
            if name in self._per_sample:
                back = pub_ns < self._last_ns.get(name, 0)  # a restarted simulator: a new run
                self._sample_counts[name] = 1 if back else self._sample_counts.get(name, 0) + 1
                unacked = self._unacked.setdefault(name, deque())
                if back:
                    unacked.clear()
                unacked.append(pub_ns)
                self._last_ns[name] = pub_ns
                self._ack()

        def _ack(self) -> None:
            if not self._acking or self._acker is None:
                return
            least = None
            for t in self._acking:
                t_ns = self._last_ns.get(t)
                if t_ns is None:
                    return  # a sample topic with a publisher has nothing yet: nothing fully recorded
                least = t_ns if least is None else min(least, t_ns)
            if least is not None:
                # Per topic, the messages up to the acknowledged stamp.  The count that goes with the
                # stamp is /gyro/gimbal's, which is what the simulator counts what it sent by (it
                # leaves out the sensor's dropped samples, and /gyro/gimbal_truth may start mid-run);
                # without /gyro/gimbal, the least of the others
                counts = {}
                for t in self._acking:
                    unacked = self._unacked[t]
                    while unacked and unacked[0] <= least:
                        unacked.popleft()
                    counts[t] = self._sample_counts[t] - len(unacked)
                gimbal = self._gimbal
                self._acker.processed(least, counts[gimbal] if gimbal in counts else min(counts.values()))

        def _flush(self) -> None:
            if self.error is None:
                try:
                    self.writer.flush_due()
                except BagError as exc:
                    self.error = str(exc)  # printed once by whoever runs the recorder

        def _publish_diagnostics(self) -> None:
            DiagnosticArray, DiagnosticStatus, KeyValue = self._diag_types
            msg = DiagnosticArray()
            msg.header.stamp = self.get_clock().now().to_msg()
            status = DiagnosticStatus(name=table.status_name(self.get_namespace(), PROG),
                                      hardware_id=str(self.writer.path))
            counts = self.writer.counts
            if self.error is None:
                status.level = DiagnosticStatus.OK
                status.message = f"recording {sum(counts.values())} messages on {len(counts)} topics"
            else:
                status.level = DiagnosticStatus.ERROR
                status.message = self.error
            status.values = [KeyValue(key="bag", value=str(self.writer.path))] + [
                KeyValue(key=t, value=str(n)) for t, n in sorted(counts.items())
            ]
            msg.status = [status]
            self._diag.publish(msg)

    return Recorder


def __getattr__(name: str):
    # ``Recorder`` needs rclpy; build it on first use so --help and --recover never import it.
    if name == "Recorder":
        return _make_node_class()  # the one class (cached), whichever way it is reached
    raise AttributeError(name)


def _record(args, ros_args: List[str]) -> int:
    writer = BagWriter(args.output, compression=args.compression)  # refuses an existing DIR before DDS starts
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    with stop_signals(restore=False) as stop:
        rclpy.init(args=[PROG, *ros_args], signal_handler_options=SignalHandlerOptions.NO)
        node = None
        try:
            node = _make_node_class()(writer, args.topics or None)
            from rclpy.executors import SingleThreadedExecutor

            executor = SingleThreadedExecutor()
            executor.add_node(node)
            while not stop and node.error is None:
                executor.spin_once(timeout_sec=0.1)
            # Stopped: what is already on its way is still recorded.  A Ctrl-C stops the simulator
            # too (ros2 launch, a terminal's process group), up to ack_window samples ahead of us.
            # It finishes once the simulator is gone and nothing more comes (gyro_sim.ros.spinning).
            stopping = Stopping(stop)
            stopping.started()
            wind_down = WindDown(lambda: node._received, node.source_present)
            while node.error is None and not stopping.over() and not wind_down.done():
                executor.spin_once(timeout_sec=0.05)
        finally:
            error = node.error if node is not None else None
            try:
                info = writer.finish()
            except BagError as exc:
                error = error or str(exc)
                info = None
            teardown([node])
        counts = writer.counts if info is None else {t.name: t.message_count for t in info.topics}
        print(f"{PROG}: {args.output}: {sum(counts.values())} messages")
        for topic, n in sorted(counts.items()):
            print(f"  {topic}  {n}")
        if error is not None:
            print(f"{PROG}: error: {' '.join(error.split())}", file=sys.stderr)
            return 1
        return 0


def _recover(args) -> int:
    report = recover(args.recover)
    print(f"{PROG}: {report.summary()}")
    for p in report.problems:
        print(f"  {p}")
    return 0


def main(argv: Optional[Sequence[str]] = None) -> None:
    own, ros_args = ros_args_split(sys.argv[1:] if argv is None else argv)
    args = parse_args(own)
    check_params_files(PROG, ros_args, "gyro_record")  # before a bag directory or DDS exists
    run(PROG, lambda: _recover(args) if args.recover is not None else _record(args, ros_args))


if __name__ == "__main__":
    main()
