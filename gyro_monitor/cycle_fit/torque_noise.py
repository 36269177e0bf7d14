"""The fit's error covariance from white noise on the drift torques: a process noise, through the motion.

The simulator's random drift torque (``drift_noise_density``, seed 000 eq. 4.2)
adds white noise of density ``D`` (dimensionless torque squared per unit tau) to
each of ``m11, m12, m21, m22``.  It acts on the gyroscope, so its effect on the
angles goes through the motion: with ``Phi(t) = d y(t) / d alpha(t_0)`` (the
Jacobian's two initial-angle columns, a 2 x 2 matrix per sample: the state is
the two angles) and ``G_j(t) = d y(t) / d m_j`` (the torque's column),

    G_j(t) = Phi(t) C_j(t),   C_j(t) = int_0^t Phi(s)^-1 B_j(s) ds,

so a torque noise ``w_j`` moves the angles by ``Phi(t) int_0^t dC_j(s)/ds w_j(s) ds``
and, the noise being white,

    Cov(y(t), y(t')) = D Phi(t) U(min(t, t')) Phi(t')^T,   U(t) = sum_j int_0^t C_j' C_j'^T ds

(``C_j'`` by differences between samples: the simulator holds the drawn torque
over each sample interval).  That is the walk's structure (``min(t, t')``) in
the motion's own coordinates, and it enters the sandwich and the moments the
same way, through tail sums ``T_k = sum_{t >= t_k} Phi(t)^T J(t)`` (both angles'
rows of the Jacobian at ``t``): ``J^T Sigma J = D sum_k T_k^T dU_k T_k``, in
O(n p^2).  Only the free drift torques' columns are known, so a held torque's
noise is not modelled.  Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

__all__ = ["TorqueNoise", "torque_noise", "pair_moment", "quad_sum"]


@dataclass(frozen=True)
class TorqueNoise:
    """Per sample: ``phi`` (n, angle, state), ``u`` = U(t) (n, 2, 2), ``f_base`` (n, p, 2); ``meat`` = J^T K_D J."""

    phi: np.ndarray
    u: np.ndarray
    f_base: np.ndarray
    meat: np.ndarray


def torque_noise(jac: np.ndarray, t: np.ndarray, torque_cols: Sequence[int]) -> Optional[TorqueNoise]:
    """The pieces of the torque noise's covariance per unit ``D``; None without torque columns or a
    singular ``Phi`` (then the term is left out)."""
    if not torque_cols:
        return None
    n, p = len(t), jac.shape[1]
    rows = np.stack([jac[:n], jac[n:]], 1)  # (n, angle, p)
    phi = rows[:, :, :2]
    with np.errstate(all="ignore"):
        try:
            phi_inv = np.linalg.inv(phi)
        except np.linalg.LinAlgError:
            return None
        du = np.zeros((n, 2, 2))
        for c in torque_cols:
            dc = np.diff(np.einsum("nij,nj->ni", phi_inv, rows[:, :, c]), axis=0)
            du[1:] += np.einsum("ni,nj->nij", dc, dc) / np.diff(t)[:, None, None]
    if not np.all(np.isfinite(du)):
        return None
    u = np.cumsum(du, axis=0)
    a = np.einsum("nis,nip->nsp", phi, rows)  # Phi(t)^T J(t)
    tails = np.cumsum(a[::-1], axis=0)[::-1]
    # sum_n T_n^T dU_n T_n as one product over the (n, angle) rows (a three-operand einsum summing
    # over n was 12 ms of a 0.3 s refit at 3,600 samples)
    meat = tails.reshape(2 * n, p).T @ (du @ tails).reshape(2 * n, p)
    a_u = a.transpose(0, 2, 1) @ u
    # sum_t J(t)^T Cov(y(t), y(t_k)) = (sum_{t < t_k} a_t^T U(t) + T_k^T U(t_k)) Phi(t_k)^T
    before = np.concatenate([np.zeros((1, p, 2)), np.cumsum(a_u, axis=0)[:-1]])
    f_base = before + tails.transpose(0, 2, 1) @ u
    return TorqueNoise(phi=phi, u=u, f_base=f_base, meat=meat)


def quad_sum(b: np.ndarray, m: np.ndarray) -> float:
    """``sum_i b_i^T M b_i`` over the rows ``b_i`` of ``b``: one matrix product (numpy's einsum takes a
    three-operand sum like this one element at a time, 50 ms of a 0.3 s refit)."""
    return float(np.sum((b @ m) * b))


def pair_moment(tn: TorqueNoise, angle: int, k1: np.ndarray, k2: np.ndarray, bmat: np.ndarray) -> float:
    """``sum over pairs of E[(r_k2 - r_k1)^2]`` per unit ``D`` of angle ``angle``'s residuals, through the
    fit's projection: ``d^T Sigma d - 2 b^T J^T Sigma d + b^T J^T Sigma J b`` with ``b = A^-1 (J_k2 - J_k1)``
    (the rows of ``bmat``) and ``k1 < k2``."""
    f1, f2 = tn.phi[k1, angle], tn.phi[k2, angle]
    own = np.einsum("mi,mij,mj->m", f2, tn.u[k2], f2) + np.einsum("mi,mij,mj->m", f1, tn.u[k1], f1) \
        - 2.0 * np.einsum("mi,mij,mj->m", f2, tn.u[k1], f1)
    cross = np.einsum("mpr,mr->mp", tn.f_base[k2], f2) - np.einsum("mpr,mr->mp", tn.f_base[k1], f1)
    return float(np.sum(own) - 2.0 * np.sum(bmat * cross) + quad_sum(bmat, tn.meat))
