"""Closed orbits of the full model: the return map on sigma = 0 and its fixed points.

Reference numbers: test/reference.py's CYCLES (mean rho within 0.005 deg,
multiplier within 0.005, period within 1e-4).  The map itself is
checked against an independent integration (the numpy vector form in tau,
solve_ivp with event location) and the closed orbit against the
simulator's own integrator.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference import CYCLES, MOSCOW_LATITUDE_DEG
from scipy.integrate import solve_ivp

from gyro_sim.model.esg import EsgParams, alpha_from_k, k_from_rho_sigma, mat_t_vec, mat_vec, vector_rhs_numpy
from gyro_sim.model.integrator import AlphaIntegrator
from gyro_sim.theory import exact
from gyro_sim.theory import first_order as fo

PHI = MOSCOW_LATITUDE_DEG

# (params, first-order rho*, mean rho, period, multiplier)
TABLE = [pytest.param(c.torques, c.first_order_rho_deg, c.mean_rho_deg, c.period_tau, c.multiplier, id=c.scenario)
         for c in CYCLES]


@pytest.mark.parametrize("torques, rho_first_deg, mean_rho_deg, period_tau, multiplier", TABLE)
def test_reference_cycles(torques, rho_first_deg, mean_rho_deg, period_tau, multiplier):
    p = EsgParams(latitude_deg=PHI, **torques)
    stable_first = [c for c in fo.cycles(p) if c.stable]
    assert len(stable_first) == 1 and stable_first[0].rho_deg == pytest.approx(rho_first_deg, abs=0.001)
    stable = [c for c in exact.cycles(p) if c.stable]
    assert len(stable) == 1
    (c,) = stable
    assert c.mean_rho_deg == pytest.approx(mean_rho_deg, abs=0.005)
    assert c.multiplier == pytest.approx(multiplier, abs=0.005)
    assert c.period_tau == pytest.approx(period_tau, abs=1e-4)
    # a fixed point: the map returns to where it started
    mu_next, period, mean = exact.return_map(p, c.section_mu)
    assert mu_next == pytest.approx(c.section_mu, abs=1e-12)
    assert (period, mean) == (pytest.approx(c.period_tau, abs=1e-12), pytest.approx(c.mean_rho_deg, abs=1e-10))
    assert c.section_rho_deg == pytest.approx(math.degrees(math.acos(c.section_mu)), abs=1e-12)


def _reference_map(p: EsgParams, mu: float):
    """The return map by a different route: k in xi, integrated in tau, the crossing by event location."""
    rhs = vector_rhs_numpy(p)

    def full(tau, y):
        return np.concatenate([rhs(tau, y[:3]), [math.atan2(math.hypot(y[0], y[1]), y[2])]])

    def crossing(tau, y):  # k2 = 0, going from + to -
        return y[1]

    crossing.direction = -1
    crossing.terminal = True
    opts = dict(method="DOP853", rtol=1e-13, atol=1e-14)
    # half a turn first, so that the start (on the section) is not an event
    half = solve_ivp(full, (0.0, math.pi), [*k_from_rho_sigma(math.acos(mu), 0.0), 0.0], **opts)
    sol = solve_ivp(full, (math.pi, 3.0 * math.pi), half.y[:, -1], events=crossing, **opts)
    (tau,), (y,) = sol.t_events[0], sol.y_events[0]
    assert y[0] > 0.0
    return y[2], tau, math.degrees(y[3] / tau)


CUSTOM = dict(base="custom", base_rpy_deg=(20.0, -35.0, 50.0), m11=0.03, m12=-0.02, m21=0.05, m22=0.04, mc1=-0.03,
              mc2=0.02)


@pytest.mark.parametrize("torques", [t.values[0] for t in TABLE] + [CUSTOM])
def test_return_map_against_an_independent_integration(torques):
    p = EsgParams(latitude_deg=PHI, **torques)
    for mu in (-0.6, 0.2, 0.8):
        got = exact.return_map(p, mu)
        want = _reference_map(p, mu)
        assert got[0] == pytest.approx(want[0], abs=1e-10)  # mu_next
        assert got[1] == pytest.approx(want[1], abs=1e-10)  # period, tau
        assert got[2] == pytest.approx(want[2], abs=1e-8)  # mean rho, deg


@pytest.mark.parametrize("torques", [TABLE[0].values[0], TABLE[2].values[0]])
def test_closed_orbit_closes_under_the_simulators_integrator(torques):
    p = EsgParams(latitude_deg=PHI, **torques)
    (c,) = [c for c in exact.cycles(p) if c.stable]
    k0 = k_from_rho_sigma(math.acos(c.section_mu), 0.0)
    integ = AlphaIntegrator(p, *alpha_from_k(mat_vec(p.matrix, k0)))
    integ.advance(c.period_tau)
    k1 = mat_t_vec(p.matrix, integ.k_zeta())
    assert np.linalg.norm(np.subtract(k1, k0)) < 1e-8
    # and half a period later it is on the far side (sigma ~ -pi), not back already
    integ.advance(c.period_tau / 2)
    assert mat_t_vec(p.matrix, integ.k_zeta())[0] < 0


def test_unstable_cycles_are_found_too():
    # Fig. 1, m21 = -m22 = 0.1: one unstable cycle, mirror image of the stable one
    p = EsgParams(m21=0.1, m22=-0.1)
    (c,) = exact.cycles(p)
    assert not c.stable and c.multiplier > 1.0
    mirror = [x for x in exact.cycles(EsgParams(m21=0.1, m22=0.1)) if x.stable][0]
    assert c.mean_rho_deg == pytest.approx(180.0 - mirror.mean_rho_deg, abs=1e-8)
    assert c.period_tau == pytest.approx(mirror.period_tau, abs=1e-10)


@pytest.mark.parametrize("curve, torques", [(3, dict(m21=0.1, m22=0.1, mc1=-0.1)),
                                            (4, dict(m21=0.1, m22=-0.1, mc1=-0.1))])
def test_equatorial_pairs_follow_first_order(curve, torques):
    p = EsgParams(base="equatorial", **torques)
    first, full = fo.cycles(p), exact.cycles(p)
    assert len(full) == len(first) == 2
    for a, b in zip(sorted(first, key=lambda c: c.rho_deg), sorted(full, key=lambda c: c.mean_rho_deg)):
        assert a.stable is b.stable
        # O(eps) apart at eps = 0.1 (0.41 deg: reference.EQUATORIAL_FIG2_4)
        assert abs(a.rho_deg - b.mean_rho_deg) < 1.0
        assert (abs(b.multiplier) < 1.0) is b.stable


@pytest.mark.parametrize("torques", [dict(m21=0.1, m22=0.1, mc1=0.1), dict(m21=0.1, m22=-0.1, mc1=0.1)])
def test_equatorial_curves_1_and_2_have_no_cycle(torques):
    p = EsgParams(base="equatorial", **torques)
    assert fo.cycles(p) == []
    assert exact.cycles(p) == []


def test_no_torque_no_isolated_cycle():
    assert exact.cycles(EsgParams(m21=0.0, m22=0.0)) == []


def test_custom_base_first_order_is_the_limit_of_the_full_model():
    # The numerical average is the only theory for a custom base: the full
    # model's cycle must approach it linearly in eps.
    gaps = []
    for eps in (0.02, 0.005):
        p = EsgParams(base="custom", base_rpy_deg=(20.0, -35.0, 50.0), m21=eps, m22=eps, mc1=-eps, mc2=eps / 2)
        (a,) = [c for c in fo.cycles(p) if c.stable]
        (b,) = [c for c in exact.cycles(p) if c.stable]
        gaps.append(abs(a.rho_deg - b.mean_rho_deg))
    assert gaps[1] < 0.1
    assert 2.0 < gaps[0] / gaps[1] < 8.0  # ~4: first order in eps


def test_near_the_poles_no_nan_and_no_map():
    for torques in (dict(base="equatorial", m21=0.1, m22=0.1, mc1=0.1), dict(base="polar", m21=0.1, m22=0.1, mc2=0.05)):
        p = EsgParams(**torques)
        for mu in (-1.0, -0.99999, -0.9999, 0.9999, 0.99999, 1.0):
            out = exact.return_map(p, mu)
            assert out is None or all(math.isfinite(v) for v in out)
        assert exact.return_map(p, 1.0) is None and exact.return_map(p, -1.0) is None
    # the equatorial gimbal locks at the poles: body torque drives the axis into one within a turn
    curve1 = EsgParams(base="equatorial", m21=0.1, m22=0.1, mc1=0.1)
    assert exact.return_map(curve1, math.cos(math.radians(3.0))) is None
    for c in exact.cycles(EsgParams(base="polar", m21=0.3, m22=0.1, mc1=0.05)):
        assert all(math.isfinite(v) for v in (c.mean_rho_deg, c.multiplier, c.period_tau))


#: Sets of every kind the search meets: stable and unstable, pairs, body torques, a custom base,
#: none, and torques that take part of the section off the map.
VARIED = [EsgParams(latitude_deg=PHI, m21=0.1, m22=0.1), EsgParams(m21=0.1, m22=-0.1),
          EsgParams(latitude_deg=20.0, m21=0.05, m22=0.12, m11=0.02, m12=-0.01),
          EsgParams(base="equatorial", m21=0.1, m22=0.1, mc1=-0.1),
          EsgParams(base="equatorial", m21=0.1, m22=-0.1, mc1=-0.1),
          EsgParams(base="equatorial", m21=0.1, m22=0.1, mc1=0.1),
          EsgParams(base="custom", base_rpy_deg=(20.0, -35.0, 50.0), m21=0.02, m22=0.02, mc1=-0.02, mc2=0.01),
          EsgParams(base="polar", m21=0.3, m22=0.1, mc1=0.05), EsgParams(m21=0.0, m22=0.0)]


@pytest.mark.parametrize("p", VARIED, ids=lambda p: f"{p.base}-m21={p.m21}-m22={p.m22}-mc1={p.mc1}")
def test_every_cycle_is_a_fixed_point_of_scipys_return_map(p):
    """The search integrates with section_map.turns; scipy's solve_ivp (return_map) is the
    independent check: P(mu*) = mu* to the maps' accuracy, the same mean rho and period, and the
    multiplier equal to scipy's central difference over the same step."""
    found = exact.cycles(p)
    for c in found:
        mu_next, period, mean_rho_deg = exact.return_map(p, c.section_mu)
        assert abs(mu_next - c.section_mu) < 1e-11
        assert c.mean_rho_deg == pytest.approx(mean_rho_deg, abs=1e-9)
        assert c.period_tau == pytest.approx(period, abs=1e-9)
        d = min(1e-5, 0.5 * (1.0 - abs(c.section_mu)))
        slope = (exact.return_map(p, c.section_mu + d)[0] - exact.return_map(p, c.section_mu - d)[0]) / (2 * d)
        assert c.multiplier == pytest.approx(slope, abs=1e-6)
        assert c.stable == (abs(c.multiplier) < 1.0)
    # and none missed: every sign change of scipy's P(mu) - mu on a 1 deg grid (the scan's is 2) holds one
    mus = np.cos(np.radians(np.linspace(1.0, 179.0, 179)))[::-1]
    g = [None if (o := exact.return_map(p, m)) is None else o[0] - m for m in mus]
    changes = [(a, b) for a, b, ga, gb in zip(mus, mus[1:], g, g[1:])
               if ga is not None and gb is not None and ga * gb < 0.0 and max(abs(ga), abs(gb)) > 1e-9]
    for a, b in changes:
        assert any(a <= c.section_mu <= b for c in found), (a, b, found)


def test_a_batch_finds_what_each_set_finds_alone():
    """cycles_batch integrates the sets of one base together, other bases apart; each set's
    cycles are those it has searched alone.  Not bit for bit: a stage sum over more lanes may
    round differently (a matrix product), so the turns differ by rounding and the multiplier,
    a difference quotient over 2e-5, by ~1e-11."""
    batch = exact.cycles_batch(VARIED + [EsgParams(latitude_deg=PHI, m21=0.11, m22=0.09)])
    assert len(batch) == len(VARIED) + 1
    for p, got in zip(VARIED, batch):
        alone = exact.cycles(p)
        assert not isinstance(got, BaseException) and len(got) == len(alone)
        for a, b in zip(got, alone):
            for field, tol in (("section_mu", 1e-12), ("mean_rho_deg", 1e-10), ("period_tau", 1e-11),
                               ("multiplier", 1e-8)):
                assert getattr(a, field) == pytest.approx(getattr(b, field), abs=tol), field


def test_one_sigma_clocked_rhs_for_scalar_lane_and_complex_callers():
    """section_map.sigma_rates: real lanes, the same lanes as complex numbers (the fit's gradient pass),
    and one state of floats at a time (return_map's solve_ivp) agree to rounding; a pole is refused."""
    import numpy as np

    from gyro_sim.theory.section_map import sigma_rates

    p = EsgParams(base="custom", base_rpy_deg=(20.0, 30.0, 40.0), m21=0.04, m22=0.05, mc1=0.01, mc2=-0.012)
    f = sigma_rates(p)
    y = np.array([[0.3, 0.7, -0.2, 1.0], [0.0, 1.0, 2.0, 0.0], [0.0, 0.5, 0.1, 0.0]])
    sigma = np.array([0.0, -1.0, -2.5, 0.0])
    rates, bad = f(sigma, y)
    assert list(bad) == [False, False, False, True]  # mu = 1: the pole
    c_rates, c_bad = f(sigma, y.astype(complex))
    assert list(c_bad) == list(bad)
    assert np.max(np.abs(c_rates[:, :3] - rates[:, :3])) < 1e-14
    for lane in range(4):
        one, one_bad = f(float(sigma[lane]), y[:, lane])
        assert one_bad is bool(bad[lane])
        if not one_bad:
            assert np.max(np.abs(np.array(one) - rates[:, lane])) < 1e-14
