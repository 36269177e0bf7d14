"""One turn of the full model's return map on the section, for many lanes at once.

The return map of :mod:`gyro_sim.theory.exact` takes sigma, the phase of the
spin axis around Earth's axis, as the clock: from seed 000 (2.4) and (2.1),
``dmu/dsigma = mu'/sigma'``, ``dtau/dsigma = 1/sigma'`` and
``d(int rho dtau)/dsigma = rho/sigma'``, integrated from ``sigma = 0`` to
``-2 pi`` (:mod:`gyro_sim.theory.exact` for the derivation).  :func:`turns`
integrates that for an array of lanes, each with its own start and torques
(one base, latitude and orientation for all), in numpy, with the one
sigma-clocked right-hand side :func:`sigma_rates`:

* DOP853 with the error control of scipy's ``solve_ivp``, lane by lane: the
  steps of :mod:`gyro_sim.model.dop853`'s lane path, the error norm of Hairer,
  Norsett & Wanner's ``dop853`` over ``atol + rtol |y|``, their initial step
  (*Solving ODEs I*, II.4) and step-size rule, with scipy's constants (safety
  0.9, factors 0.2 to 10), each lane with its own step;
* a lane stops where the map does not exist (the constants below).

So one call serves a whole stage of the cycle search (every scan point of
every parameter set of a campaign's batch); one lane costs about what
scipy's ``solve_ivp`` costs, a thousand lanes hardly more than ten.
The turns agree with ``exact.return_map``'s (``solve_ivp``) to about 1e-13
in mu (test_exact.py).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Callable, Optional, Sequence, Tuple

import numpy as np

from gyro_sim.model.dop853 import STAGES, lane_error, lane_step
from gyro_sim.model.esg import TORQUE_NAMES, EsgParams, EsgRhs, mat_t_vec, mat_vec, spin_rate_array_fn

from . import SECTION_SIGMA

__all__ = ["turns", "sigma_rates", "RTOL", "ATOL", "SCAN_RTOL", "SCAN_ATOL", "SIGMA_RATE_MIN", "SIN_RHO_MIN",
           "MAX_EVALUATIONS"]

#: Tolerances of a turn.  The map then agrees with an independent
#: integration of the vector form in tau with event location to ~1e-12 in mu
#: (test_exact.py).
RTOL = 1e-12
ATOL = 1e-13
#: Looser tolerances for the scan, which only needs the sign of P(mu) - mu;
#: every bracket is re-evaluated at RTOL before it is solved.
SCAN_RTOL = 1e-9
SCAN_ATOL = 1e-10
#: The map exists only while sigma' <= -SIGMA_RATE_MIN along the whole turn
#: (the generating solution has sigma' = -1) ...
SIGMA_RATE_MIN = 0.1
#: ... and the axis stays at least this far (sin rho) from the poles.  Body
#: torques on an equatorial base, whose gimbal locks at the poles, can drive
#: the axis into a pole in finite time with sigma' still near -1.
SIN_RHO_MIN = 1e-3
#: Right-hand-side evaluations allowed for one turn (a smooth turn takes ~400).
MAX_EVALUATIONS = 20000

# scipy's RungeKutta step-size constants, and DOP853's error exponent -1 / (7 + 1)
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
_EXPONENT = -1.0 / 8.0
_TURN = 2.0 * math.pi


class _Floats:
    """The operations :func:`sigma_rates` needs, on plain floats (one state: ``return_map``)."""

    sqrt_clipped = staticmethod(lambda x: math.sqrt(max(0.0, x)))
    cos, sin = staticmethod(math.cos), staticmethod(math.sin)
    polar_angle = staticmethod(math.atan2)  # rho = atan2(sin rho, cos rho)
    invert = staticmethod(lambda b: not b)
    where = staticmethod(lambda c, a, b: a if c else b)
    stack = staticmethod(tuple)


class _Lanes:
    """The same on numpy lanes, real; and complex (:class:`_Complex`: analytic operations only)."""

    sqrt_clipped = staticmethod(lambda x: np.sqrt(np.maximum(0.0, x)))
    cos, sin = staticmethod(np.cos), staticmethod(np.sin)
    polar_angle = staticmethod(np.arctan2)
    invert = staticmethod(np.invert)
    where = staticmethod(np.where)
    stack = staticmethod(np.stack)


class _Complex(_Lanes):
    sqrt_clipped = staticmethod(np.sqrt)
    polar_angle = staticmethod(lambda _r, mu: np.arccos(mu))


def sigma_rates(base: EsgParams, torques: Optional[Sequence[Any]] = None) -> Callable[[Any, Any], Tuple[Any, Any]]:
    """``f(sigma, y) -> (rates, bad)``: the sigma-clocked form of the full model (seed 000 eqs. 2.1
    and 2.4, derivation in :mod:`gyro_sim.theory.exact`) for ``y = (mu, tau, int rho dtau)``.

    The one right-hand side of every integration of a turn, written once over three kinds of
    ``y``: one state of floats (a sequence; :func:`gyro_sim.theory.exact.return_map`'s
    solve_ivp, in plain ``math``, since numpy's per-call cost would be most of it), lanes of
    shape ``(3, L)`` (:func:`turns`), and complex lanes (the fit's complex-step gradient pass:
    analytic operations only, ``rho = arccos(mu)``).  ``sigma``: a scalar or one value per
    lane; ``torques``, ``(m11, m12, m21, m22, mc1, mc2)``, default ``base``'s own, scalars or
    ``(L,)`` arrays for lanes.  ``bad`` marks where the map does not exist here (a bool, or
    one per lane): within :data:`SIN_RHO_MIN` of a pole, or ``sigma' > -SIGMA_RATE_MIN``
    (NaN too); the rates there are finite but meaningless.
    """
    s = base.matrix
    if torques is None:
        torques = [float(getattr(base, name)) for name in TORQUE_NAMES]
    scalar_torques = all(isinstance(t, (int, float)) for t in torques)
    # the same equations twice in the model layer: in plain floats, and over numpy arrays
    w_float = EsgRhs(replace(base, **dict(zip(TORQUE_NAMES, map(float, torques))))).spin_rate_fn() \
        if scalar_torques else None
    s_arr = np.asarray(s)
    w_arr = spin_rate_array_fn(base, torques)

    def f(sigma: Any, y: Any) -> Tuple[Any, Any]:
        mu = y[0]
        ops: Any
        if isinstance(y, np.ndarray) and y.ndim == 2:
            ops = _Complex if np.iscomplexobj(mu) else _Lanes
        elif w_float is not None:
            ops = _Floats
        else:
            raise ValueError("one state of floats needs scalar torques")
        r = ops.sqrt_clipped(1.0 - mu * mu)
        bad = ops.invert(r.real >= SIN_RHO_MIN)
        cs, ss = ops.cos(sigma), ops.sin(sigma)
        if ops is _Floats:
            w1, w2, w3 = mat_t_vec(s, w_float(*mat_vec(s, (r * cs, r * ss, mu))))
        else:
            w1, w2, w3 = s_arr.T @ w_arr(s_arr @ np.stack([r * cs, r * ss, mu]))
        sigma_rate = (cs * w2 - ss * w1) / ops.where(bad, 1.0, r)  # seed (2.4), second line
        bad = bad | ops.invert(sigma_rate.real <= -SIGMA_RATE_MIN)  # NaN too
        dtau = 1.0 / ops.where(bad, -1.0, sigma_rate)
        return ops.stack([w3 * dtau, dtau, ops.polar_angle(r, mu) * dtau]), bad

    return f


def _rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt((x * x).sum(axis=0) / x.shape[0])


def turns(base: EsgParams, torques: Sequence[np.ndarray], mu0: np.ndarray, rtol: float = RTOL,
          atol: float = ATOL) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One turn of the return map for each lane: ``(mu_next, period_tau, mean_rho_rad, ok)``.

    ``base``: the base, latitude and orientation all lanes share (its torques are ignored);
    ``torques``: ``(m11, m12, m21, m22, mc1, mc2)``, each an ``(L,)`` array; ``mu0``: the start on
    the section.  ``ok`` False where the map does not exist: ``|mu| >= 1``, or the lane comes
    within ``SIN_RHO_MIN`` of a pole or has ``sigma' > -SIGMA_RATE_MIN`` at any evaluation, needs
    more than ``MAX_EVALUATIONS`` of them, or a step below the spacing of floats.
    """
    mu0 = np.asarray(mu0, dtype=float)
    n = mu0.size
    torques = [np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in torques]
    t_end = SECTION_SIGMA - _TURN
    t = np.full(n, SECTION_SIGMA)
    y = np.stack([mu0, np.zeros(n), np.zeros(n)])
    ok = (mu0 > -1.0) & (mu0 < 1.0)
    done = np.zeros(n, dtype=bool)
    h_abs = np.zeros(n)
    rejected = np.zeros(n, dtype=bool)
    nfev = np.zeros(n, dtype=int)
    fy = np.zeros_like(y)
    with np.errstate(all="ignore"):
        lanes = np.flatnonzero(ok)
        if lanes.size:
            f = sigma_rates(base, [v[lanes] for v in torques])
            y_a, t_a = y[:, lanes], t[lanes]
            f0, bad0 = f(t_a, y_a)
            # the initial step (Hairer, Norsett & Wanner II.4, as solve_ivp chooses it), backwards in sigma
            scale = atol + np.abs(y_a) * rtol
            d0, d1 = _rms(y_a / scale), _rms(f0 / scale)
            h0 = np.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / np.where(d1 > 0.0, d1, 1.0))
            h0 = np.minimum(h0, _TURN)
            f1, bad1 = f(t_a - h0, y_a - h0 * f0)
            d2 = _rms((f1 - f0) / scale) / h0
            tiny = (d1 <= 1e-15) & (d2 <= 1e-15)
            h1 = np.where(tiny, np.maximum(1e-6, h0 * 1e-3), (0.01 / np.maximum(d1, d2)) ** (1.0 / 8.0))
            h_abs[lanes] = np.minimum(np.minimum(100.0 * h0, h1), _TURN)
            fy[:, lanes] = f0
            nfev[lanes] = 2
            ok[lanes[bad0 | bad1]] = False
        current = None
        while True:
            lanes = np.flatnonzero(ok & ~done)
            if not lanes.size:
                break
            if current is None or current.size != lanes.size or np.any(current != lanes):
                f = sigma_rates(base, [v[lanes] for v in torques])
                current = lanes
            t_a, y_a, h = t[lanes], y[:, lanes], h_abs[lanes]
            too_small = h < 10.0 * np.abs(np.nextafter(t_a, -np.inf) - t_a)
            t_new = np.maximum(t_a - h, t_end)
            hs = t_new - t_a  # negative: sigma decreases
            bad = np.zeros(lanes.size, dtype=bool)

            def rates(sigma: np.ndarray, y_s: np.ndarray) -> np.ndarray:
                out, b = f(sigma, y_s)
                bad[...] |= b
                return out

            y_new, k = lane_step(rates, t_a, y_a, hs, fy[:, lanes], t_new)
            nfev[lanes] += STAGES
            scale = atol + np.maximum(np.abs(y_a), np.abs(y_new)) * rtol
            err = lane_error(k, hs, scale)
            accept = err < 1.0
            grow = np.where(err == 0.0, _MAX_FACTOR, np.minimum(_MAX_FACTOR, _SAFETY * err ** _EXPONENT))
            grow = np.where(rejected[lanes], np.minimum(1.0, grow), grow)
            shrink = np.maximum(_MIN_FACTOR, _SAFETY * err ** _EXPONENT)
            acc = lanes[accept]
            t[acc], y[:, acc], fy[:, acc] = t_new[accept], y_new[:, accept], k[STAGES][:, accept]
            h_abs[lanes] = np.abs(hs) * np.where(accept, grow, shrink)
            rejected[lanes] = ~accept
            done[acc] = t[acc] <= t_end
            ok[lanes[bad | too_small | (nfev[lanes] > MAX_EVALUATIONS)]] = False
    mu_next, period, rho_int = y
    ok &= (mu_next > -1.0) & (mu_next < 1.0) & (period > 0.0) & np.isfinite(y).all(axis=0)
    with np.errstate(all="ignore"):
        mean = np.where(ok, rho_int / np.where(ok, period, 1.0), np.nan)
    return mu_next, period, mean, ok
