"""The fit's model of the gimbal angles: seed 000's dynamics on a fixed step, and its Jacobian.

Seed 000's equation (2.1) with the drift torques (4.2) and the body torques
(7.2), integrated in its vector form ``k' = m - u x k`` in base (zeta)
coordinates -- no gimbal angles, so no chart switch at gimbal lock -- and
mapped to the real gimbal's angles with (7.4) only at the sample times.  The
steps are DOP853's (:mod:`gyro_sim.model.dop853`, its lane path) on a fixed
step of :data:`STEP_TAU` with the 7th-order dense output at the samples, so
one pass costs a few hundred right-hand sides whatever the sample rate.  The
Jacobian comes from the same pass: every unknown of the dynamics gets its own
copy of the state with an imaginary perturbation (complex-step
differentiation), which gives derivatives to rounding error, with no
difference step to tune.
"""

from __future__ import annotations

import math
from typing import Any, Callable, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from gyro_sim.model.dop853 import STAGES, dense_eval, lane_dense, lane_step
from gyro_sim.model.esg import TORQUE_NAMES, EsgParams, alpha_from_k, k_from_alpha
from gyro_sim.model.esg import spin_rate_array_fn as spin_rate_fn

__all__ = ["TORQUES", "STEP_TAU", "CS", "LOCK_COS_MIN", "LOCK_SHRINK_BELOW", "FixedStepRun", "lock_shrink",
           "model_run", "spin_rate_fn", "torque_values", "predict"]

TWO_PI = 2.0 * math.pi
#: The six torque coefficients, in the order of :class:`EsgParams`.
TORQUES = TORQUE_NAMES
#: Fixed integration step in tau (24 per revolution): against the
#: simulator's integrator the model error over ten revolutions is 4e-10 rad
#: at torques of 0.1 (test_fitted_cycle.py), far below any sensor's noise.
STEP_TAU = TWO_PI / 24.0
#: Imaginary step of the complex-step derivatives: far below rounding of the
#: real part, far above underflow of its square.
CS = 1e-30
#: Samples this near gimbal lock (|cos alpha2| below it) are not fitted:
#: alpha1 is undefined there and its residual would be the model's phase error
#: magnified by 1 / cos(alpha2).
LOCK_COS_MIN = 0.05


class FixedStepRun:
    """DOP853 on a fixed grid for many copies of a state at once, with dense output.

    ``f(t, y)`` maps states of shape ``y0.shape`` (a leading axis of steps is
    added for the dense output's extra stages, with ``t`` then an array) to
    their rates.  Each step is :func:`gyro_sim.model.dop853.lane_step`; with
    ``dense`` the dense output's extra stages of all steps come afterwards
    (:func:`~gyro_sim.model.dop853.lane_dense`, one vectorised call per stage),
    and :meth:`at` evaluates the copies anywhere in ``[t0, t1]``.  ``t1 < t0``
    integrates backwards in ``t``.

    Steps are ``step`` long (equal ones that fit the interval) unless
    ``shrink(t, y)`` returns a factor below 1 for the next ones: body
    torques turn with the platform axes ever faster near gimbal lock, and
    there the step shrinks (:func:`lock_shrink`).
    """

    def __init__(self, f: Callable[[Any, np.ndarray], np.ndarray], y0: np.ndarray, t0: float, t1: float,
                 step: float, dense: bool = True,
                 shrink: Optional[Callable[[float, np.ndarray], float]] = None):
        y = np.array(y0)
        starts: List[float] = []
        widths: List[float] = []
        olds: List[np.ndarray] = []
        all_stages: List[np.ndarray] = []
        t, remaining = float(t0), float(t1) - float(t0)
        k_first = f(t, y)
        while remaining != 0.0:
            h_max = step if shrink is None else step * shrink(t, y)
            n = max(1, math.ceil(abs(remaining) / h_max - 1e-9))
            h = remaining / n
            t_next = float(t1) if n == 1 else t + h
            starts.append(t)
            widths.append(h)
            olds.append(y)
            y, kk = lane_step(f, t, y, h, k_first, t_next)
            t = t_next
            remaining = 0.0 if n == 1 else remaining - h
            k_first = kk[STAGES]  # f at the step's end: the next step's first stage
            all_stages.append(kk)
        self.y_end = y
        self.n = len(starts)
        self._t = np.array(starts)
        self._h = np.array(widths)
        if not dense:
            return
        y_old = np.stack(olds)
        y_new = np.concatenate([y_old[1:], y[None]], axis=0)
        self._y_old = y_old
        self._coeffs = lane_dense(f, self._t, self._h, y_old, y_new, np.stack(all_stages))

    def at(self, t: np.ndarray) -> np.ndarray:
        """States at the times ``t`` (1-d), shape ``(len(t),) + y0.shape``."""
        t = np.asarray(t, dtype=float)
        sign = 1.0 if self._h[0] > 0.0 else -1.0
        idx = np.clip(np.searchsorted(sign * self._t, sign * t, side="right") - 1, 0, self.n - 1)
        return dense_eval(self._coeffs[idx], self._y_old[idx], (t - self._t[idx]) / self._h[idx])


#: With body torques the step shrinks in proportion to ``|cos(alpha2)|``
#: below this (down to 1/100): the platform axes they act on turn ever faster
#: near gimbal lock.  Measured on a custom base (rpy 20/30/40 deg, six
#: torques, passing 3.2 deg from lock): model error 6e-9 rad over ten
#: revolutions with 372 steps, against 2e-6 with the simulator's threshold
#: of 0.3 (test_fitted_cycle.py).
LOCK_SHRINK_BELOW = 0.6


def lock_shrink(r: float) -> float:
    """Step factor at ``r = |cos(alpha2)|`` when body torques act (see :data:`LOCK_SHRINK_BELOW`)."""
    return 1.0 if r >= LOCK_SHRINK_BELOW else max(0.01, r / LOCK_SHRINK_BELOW)


def model_run(params: EsgParams, torques: Sequence[Any], k0: np.ndarray, tau0: float, tau1: float,
              step: float = STEP_TAU) -> FixedStepRun:
    """Copies of the spin axis ``k0`` (shape ``(3, M)``, zeta coordinates)
    integrated from ``tau0`` to ``tau1`` under eq. (2.1); torques scalars or ``(M,)`` arrays."""
    torques = tuple(torques)
    w = spin_rate_fn(params, torques)
    body = any(bool(np.any(t != 0.0)) for t in torques[4:])

    def shrink(_tau: float, k: np.ndarray) -> float:
        return lock_shrink(math.hypot(k[1, 0].real, k[2, 0].real))

    return FixedStepRun(lambda _tau, k: w(k), k0, tau0, tau1, step, shrink=shrink if body else None)


def torque_values(free: Sequence[str], fixed: Mapping[str, float], z: np.ndarray,
                   copies: Any = 0.0) -> list:
    """The six torques for :func:`model_run`: free ones from ``z``, with their
    complex step (row ``i`` of ``copies``) when given."""
    out: list = []
    for name in TORQUES:
        if name in free:
            i = 2 + free.index(name)
            out.append(z[i] + (copies[i] if np.ndim(copies) else copies))
        else:
            out.append(float(fixed[name]))
    return out


def predict(params: EsgParams, free: Tuple[str, ...], fixed: Mapping[str, float], z: np.ndarray,
             tau: np.ndarray, alpha1_ref: np.ndarray) -> Tuple[np.ndarray, np.ndarray, FixedStepRun]:
    """Model angles with biases, stacked ``[alpha1; alpha2]``, and their Jacobian in ``z``.

    Copy ``j`` of the state carries ``i * CS`` on unknown ``j`` of the
    dynamics (the two initial angles, then the free torques); the imaginary
    part of the state divided by ``CS`` is then its derivative (complex
    step, exact to rounding).  The map from ``k`` to the angles (seed eq.
    7.4 inverted) is differentiated by hand.
    """
    nd = 2 + len(free)
    copies = np.eye(nd) * (1j * CS)
    k0 = np.stack(k_from_alpha(z[0] + copies[0], z[1] + copies[1]))  # seed eq. (7.4)
    torques = torque_values(free, fixed, z, copies)
    run = model_run(params, torques, k0, float(tau[0]), float(tau[-1]))
    states = run.at(tau)
    k = states[:, :, 0].real
    dk = states.imag / CS  # (N, 3, nd)
    k1, k2, k3 = k[:, 0], k[:, 1], k[:, 2]
    r2 = k2 * k2 + k3 * k3
    r = np.sqrt(r2)
    b1, b2 = z[-2], z[-1]
    alpha1, alpha2 = alpha_from_k((k1, k2, k3), alpha1_ref - b1)
    d1 = (-k3[:, None] * dk[:, 1] + k2[:, None] * dk[:, 2]) / r2[:, None]
    d2 = (r[:, None] * dk[:, 0] - k1[:, None] * (k2[:, None] * dk[:, 1] + k3[:, None] * dk[:, 2]) / r[:, None]) \
        / (k1 * k1 + r2)[:, None]
    n = len(tau)
    jac = np.zeros((2 * n, nd + 2))
    jac[:n, :nd] = d1
    jac[n:, :nd] = d2
    jac[:n, nd] = 1.0
    jac[n:, nd + 1] = 1.0
    return np.concatenate([alpha1 + b1, alpha2 + b2]), jac, run

