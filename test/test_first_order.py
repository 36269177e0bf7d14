"""Seed 000's first-order averaging: f(mu), its zeros and their stability.

Reference numbers: the seed's Fig. 1 and Fig. 2 as test/reference.py
lists them (mu to 1e-3), and the closed forms (5.1), (6.2),
(7.7).  The numerical average over the generating solution, which a custom
base needs, must reproduce the closed forms to 1e-10.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference import FIG1_MU, FIG1_UNSTABLE_RHO_DEG, FIG2_INNER_MU, FIG2_OUTER_MU, MOSCOW_LATITUDE_DEG

from gyro_sim.model.esg import EsgParams, base_matrix, rpy_matrix
from gyro_sim.theory import first_order as fo

PHI = MOSCOW_LATITUDE_DEG
# Roll, pitch, yaw that turn a custom base into the seed's two schemes, so
# that the same torques go through the numerical path.
RPY = {"polar": (0.0, 0.0, 0.0), "equatorial": (180.0, -90.0, 0.0)}


def _custom(base: str, **torques: float) -> EsgParams:
    return EsgParams(latitude_deg=torques.pop("latitude_deg", PHI), base="custom", base_rpy_deg=RPY[base], **torques)


def test_custom_rpy_reproduces_the_schemes():
    for base, rpy in RPY.items():
        np.testing.assert_allclose(np.array(rpy_matrix(*rpy)), np.array(base_matrix(base)), atol=1e-15)


# -- Fig. 1 (polar base, Moscow) ------------------------------------------------

@pytest.mark.parametrize("m22, mu, rho_deg, stable", [(0.1, FIG1_MU, 38.2, True),
                                                       (-0.1, -FIG1_MU, FIG1_UNSTABLE_RHO_DEG, False)])
def test_fig1(m22, mu, rho_deg, stable):
    p = EsgParams(latitude_deg=PHI, base="polar", m21=0.1, m22=m22)
    (c,) = fo.cycles(p)
    assert c.mu == pytest.approx(mu, abs=1e-3)
    assert c.rho_deg == pytest.approx(rho_deg, abs=0.05)
    assert c.stable is stable
    # (6.2) in closed form, and (6.4): stable iff (3 sin^2 phi - 1) m22 > 0
    s = math.sin(math.radians(PHI))
    assert c.mu == pytest.approx(0.1 * s / (m22 * (3 * s * s - 1)), abs=1e-13)
    assert fo.mu_star(p) == pytest.approx(c.mu, abs=1e-13)
    assert ((3 * s * s - 1) * m22 > 0) is c.stable
    assert abs(fo.f(p, c.mu)) < 1e-15


def test_polar_body_torque_drops_out_and_mu_star_limits():
    plain = EsgParams(base="polar", m21=0.1, m22=0.1)
    body = EsgParams(base="polar", m21=0.1, m22=0.1, mc1=0.05, mc2=-0.03, m11=0.02, m12=0.04)
    assert fo.cycles(body) == fo.cycles(plain)
    # (6.3): |mu*| >= 1 means no cycle; m22 = 0 means no zero at all
    assert fo.mu_star(EsgParams(m21=0.2, m22=0.1)) is None
    assert fo.cycles(EsgParams(m21=0.2, m22=0.1)) == []
    assert fo.mu_star(EsgParams(m21=0.1, m22=0.0)) is None
    assert fo.cycles(EsgParams(m21=0.1, m22=0.0)) == []


def test_no_nonconservative_torque_means_no_isolated_cycle():
    assert fo.cycles(EsgParams(m21=0.0, m22=0.0, m11=0.1, m12=0.1)) == []
    assert fo.cycles(EsgParams(m21=0.0, m22=0.0, mc1=0.1, mc2=0.1)) == []


# -- Fig. 2 (equatorial base, Moscow) ---------------------------------------------

FIG2 = {
    1: (dict(m21=0.1, m22=0.1, mc1=0.1), []),
    2: (dict(m21=0.1, m22=-0.1, mc1=0.1), []),
    # the roots themselves give rho 143.21 / 36.79 deg (the seed's 143.13 / 36.87 are arccos of the rounded 0.8)
    3: (dict(m21=0.1, m22=0.1, mc1=-0.1), [(-FIG2_OUTER_MU, 143.21, False), (-FIG2_INNER_MU, 100.37, True)]),
    4: (dict(m21=0.1, m22=-0.1, mc1=-0.1), [(FIG2_INNER_MU, 79.63, False), (FIG2_OUTER_MU, 36.79, True)]),
}


@pytest.mark.parametrize("curve", sorted(FIG2))
def test_fig2(curve):
    torques, expected = FIG2[curve]
    got = fo.cycles(EsgParams(latitude_deg=PHI, base="equatorial", **torques))
    assert len(got) == len(expected)
    for c, (mu, rho_deg, stable) in zip(got, expected):
        assert c.mu == pytest.approx(mu, abs=1e-3)
        assert c.rho_deg == pytest.approx(rho_deg, abs=0.01)
        assert c.stable is stable
    # the seed: f crosses from - to + at the unstable cycle, + to - at the stable one
    for c in got:
        left, right = fo.f(EsgParams(base="equatorial", **torques), np.array([c.mu - 1e-4, c.mu + 1e-4]))
        assert bool(left > 0 > right) is c.stable


def test_slope_is_the_derivative():
    p = EsgParams(base="equatorial", m21=0.1, m22=-0.1, mc1=-0.1)
    for mu in (-0.9, -0.3, 0.2, 0.8):
        d = 1e-6
        fd = (fo.f(p, mu + d) - fo.f(p, mu - d)) / (2 * d)
        assert fo.slope(p, mu) == pytest.approx(fd, abs=1e-9)


def test_double_root_is_reported_as_tangency():
    # (7.7) over sqrt(1 - mu^2): g = sqrt(1 - mu^2) (a + b mu) + c.  Choose a
    # and b, put g' = 0 at mu0, and pick c so that g(mu0) = 0 as well.
    s = math.sin(math.radians(PHI))
    a, b = 0.05, 0.08
    mu0 = (-a + math.sqrt(a * a + 8 * b * b)) / (4 * b)  # b - a mu - 2 b mu^2 = 0
    c = -math.sqrt(1 - mu0 * mu0) * (a + b * mu0)
    p = EsgParams(latitude_deg=PHI, base="equatorial", m21=a / s, m22=b / (1 - 3 * s * s), mc1=c)
    (cycle,) = fo.cycles(p)
    assert cycle.mu == pytest.approx(mu0, abs=1e-6)
    assert cycle.slope == 0.0 and not cycle.stable
    # a little less body torque splits it into the seed's two cycles, a little more removes it
    def with_mc1(mc1):
        return fo.cycles(EsgParams(latitude_deg=PHI, base="equatorial", m21=a / s, m22=b / (1 - 3 * s * s), mc1=mc1))

    split = with_mc1(c * 0.999)
    assert sorted(x.stable for x in split) == [False, True]
    assert all(abs(x.mu - mu0) < 0.05 and x.slope != 0.0 for x in split)
    assert with_mc1(c * 1.001) == []


# -- numerical averaging along the generating solution ----------------------------

MUS = (-0.999, -0.9, -0.5, -0.1, 0.0, 0.1, 0.3, 0.5, 0.786, 0.9, 0.999)
TORQUES = dict(m11=0.03, m12=-0.02, m21=0.1, m22=-0.07, mc1=0.05, mc2=-0.04)


@pytest.mark.parametrize("base", ["polar", "equatorial"])
def test_numerical_average_reproduces_closed_forms(base):
    closed = EsgParams(base=base, **TORQUES)
    custom = _custom(base, **TORQUES)
    assert fo.closed_form_applies(closed) and not fo.closed_form_applies(custom)
    for mu in MUS:
        exact = fo.f(closed, mu)
        assert fo.averaged_rate(closed, mu) == pytest.approx(exact, abs=1e-10)
        assert fo.f(custom, mu) == pytest.approx(exact, abs=1e-10)
    # the zeros too, for a case with two (Fig. 2, curve 4, plus the other torques)
    torques = dict(TORQUES, m21=0.1, m22=-0.1, mc1=-0.1)
    want = fo.cycles(EsgParams(base=base, **torques))
    got = fo.cycles(_custom(base, **torques))
    assert len(got) == len(want) >= 1
    for g, w in zip(got, want):
        assert g.mu == pytest.approx(w.mu, abs=1e-10)
        assert g.stable is w.stable


@settings(max_examples=25, deadline=None)
@given(
    base=st.sampled_from(["polar", "equatorial"]),
    latitude_deg=st.floats(-90, 90),
    torques=st.lists(st.floats(-0.2, 0.2), min_size=6, max_size=6),
    mu=st.floats(-0.999, 0.999),
)
def test_numerical_average_any_torques(base, latitude_deg, torques, mu):
    names = ("m11", "m12", "m21", "m22", "mc1", "mc2")
    kw = dict(zip(names, torques))
    closed = EsgParams(latitude_deg=latitude_deg, base=base, **kw)
    assert fo.f(_custom(base, latitude_deg=latitude_deg, **kw), mu) == pytest.approx(fo.f(closed, mu), abs=1e-10)


def test_custom_base_zeros_are_zeros_of_the_average():
    p = EsgParams(base="custom", base_rpy_deg=(20.0, -35.0, 50.0), m21=0.02, m22=0.02, mc1=-0.02, mc2=0.01)
    got = fo.cycles(p)
    assert got, "this base has a first-order cycle (test_exact checks it against the full model)"
    for c in got:
        assert abs(fo.averaged_rate(p, c.mu)) < 1e-13
        assert (c.slope < 0) is c.stable


def test_f_accepts_arrays_and_refuses_mu_outside():
    p = EsgParams(base="polar", m21=0.1, m22=0.1)
    mus = np.linspace(-1, 1, 5)
    out = fo.f(p, mus)
    assert out.shape == (5,) and out[0] == 0.0 and out[-1] == 0.0
    with pytest.raises(ValueError, match="mu must be in"):
        fo.averaged_rate(p, 1.5)
