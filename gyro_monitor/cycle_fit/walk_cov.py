"""The fit's covariance when the residuals are not white: white noise and a random walk per angle, and
white noise on the drift torques.

Model of the measurement errors, each angle ``a`` on its own::

    e_a(t_i) = W_a z_i + N_a b(t_i),   b a unit Wiener process in t (tau here), z ~ N(0, 1)

so ``Cov(e_a) = W_a^2 I + N_a^2 K`` with ``K_ij = min(t_i, t_j) - t_0`` (the walk's
start is a constant bias, which the fit has as an unknown); and, through the
motion, a random drift torque of density ``D`` on each free drift torque
(:mod:`.torque_noise`: ``D Phi(t) U(min(t, t')) Phi(t')^T``, both angles
together).  The least-squares estimate's error is ``A^-1 J^T e`` (``A = J^T J``),
so its covariance is the sandwich ``A^-1 J^T Sigma J A^-1`` -- with ``Sigma``
the white one only, the delta method's ``s^2 A^-1`` (``ci95_white_deg``).

**Estimating the five variances.**  The residuals are ``r = M e`` with
``M = I - J A^-1 J^T``: the fit takes out of them exactly the slow part of a
walk that looks like the motion's response to the torques, so a deviation read
off the residuals (an Allan deviation, a HAC long-run variance) underestimates
the walk's effect on the torques.  Instead the variances are moments of the
residuals whose expectations include ``M`` exactly: for each angle the sum of
squared differences of residuals at time lags of one sample interval and of
:data:`LONG_LAGS_REVOLUTIONS` (pairs by time, so a gap is no
difference), ``E[q] = tr(D^T D M Sigma M)``, which is linear in
``(W_1^2, W_2^2, N_1^2, N_2^2, D)``: up to eight equations, solved by least squares with
the variances kept non-negative (scipy.optimize.nnls).  The slow terms are null
unless told apart from white noise at the longest lag: under white noise the
sum of ``m`` squared lag differences has variance about ``12 m W^4`` (each
term ``8 W^4``, and neighbours sharing a sample ``2 W^4`` each), so a variance
whose coefficient there is ``c`` has sd ``sqrt(12 m) W^2 / c``.  First without
the torque noise: the two walks are tested together (their z's summed, over
sqrt(2)), one-sided at :data:`NULL_Z` (about 16% false alarms).  Then with it:
the torque noise is kept only above :data:`NULL_Z_TORQUE` sd, the walks
tested again beside it; otherwise the first answer stands.  The torque noise
and the walks share the long lags' moments, so a weak torque noise only takes
the walks' share (at 3 revolutions the walk alone covers a drift torque's
effect: 38 of 40), and under white noise of 1e-2 rad (moscow_stable) its z
reached 3.1 from one refit to the next (a verdict that flipped); a drift
torque of density 1e-9 at 8 revolutions gives z above 4.7 in 36 of 40 fits.
Null terms are then refitted without them.  The non-negative estimate of a zero variance
is biased up, so without the test every white-noise interval would widen
(2.6x on average at 3 revolutions, bench/bench_coverage.py's case); at 1.5 sd
(the threshold before) a real walk of 1.9e-7 rad/sqrt(s) was taken as null in
7 of 40 fits at 3 revolutions, and those were the misses (32 of 40 covered; 38
of 40 at 1.0, docs/noise.md).  Where every slow term is null the interval is
the white-noise sandwich, as before.

Every trace is a sum over pairs and samples in O(n p^2): ``K`` enters through
cumulative sums of the Jacobian (``J^T K J = sum_j dt_j T_j T_j^T``, ``T_j`` the
Jacobian summed from sample ``j`` on), never as an n x n matrix.

A bias instability (Gauss-Markov) is not this model; its error looks like a
walk at the long lags and like white noise at the short one, so it is
covered by the walk term, with a wide interval (bench/bench_coverage.py).  The
quantile is the normal one: a Student-t with a Satterthwaite (1946) effective
number of degrees of freedom was measured and left out (docs/noise.md).

Pure numpy and scipy.
"""

from __future__ import annotations

from typing import List, Sequence, Tuple

import numpy as np
from scipy.optimize import nnls

from .torque_noise import pair_moment, quad_sum, torque_noise

__all__ = ["METHOD", "LONG_LAGS_REVOLUTIONS", "NULL_Z", "NULL_Z_TORQUE", "walk_covariance"]

#: ``fitted_cycle.interval_method``
METHOD = "sandwich_white_walk_torque_noise_moments"
#: the long lags of the moments, in revolutions (2 pi of tau); those longer than half the data's span are left out
LONG_LAGS_REVOLUTIONS = (0.25, 0.5, 1.0)
#: a walk variance below this many of its sd under white noise alone is null
NULL_Z = 1.0
#: the same for the torque noise, which competes with the walks for the same moments
NULL_Z_TORQUE = 3.5


def _pairs(t: np.ndarray, lag: float) -> Tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(k, k')`` with ``t_k' - t_k`` within a quarter of a sample interval of ``lag``."""
    step = float(np.median(np.diff(t)))
    k2 = np.clip(np.searchsorted(t, t + lag), 0, len(t) - 1)
    below = np.clip(k2 - 1, 0, len(t) - 1)
    k2 = np.where(np.abs(t[below] - t - lag) < np.abs(t[k2] - t - lag), below, k2)
    k1 = np.arange(len(t))
    ok = (k2 > k1) & (np.abs(t[k2] - t - lag) <= 0.25 * step)
    return k1[ok], k2[ok]


def walk_covariance(jac: np.ndarray, res: np.ndarray, t: np.ndarray,
                    torque_cols: Sequence[int] = ()) -> Tuple[np.ndarray, np.ndarray]:
    """The sandwich covariance of the unknowns, and the variances ``(W1^2, W2^2, N1^2, N2^2, D)``.

    ``jac`` is ``(2n, p)``: rows of angle 1, then angle 2, at the ``n`` times
    ``t``; ``res`` the ``2n`` residuals; ``torque_cols`` the columns of the
    free drift torques (``m11 .. m22``) whose noise ``D`` is modelled (none:
    ``D = 0``).  ``N^2`` and ``D`` are per unit of ``t``.
    """
    n = len(t)
    scale = np.sqrt(np.einsum("ij,ij->j", jac, jac))
    js = jac / scale
    a_inv = np.linalg.inv(js.T @ js) / np.outer(scale, scale)
    blocks = (jac[:n], jac[n:])
    dt = np.concatenate([[0.0], np.diff(t)])
    # J_b^T J_b and J_b^T K J_b (tail sums of the Jacobian)
    jtj = [b.T @ b for b in blocks]
    tails = [np.cumsum(b[::-1], axis=0)[::-1] for b in blocks]
    jkj = [(tl * dt[:, None]).T @ tl for tl in tails]
    prefix_j = [np.vstack([np.zeros(jac.shape[1]), np.cumsum(b, axis=0)]) for b in blocks]
    prefix_tj = [np.vstack([np.zeros(jac.shape[1]), np.cumsum(b * t[:, None], axis=0)]) for b in blocks]
    tn = torque_noise(jac, t, torque_cols)
    span = float(t[-1] - t[0])
    lags = [float(np.median(np.diff(t)))] + [x * 2.0 * np.pi for x in LONG_LAGS_REVOLUTIONS
                                            if x * 2.0 * np.pi <= 0.5 * span]
    rows, moments = [], []
    # per angle: the longest lag's pair count and coefficients, for the null tests below
    longest = [(0, np.zeros(5)), (0, np.zeros(5))]
    for a in range(2):
        r = res[a * n:(a + 1) * n]
        for lag in lags:
            k1, k2 = _pairs(t, lag)
            if len(k1) == 0:
                continue
            dj = blocks[a][k2] - blocks[a][k1]
            bmat = dj @ a_inv
            # J_a^T K d for each pair: sum_i J_i clip(t_i - t_k1, 0, t_k2 - t_k1)
            pj, ptj = prefix_j[a], prefix_tj[a]
            inner = (ptj[k2 + 1] - ptj[k1 + 1]) - t[k1, None] * (pj[k2 + 1] - pj[k1 + 1])
            outer = (t[k2] - t[k1])[:, None] * (pj[n] - pj[k2 + 1])
            jkd = inner + outer
            row = np.zeros(5)
            for b in range(2):
                same = 1.0 if a == b else 0.0
                row[b] = same * (2.0 * len(k1) - 2.0 * np.sum(bmat * dj)) + quad_sum(bmat, jtj[b])
                row[2 + b] = same * (np.sum(t[k2] - t[k1]) - 2.0 * np.sum(bmat * jkd)) + quad_sum(bmat, jkj[b])
            if tn is not None:
                row[4] = pair_moment(tn, a, k1, k2, bmat)
            rows.append(row)
            moments.append(float(np.sum((r[k2] - r[k1]) ** 2)))
            longest[a] = (len(k1), row)
    rows_m, moments_m = np.array(rows), np.array(moments)
    # white and walks first: the terms kept without the torque noise
    var = np.zeros(5)
    var[:4] = nnls(rows_m[:, :4], moments_m)[0]
    keep = [0, 1] + [k for k in _walks(var, longest) if var[k] > 0.0]
    if tn is not None:
        # the torque noise, kept only where it stands well clear of white noise (module doc)
        full, _ = nnls(rows_m, moments_m)
        if _torque_noise_z(full, longest) > NULL_Z_TORQUE:
            var = full
            keep = [0, 1] + [k for k in _walks(var, longest) if var[k] > 0.0] + [4]
    if len(keep) < 5:
        var = np.zeros(5)
        var[keep] = nnls(rows_m[:, keep], moments_m)[0]
    meat = var[0] * jtj[0] + var[1] * jtj[1] + var[2] * jkj[0] + var[3] * jkj[1]
    if tn is not None:
        meat = meat + var[4] * tn.meat
    return a_inv @ meat @ a_inv, var


def _walks(var: np.ndarray, longest: List[Tuple[int, np.ndarray]]) -> List[int]:
    """The walks (terms 2, 3) if told apart from white noise at the longest lag, together (module doc).

    Under white noise alone the longest lag's sum of ``m`` squared differences
    has sd ``sqrt(12 m) W^2``; a variance whose coefficient there is ``c`` then
    has sd ``sqrt(12 m) W^2 / c``; the two angles' z's are summed over sqrt(2).
    """
    z = [var[2 + a] * row[2 + a] / (np.sqrt(12.0 * m) * var[a]) if var[a] > 0.0 and row[2 + a] > 0.0 else 0.0
         for a, (m, row) in enumerate(longest)]
    return [2, 3] if (z[0] + z[1]) / np.sqrt(2.0) > NULL_Z else []


def _torque_noise_z(var: np.ndarray, longest: List[Tuple[int, np.ndarray]]) -> float:
    """The torque noise's variance in sd of its estimate under white noise alone (both angles' longest lags)."""
    coef = sum(row[4] for _, row in longest)
    sd = np.sqrt(sum(12.0 * m * var[a] ** 2 for a, (m, _) in enumerate(longest)))
    return float(var[4] * coef / sd) if coef > 0.0 and sd > 0.0 else 0.0
