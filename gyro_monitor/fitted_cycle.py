"""The limit cycle from noisy gimbal angles: a least-squares fit of the full model.

Pure (numpy/scipy, no rclpy).  The measurement model is that of a test rig::

    alpha_i(tau_j) measured = alpha_i(tau_j) of seed 000's model + b_i + noise

with white noise of unknown level, possibly quantised, samples dropped at
will (irregular times) and no velocities.  The unknowns are the torques that
the data can identify on this base, the gimbal angles at the window's first
sample, and the two biases ``b_i``.  The fitted torques' exact cycle
(:func:`gyro_sim.theory.exact.cycles`) is the answer, with 95% intervals for
its mean rho and its multiplier from the fit's covariance and the delta
method.

The model is seed 000's equation (2.1) with the drift torques (4.2) and the
body torques (7.2), integrated in its vector form ``k' = m - u x k`` in base
(zeta) coordinates -- no gimbal angles, so no chart switch at gimbal lock --
and mapped to the real gimbal's angles with (7.4) only at the sample times.
The integrator is the simulator's 8th-order DOP853 tableau on a fixed step
of :data:`STEP_TAU` with DOP853's 7th-order dense output at the samples, so
one pass costs a few hundred right-hand sides whatever the sample rate.  The
Jacobian comes from the same pass: every unknown of the dynamics gets its own
copy of the state with an imaginary perturbation (complex-step
differentiation), which gives derivatives to rounding error, with no
difference step to tune.

Which torques are fitted: all six unless the caller holds some
(``fixed_torques``) or the data cannot tell them apart -- while the
column-scaled Jacobian's condition number exceeds :data:`COND_MAX` the most
collinear torque is held at its nominal value, and the result says so.  On
polar, equatorial and custom bases three revolutions identify all six
(condition numbers 80 to 300); on a polar base the body torques are the weakest,
nearly confounded with the biases (correlation ~0.98), and at epsilon = 0.01
they dominate the interval of the mean rho.

The interval: the covariance ``s^2 (J^T J)^-1`` of the fit (``s`` from the
residuals) pushed through the cycle by the delta method, with the gradient of
the cycle's mean rho and multiplier from one complex-step pass of the return
map (:func:`cycle_gradient`).  Over 20 seeds (moscow_stable, sigma 1e-3,
three revolutions) it covers the exact cycle as often as a 95% interval
should (test_fitted_cycle.py).

Cost is bounded by a sliding window (option ``window_revolutions``, default
10); the gimbal angles at the window's first sample are unknowns of the fit,
so nothing before the window is needed.  A refit once per revolution is
warm-started from the previous one: one model run of the window (plus a cold
start's spans of 1, 3, 9 ... revolutions the first time), a few return maps to follow the
cycle (:func:`_track_cycle`; exact.cycles' full scan only when that fails),
and one pass for the gradient.  bench/bench_fit.py measures it: 0.09 s of
CPU at one revolution, 0.16 s median (0.3 s at most) once a 10-revolution
window at 360 samples per revolution is full, and no growth after that; a
cold fit of a full window, 0.7 s.  Results depend on the history of
refits only through their starting points, by well under 1% of a standard
deviation.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Deque, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from gyro_sim.model import dop853_tableau
from gyro_sim.model.esg import TORQUE_NAMES, EsgParams, mat_vec
from gyro_sim.model.esg import spin_rate_array_fn as spin_rate_fn
from gyro_sim.model.stepper import esg_params
from gyro_sim.theory import SECTION_SIGMA, ExactCycle, exact, first_order

from .verdict import Z95

__all__ = [
    "TORQUES",
    "STEP_TAU",
    "STATUSES",
    "DEFAULT_OPTIONS",
    "FittedCycle",
    "CycleFitter",
    "FitError",
    "spin_rate_fn",
    "FixedStepRun",
    "model_run",
    "mean_rho_deg",
    "eta_revolutions",
]

TWO_PI = 2.0 * math.pi
#: The six torque coefficients, in the order of :class:`EsgParams`.
TORQUES = TORQUE_NAMES
#: Fixed integration step in tau (24 per revolution): against the
#: simulator's integrator the model error over ten revolutions is 4e-10 rad
#: at torques of 0.1 (test_fitted_cycle.py), far below any sensor's noise.
STEP_TAU = TWO_PI / 24.0

_TABLEAU = dop853_tableau.as_arrays()  # the simulator's DOP853 coefficients, as arrays
_A = _TABLEAU["A"]
_B = _TABLEAU["B"]
_C = _TABLEAU["C"]
_D = _TABLEAU["D"]
_NS = dop853_tableau.N_STAGES  # 12 stages; stage 12 is f(y_new) (FSAL); 13..15 for dense output
_POWER = dop853_tableau.INTERPOLATOR_POWER


class FixedStepRun:
    """DOP853 on a fixed grid for many copies of a state at once, with dense output.

    ``f(t, y)`` maps states of shape ``y0.shape`` (a leading axis of steps is
    added for the dense output's extra stages, with ``t`` then an array) to
    their rates.  The 12 stages per step are the simulator's tableau
    (:mod:`gyro_sim.model.integrator`); with ``dense`` the three extra stages
    of DOP853's 7th-order interpolant (Hairer, Norsett & Wanner, *Solving
    ODEs I*, II.6) are added afterwards, one vectorised call per stage for
    all steps at once, and :meth:`at` evaluates the copies anywhere in
    ``[t0, t1]``.  ``t1 < t0`` integrates backwards in ``t``.

    Steps are ``step`` long (equal ones that fit the interval) unless
    ``shrink(t, y)`` returns a factor below 1 for the next ones: body
    torques turn with the platform axes ever faster near gimbal lock, and
    there the step shrinks (:func:`lock_shrink`).
    """

    def __init__(self, f: Callable[[Any, np.ndarray], np.ndarray], y0: np.ndarray, t0: float, t1: float,
                 step: float, dense: bool = True,
                 shrink: Optional[Callable[[float, np.ndarray], float]] = None):
        y = np.array(y0)
        a_rows = [_A[i, :i] for i in range(_NS)]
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
            kk = np.empty((_NS + 4,) + y.shape, dtype=y.dtype)
            kf = kk.reshape(_NS + 4, -1)  # a view: each stage sum is one dot
            starts.append(t)
            widths.append(h)
            olds.append(y)
            kk[0] = k_first
            for i in range(1, _NS):
                kk[i] = f(t + h * _C[i], y + h * (a_rows[i] @ kf[:i]).reshape(y.shape))
            y = y + h * (_B @ kf[:_NS]).reshape(y.shape)
            t = float(t1) if n == 1 else t + h
            remaining = 0.0 if n == 1 else remaining - h
            k_first = f(t, y)
            kk[_NS] = k_first
            all_stages.append(kk)
        self.y_end = y
        self.n = len(starts)
        self._t = np.array(starts)
        self._h = np.array(widths)
        if not dense:
            return
        y_old = np.stack(olds)
        stages = np.stack(all_stages)
        flat = stages.reshape(self.n, _NS + 4, -1)
        hs = self._h.reshape((self.n,) + (1,) * y.ndim)
        t_col = self._t.reshape((self.n,) + (1,) * (y.ndim - 1)) if y.ndim > 1 else self._t
        h_col = self._h.reshape(t_col.shape)
        for s_i in range(_NS + 1, _NS + 4):
            dy = (_A[s_i, :s_i] @ flat[:, :s_i]).reshape(y_old.shape) * hs
            stages[:, s_i] = f(t_col + h_col * _C[s_i], y_old + dy)
        y_new = np.concatenate([y_old[1:], y[None]], axis=0)
        delta = y_new - y_old
        f_old = stages[:, 0]
        f_new = stages[:, _NS]
        coeffs = np.empty((self.n, _POWER) + y.shape, dtype=y.dtype)
        coeffs[:, 0] = delta
        coeffs[:, 1] = hs * f_old - delta
        coeffs[:, 2] = 2.0 * delta - hs * (f_new + f_old)
        coeffs[:, 3:] = (_D @ flat).reshape((self.n, _POWER - 3) + y.shape) * hs[:, None]
        self._y_old = y_old
        self._coeffs = coeffs

    def at(self, t: np.ndarray) -> np.ndarray:
        """States at the times ``t`` (1-d), shape ``(len(t),) + y0.shape``."""
        t = np.asarray(t, dtype=float)
        sign = 1.0 if self._h[0] > 0.0 else -1.0
        idx = np.clip(np.searchsorted(sign * self._t, sign * t, side="right") - 1, 0, self.n - 1)
        x = (t - self._t[idx]) / self._h[idx]
        x = x[(slice(None),) + (None,) * (self._y_old.ndim - 1)]
        coeffs = self._coeffs[idx]
        y = np.zeros_like(self._y_old[idx])
        for i in range(_POWER):
            y = y + coeffs[:, _POWER - 1 - i]
            y = y * x if i % 2 == 0 else y * (1.0 - x)
        return y + self._y_old[idx]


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


# -- the least-squares fit ----------------------------------------------------
#: Imaginary step of the complex-step derivatives: far below rounding of the
#: real part, far above underflow of its square.
_CS = 1e-30
#: Samples this near gimbal lock (|cos alpha2| below it) are not fitted:
#: alpha1 is undefined there and its residual would be the model's phase error
#: magnified by 1 / cos(alpha2).
LOCK_COS_MIN = 0.05


#: A Gauss-Newton step within this many standard deviations in every
#: unknown is taken as the converged answer (see :func:`_least_squares`):
#: on a warm refit, and from a cold start.
ACCEPT_SD = 2.0
COLD_ACCEPT_SD = 0.01


class FitError(Exception):
    """The fit cannot give an answer (singular, diverged, non-finite)."""


@dataclass
class _Fit:
    """One converged fit on one data window."""

    z: np.ndarray  # [alpha1_0, alpha2_0, free torques..., b1, b2]
    cov: np.ndarray
    free: Tuple[str, ...]
    torques: Dict[str, float]
    noise: float
    rms: float
    n_samples: int
    tau0: float
    tau1: float
    run: FixedStepRun
    iterations: int
    #: lag-1 autocorrelation of the residuals, the larger of the two angles'
    lag1: float

    @property
    def sd(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov))


def _torque_values(free: Sequence[str], fixed: Mapping[str, float], z: np.ndarray,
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


def _predict(params: EsgParams, free: Tuple[str, ...], fixed: Mapping[str, float], z: np.ndarray,
             tau: np.ndarray, alpha1_ref: np.ndarray) -> Tuple[np.ndarray, np.ndarray, FixedStepRun]:
    """Model angles with biases, stacked ``[alpha1; alpha2]``, and their Jacobian in ``z``.

    Copy ``j`` of the state carries ``i * _CS`` on unknown ``j`` of the
    dynamics (the two initial angles, then the free torques); the imaginary
    part of the state divided by ``_CS`` is then its derivative (complex
    step, exact to rounding).  The map from ``k`` to the angles (seed eq.
    7.4 inverted) is differentiated by hand.
    """
    nd = 2 + len(free)
    copies = np.eye(nd) * (1j * _CS)
    a1 = z[0] + copies[0]
    a2 = z[1] + copies[1]
    c2 = np.cos(a2)
    k0 = np.stack([np.sin(a2), -np.sin(a1) * c2, np.cos(a1) * c2])  # seed eq. (7.4)
    torques = _torque_values(free, fixed, z, copies)
    run = model_run(params, torques, k0, float(tau[0]), float(tau[-1]))
    states = run.at(tau)
    k = states[:, :, 0].real
    dk = states.imag / _CS  # (N, 3, nd)
    k1, k2, k3 = k[:, 0], k[:, 1], k[:, 2]
    r2 = k2 * k2 + k3 * k3
    r = np.sqrt(r2)
    b1, b2 = z[-2], z[-1]
    alpha1 = np.arctan2(-k2, k3)
    alpha1 = alpha1 + TWO_PI * np.round((alpha1_ref - b1 - alpha1) / TWO_PI)
    alpha2 = np.arctan2(k1, r)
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


def _least_squares(params: EsgParams, free: Tuple[str, ...], fixed: Mapping[str, float], z0: np.ndarray,
                   tau: np.ndarray, y1: np.ndarray, y2: np.ndarray, accept_sd: float = COLD_ACCEPT_SD,
                   max_iter: int = 40) -> _Fit:
    """Levenberg-Marquardt on column-scaled Jacobians, deterministic.

    Converged when every component of the Gauss-Newton step is within
    ``accept_sd`` standard deviations: that step is taken without another
    model run.  What it leaves is the quadratic term of a Gauss-Newton step,
    (step / sd)^2 times the model's relative curvature over one sd; measured
    on moscow_stable at sigma 1e-3 (one refit per revolution), single steps
    of up to 3 sd land within 0.006 sd of the fully converged fit, and the
    next refit starts from there.  A warm refit (one more revolution of data)
    is therefore one model run.  From a cold start the model can be far from
    linear over a standard deviation (near the pole, say), so there the
    default :data:`COLD_ACCEPT_SD` asks for a step of 1% of an sd.
    """
    y = np.concatenate([y1, y2])
    m = len(y)
    p = len(z0)
    if m <= p:
        raise FitError(f"{m} residuals for {p} unknowns")

    def evaluate(z: np.ndarray):
        with np.errstate(all="ignore"):  # a wild trial step may leave the sphere: judged below
            pred, jac, run = _predict(params, free, fixed, z, tau, y1)
        res = y - pred
        if not (np.all(np.isfinite(res)) and np.all(np.isfinite(jac))):
            return None
        return res, jac, run, float(res @ res)

    z = np.array(z0, dtype=float)
    cur = evaluate(z)
    if cur is None:
        raise FitError("the model is not finite at the starting point")
    lam = 0.0
    for it in range(1, max_iter + 1):
        res, jac, run, cost = cur
        scale = np.sqrt(np.einsum("ij,ij->j", jac, jac))
        if not np.all(scale > 0.0):
            raise FitError("an unknown has no effect on the data")
        js = jac / scale
        # The scaled normal equations, p x p: with unit columns their condition
        # number is the square of the Jacobian's (a few 1e4 here), far from
        # trouble, and an SVD of the tall Jacobian costs a hundred times more.
        info, grad = js.T @ js, js.T @ res
        ev, vec = np.linalg.eigh(info)
        if not ev[0] > ev[-1] * 1e-14:
            raise FitError(f"singular fit (condition number {math.sqrt(ev[-1] / max(ev[0], 1e-300)):.3g})")
        # Levenberg-Marquardt: (Js^T Js + lam I) d = Js^T r
        step = (vec @ ((vec.T @ grad) / (ev + lam))) / scale
        s2 = cost / (m - p)
        cov = (vec / ev) @ vec.T * s2 / np.outer(scale, scale)
        sd = np.sqrt(np.diag(cov))
        if lam == 0.0 and np.all(np.abs(step) <= accept_sd * sd):
            z = z + step
            n = len(tau)
            lag1 = max(float(res[:n - 1] @ res[1:n]) / max(float(res[:n] @ res[:n]), 1e-300),
                       float(res[n:-1] @ res[n + 1:]) / max(float(res[n:] @ res[n:]), 1e-300))
            torques = dict(zip(TORQUES, (float(t) for t in _torque_values(free, fixed, z))))
            return _Fit(z=z, cov=cov, free=free, torques=torques,
                        noise=math.sqrt(s2), rms=math.sqrt(cost / m), n_samples=len(tau),
                        tau0=float(tau[0]), tau1=float(tau[-1]), run=run, iterations=it, lag1=lag1)
        trial = evaluate(z + step)
        if trial is not None and trial[3] < cost:
            z, cur = z + step, trial
            lam = 0.0 if lam < 1e-6 else lam * 0.1
        else:
            lam = 1e-4 if lam == 0.0 else lam * 10.0
            if lam > 1e8:
                raise FitError("Levenberg-Marquardt made no progress")
    raise FitError(f"no convergence in {max_iter} iterations")


# -- the cycle of the fitted torques, and its interval -------------------------
#: Section-mu step of the second differences in :func:`cycle_gradient`.
_D_MU_GRAD = 2e-5
#: Fixed step in sigma of the return map in :func:`cycle_gradient`.
_SECTION_STEP = TWO_PI / 24.0


def _track_cycle(params: EsgParams, near: Optional[ExactCycle], max_iter: int = 8) -> Optional[ExactCycle]:
    """The cycle of ``params`` next to a known cycle of nearby torques.

    Secant iterations on ``g = P(mu) - mu`` of the full model's return map
    (:func:`gyro_sim.theory.exact.return_map`), the first step with the
    known cycle's slope, until ``|g| < 1e-13`` (the mean rho then agrees
    with exact.cycles' to ~1e-11 deg).  From a refit's torques the fixed
    point has moved by ~1e-5 in mu, so this takes three or four maps instead
    of exact.cycles' scan of a hundred.  The multiplier returned is the
    secant's estimate; :func:`cycle_gradient` gives the accurate one.  None
    when it does not converge (or there is no ``near``); the caller then
    scans with exact.cycles.
    """
    if near is None:
        return None
    mu, slope = near.section_mu, near.multiplier
    last: Optional[Tuple[float, float]] = None  # (mu, g) of the previous iterate, for the secant
    for _ in range(max_iter):
        orbit = exact.return_map(params, mu)
        if orbit is None:
            return None
        g = orbit[0] - mu
        if last is not None and mu != last[0]:
            slope = 1.0 + (g - last[1]) / (mu - last[0])
        if abs(g) < 1e-13:
            break
        last = (mu, g)
        mu -= g / (slope - 1.0)
        if not -1.0 < mu < 1.0 or abs(mu - near.section_mu) > 0.05:
            return None
    else:
        return None
    return ExactCycle(section_mu=mu, section_rho_deg=math.degrees(math.acos(mu)), mean_rho_deg=orbit[2],
                      period_tau=orbit[1], multiplier=slope)


def _first_order_guess(params: EsgParams) -> Optional[ExactCycle]:
    """A starting point for :func:`_track_cycle` on a cold start: the stable
    first-order cycle (seed 000 eqs. 5.1, 7.7), with the multiplier of one
    revolution of its averaged rate, ``exp(2 pi f'(mu*))``."""
    stable = [c for c in first_order.cycles(params) if c.stable]
    if len(stable) != 1:
        return None
    c = stable[0]
    return ExactCycle(section_mu=c.mu, section_rho_deg=c.rho_deg, mean_rho_deg=c.rho_deg, period_tau=TWO_PI,
                      multiplier=math.exp(TWO_PI * c.slope))


def _choose_cycle(found: Sequence[ExactCycle], rho_now_deg: Optional[float]) -> Optional[ExactCycle]:
    """The stable cycle the motion is heading for: the one nearest the
    current revolution's mean rho (the first stable one if unknown)."""
    stable = [c for c in found if c.stable]
    if not stable:
        return None
    if rho_now_deg is None:
        return stable[0]
    return min(stable, key=lambda c: abs(c.mean_rho_deg - rho_now_deg))


def cycle_gradient(params: EsgParams, cycle: ExactCycle,
                   free: Sequence[str]) -> Optional[Tuple[np.ndarray, float]]:
    """``d(mean_rho_deg, multiplier) / d(free torques)`` at a cycle, shape ``(2, len(free))``, and the multiplier.

    One vectorised pass of the return map in the form
    :mod:`gyro_sim.theory.exact` integrates (sigma as the clock, seed eqs.
    2.1 and 2.4), from ``mu* - d, mu*, mu* + d``, each with one complex-step
    copy per free torque.  With ``g = P(mu) - mu`` and ``R`` the mean rho of
    one turn, the implicit function theorem gives

        dmu*/dm = -P_m / (P_mu - 1),   d(mean rho)/dm = R_m + R_mu dmu*/dm,
        d(multiplier)/dm = P_mu_mu dmu*/dm + P_mu_m,

    the mu-derivatives by central differences of step :data:`_D_MU_GRAD`;
    ``P_mu`` is the multiplier itself (it agrees with exact.cycles' to 1e-7,
    test_fitted_cycle.py).  None where the map does not exist along the way.
    """
    free = tuple(free)
    nf = len(free)
    d = min(_D_MU_GRAD, 0.25 * (1.0 - abs(cycle.section_mu)))
    mus = cycle.section_mu + d * np.array([-1.0, 0.0, 1.0])
    copies = np.vstack([np.zeros(nf), np.eye(nf)]) * (1j * _CS)  # (1 + nf, nf)
    torques = []
    for name in TORQUES:
        value = float(getattr(params, name))
        if name in free:
            torques.append(np.tile(value + copies[:, free.index(name)], 3))
        else:
            torques.append(value)
    mu0 = np.repeat(mus, nf + 1).astype(complex)
    y0 = np.stack([mu0, np.zeros_like(mu0), np.zeros_like(mu0)])
    s = np.asarray(params.matrix)
    w = spin_rate_fn(params, torques)
    bad = [False]

    def f(sigma: Any, y: np.ndarray) -> np.ndarray:
        mu = y[0]
        r = np.sqrt(1.0 - mu * mu)
        cs, ss = math.cos(sigma), math.sin(sigma)
        wx = s.T @ w(s @ np.stack([r * cs, r * ss, mu]))
        sigma_rate = (cs * wx[1] - ss * wx[0]) / r  # seed (2.4), second line
        if np.any(sigma_rate.real > -exact.SIGMA_RATE_MIN) or np.any(r.real < exact.SIN_RHO_MIN):
            bad[0] = True
        dtau = 1.0 / sigma_rate
        return np.stack([wx[2] * dtau, dtau, np.arccos(mu) * dtau])

    def shrink(sigma: float, y: np.ndarray) -> float:
        mu = float(y[0, 0].real)
        r = math.sqrt(max(0.0, 1.0 - mu * mu))
        kz = mat_vec(params.matrix, (r * math.cos(sigma), r * math.sin(sigma), mu))
        return lock_shrink(math.hypot(kz[1], kz[2]))

    with np.errstate(all="ignore"):
        run = FixedStepRun(f, y0, SECTION_SIGMA, SECTION_SIGMA - TWO_PI, _SECTION_STEP, dense=False,
                           shrink=shrink if (params.mc1 or params.mc2) else None)
    end = run.y_end
    if bad[0] or not np.all(np.isfinite(end)):
        return None
    p_val = end[0].reshape(3, nf + 1)
    r_val = (end[2] / end[1] * (180.0 / math.pi)).reshape(3, nf + 1)
    p0, r0 = p_val[:, 0].real, r_val[:, 0].real
    p_m = p_val[:, 1:].imag / _CS  # (3, nf): dP/dm at mu* - d, mu*, mu* + d
    r_m = r_val[:, 1:].imag / _CS
    p_mu = (p0[2] - p0[0]) / (2.0 * d)
    p_mumu = (p0[2] - 2.0 * p0[1] + p0[0]) / (d * d)
    r_mu = (r0[2] - r0[0]) / (2.0 * d)
    p_mum = (p_m[2] - p_m[0]) / (2.0 * d)
    dmu = -p_m[1] / (p_mu - 1.0)
    return np.stack([r_m[1] + r_mu * dmu, p_mumu * dmu + p_mum]), float(p_mu)


# -- the result ----------------------------------------------------------------
STATUSES = ("ok", "not_enough_data", "no_cycle", "failed")
#: Two-sided 95% point of the standard normal.

#: Options of :class:`CycleFitter` and their defaults.
DEFAULT_OPTIONS: Dict[str, float] = {
    # the ETA counts revolutions until the measured mean is this close to the cycle
    "tolerance_deg": 0.05,
    # the fit uses at most this many revolutions of the most recent samples
    "window_revolutions": 10.0,
    # below this span of data, or this many samples, there is no answer
    "min_revolutions": 0.9,
    "min_samples": 60,
    # a 95% half-width above this is reported as not enough data: the delta
    # method's linearisation is not trusted that far
    "max_halfwidth_deg": 2.0,
}
#: Residuals of a model that describes the data are white; a lag-1
#: autocorrelation above this means it does not (a torque changed in the
#: window, a random drift torque, a wrong base or latitude): no answer.
MAX_LAG1 = 0.5
#: Residuals below this RMS are the fit's own integration error, not a misfit: the
#: data are noise-free (the simulator without a sensor model), where the model is
#: exact and its residuals are smooth (correlated) rounding; no whiteness test then.
MODEL_FLOOR_RAD = 1e-7
#: A scaled Jacobian whose condition number exceeds this leaves a torque
#: unidentified: the most collinear torque is fixed at its nominal value.
COND_MAX = 1e6


@dataclass(frozen=True)
class FittedCycle:
    """The exact cycle of the fitted torques, with its uncertainty.

    Numbers are None unless ``status`` says they mean something: with
    ``not_enough_data`` and ``failed`` there are none; with ``no_cycle`` the
    fit itself (torques, biases, noise) is given but no cycle.
    """

    status: str
    message: str
    mean_rho_deg: Optional[float] = None
    ci95_deg: Optional[Tuple[float, float]] = None
    multiplier: Optional[float] = None
    multiplier_ci95: Optional[Tuple[float, float]] = None
    period_tau: Optional[float] = None
    section_rho_deg: Optional[float] = None
    torques: Dict[str, float] = field(default_factory=dict)
    torques_sd: Dict[str, float] = field(default_factory=dict)
    #: torques not fitted (unidentifiable here): held at their nominal value, sd 0
    fixed_torques: Tuple[str, ...] = ()
    bias_rad: Optional[Tuple[float, float]] = None
    bias_sd_rad: Optional[Tuple[float, float]] = None
    noise_rad: Optional[float] = None
    residual_rms_rad: Optional[float] = None
    residual_lag1: Optional[float] = None
    revolutions_used: float = 0.0
    samples_used: int = 0
    samples_skipped: int = 0
    #: mean rho of the measured angles (bias removed) over the last period
    rho_now_deg: Optional[float] = None
    eta_revolutions: Optional[float] = None
    iterations: int = 0

    @property
    def half_width_deg(self) -> Optional[float]:
        if self.ci95_deg is None:
            return None
        return 0.5 * (self.ci95_deg[1] - self.ci95_deg[0])

    def to_json(self) -> Dict[str, Any]:
        """Plain JSON types (None for a number there is no answer for)."""

        def pair(v: Optional[Tuple[float, float]]) -> Optional[List[float]]:
            return None if v is None else [float(v[0]), float(v[1])]

        return {
            "status": self.status,
            "message": self.message,
            "mean_rho_deg": self.mean_rho_deg,
            "ci95_deg": pair(self.ci95_deg),
            "multiplier": self.multiplier,
            "multiplier_ci95": pair(self.multiplier_ci95),
            "period_tau": self.period_tau,
            "section_rho_deg": self.section_rho_deg,
            "torques": dict(self.torques),
            "torques_sd": dict(self.torques_sd),
            "fixed_torques": list(self.fixed_torques),
            "bias_rad": pair(self.bias_rad),
            "bias_sd_rad": pair(self.bias_sd_rad),
            "noise_rad": self.noise_rad,
            "residual_rms_rad": self.residual_rms_rad,
            "residual_lag1": self.residual_lag1,
            "revolutions_used": self.revolutions_used,
            "samples_used": self.samples_used,
            "samples_skipped": self.samples_skipped,
            "rho_now_deg": self.rho_now_deg,
            "eta_revolutions": self.eta_revolutions,
            "iterations": self.iterations,
        }


def mean_rho_deg(params: EsgParams, tau: np.ndarray, alpha1: np.ndarray, alpha2: np.ndarray) -> float:
    """Time-weighted mean cone angle (trapezoid in tau) of gimbal samples.

    ``k_zeta`` from eq. (7.4), ``k_xi = S^T k_zeta``, rho from (2.2).
    """
    c2 = np.cos(alpha2)
    kz = np.stack([np.sin(alpha2), -np.sin(alpha1) * c2, np.cos(alpha1) * c2])
    kx = np.asarray(params.matrix).T @ kz
    rho = np.arctan2(np.hypot(kx[0], kx[1]), kx[2])
    if len(tau) < 2:
        return math.degrees(float(rho[0]))
    return math.degrees(float(np.trapezoid(rho, tau) / (tau[-1] - tau[0])))


def eta_revolutions(distance_deg: float, tolerance_deg: float, multiplier: float) -> Optional[float]:
    """Revolutions until a distance shrinking by ``|multiplier|`` per revolution is within tolerance.

    Zero when already within; None when the cycle does not attract
    (``|multiplier| >= 1``) or does so in no finite time (0).
    """
    if distance_deg <= tolerance_deg:
        return 0.0
    q = abs(multiplier)
    if not 0.0 < q < 1.0:
        return None
    return math.log(tolerance_deg / distance_deg) / math.log(q)


# -- the fitter the monitor feeds --------------------------------------------------
class CycleFitter:
    """Collects gimbal samples and fits the full model to a sliding window of them.

    ``add`` is O(1); ``refit`` runs the fit on the last
    ``window_revolutions`` revolutions of samples (so its cost stops growing
    once the window is full), warm-started from the previous fit when there
    is one (the angles at the new window start taken from its trajectory),
    else grown from one revolution by spans tripling each time so that a 30% error in
    the nominal torques is corrected before the phase error accumulates.

    When the torques of the run itself change, the window mixes two models:
    the caller should :meth:`reset`.
    """

    def __init__(self, values: Mapping[str, Any], options: Optional[Mapping[str, Any]] = None, *,
                 fixed_torques: Sequence[str] = ()):
        unknown = [t for t in fixed_torques if t not in TORQUES]
        if unknown:
            raise ValueError(f"fixed_torques: unknown torque(s) {', '.join(map(repr, unknown))}; "
                             f"expected some of {', '.join(TORQUES)}")
        #: torques held at their nominal values by the caller's choice (known
        #: to be zero on this rig, say); the others are fitted if identifiable
        self.fixed_torques = tuple(t for t in TORQUES if t in fixed_torques)
        opts = dict(DEFAULT_OPTIONS)
        for name in DEFAULT_OPTIONS:
            if options is not None and name in options:
                value = options[name]
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                        or value <= 0:
                    raise ValueError(f"option {name} must be a positive number, got {value!r}")
                opts[name] = float(value)
        self.options = opts
        self._tau: Deque[float] = deque()
        self._a1: Deque[float] = deque()
        self._a2: Deque[float] = deque()
        self.skipped = 0
        self._prev: Optional[_Fit] = None
        self._cycle: Optional[ExactCycle] = None
        self.set_nominal(values)

    def set_nominal(self, values: Mapping[str, Any]) -> None:
        """New nominal parameters (the run's /gyro/config): the next fit starts from them.

        Raises ValueError naming a missing or bad value.
        """
        try:
            params = esg_params(values)
        except KeyError as exc:
            raise ValueError(f"nominal parameters lack {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise ValueError(f"bad nominal parameters: {exc}") from None
        self.params = params
        self.nominal = {t: float(getattr(params, t)) for t in TORQUES}
        self._prev = None
        self._cycle = None

    def reset(self) -> None:
        """Forget every sample and the previous fit (a new run)."""
        self._tau.clear()
        self._a1.clear()
        self._a2.clear()
        self.skipped = 0
        self._prev = None
        self._cycle = None

    def add(self, tau: float, alpha1: float, alpha2: float) -> None:
        """One sample: ``tau = t_s * earth_rate``, the measured ring angles (rad).

        Non-finite samples and samples not later than the last are skipped
        and counted.  Samples that fall out of the window are dropped.
        """
        try:
            tau, alpha1, alpha2 = float(tau), float(alpha1), float(alpha2)
        except (TypeError, ValueError):
            self.skipped += 1
            return
        if not (math.isfinite(tau) and math.isfinite(alpha1) and math.isfinite(alpha2)) \
                or (self._tau and tau <= self._tau[-1]):
            self.skipped += 1
            return
        self._tau.append(tau)
        self._a1.append(alpha1)
        self._a2.append(alpha2)
        span = self.options["window_revolutions"] * TWO_PI
        while tau - self._tau[0] > span:
            self._tau.popleft()
            self._a1.popleft()
            self._a2.popleft()

    @property
    def samples(self) -> int:
        return len(self._tau)

    # -- the fit ----------------------------------------------------------------
    def refit(self) -> FittedCycle:
        """Fit the samples in the window; never raises on bad data."""
        tau = np.fromiter(self._tau, float, len(self._tau))
        y1 = np.fromiter(self._a1, float, len(self._a1))
        y2 = np.fromiter(self._a2, float, len(self._a2))
        keep = np.abs(np.cos(y2)) >= LOCK_COS_MIN
        tau, y1, y2 = tau[keep], y1[keep], y2[keep]
        skipped = self.skipped + int(np.count_nonzero(~keep))
        n = len(tau)
        revs = float((tau[-1] - tau[0]) / TWO_PI) if n else 0.0
        base = dict(revolutions_used=revs, samples_used=n, samples_skipped=skipped)
        if n < self.options["min_samples"] or revs < self.options["min_revolutions"]:
            return FittedCycle("not_enough_data",
                               f"{n} samples over {revs:.3g} revolutions; the fit needs at least "
                               f"{self.options['min_samples']:.0f} samples over "
                               f"{self.options['min_revolutions']:g} revolutions", **base)
        try:
            fit = self._fit(tau, y1, y2)
        except (FitError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            self._prev = self._cycle = None
            return FittedCycle("failed", f"the fit failed: {exc}", **base)
        self._prev = fit
        return self._result(fit, tau, y1, y2, base)

    def _fit(self, tau: np.ndarray, y1: np.ndarray, y2: np.ndarray) -> _Fit:
        prev = self._prev
        if prev is not None and prev.tau0 <= tau[0] <= prev.tau1:
            k = prev.run.at(tau[:1])[0, :, 0].real
            b1, b2 = prev.z[-2], prev.z[-1]
            a1 = math.atan2(-k[1], k[2])
            a1 += TWO_PI * round((y1[0] - b1 - a1) / TWO_PI)
            z0 = np.array([a1, math.atan2(k[0], math.hypot(k[1], k[2]))]
                          + [prev.torques[t] for t in prev.free] + [b1, b2])
            try:
                return _least_squares(self.params, prev.free, self.nominal, z0, tau, y1, y2, ACCEPT_SD)
            except FitError:
                pass  # fall back to a cold start below
        free = self._identifiable(tau, y1, y2)
        z = np.array([y1[0], y2[0]] + [self.nominal[t] for t in free] + [0.0, 0.0])
        end = tau[0] + TWO_PI
        while True:
            part = tau <= end
            fit = _least_squares(self.params, free, self.nominal, z, tau[part], y1[part], y2[part])
            if part[-1]:
                return fit
            z = fit.z
            end = tau[0] + 3.0 * (end - tau[0])

    def _identifiable(self, tau: np.ndarray, y1: np.ndarray, y2: np.ndarray) -> Tuple[str, ...]:
        """Torques the window's data can tell apart, from the Jacobian at the nominal values.

        While the column-scaled Jacobian's condition number exceeds
        :data:`COND_MAX`, the torque with the largest variance inflation
        (diagonal of the scaled inverse Fisher information) is fixed.
        """
        free = [t for t in TORQUES if t not in self.fixed_torques]
        z = np.array([y1[0], y2[0]] + [self.nominal[t] for t in free] + [0.0, 0.0])
        with np.errstate(all="ignore"):
            _, jac, _ = _predict(self.params, tuple(free), self.nominal, z, tau, y1)
        if not np.all(np.isfinite(jac)):
            raise FitError("the model is not finite at the nominal torques")
        names = tuple(free)
        cols = list(range(jac.shape[1]))
        while free:
            j = jac[:, cols]
            scale = np.sqrt(np.einsum("ij,ij->j", j, j))
            js = j / np.where(scale > 0.0, scale, 1.0)
            info = js.T @ js
            ev = np.linalg.eigvalsh(info)  # squares of the singular values of js
            if np.all(scale > 0.0) and ev[0] * COND_MAX ** 2 >= ev[-1]:
                break
            info_inv = np.linalg.pinv(info)
            torque_cols = [i for i, c in enumerate(cols) if 2 <= c < 2 + len(names)]
            worst = max(torque_cols, key=lambda i: (info_inv[i, i] if scale[i] > 0.0 else math.inf))
            free.remove(names[cols[worst] - 2])
            del cols[worst]
        return tuple(free)

    def _find_cycle(self, params: EsgParams, free: Sequence[str], rho_now_deg: float
                    ) -> Tuple[Sequence[ExactCycle], Optional[ExactCycle], Optional[np.ndarray]]:
        """``(cycles scanned, the stable cycle, its gradient)`` for the fitted torques.

        The cycle is followed from the previous refit's (or the first-order
        one) when that converges to a stable cycle; otherwise it is the
        stable cycle of exact.cycles nearest the current mean rho.  No cycle:
        None; a cycle whose gradient cannot be taken: no gradient.
        """
        tracked = _track_cycle(params, self._cycle or _first_order_guess(params))
        if tracked is not None and tracked.stable:
            out = cycle_gradient(params, tracked, free)
            if out is not None and abs(out[1]) < 1.0:
                return (), replace(tracked, multiplier=out[1]), out[0]
        found = exact.cycles(params)
        best = _choose_cycle(found, rho_now_deg)
        out = cycle_gradient(params, best, free) if best is not None else None
        if best is None or out is None:
            return found, best, None
        return found, replace(best, multiplier=out[1]), out[0]

    def _result(self, fit: _Fit, tau: np.ndarray, y1: np.ndarray, y2: np.ndarray,
                base: Dict[str, Any]) -> FittedCycle:
        nf = len(fit.free)
        sd = fit.sd
        torques_sd = {t: (float(sd[2 + fit.free.index(t)]) if t in fit.free else 0.0) for t in TORQUES}
        b1, b2 = float(fit.z[-2]), float(fit.z[-1])
        fitted = dict(
            torques=dict(fit.torques), torques_sd=torques_sd,
            fixed_torques=tuple(t for t in TORQUES if t not in fit.free),
            bias_rad=(b1, b2), bias_sd_rad=(float(sd[-2]), float(sd[-1])),
            noise_rad=fit.noise, residual_rms_rad=fit.rms, residual_lag1=fit.lag1, iterations=fit.iterations,
            **base)
        if fit.lag1 > MAX_LAG1 and fit.rms > MODEL_FLOOR_RAD:
            return FittedCycle("failed", f"the residuals are correlated (lag-1 autocorrelation {fit.lag1:.2f} > "
                               f"{MAX_LAG1}): the model does not describe these data", **base)
        try:
            params = replace(self.params, **fit.torques)
        except ValueError as exc:
            return FittedCycle("failed", f"fitted torques are not a model: {exc}", **base)
        rough_now = mean_rho_deg(params, *_last_span(tau, y1 - b1, y2 - b2, TWO_PI))
        found, cycle, grad = self._find_cycle(params, fit.free, rough_now)
        self._cycle = cycle if grad is not None else None
        if cycle is None:
            others = ", ".join(f"{c.mean_rho_deg:.3f} deg (multiplier {c.multiplier:.3f})" for c in found)
            return FittedCycle("no_cycle", "the fitted torques have no stable cycle"
                               + (f"; unstable: {others}" if others else ""), **fitted)
        if grad is None:
            return FittedCycle("failed", "the return map does not exist next to the fitted cycle", **fitted)
        cov_t = fit.cov[2:2 + nf, 2:2 + nf]
        var = np.einsum("ij,jk,ik->i", grad, cov_t, grad)
        half_rho, half_mult = (Z95 * math.sqrt(max(0.0, float(v))) for v in var)
        rho_now = mean_rho_deg(params, *_last_span(tau, y1 - b1, y2 - b2, cycle.period_tau))
        if half_rho > self.options["max_halfwidth_deg"]:
            return FittedCycle("not_enough_data",
                               f"the 95% interval of the cycle's mean rho is +-{half_rho:.3g} deg, wider than "
                               f"max_halfwidth_deg = {self.options['max_halfwidth_deg']:g}", **fitted)
        eta = eta_revolutions(abs(rho_now - cycle.mean_rho_deg), self.options["tolerance_deg"], cycle.multiplier)
        unidentified = [t for t in fitted["fixed_torques"] if t not in self.fixed_torques]
        fixed_note = "".join([
            f"; held at nominal by request: {', '.join(self.fixed_torques)}" if self.fixed_torques else "",
            f"; held at nominal (not identifiable here): {', '.join(unidentified)}" if unidentified else ""])
        return FittedCycle(
            "ok", f"fit of {nf} torques, 2 initial angles and 2 biases to {base['samples_used']} samples"
            + fixed_note,
            mean_rho_deg=cycle.mean_rho_deg, ci95_deg=(cycle.mean_rho_deg - half_rho, cycle.mean_rho_deg + half_rho),
            multiplier=cycle.multiplier,
            multiplier_ci95=(cycle.multiplier - half_mult, cycle.multiplier + half_mult),
            period_tau=cycle.period_tau, section_rho_deg=cycle.section_rho_deg,
            rho_now_deg=rho_now, eta_revolutions=eta, **fitted)


def _last_span(tau: np.ndarray, a1: np.ndarray, a2: np.ndarray,
               span: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The samples of the last ``span`` of tau (all of them if the data are shorter)."""
    keep = tau >= tau[-1] - span
    return tau[keep], a1[keep], a2[keep]
