"""The gyroscope's verdict state machine: each revolution's mean judged against its cycle (pure).

States: WAITING (no full revolution yet), CONVERGING, CONVERGED (the mean within
``tolerance_deg`` of the cycle, at 95% confidence, for ``hold_revolutions`` revolutions in a
row), DIVERGING, INCONCLUSIVE (the noise does not let the data decide), NO_CYCLE (the theory
has none: the axis heads for a pole), GIMBAL_LOCK (alpha2 reached the lock margin) and
POLAR_FOCUS.  The estimator sets POLAR_FOCUS, WAITING on leaving it, and NO_CYCLE before the
first revolution from :mod:`gyro_monitor.polar_regime`; the rest is :meth:`ConvergenceMachine.step`.

A revolution's mean is judged against the full model's cycle for the nominal torques,
unless the fitted cycle's 95% interval excludes it (:class:`Judgement`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Optional, Sequence

from .cycle_choice import cycle_mu, cycle_rho_deg, nearest_cycle
from .cycle_fit import FittedCycle
from .data_only_cycle import DataOnlyPrediction
from .revolution_cutter import Revolution
from .verdict import Z95

__all__ = ["ConvergenceMachine", "Judgement", "CYCLE_ACCURACY_DEG"]

#: How exactly two computations of one cycle's mean rho agree (the fit's integrator and the
#: return-map search each keep ~1e-9 deg): a fitted interval narrower than this (noise-free
#: data) says nothing against the nominal cycle.
CYCLE_ACCURACY_DEG = 1e-5


@dataclass(frozen=True)
class Judgement:
    """One revolution's mean against the cycle it is judged by."""

    #: the cycle's mean rho (nominal torques' exact cycle, or the fitted one), deg
    cycle_deg: float
    #: that cycle's own 95% half-width (0 for the nominal one), deg
    cycle_halfwidth_deg: float
    #: ``nominal`` or ``fitted``
    source: str
    #: |mean - cycle|, deg
    distance_deg: float
    #: 95% uncertainty of that distance, deg
    u_deg: float
    #: the part of it that is the revolution mean's own noise (more revolutions do not shrink it), deg
    noise_u_deg: float
    #: ``inside``, ``outside`` or ``undecided`` (the tolerance lies within the uncertainty)
    verdict: str


def judge(rev: Revolution, nominal_deg: float, fit: Optional[FittedCycle], tolerance_deg: float,
          fitted_only: bool = False) -> Judgement:
    """Is this revolution's mean within ``tolerance_deg`` of the cycle, at 95% confidence?

    The cycle is the full model's for the nominal torques (mean ``nominal_deg``), unless the
    fitted cycle's 95% interval excludes it: then the data say the nominal torques are off,
    and the fitted cycle (with its interval) is the target.  ``fitted_only`` (some torques are
    unknown: there is no nominal cycle, ``nominal_deg`` is the fitted one's) always takes the
    fitted cycle with its interval.  The mean's own standard error is
    the revolution's (noise and crossing jitter; the floor for clean data).
    """
    cycle, half, source = nominal_deg, 0.0, "nominal"
    if fit is not None and fit.status == "ok" and fit.ci95_deg is not None:
        lo, hi = fit.ci95_deg
        if fitted_only or not lo - CYCLE_ACCURACY_DEG <= nominal_deg <= hi + CYCLE_ACCURACY_DEG:
            cycle, half, source = float(fit.mean_rho_deg), 0.5 * (hi - lo), "fitted"
    assert rev.mean_rho_deg is not None and rev.mean_rho_se_deg is not None
    se = rev.mean_rho_se_deg
    u = Z95 * math.hypot(se, half / Z95)
    d = abs(rev.mean_rho_deg - cycle)
    verdict = "inside" if d + u <= tolerance_deg else ("outside" if d - u > tolerance_deg else "undecided")
    return Judgement(cycle, half, source, d, u, Z95 * se, verdict)


class ConvergenceMachine:
    """The verdict's state, stepped once per revolution (:meth:`step`) and on gimbal lock."""

    def __init__(self) -> None:
        self.state = "WAITING"
        #: revolutions in a row whose mean was inside the tolerance
        self.hold = 0
        #: revolutions in a row whose mean could not be told inside or outside the tolerance
        self.undecided = 0
        #: the latest comparison of a revolution's mean with the cycle it is judged against
        self.judged: Optional[Judgement] = None
        self.locked = False
        #: sim time of the first sample in gimbal lock, s
        self.lock_t_s: Optional[float] = None

    def lock(self, t_s: float) -> None:
        """A sample within the gimbal-lock margin; the first one at ``t_s`` locks the verdict."""
        if self.locked:
            return
        self.locked, self.lock_t_s = True, t_s
        # Heading for the pole on an equatorial base *is* heading for lock
        # (the outer-ring axis is Earth's axis): the verdict stays NO_CYCLE.
        if self.state != "NO_CYCLE":
            self.state = "GIMBAL_LOCK"

    def torques_changed(self) -> None:
        """New torques, a new target: the hold starts again."""
        self.hold = 0
        if self.state == "CONVERGED":
            self.state = "CONVERGING"

    def step(self, rev: Revolution, prev: Optional[Revolution], cycles: Sequence[Any], source: Optional[str],
             fit: Optional[FittedCycle], data_only: Optional[DataOnlyPrediction], polar: bool,
             options: Mapping[str, Any], fitted_only: bool = False) -> None:
        """A revolution closed (``prev``: the one before it); ``cycles`` and ``source`` are what
        :func:`gyro_monitor.cycle_choice.judged_cycles` gives, ``polar``: the axis is in the polar regime;
        ``fitted_only``: the cycles are the fitted one (see :func:`judge`)."""
        if self.locked or polar:
            return
        if not rev.returns_ok and self.state == "WAITING":
            return
        mu = rev.mu_end
        target = nearest_cycle(cycles, mu, cycle_mu)
        hold = int(options["hold_revolutions"])
        tolerance = float(options["tolerance_deg"])
        if rev.complete and target is not None:
            j = self.judged = judge(rev, cycle_rho_deg(target), fit, tolerance, fitted_only)
            if j.verdict == "inside":
                self.hold += 1
                self.undecided = 0
            elif j.verdict == "outside":
                self.hold = 0
                self.undecided = 0
            else:
                self.undecided += 1  # the hold neither grows nor restarts: no flip-flop on noise
        elif rev.complete:
            self.hold = 0
        if target is not None and self.hold >= hold:
            self.state = "CONVERGED"
            return
        if not cycles and source is not None:
            self.state = "NO_CYCLE"
            return
        j = self.judged
        if target is not None and j is not None and j.verdict == "undecided" and (
                j.noise_u_deg >= tolerance or self.undecided >= 2 * hold):
            # a revolution mean's own noise is as large as the tolerance (more revolutions will not
            # help), or the means have sat on its edge for twice the hold: this cannot be decided here
            self.state = "INCONCLUSIVE"
            return
        if self.state == "INCONCLUSIVE" and j is not None and j.verdict == "undecided":
            return  # still on the tolerance's edge: no flip back and forth
        if not rev.returns_ok:
            return  # no direction from this revolution: keep the state
        if target is not None:
            towards = self._towards(rev, prev, target, rev.mu_end - rev.mu_start, mu)
            if towards is None:  # the change is within the noise: no new direction
                if self.state not in ("CONVERGING", "DIVERGING"):
                    self.state = "CONVERGING"
                return
            self.state = "CONVERGING" if towards else "DIVERGING"
        elif cycles:
            self.state = "DIVERGING"  # only unstable cycles: the axis is leaving one
        else:
            # no theory to judge by: the data-only prediction decides once it has an answer
            d = data_only
            attracting = d is None or not d.ok or d.multiplier is None or abs(d.multiplier) < 1.0
            self.state = "CONVERGING" if attracting else "DIVERGING"

    def _towards(self, rev: Revolution, prev: Optional[Revolution], target: Any, step: float,
                 mu: float) -> Optional[bool]:
        """Is the axis heading for the target cycle?  None: the data cannot tell.

        From the distance of consecutive revolution means to the cycle, when both
        have a mean: a change within 2.8 standard errors of the difference is noise.
        Otherwise from the section values' step, as far as it goes."""
        if self.hold > 0:
            return True
        j = self.judged
        if (rev.complete and j is not None and prev is not None and prev.mean_rho_deg is not None
                and prev.index == rev.index - 1):
            assert rev.mean_rho_deg is not None
            now_d = abs(rev.mean_rho_deg - j.cycle_deg)
            prev_d = abs(prev.mean_rho_deg - j.cycle_deg)
            noise = 2.0 * math.sqrt(2.0) * j.noise_u_deg / Z95
            if now_d < prev_d - noise:
                return True
            if now_d > prev_d + noise:
                return False
            return None
        towards = step * (cycle_mu(target) - mu) > 0.0
        if not towards and j is not None and j.verdict != "outside":
            return None  # within the tolerance's reach: a step against the cycle is noise
        return towards
