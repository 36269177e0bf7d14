"""The fit's covariance when the residuals carry a wandering bias: white noise plus a random walk per angle.

Model of the measurement errors, each angle ``a`` on its own::

    e_a(t_i) = W_a z_i + N_a b(t_i),   b a unit Wiener process in t (tau here), z ~ N(0, 1)

so ``Cov(e_a) = W_a^2 I + N_a^2 K`` with ``K_ij = min(t_i, t_j) - t_0`` (the walk's
start is a constant bias, which the fit has as an unknown).  The least-squares
estimate's error is ``A^-1 J^T e`` (``A = J^T J``), so its covariance is the
sandwich ``A^-1 J^T Sigma J A^-1`` -- with ``Sigma`` the white one only, today's
``s^2 A^-1``.

**Estimating the four variances.**  The residuals are ``r = M e`` with
``M = I - J A^-1 J^T``: the fit takes out of them exactly the slow part of a
walk that looks like the motion's response to the torques, so a deviation read
off the residuals (an Allan deviation, a HAC long-run variance) underestimates
the walk's effect on the torques.  Instead the variances are moments of the
residuals whose expectations include ``M`` exactly: for each angle the sum of
squared differences of residuals at time lags of one sample interval and of
:data:`LONG_LAGS_REVOLUTIONS` (pairs by time, so a gap is no
difference), ``E[q] = tr(D^T D M Sigma M)``, which is linear in
``(W_1^2, W_2^2, N_1^2, N_2^2)``: up to eight equations, solved by least squares with
the variances kept non-negative (scipy.optimize.nnls).  The walks are null unless
the two angles' walk variances, in sd of their estimate under white noise alone,
sum to more than :data:`NULL_Z` times sqrt(2) (a one-sided test on both angles
together, about 7% false alarms): under white noise the sum of ``m`` squared lag
differences has variance about ``12 m W^4`` (each term ``8 W^4``, and neighbours
sharing a sample ``2 W^4`` each), so at the longest lag ``N^2`` has sd
``sqrt(12 m) W^2 / c``, ``c`` the walk's coefficient; null walks are then
refitted without them.  This keeps a white-noise interval near today's
(the non-negative estimate of a zero variance is biased up).  Every trace is a sum over pairs and
samples in O(n p^2): ``K`` enters through cumulative sums of the Jacobian
(``J^T K J = sum_j dt_j T_j T_j^T``, ``T_j`` the Jacobian summed from sample
``j`` on), never as an n x n matrix.

A bias instability (Gauss-Markov) and the random drift torque are not this
model; their errors look like a walk at the long lag and like white noise at
the short one, so they are covered by the walk term (bench/bench_coverage.py
measures how well).

Pure numpy and scipy.
"""

from __future__ import annotations

from typing import Tuple

import numpy as np
from scipy.optimize import nnls

__all__ = ["METHOD", "LONG_LAGS_REVOLUTIONS", "walk_covariance"]

#: ``fitted_cycle.interval_method``
METHOD = "sandwich_white_plus_random_walk_moments"
#: the long lags of the moments, in revolutions (2 pi of tau); those longer than half the data's span are left out
LONG_LAGS_REVOLUTIONS = (0.25, 0.5, 1.0)
#: a walk variance below this many of its sd under white noise alone is null
NULL_Z = 1.5


def _pairs(t: np.ndarray, lag: float) -> Tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(k, k')`` with ``t_k' - t_k`` within a quarter of a sample interval of ``lag``."""
    step = float(np.median(np.diff(t)))
    k2 = np.clip(np.searchsorted(t, t + lag), 0, len(t) - 1)
    below = np.clip(k2 - 1, 0, len(t) - 1)
    k2 = np.where(np.abs(t[below] - t - lag) < np.abs(t[k2] - t - lag), below, k2)
    k1 = np.arange(len(t))
    ok = (k2 > k1) & (np.abs(t[k2] - t - lag) <= 0.25 * step)
    return k1[ok], k2[ok]


def walk_covariance(jac: np.ndarray, res: np.ndarray, t: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """The sandwich covariance of the unknowns, and the variances ``(W1^2, W2^2, N1^2, N2^2)``.

    ``jac`` is ``(2n, p)``: rows of angle 1, then angle 2, at the ``n`` times
    ``t``; ``res`` the ``2n`` residuals.  ``N^2`` is per unit of ``t``.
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
    jkj = [np.einsum("j,ji,jk->ik", dt, tl, tl) for tl in tails]
    prefix_j = [np.vstack([np.zeros(jac.shape[1]), np.cumsum(b, axis=0)]) for b in blocks]
    prefix_tj = [np.vstack([np.zeros(jac.shape[1]), np.cumsum(b * t[:, None], axis=0)]) for b in blocks]
    span = float(t[-1] - t[0])
    lags = [float(np.median(np.diff(t)))] + [x * 2.0 * np.pi for x in LONG_LAGS_REVOLUTIONS
                                            if x * 2.0 * np.pi <= 0.5 * span]
    rows, moments = [], []
    null_sd = [0.0, 0.0]  # per angle: the longest lag's pairs and walk coefficient, for the null test below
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
            row = np.zeros(4)
            for b in range(2):
                same = 1.0 if a == b else 0.0
                row[b] = same * (2.0 * len(k1) - 2.0 * np.sum(bmat * dj)) + np.einsum("ij,jk,ik->", bmat, jtj[b], bmat)
                row[2 + b] = same * (np.sum(t[k2] - t[k1]) - 2.0 * np.sum(bmat * jkd)) \
                    + np.einsum("ij,jk,ik->", bmat, jkj[b], bmat)
            rows.append(row)
            moments.append(float(np.sum((r[k2] - r[k1]) ** 2)))
            null_sd[a] = np.sqrt(12.0 * len(k1)) / row[2 + a] if row[2 + a] > 0.0 else np.inf
    rows_m, moments_m = np.array(rows), np.array(moments)
    var, _ = nnls(rows_m, moments_m)
    # a walk not told apart from white noise at the longest lag is taken as absent (see the module's doc)
    z = [var[2 + a] / (null_sd[a] * var[a]) if var[a] > 0.0 else 0.0 for a in range(2)]
    walking = (z[0] + z[1]) / np.sqrt(2.0) > NULL_Z
    keep = [0, 1] + [2 + a for a in range(2) if walking and var[2 + a] > 0.0]
    if len(keep) < 4:
        var = np.zeros(4)
        var[keep] = nnls(rows_m[:, keep], moments_m)[0]
    meat = var[0] * jtj[0] + var[1] * jtj[1] + var[2] * jkj[0] + var[3] * jkj[1]
    return a_inv @ meat @ a_inv, var
