"""The cycle of the fitted torques and its interval: the cycle followed from refit to refit, the
gradient of its mean rho and multiplier in the torques (complex step), the delta method, and the ETA.

The interval: the covariance ``s^2 (J^T J)^-1`` of the fit (``s`` from the
residuals) pushed through the cycle by the delta method (:func:`ci95_halfwidths`),
with the gradient of the cycle's mean rho and multiplier from one complex-step pass
of the return map (:func:`cycle_gradient`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional, Sequence, Tuple

import numpy as np

from gyro_sim.model.esg import EsgParams, k_from_alpha, mat_vec
from gyro_sim.model.sensor import DRIFT_TORQUES
from gyro_sim.theory import SECTION_SIGMA, ExactCycle, exact, first_order
from gyro_sim.theory.section_map import sigma_rates

from ..cycle_choice import cycle_rho_deg, nearest_cycle
from ..verdict import Z95
from .residuals import CS, TORQUES, FixedStepRun, lock_shrink
from .solver import Fit
from .walk_cov import METHOD, walk_covariance

__all__ = ["track_cycle", "first_order_guess", "choose_cycle", "cycle_gradient", "ci95_halfwidths",
           "RobustCovariance", "robust_covariance",
           "mean_rho_deg", "eta_revolutions"]

TWO_PI = 2.0 * math.pi
#: Section-mu step of the second differences in :func:`cycle_gradient`.
_D_MU_GRAD = 2e-5
#: Fixed step in sigma of the return map in :func:`cycle_gradient`.
_SECTION_STEP = TWO_PI / 24.0


def track_cycle(params: EsgParams, near: Optional[ExactCycle], max_iter: int = 8) -> Optional[ExactCycle]:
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


def first_order_guess(params: EsgParams) -> Optional[ExactCycle]:
    """A starting point for :func:`track_cycle` on a cold start: the stable
    first-order cycle (seed 000 eqs. 5.1, 7.7), with the multiplier of one
    revolution of its averaged rate, ``exp(2 pi f'(mu*))``."""
    stable = [c for c in first_order.cycles(params) if c.stable]
    if len(stable) != 1:
        return None
    c = stable[0]
    return ExactCycle(section_mu=c.mu, section_rho_deg=c.rho_deg, mean_rho_deg=c.rho_deg, period_tau=TWO_PI,
                      multiplier=math.exp(TWO_PI * c.slope))


def choose_cycle(found: Sequence[ExactCycle], rho_now_deg: Optional[float]) -> Optional[ExactCycle]:
    """The stable cycle the motion is heading for: the one nearest the
    current revolution's mean rho (the first stable one if unknown)."""
    return nearest_cycle(found, rho_now_deg, cycle_rho_deg)


def cycle_gradient(params: EsgParams, cycle: ExactCycle,
                   free: Sequence[str]) -> Optional[Tuple[np.ndarray, float]]:
    """``d(mean_rho_deg, multiplier) / d(free torques)`` at a cycle, shape ``(2, len(free))``, and the multiplier.

    One vectorised pass of the return map in the form
    :mod:`gyro_sim.theory.exact` integrates (sigma as the clock, seed eqs.
    2.1 and 2.4; :func:`gyro_sim.theory.section_map.sigma_rates`), from
    ``mu* - d, mu*, mu* + d``, each with one complex-step copy per free
    torque.  With ``g = P(mu) - mu`` and ``R`` the mean rho of one turn, the implicit function theorem gives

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
    copies = np.vstack([np.zeros(nf), np.eye(nf)]) * (1j * CS)  # (1 + nf, nf)
    torques = []
    for name in TORQUES:
        value = float(getattr(params, name))
        if name in free:
            torques.append(np.tile(value + copies[:, free.index(name)], 3))
        else:
            torques.append(value)
    mu0 = np.repeat(mus, nf + 1).astype(complex)
    y0 = np.stack([mu0, np.zeros_like(mu0), np.zeros_like(mu0)])
    rates = sigma_rates(params, torques)
    bad = [False]

    def f(sigma: Any, y: np.ndarray) -> np.ndarray:
        out, b = rates(sigma, y)
        bad[0] = bad[0] or bool(np.any(b))
        return out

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
    p_m = p_val[:, 1:].imag / CS  # (3, nf): dP/dm at mu* - d, mu*, mu* + d
    r_m = r_val[:, 1:].imag / CS
    p_mu = (p0[2] - p0[0]) / (2.0 * d)
    p_mumu = (p0[2] - 2.0 * p0[1] + p0[0]) / (d * d)
    r_mu = (r0[2] - r0[0]) / (2.0 * d)
    p_mum = (p_m[2] - p_m[0]) / (2.0 * d)
    dmu = -p_m[1] / (p_mu - 1.0)
    return np.stack([r_m[1] + r_mu * dmu, p_mumu * dmu + p_mum]), float(p_mu)



def ci95_halfwidths(grad: np.ndarray, cov: np.ndarray, quantile: float = Z95) -> Tuple[float, ...]:
    """The delta method: 95% half-widths (``quantile`` sd) of the quantities whose gradients in the
    fitted torques are the rows of ``grad``, given the torques' covariance ``cov``."""
    var = np.einsum("ij,jk,ik->i", grad, cov, grad)
    return tuple(quantile * math.sqrt(max(0.0, float(v))) for v in var)


@dataclass(frozen=True)
class RobustCovariance:
    """The unknowns' covariance that holds when the residuals carry a wandering bias or a random drift torque,
    and its 95% quantile."""

    cov: np.ndarray
    #: the 95% two-sided quantile to use with it
    quantile: float
    #: the error model's variances: white (rad^2 per sample) and random walk (rad^2 per unit tau), per angle
    white_var: Tuple[float, float]
    walk_var_per_tau: Tuple[float, float]
    #: the density of the white noise on each drift torque (dimensionless torque^2 per unit tau, :mod:`.torque_noise`)
    torque_noise_per_tau: float = 0.0
    method: str = METHOD


def robust_covariance(fit: Fit) -> RobustCovariance:
    """The sandwich covariance of ``fit`` under white noise, a random-walk bias and white noise on the free
    drift torques (:mod:`.walk_cov`)."""
    cols = [2 + fit.free.index(t) for t in DRIFT_TORQUES if t in fit.free]
    cov, var = walk_covariance(fit.jac, fit.res, fit.tau, cols)
    return RobustCovariance(cov=cov, quantile=Z95, white_var=(float(var[0]), float(var[1])),
                            walk_var_per_tau=(float(var[2]), float(var[3])), torque_noise_per_tau=float(var[4]))


def mean_rho_deg(params: EsgParams, tau: np.ndarray, alpha1: np.ndarray, alpha2: np.ndarray) -> float:
    """Time-weighted mean cone angle (trapezoid in tau) of gimbal samples.

    ``k_zeta`` from eq. (7.4), ``k_xi = S^T k_zeta``, rho from (2.2).
    """
    kz = np.stack(k_from_alpha(alpha1, alpha2))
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

