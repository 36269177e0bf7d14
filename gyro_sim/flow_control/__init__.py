"""Lossless flow control between the simulator and its subscribers, as plain bookkeeping.

DDS acknowledgement is not delivery: a reliable writer's samples are acked
once they sit in the reader's cache, long before a Python callback has
taken them, and a keep-last cache overwrites what was not taken in time.
So the subscribers that must see every sample (the monitor and the
recorder) say what they have *processed*, and the simulator never runs
more than ``ack_window`` samples ahead of the slowest of them.  Because the
window is smaller than the topics' queue depth (:data:`gyro_sim.topics.DATA_DEPTH`), no
sample can be overwritten in any acknowledging subscriber's queue.

Per instrument (:mod:`.instrument`): an acknowledger acknowledges on its own
namespace's ``gyro/ack``, to that instrument's simulator only, over that
instrument's own per-sample topics (``/clock`` counts for nothing).

Protocol, topic ``gyro/ack`` (std_msgs/Header, reliable, volatile;
:mod:`.protocol`): ``frame_id`` is ``NAME|COUNT``: the acknowledging node's
fully qualified name and how many samples of this run it has processed;
``stamp`` is the sim time of the last sample it has completely handled.
Before its first sample an acknowledger says ``NAME|0`` with stamp 0
("ready") once its data subscriptions have matched a publisher
(:mod:`.counter`).  A bare ``NAME`` (no count, the format before counts)
is still accepted for flow control and judged by its last stamp only; but
such an acknowledger never says "ready", so a simulator that counts it
among those present at the start waits for it.

The simulator waits, before the first sample (:mod:`.gate`), for
``wait_for_ackers`` of them, each ready, each reading the per-sample topics
and every reader the graph lists there matched by the simulator's writer
(:meth:`.ledger.AckLedger.ready`): a volatile writer sends nothing to a
reader it has not matched yet, and a count of matched readers alone (which
a non-acknowledging probe inflates) let an acknowledger miss the first
samples and still ack the last one.  One that joins a run under way is
waited for from its first acknowledgement on.

The counts make a lost sample visible: the simulator knows what it
published (:mod:`.window`), so at the end of a run
:meth:`.ledger.AckLedger.short` names every acknowledger whose count falls
short of the samples published (a late joiner's: of those after the sample
published when its first ack came, from when it is waited for and no
sample queued for it can be overwritten; what it missed before shows in its
own gap count).  An acknowledger that holds the simulator back for
``ack_timeout_s`` without a new ack is dropped
(:meth:`.ledger.AckLedger.hold`): the run goes on without it, and its next
ack takes it back.  Pacing to a real-time factor is :mod:`.pacing`.

Tools that do not acknowledge (``ros2 topic echo``, PlotJuggler, Foxglove)
do not slow the simulator and see whatever their queues keep.

Everything here is numbers, names and a clock passed in; no rclpy.  The graph and
the log come in through :mod:`.adapter`, which :mod:`gyro_sim.ros.flow` implements
over an rclpy node.
"""

__all__: list = []
