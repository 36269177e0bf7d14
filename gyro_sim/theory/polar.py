"""Seed 000, section 8: the "polar" gyroscope near the celestial pole.

On a polar base (scheme 1) the gimbal angles are small near the pole and
the motion is that of the linear system (8.1): a logarithmic spiral (8.2)

    alpha1 = alpha1c + exp(-lam tau) (A1 cos(nu tau) + A2 sin(nu tau))
    alpha2 = alpha2c - exp(-lam tau) (-A2 cos(nu tau) + A1 sin(nu tau))

i.e. ``z = (alpha1 - alpha1c) + i (alpha2 - alpha2c) ~ exp(-(lam + i nu) tau)``:
for ``nu > 0`` the point (alpha1, alpha2) turns clockwise, the way the
unperturbed axis (``alpha1' = alpha2, alpha2' = -alpha1``, Earth turning
under an axis fixed in space) does.

The base is fixed to the Earth and the alpha-equations are autonomous, so
the centre of the spiral is an equilibrium of them: the spin axis at rest
relative to the Earth, the torque balancing the apparent drift ``u x k``.
To first order in the torques it is (alpha1c, alpha2c) of (8.1), with the
erratum (docs/model.md, "Near the pole"): alpha2c carries ``- m11 cos(phi)``, not the
printed ``- m22 cos(phi)``.  :func:`focus_exact` finds the equilibrium of
the full model and the eigenvalues of its Jacobian, for comparison.
"""

from __future__ import annotations

import math
from typing import Tuple

import numpy as np

from gyro_sim.errors import ModelError, ParamsError
from gyro_sim.model.esg import EsgParams, EsgRhs

from . import PolarFocus

__all__ = ["focus", "focus_exact", "jacobian"]


def _require_polar(params: EsgParams) -> None:
    if params.base != "polar":
        raise ParamsError(f"section 8's focus is for a polar base, got base {params.base!r}")


def focus(params: EsgParams) -> PolarFocus:
    """First-order centre, decay rate and frequency of the spiral, seed (8.1)-(8.2).

    ``alpha1c = mc1 + m21 cos(phi) - m22 sin(2 phi)``,
    ``alpha2c = mc2 - m11 cos(phi) + m12 sin(2 phi)`` (erratum corrected),
    ``lam = m21 sin(phi) + m22 (1 - 3 sin^2 phi)`` (> 0: stable focus),
    ``nu = 1 - m11 sin(phi) - m12 (1 - 3 sin^2 phi)``.
    """
    _require_polar(params)
    phi = math.radians(params.latitude_deg)
    s, c, s2 = math.sin(phi), math.cos(phi), math.sin(2.0 * phi)
    p2 = 1.0 - 3.0 * s * s
    return PolarFocus(
        alpha1c=params.mc1 + params.m21 * c - params.m22 * s2,
        # seed prints "- m22 cos(phi)" here; linearising (2.1) gives m11 (the erratum)
        alpha2c=params.mc2 - params.m11 * c + params.m12 * s2,
        lam=params.m21 * s + params.m22 * p2,
        nu=1.0 - params.m11 * s - params.m12 * p2,
    )


def jacobian(params: EsgParams, alpha1: float, alpha2: float, step: float = 1e-5) -> np.ndarray:
    """``d(alpha1', alpha2') / d(alpha1, alpha2)`` of the full model (7.1), central differences.

    The right-hand side is accurate to round-off, so ``step = 1e-5`` leaves
    ~1e-10 of truncation and ~1e-11 of round-off.
    """
    rate = EsgRhs(params).alpha_rate_fn(0)
    jac = np.empty((2, 2))
    for j, (d1, d2) in enumerate(((step, 0.0), (0.0, step))):
        up = rate(alpha1 + d1, alpha2 + d2)
        down = rate(alpha1 - d1, alpha2 - d2)
        jac[:, j] = [(up[0] - down[0]) / (2.0 * step), (up[1] - down[1]) / (2.0 * step)]
    return jac


def _spiral(jac: np.ndarray) -> Tuple[float, float]:
    """``(lam, nu)`` with eigenvalues ``-lam +- i nu``; nu's sign is the sense of (8.2)."""
    eig = np.linalg.eigvals(jac)
    if abs(eig[0].imag) == 0.0:
        raise ModelError("the equilibrium near the pole is a node, not a focus: torques too large for section 8")
    # (8.2) turns clockwise for nu > 0: alpha1' ~ +nu (alpha2 - alpha2c).
    return float(-eig[0].real), float(math.copysign(abs(eig[0].imag), jac[0, 1]))


def focus_exact(params: EsgParams) -> PolarFocus:
    """The equilibrium of the full alpha-equations near the pole and its linearisation.

    Newton-type solve (MINPACK hybrd) started at the first-order centre;
    lam and nu from the eigenvalues ``-lam +- i nu`` of the Jacobian there.
    Differs from :func:`focus` by O(eps^2) in the torques.
    """
    from scipy.optimize import root  # here: half a CPU-second of a start

    first = focus(params)
    rate = EsgRhs(params).alpha_rate_fn(0)
    sol = root(lambda a: rate(a[0], a[1]), [first.alpha1c, first.alpha2c], method="hybr", tol=1e-15)
    residual = max(abs(v) for v in rate(*sol.x))
    if not sol.success and residual > 1e-13:
        raise ModelError(f"no equilibrium near the pole found (residual {residual:.3g}): {sol.message}")
    a1, a2 = (float(v) for v in sol.x)
    lam, nu = _spiral(jacobian(params, a1, a2))
    return PolarFocus(alpha1c=a1, alpha2c=a2, lam=lam, nu=nu)
