"""The least-squares fit: Levenberg-Marquardt on column-scaled Jacobians of :func:`.model.predict`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Mapping, Optional, Tuple

import numpy as np

from gyro_sim.model.esg import EsgParams

from .residuals import TORQUES, FixedStepRun, predict, torque_values

__all__ = ["ACCEPT_SD", "COLD_ACCEPT_SD", "FitError", "Fit", "least_squares"]

#: A Gauss-Newton step within this many standard deviations in every
#: unknown is taken as the converged answer (see :func:`least_squares`):
#: on a warm refit, and from a cold start.
ACCEPT_SD = 2.0
COLD_ACCEPT_SD = 0.01


class FitError(Exception):
    """The fit cannot give an answer (singular, diverged, non-finite)."""


@dataclass
class Fit:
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
    #: residuals ``[alpha1; alpha2]`` (rad) and their Jacobian in ``z`` at the
    #: last model run (one linear step from ``z``): the robust covariance's inputs
    res: Optional[np.ndarray] = None
    jac: Optional[np.ndarray] = None
    #: the sample times (tau) of the fit
    tau: Optional[np.ndarray] = None

    @property
    def sd(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov))



def least_squares(params: EsgParams, free: Tuple[str, ...], fixed: Mapping[str, float], z0: np.ndarray,
                   tau: np.ndarray, y1: np.ndarray, y2: np.ndarray, accept_sd: float = COLD_ACCEPT_SD,
                   max_iter: int = 40) -> Fit:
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
            pred, jac, run = predict(params, free, fixed, z, tau, y1)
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
            torques = dict(zip(TORQUES, (float(t) for t in torque_values(free, fixed, z))))
            return Fit(z=z, cov=cov, free=free, torques=torques,
                        noise=math.sqrt(s2), rms=math.sqrt(cost / m), n_samples=len(tau),
                        tau0=float(tau[0]), tau1=float(tau[-1]), run=run, iterations=it, lag1=lag1,
                       res=res, jac=jac, tau=tau)
        trial = evaluate(z + step)
        if trial is not None and trial[3] < cost:
            z, cur = z + step, trial
            lam = 0.0 if lam < 1e-6 else lam * 0.1
        else:
            lam = 1e-4 if lam == 0.0 else lam * 10.0
            if lam > 1e8:
                raise FitError("Levenberg-Marquardt made no progress")
    raise FitError(f"no convergence in {max_iter} iterations")

