"""The acknowledging subscriber's side: what it has processed, and what its next ack says."""

from __future__ import annotations

from typing import Optional, Sequence, Tuple

__all__ = ["AckCounter"]


class AckCounter:
    """Counts the samples a subscriber has processed and decides its acks.

    Acks go out every ``every`` samples (:meth:`processed` says when) and, at each flush
    (:meth:`due`), whenever a processed sample has not been acked yet (so the last ones of a
    run are acked too).  Each time the subscriptions whose samples are acknowledged match a
    new publisher (a simulator started, or restarted), the acker says "ready" (count 0,
    stamp 0), and repeats it until a sample comes, so that a simulator waits for it before
    its first sample (:mod:`gyro_sim.flow_control`).
    """

    def __init__(self, every: int = 25):
        self._every = every
        self._pending = 0
        self._last_ns: Optional[int] = None
        #: samples processed in this run (since the stamps last went back)
        self.count = 0
        #: the publisher count of each acknowledged subscription, at the last flush
        self._publishers: Tuple[int, ...] = ()
        self._hello = True  # say "ready" (at once when there is nothing to wait for)

    def processed(self, t_ns: int, count: Optional[int] = None) -> bool:
        """The sample stamped ``t_ns`` is handled; True when an ack is due now (every ``every``).

        ``count``: how many samples of this run the subscriber has processed, if it counts
        them itself (the recorder: the least over its topics); else one per new stamp is
        counted, from 1 again when the stamps go back (a restarted simulator)."""
        if count is not None:
            self.count = count
        elif self._last_ns is None or t_ns > self._last_ns:
            self.count += 1
        elif t_ns < self._last_ns:
            self.count = 1
        self._last_ns = t_ns
        self._hello = False
        self._pending += 1
        return self._pending >= self._every

    def due(self, publishers: Optional[Sequence[int]] = None) -> Optional[Tuple[int, int]]:
        """The ack to send at a flush, ``(stamp_ns, count)``, ``(0, 0)`` for "ready", or None.

        ``publishers``: the publisher count of each acknowledged subscription now (None:
        always ready).  "Ready" is said while nothing was processed since a publisher
        matched anew and every subscription has one."""
        if publishers is not None:
            counts = tuple(publishers)
            if all(n > 0 for n in counts):
                if len(counts) != len(self._publishers) or any(n > m for n, m in zip(counts, self._publishers)):
                    self._hello = True  # a publisher matched anew: perhaps a new run
            self._publishers = counts
        if self._pending == 0 or self._last_ns is None:
            if self._hello and all(n > 0 for n in self._publishers):
                return 0, 0
            return None
        self._pending = 0
        return self._last_ns, self.count
