"""Spinning nodes until their work is done, and stopping them cleanly on SIGINT/SIGTERM.

rclpy's own signal handlers shut the context down at once, in the middle of
a callback that may be publishing, which then fails with "publisher's
context is invalid".  Our executables install :func:`gyro_sim.cli.stop_signals`
instead and spin with :func:`spin_until_done`: the first signal asks the work
to wind down (the simulator stops publishing and lets its acknowledging
subscribers catch up), a second signal or the grace period ends the loop.
A second signal within :data:`ECHO_S` of the first is the same Ctrl-C: under
``ros2 launch`` every node gets it twice, from the terminal (to the whole
process group) and forwarded by launch.

A signal to the whole process group (Ctrl-C in a terminal, ``ros2 launch``)
stops the simulator and its acknowledging subscribers at the same moment, while
up to ``ack_window`` samples are still on their way to them.  So a monitor or
recorder does not stop at its signal: it winds down (:class:`WindDown`), taking
samples while their source is still on the graph (it leaves once every
acknowledger has them) and until nothing has come for :data:`QUIET_S`, within
the grace period.
"""

from __future__ import annotations

import time
from typing import Callable, Iterable, List, Optional

__all__ = ["spin_until_done", "Stopping", "WindDown", "QUIET_S", "shutdown_rclpy", "teardown", "GRACE_S", "ECHO_S",
           "TEARDOWN_TIMEOUT_S"]

#: How long after the first signal the work may take to wind down, s.
GRACE_S = 3.0
#: Signals this soon after the first one are the same stop request, s.
ECHO_S = 1.0
#: After a stop signal, a subscriber goes on taking samples until nothing has come for this long, s.
QUIET_S = 0.5


class Stopping:
    """The stop requests seen in a :func:`gyro_sim.cli.stop_signals` list, polled by a spin loop."""

    def __init__(self, stop: List[int], grace_s: float = GRACE_S):
        self._stop = stop
        self._grace_s = grace_s
        self.since: Optional[float] = None
        self._seen = 0

    def started(self) -> bool:
        """True once, at the first poll that sees a signal."""
        if self.since is None and self._stop:
            self.since, self._seen = time.monotonic(), len(self._stop)
            return True
        return False

    def over(self) -> bool:
        """A second stop request (not an echo of the first), or the grace period is over."""
        if self.since is None:
            return False
        waited = time.monotonic() - self.since
        if len(self._stop) > self._seen:
            if waited > ECHO_S:
                return True
            self._seen = len(self._stop)
        return waited > self._grace_s
class WindDown:
    """When an acknowledging subscriber, told to stop, may go: poll :meth:`done` from its spin loop.

    Done once no publisher of its samples is left on the graph (the simulator
    finished: it leaves only when every acknowledger has acked its last sample,
    or gave up on it) and nothing has arrived for ``quiet_s``.  A source that
    runs on (only this node was stopped) keeps it until the grace period of its
    :class:`Stopping` ends the loop.
    """

    def __init__(self, received: Callable[[], int], source_present: Callable[[], bool], quiet_s: float = QUIET_S):
        """``received()``: messages taken so far; ``source_present()``: a publisher of them is on the graph."""
        self._received = received
        self._source_present = source_present
        self._quiet_s = quiet_s
        self._count: Optional[int] = None
        self._since = 0.0

    def done(self) -> bool:
        now, count = time.monotonic(), self._received()
        if count != self._count:
            self._count, self._since = count, now
        return now - self._since >= self._quiet_s and not self._source_present()


#: How long destroying the nodes and shutting rclpy down may take before the process exits anyway, s.
TEARDOWN_TIMEOUT_S = 10.0


def spin_until_done(nodes: Iterable, done: Callable[[], bool], stop: List[int],
                    on_stop: Optional[Callable[[], None]] = None, each: Optional[Callable[[], None]] = None,
                    grace_s: float = GRACE_S) -> bool:
    """Spin ``nodes`` in one executor until ``done()``; False if a signal cut it short."""
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor()
    for node in nodes:
        executor.add_node(node)
    stopping = Stopping(stop, grace_s)
    try:
        while not done():
            executor.spin_once(timeout_sec=0.05)
            if each is not None:
                each()
            if stopping.started():
                if on_stop is not None:
                    on_stop()
            elif stopping.over():
                return False
    finally:
        executor.shutdown(timeout_sec=0.0)
    return stopping.since is None


def shutdown_rclpy() -> None:
    """``rclpy.try_shutdown()``, keeping this process's own SIGINT/SIGTERM handlers.

    rclpy's shutdown puts back, at the C level, the handlers it found when it
    was loaded (the defaults), behind Python's back: a signal in the last
    moments of a run would then kill the process.  Re-setting the handlers
    Python still records re-installs them.
    """
    import rclpy

    from gyro_sim.ros.internals import reinstall_signal_handlers

    rclpy.try_shutdown()
    reinstall_signal_handlers()


def teardown(nodes: Iterable) -> None:
    """Destroy ``nodes`` (None entries skipped) and shut rclpy down, within :data:`TEARDOWN_TIMEOUT_S`.

    Fast DDS 2.14 can deadlock while this process's participant is destroyed and
    another one leaves: ``DomainParticipant::set_listener`` waits for a discovery
    callback that waits for a lock the destroying thread holds (seen in a CI
    rehearsal, a monitor and a recorder stopped together, eProsima/Fast-DDS has
    several such reports).  By then the work is done (a bag is finished before
    its node goes), so a watchdog that needs no GIL (:mod:`faulthandler`'s)
    prints where the process hung and exits 1 instead of hanging for ever.
    """
    import faulthandler

    # Loaded before the watchdog starts, which times DDS's teardown, not an import (under load,
    # importing rclpy alone has taken longer than a short timeout)
    import rclpy  # noqa: F401

    import gyro_sim.ros.internals  # noqa: F401

    faulthandler.dump_traceback_later(TEARDOWN_TIMEOUT_S, exit=True)
    try:
        for node in nodes:
            if node is not None:
                node.destroy_node()
        shutdown_rclpy()
    finally:
        faulthandler.cancel_dump_traceback_later()
