"""The drift torque's noise in the fit's covariance (gyro_monitor/cycle_fit/torque_noise.py) against the
n x n matrices it avoids: the angles' response to each interval's torque draw built out explicitly."""

from __future__ import annotations

import numpy as np

from gyro_monitor.cycle_fit.torque_noise import pair_moment, torque_noise
from gyro_monitor.cycle_fit.walk_cov import _pairs


def _case(n: int = 40, p: int = 6, seed: int = 4):
    """A Jacobian shaped like the fit's: initial-angle columns near the identity, two torque columns
    growing with time, two bias columns; uneven sample times."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5, 1.5, n))
    jac = np.zeros((2 * n, p))
    rot = 0.3 * np.sin(0.2 * t)
    jac[:n, 0], jac[:n, 1] = np.cos(rot), -np.sin(rot) * 0.5
    jac[n:, 0], jac[n:, 1] = np.sin(rot) * 0.5, np.cos(rot)
    jac[:, 2:4] = rng.standard_normal((2 * n, 2)) * 0.1 + np.concatenate([t, t])[:, None] * [0.2, -0.1]
    jac[:n, 4] = jac[n:, 5] = 1.0
    return t, jac


def _brute_sigma(jac: np.ndarray, t: np.ndarray, cols) -> np.ndarray:
    """Cov of the angles (2n x 2n) per unit density: torque j's draw over interval k (variance 1 / dt_k,
    held over it) moves ``C_j`` by its difference there, and every later angle by ``Phi(t) dC``."""
    n = len(t)
    phi = np.stack([jac[:n, :2], jac[n:, :2]], 1)
    lmat = np.zeros((2 * n, n * len(cols)))
    for c_i, c in enumerate(cols):
        g = np.stack([jac[:n, c], jac[n:, c]], 1)
        cj = np.einsum("nij,nj->ni", np.linalg.inv(phi), g)
        for k in range(1, n):
            dc = (cj[k] - cj[k - 1]) / np.sqrt(t[k] - t[k - 1])  # per unit-variance draw
            resp = np.einsum("nij,j->ni", phi[k:], dc)
            lmat[k:n, c_i * n + k] = resp[:, 0]
            lmat[n + k:, c_i * n + k] = resp[:, 1]
    return lmat @ lmat.T


def test_meat_and_moments_match_the_explicit_covariance():
    t, jac = _case()
    n = len(t)
    cols = [2, 3]
    tn = torque_noise(jac, t, cols)
    sigma = _brute_sigma(jac, t, cols)
    np.testing.assert_allclose(tn.meat, jac.T @ sigma @ jac, rtol=1e-10, atol=1e-12)
    a_inv = np.linalg.inv(jac.T @ jac)
    proj = np.eye(2 * n) - jac @ a_inv @ jac.T
    for angle in range(2):
        for lag in (float(np.median(np.diff(t))), 5.0, 12.0):
            k1, k2 = _pairs(t, lag)
            assert len(k1) > 0
            diff = np.zeros((len(k1), 2 * n))
            diff[np.arange(len(k1)), angle * n + k2] = 1.0
            diff[np.arange(len(k1)), angle * n + k1] = -1.0
            expected = np.trace(diff @ proj @ sigma @ proj @ diff.T)
            bmat = (diff @ jac) @ a_inv
            assert abs(pair_moment(tn, angle, k1, k2, bmat) - expected) <= 1e-9 * abs(expected), (angle, lag)


def test_no_torque_columns_no_term():
    t, jac = _case()
    assert torque_noise(jac, t, []) is None
