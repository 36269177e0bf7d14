"""Seed 000, section 8: the spiral near the pole on a polar base.

The centre of the spiral (8.2) is an equilibrium of the alpha-equations
(the base is fixed to the Earth, so they are autonomous).  The seed's
first-order centre, decay rate and frequency must agree with the full
model to O(eps^2): checked at eps = 1e-3 and 1e-2, where the error must
shrink ~100-fold.  lambda and nu are also fitted to a trajectory of the
simulator's integrator, which fixes the sense of rotation too.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from gyro_sim.errors import ParamsError
from gyro_sim.model.esg import EsgParams
from gyro_sim.model.integrator import AlphaIntegrator
from gyro_sim.theory import polar

PHI = 55.8
# A direction in torque space with all six torques, eps scales it.  Near
# config/polar_focus.yaml's ratios, but m11 != m22 so that the erratum shows.
DIRECTION = dict(m11=0.6, m12=0.2, m21=1.0, m22=0.4, mc1=0.2, mc2=-0.2)


def _params(eps: float, latitude_deg: float = PHI) -> EsgParams:
    return EsgParams(latitude_deg=latitude_deg, base="polar", **{k: eps * v for k, v in DIRECTION.items()})


def test_first_order_formulas():
    p = EsgParams(latitude_deg=PHI, base="polar", m11=0.02, m12=0.01, m21=0.05, m22=0.02, mc1=0.01, mc2=-0.01)
    f = polar.focus(p)
    phi = math.radians(PHI)
    s, c = math.sin(phi), math.cos(phi)
    assert f.alpha1c == pytest.approx(0.01 + 0.05 * c - 0.02 * math.sin(2 * phi), abs=1e-15)
    assert f.alpha2c == pytest.approx(-0.01 - 0.02 * c + 0.01 * math.sin(2 * phi), abs=1e-15)
    assert f.lam == pytest.approx(0.05 * s + 0.02 * (1 - 3 * s * s), abs=1e-15)
    assert f.lam == pytest.approx(0.0203, abs=1e-4)  # config/polar_focus.yaml's comment
    assert f.nu == pytest.approx(1 - 0.02 * s - 0.01 * (1 - 3 * s * s), abs=1e-15)
    assert f.stable


@pytest.mark.parametrize("latitude_deg", [PHI, 20.0, -40.0])
def test_centre_and_rates_are_first_order_accurate(latitude_deg):
    errors = {}
    for eps in (1e-3, 1e-2):
        p = _params(eps, latitude_deg)
        first, full = polar.focus(p), polar.focus_exact(p)
        errors[eps] = np.array([
            math.hypot(full.alpha1c - first.alpha1c, full.alpha2c - first.alpha2c),
            abs(full.lam - first.lam),
            abs(full.nu - first.nu),
        ])
        # O(eps^2) with a modest constant (|DIRECTION| ~ 1.2)
        assert np.all(errors[eps] < 10.0 * eps * eps), (eps, errors[eps])
        # ... while the quantities themselves are O(eps): the check is not empty
        assert math.hypot(first.alpha1c, first.alpha2c) > 0.3 * eps
    ratio = errors[1e-2] / errors[1e-3]
    assert np.all((50.0 < ratio) & (ratio < 200.0)), ratio  # eps^2 scaling: ~100


def test_erratum_the_printed_alpha2c_is_first_order_wrong():
    # The seed prints alpha2c = mc2 - m22 cos(phi) + m12 sin(2 phi); with
    # m11 != m22 that misses the full model by O(eps), the corrected one by O(eps^2).
    eps = 1e-3
    p = _params(eps)
    full = polar.focus_exact(p)
    phi = math.radians(PHI)
    printed = p.mc2 - p.m22 * math.cos(phi) + p.m12 * math.sin(2 * phi)
    assert abs(polar.focus(p).alpha2c - full.alpha2c) < 10 * eps * eps
    assert abs(printed - full.alpha2c) > 0.1 * eps


def _fit_spiral(p: EsgParams, amplitude: float, revolutions: int, per_rev: int = 60):
    """Integrate from near the centre and fit alpha = c + exp(-lam tau) (A cos nu tau + B sin nu tau) (8.2)."""
    first = polar.focus(p)
    integ = AlphaIntegrator(p, first.alpha1c + amplitude, first.alpha2c)
    taus, a1, a2 = [], [], []
    for _ in range(revolutions * per_rev + 1):
        taus.append(integ.tau)
        a = integ.alpha()
        a1.append(a[0])
        a2.append(a[1])
        integ.advance(2 * math.pi / per_rev)
    t, a1, a2 = np.array(taus), np.array(a1), np.array(a2)

    def residual(x):
        c1, c2, lam, nu, p1, p2 = x
        e = np.exp(-lam * t)
        # (8.2): alpha2 - alpha2c = -exp(-lam tau)(-A2 cos + A1 sin)
        r1 = c1 + e * (p1 * np.cos(nu * t) + p2 * np.sin(nu * t)) - a1
        r2 = c2 - e * (-p2 * np.cos(nu * t) + p1 * np.sin(nu * t)) - a2
        return np.concatenate([r1, r2]) / amplitude

    x0 = [first.alpha1c, first.alpha2c, first.lam, first.nu, amplitude, 0.0]
    fit = least_squares(residual, x0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert np.sqrt(np.mean(fit.fun ** 2)) < 1e-2  # it is a spiral (8.2)
    return fit.x


@pytest.mark.parametrize("eps", [1e-3, 1e-2])
def test_integrated_trajectory_is_the_spiral(eps):
    p = _params(eps)
    first, full = polar.focus(p), polar.focus_exact(p)
    # amplitude well below eps so that the fit sees the linear motion
    c1, c2, lam, nu, _, _ = _fit_spiral(p, amplitude=0.05 * eps, revolutions=20)
    assert nu > 0  # the sense of (8.2): clockwise in (alpha1, alpha2), as the Earth turns
    assert abs(lam - first.lam) < 10 * eps * eps and abs(nu - first.nu) < 10 * eps * eps
    # ... and the linearisation of the full model far better than that
    assert lam == pytest.approx(full.lam, abs=0.1 * eps * eps)
    assert nu == pytest.approx(full.nu, abs=0.1 * eps * eps)
    # the spiral's centre is the full model's equilibrium
    assert math.hypot(c1 - full.alpha1c, c2 - full.alpha2c) < 1e-3 * eps


def test_unstable_focus_unwinds():
    # moscow_stable: lambda < 0 near the pole, the axis spirals out towards the cycle (6.2)
    p = EsgParams(latitude_deg=PHI, base="polar", m21=0.01, m22=0.01)
    f = polar.focus(p)
    assert not f.stable
    _, _, lam, nu, _, _ = _fit_spiral(p, amplitude=1e-4, revolutions=10)
    assert lam == pytest.approx(f.lam, abs=1e-3) and lam < 0 and nu > 0


def test_focus_needs_a_polar_base():
    with pytest.raises(ParamsError, match="polar base, got base 'equatorial'"):
        polar.focus(EsgParams(base="equatorial"))
    with pytest.raises(ParamsError, match="polar base"):
        polar.focus_exact(EsgParams(base="custom", base_rpy_deg=(0.0, 10.0, 0.0)))
