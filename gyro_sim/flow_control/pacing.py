"""Pacing: the simulator publishes ``real_time_factor`` seconds of sim time per wall second."""

from __future__ import annotations

from typing import Callable, Optional

__all__ = ["Pacer"]


class Pacer:
    """How many samples are due at a real-time factor, on the clock ``clock_s`` (monotonic s).

    Anchored at the first call after a start or a change of the factor, so that the wait
    before the first sample, or the time at an earlier factor, is not made up for in a burst.
    A factor of 0 or less: not paced (as fast as the acknowledgement window allows).
    """

    def __init__(self, real_time_factor: float, dt_s: float, clock_s: Callable[[], float]):
        self._factor = float(real_time_factor)
        self._dt_s = dt_s
        self._clock_s = clock_s
        self._t0_s: Optional[float] = None
        self._t0_sample = 0

    @property
    def factor(self) -> float:
        return self._factor

    def set_factor(self, real_time_factor: float) -> None:
        """A new factor, from the current sample on (pacing anchors anew)."""
        self._factor = float(real_time_factor)
        self._t0_s = None

    def tick_period_s(self, fastest_s: float, slowest_s: float, per_tick: int) -> float:
        """How often to look for due samples: ``fastest_s`` when not paced (the acknowledgement
        window decides); paced, ``slowest_s``, the samples that fell due since the last look
        going out together (:meth:`limit`), each at most that late on the wall clock and
        stamped on its own sim time as always.  At a rate where a look would have more than
        half of ``per_tick`` samples due (the most one look publishes), looks come as often as
        that needs, down to ``fastest_s``: a late look then still catches up.  Each look is a
        pass of the executor in every process the samples reach, so one look per sample at a
        high rate cost more than the samples (a run paced at 700 samples/s: 17.2 CPU-s of
        simulator, monitor and recorder with a look every 1.4 ms, 13.0 with one every 10 ms)."""
        if self._factor <= 0.0:
            return fastest_s
        return min(max(0.5 * per_tick * self._dt_s / self._factor, fastest_s), slowest_s)

    def limit(self, n: int, published: int) -> int:
        """``n`` samples wanted after ``published``: as many of them as are due now."""
        if self._factor <= 0.0:
            return n
        now = self._clock_s()
        if self._t0_s is None:
            self._t0_s, self._t0_sample = now, published
        due = self._t0_sample + int((now - self._t0_s) * self._factor / self._dt_s) - published
        return min(n, due)
