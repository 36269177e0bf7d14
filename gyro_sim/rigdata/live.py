"""A driver's live JointState stream into a monitor session, configured by the instrument file (pure).

What ``gyro_monitor --bag DIR --params FILE`` does to a bag's messages
(:func:`gyro_sim.app.rig_analysis.analyse_series`), one message at a time:

* the two joints found by name in each message (any order, other joints
  beside them); a message without both, or with a NaN, goes to the session
  as a missing sample (NaN angles: the estimator counts it and takes nothing);
* the angles brought onto the model's branch by :class:`~.unwrap.BranchTracker`,
  as :func:`~.unwrap.onto_branch` does offline;
* the stamps relative to the first message's (as offline: epoch stamps keep
  their nanoseconds, and the equations in gimbal angles do not care about the
  origin); :meth:`LiveRig.stamp_ns` turns one back, for acknowledgements;
* the configuration: the instrument's (:meth:`~.instrument.Instrument.monitor_values`),
  its nominal sample period the median interval of the first
  :data:`PERIOD_SAMPLES` messages (offline it is the whole series' median; the
  period only scales the estimator's hole and reset thresholds, the fits take
  every sample at its own stamp).  The session keeps the messages that come
  before it (its pending buffer) and takes them once configured.

The header stamps are taken as they are, a first one of zero too (this project's bags
and ``gyro_import``'s start at 0).  A driver that stamps nothing (two zero stamps
in a row) is timed by each message's arrival on the system clock, which the node
passes in (``received_ns``): what a rosbag2 recording of it holds as the receive
time, which ``gyro_monitor --bag`` takes for a zero stamp, so the driver is timed
the same live and offline.  A first message stamped 0 waits for the second to
tell which it is.
"""

from __future__ import annotations

import math
import statistics
from typing import List, Optional, Sequence, Tuple

from gyro_monitor.session import MonitorSession

from .foreign_bag import DEFAULT_JOINTS
from .instrument import Instrument
from .unwrap import BranchTracker

__all__ = ["PERIOD_SAMPLES", "LiveRig"]

#: messages whose stamps give the nominal sample period (their median interval) before configuring
PERIOD_SAMPLES = 5
_NAN = (math.nan, math.nan)


class LiveRig:
    """One driver's topic into ``session`` (see the module)."""

    def __init__(self, session: MonitorSession, instrument: Instrument, joints: Sequence[str] = DEFAULT_JOINTS):
        self.session = session
        self.instrument = instrument
        self.joints: Tuple[str, str] = (joints[0], joints[1])
        self._branch = BranchTracker(instrument.unwrapping())
        self._origin_ns: Optional[int] = None
        self._last_ns: Optional[int] = None  # the last stamp unwrapped (the tracker takes increasing times)
        self._first: List[int] = []
        #: whether the source stamps nothing (its times are arrivals); None until its first nonzero or second stamp
        self.unstamped: Optional[bool] = None
        self._held: Optional[Tuple[int, Sequence[str], Sequence[float]]] = None  # a first message stamped 0

    @property
    def configured(self) -> bool:
        return self.session.estimator is not None

    def stamp_ns(self, rel_ns: int) -> int:
        """The source's stamp of the sample the session knows as ``rel_ns``."""
        return rel_ns + (self._origin_ns or 0)

    def on_message(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float],
                   received_ns: Optional[int] = None) -> None:
        """One JointState message: its header stamp, joint names and positions, and when it came in
        (ns on the system clock; None: not known, the stamp is taken as it is)."""
        if self.unstamped is None and received_ns is not None:
            if stamp_ns == 0 and self._held is None:
                self._held = (received_ns, names, positions)
                return
            self.unstamped = stamp_ns == 0
            self.release()
        if self.unstamped and stamp_ns == 0 and received_ns is not None:
            stamp_ns = received_ns
        self._take(stamp_ns, names, positions)

    def release(self) -> None:
        """Pass on a first message stamped 0 still waiting for the second (at its arrival if the source
        turned out to stamp nothing, else at 0); at the end of the data too."""
        if self._held is not None:
            received_ns, names, positions = self._held
            self._held = None
            self._take(received_ns if self.unstamped else 0, names, positions)

    def _take(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float]) -> None:
        if self._origin_ns is None:
            self._origin_ns = stamp_ns
        rel = stamp_ns - self._origin_ns
        self.session.on_sample(rel, DEFAULT_JOINTS, self._angles(rel, list(names), positions))
        if not self.configured:
            self._first.append(rel)
            if len(self._first) >= PERIOD_SAMPLES:
                self.configure()

    def configure(self) -> bool:
        """Configure the session from the instrument with the stamps seen so far (at least two);
        False if there are fewer."""
        self.release()
        stamps = sorted(set(self._first))
        if len(stamps) < 2:
            return False
        median_s = statistics.median(b - a for a, b in zip(stamps, stamps[1:])) * 1e-9
        return self.session.configure(self.instrument.monitor_values(median_s), f"from {self.instrument.source}")

    def _angles(self, rel_ns: int, names: List[str], positions: Sequence[float]) -> Tuple[float, float]:
        a, b = self.joints
        if a not in names or b not in names:
            return _NAN
        i, j = names.index(a), names.index(b)
        if max(i, j) >= len(positions):
            return _NAN
        p1, p2 = float(positions[i]), float(positions[j])
        if not (math.isfinite(p1) and math.isfinite(p2)):
            return _NAN
        if self._last_ns is not None and rel_ns <= self._last_ns:
            return p1, p2  # out of order or repeated: the estimator drops it (the branch follows time only)
        self._last_ns = rel_ns
        return self._branch(rel_ns * 1e-9, p1, p2)
