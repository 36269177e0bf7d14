"""Spinning nodes until their work is done, and stopping them cleanly on SIGINT/SIGTERM.

rclpy's own signal handlers shut the context down at once, in the middle of
a callback that may be publishing, which then fails with "publisher's
context is invalid".  Our executables install :func:`gyro_sim.cli.stop_signals`
instead and spin with :func:`spin_until_done`: the first signal asks the work
to wind down (the simulator stops publishing and lets its acknowledging
subscribers catch up), a second signal or the grace period ends the loop.
"""

from __future__ import annotations

import time
from typing import Callable, Iterable, List, Optional

__all__ = ["spin_until_done", "shutdown_rclpy", "GRACE_S"]

#: How long after the first signal the work may take to wind down, s.
GRACE_S = 3.0


def spin_until_done(nodes: Iterable, done: Callable[[], bool], stop: List[int],
                    on_stop: Optional[Callable[[], None]] = None, each: Optional[Callable[[], None]] = None,
                    grace_s: float = GRACE_S) -> bool:
    """Spin ``nodes`` in one executor until ``done()``; False if a signal cut it short."""
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor()
    for node in nodes:
        executor.add_node(node)
    stopped_at: Optional[float] = None
    try:
        while not done():
            executor.spin_once(timeout_sec=0.05)
            if each is not None:
                each()
            if stop:
                if stopped_at is None:
                    stopped_at = time.monotonic()
                    if on_stop is not None:
                        on_stop()
                elif len(stop) > 1 or time.monotonic() - stopped_at > grace_s:
                    return False
    finally:
        executor.shutdown(timeout_sec=0.0)
    return stopped_at is None


def shutdown_rclpy() -> None:
    """``rclpy.try_shutdown()``, keeping this process's own SIGINT/SIGTERM handlers.

    rclpy's shutdown puts back, at the C level, the handlers it found when it
    was loaded (the defaults), behind Python's back: a signal in the last
    moments of a run would then kill the process.  Re-setting the handlers
    Python still records re-installs them.
    """
    import signal

    import rclpy

    rclpy.try_shutdown()
    for signum in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(signum)
        if handler is not None:
            signal.signal(signum, handler)
