"""The acknowledgement window: how many samples the simulator may publish now.

Acknowledgements name the last /gyro/gimbal sample handled, so they can reach no further
than the last *measured* sample: one that has handled that has handled all it was sent (the
recorder acknowledges the least over its topics), and the samples since, dropped from
/gyro/gimbal by the sensor model, must not hold the run.  What may then be queued
unacknowledged on /clock or /gyro/spin_axis is the run of drops plus the window, below the
queue depth but for a run of more than ``DATA_DEPTH - ack_window`` drops (at
drop_probability <= 0.5: 2**-100 or less).
"""

from __future__ import annotations

import bisect
from typing import Any, Dict, List

from gyro_sim.model.stepper import sample_stamp_ns

from .ledger import AckLedger

__all__ = ["SampleWindow", "BATCH"]

#: Samples published per timer callback at most, so that acknowledgements
#: (and, in one process, the subscribers) get the executor between batches.
BATCH = 50


class SampleWindow:
    """What the simulator has published (sample ``i`` stamped ``i * dt_s``, the first ``i = 1``),
    and how far the acknowledgers in ``ledger`` let it go: at most ``window`` samples past the
    slowest one's acknowledged sample, ``batch`` at a time."""

    def __init__(self, ledger: AckLedger, window: int, dt_s: float, batch: int = BATCH):
        if window < 1:
            raise ValueError(f"the acknowledgement window must be at least 1 sample, not {window}")
        self.ledger = ledger
        self.window = int(window)
        self.dt_s = dt_s
        self.batch = batch
        #: samples published (the last one's index)
        self.published = 0
        #: the last sample published on /gyro/gimbal (dropped ones are not): what acknowledgements can reach
        self.last_measured = 0
        #: the samples dropped from /gyro/gimbal (ascending): what no acknowledger is short of
        self._dropped: List[int] = []

    def stamp_ns(self, i: int) -> int:
        """The stamp of sample ``i``."""
        return sample_stamp_ns(i, self.dt_s)

    def sent(self, measured: bool) -> int:
        """One more sample is published (on /gyro/gimbal too if ``measured``): its index."""
        self.published += 1
        if measured:
            self.last_measured = self.published
        else:
            self._dropped.append(self.published)
        return self.published

    def allowed(self) -> int:
        """How many samples may go out now without outrunning an acknowledging subscriber.

        None at all: the ledger is told whom the run waits for (:meth:`AckLedger.hold`: named
        once, dropped after ``ack_timeout_s``)."""
        published_ns = self.stamp_ns(self.published)
        slowest = self.ledger.slowest_ns(published_ns)
        if slowest is None:
            return self.batch
        acked = self.ledger.index(slowest)
        if acked >= self.last_measured:
            acked = self.published  # it has all that went out on /gyro/gimbal: the drops since do not hold it
        allowed = max(0, min(self.batch, acked + self.window - self.published))
        if allowed == 0:
            need = min(self.published - self.window + 1, self.last_measured)
            self.ledger.hold(self.stamp_ns(need), published_ns)
        return allowed

    def drained(self) -> bool:
        """After the last sample: every acknowledger has the last one measured (acknowledgements
        cannot name a sample dropped from /gyro/gimbal); if not, the ledger is told whom the
        run waits for."""
        published_ns = self.stamp_ns(self.published)
        slowest = self.ledger.slowest_ns(published_ns)
        measured_ns = self.stamp_ns(self.last_measured)
        if slowest is not None and slowest < measured_ns:
            self.ledger.hold(measured_ns, published_ns)
            return False
        return True

    def measured_upto(self, i: int) -> int:
        """How many of samples 1..i went out on /gyro/gimbal (the sensor model drops some)."""
        return i - bisect.bisect_right(self._dropped, i)

    def short(self) -> Dict[str, Dict[str, Any]]:
        """Who did not get every sample published so far (:meth:`AckLedger.short`): a sample the
        sensor model dropped never went out on /gyro/gimbal, so nobody lacks it."""
        return self.ledger.short(self.published, measured=self.measured_upto)
