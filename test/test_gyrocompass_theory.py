"""Seed 002's theory: equilibria (4)/(9), kinds (11), closed forms (5), (8), (10)-(12), periods, basins.

Reference numbers: seed 002 (Tokar)'s equations worked by hand (checked case k = 0.5 Gamma w,
h = Gamma w at the equator: north and south stable, saddles at (120, -60)
and (-120, 60) deg); the seed's T' ~ 17 h (16 h 58.3 min printed for
w = 7.27e-5; sqrt(2) pi / w gives 16 h 58.5 min); and, everywhere else, an
independent root search (scipy.optimize.root from a grid of starts on the
torus) and a finite-difference Jacobian.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import root

from gyro_sim.model.gyrocompass import CompassParams, CompassRhs, k_from_period
from gyro_sim.params import resolve
from gyro_sim.theory.compass_equilibria import (
    KINDS,
    angular_distance,
    classify,
    critical_period_s,
    end_state,
    equator_saddles,
    equilibria,
    equilibrium_residual,
    format_prediction,
    north_closed_form,
    period_north_s,
    prediction_dict,
    quartic_coefficients,
    separatrix_alpha,
    south_can_settle,
    south_closed_form,
    wrap_angle,
)

W = 7.292115e-5
RAD = math.radians


def params(kk, hh, lat=0.0, gamma=1.0, w=W):
    """k and h in units of Gamma w."""
    return CompassParams(gamma, kk * gamma * w, hh * gamma * w, lat, w)


def by_name(eqs):
    return {e.name: e for e in eqs}


# -- the seed's reference case --------------------------------------------

def test_model_md_checked_case():
    """k = 0.5 Gamma w, h = Gamma w, equator: four equilibria (seed 002 (4), worked by hand), to 1e-9 rad."""
    eqs = equilibria(params(0.5, 1.0))
    got = sorted((round(e.alpha_deg, 6), round(e.beta_deg, 6), e.kind) for e in eqs)
    assert got == [(-120.0, 60.0, "saddle"), (0.0, 0.0, "stable"), (120.0, -60.0, "saddle"), (180.0, 0.0, "stable")]
    named = by_name(eqs)
    assert abs(named["north"].alpha) < 1e-9 and abs(named["north"].beta) < 1e-9
    assert abs(wrap_angle(named["south"].alpha - math.pi)) < 1e-9 and abs(named["south"].beta) < 1e-9
    saddles = sorted((e.alpha, e.beta) for e in eqs if e.kind == "saddle")
    assert saddles[0] == pytest.approx((RAD(-120.0), RAD(60.0)), abs=1e-9)
    assert saddles[1] == pytest.approx((RAD(120.0), RAD(-60.0)), abs=1e-9)


EQUATOR_FOUR = [(0.5, 1.0), (0.1, 1.0), (0.9, 0.5), (0.3, 2.0), (0.7, 0.72), (0.99, 0.2), (0.0, 1.5)]


@pytest.mark.parametrize("kk,hh", EQUATOR_FOUR)
@pytest.mark.parametrize("gamma,w", [(1.0, W), (250.0, 7.27e-5)])
def test_equator_four_equilibria_match_closed_forms(kk, hh, gamma, w):
    """k < Gamma w and sqrt(G^2 w^2 - k^2) <= h: north, south stable; the saddles of (10) at
    (+-arccos(-k/G w), -+arcsin(sqrt(G^2 w^2 - k^2)/h)); all to 1e-9 rad."""
    assert kk < 1.0 and math.sqrt(1 - kk * kk) <= hh
    p = params(kk, hh, gamma=gamma, w=w)
    eqs = equilibria(p)
    assert len(eqs) == 4
    named = by_name(eqs)
    assert named["north"].kind == "stable" and named["south"].kind == "stable"
    assert (named["north"].alpha, named["north"].beta) == pytest.approx(north_closed_form(p), abs=1e-9)
    assert abs(wrap_angle(named["south"].alpha - south_closed_form(p)[0])) < 1e-9
    assert named["south"].beta == pytest.approx(south_closed_form(p)[1], abs=1e-9)
    saddles = [e for e in eqs if e.name == "other"]
    assert [e.kind for e in saddles] == ["saddle", "saddle"]
    closed = equator_saddles(p)
    a3 = math.acos(-kk)
    b3 = math.asin(math.sqrt(1 - kk * kk) / hh)
    assert np.allclose(closed, [(a3, -b3), (-a3, b3)], rtol=0.0, atol=1e-12)
    for a, b in closed:
        assert min(angular_distance(a, b, e.alpha, e.beta) for e in saddles) < 1e-9
    # the saddles' characteristic polynomial is the seed's (12), in units of w
    for e in saddles:
        (j11, j12), (j21, j22) = CompassRhs(p).jacobian(e.alpha, e.beta)
        trace_coef = -(j11 + j22) / w
        det = (j11 * j22 - j12 * j21) / (w * w)
        assert trace_coef == pytest.approx((2 * kk ** 2 + hh ** 2 - 2) / math.sqrt(hh ** 2 + kk ** 2 - 1), abs=1e-9)
        assert det == pytest.approx(-(1 - kk ** 2), abs=1e-9)


@pytest.mark.parametrize("kk,hh", [(0.5, 0.5), (0.2, 0.9), (0.8, 0.1)])
def test_equator_low_damping_has_only_north_and_south(kk, hh):
    """k < Gamma w but h < sqrt(G^2 w^2 - k^2): (10)'s u3 is not real, so just north and south, both stable."""
    p = params(kk, hh)
    eqs = equilibria(p)
    assert sorted((e.name, e.kind) for e in eqs) == [("north", "stable"), ("south", "stable")]
    assert equator_saddles(p) == []


@pytest.mark.parametrize("kk", [0.0, 0.3, 0.9, 0.999, 1.0, 1.001, 1.5, 10.0, 500.0])
@pytest.mark.parametrize("hh", [0.05, 0.5, 2.0])
def test_south_unstable_iff_k_at_least_gamma_w(kk, hh):
    """Seed 002 after (8): south unstable for k >= Gamma w' and stable below (equator, where (8) is exact)."""
    named = by_name(equilibria(params(kk, hh)))
    assert named["north"].kind == "stable"  # (7): always, for positive parameters
    south = named["south"]
    if kk < 1.0:
        assert south.kind == "stable"
    elif kk == 1.0:
        assert south.kind == "unstable" and not south.hyperbolic  # the saddles merge into it
    else:
        assert south.kind == "saddle"


@pytest.mark.parametrize("kk,hh,lat", [(0.5, 1.0, 3.0), (0.3, 0.7, -5.0), (1.5, 0.5, 2.0), (4.0, 1.0, 6.0)])
def test_seed_criterion_holds_at_low_latitude(kk, hh, lat):
    """Near the equator (w'' << w', the seed's assumption) south's stability still follows k < Gamma w'."""
    p = params(kk, hh, lat)
    south = by_name(equilibria(p))["south"]
    assert south_can_settle(p) == (kk < math.cos(RAD(lat)))
    assert (south.kind == "stable") == south_can_settle(p)


def test_seed_criterion_fails_at_45_deg():
    """At 45 deg (w'' = w') T > T' but the south equilibrium is unstable: the criterion is a low-latitude one."""
    p = params(0.3, 0.2, 45.0)
    assert period_north_s(p) > critical_period_s(p)
    assert south_can_settle(p)
    assert by_name(equilibria(p))["south"].kind == "unstable"
    d = prediction_dict(resolve({"model": "gyrocompass", "latitude_deg": 45.0, "k": 0.3 * W, "h": 0.2 * W}))
    assert d["south_can_settle"] is True and d["south_stable"] is False


def test_north_and_south_char_equations():
    """(7) for north, and the seed's equation after (8) for south, at the equator."""
    for kk, hh in ((0.5, 1.0), (3.0, 0.2)):
        p = params(kk, hh)
        rhs = CompassRhs(p)
        for alpha, sign in ((0.0, 1.0), (math.pi, -1.0)):
            (j11, j12), (j21, j22) = rhs.jacobian(alpha, 0.0)
            assert -(j11 + j22) == pytest.approx(p.eta, rel=1e-14)              # p^2 + (h/G) p + ...
            expected = (p.kappa + sign * W) * W * sign                          # (G w' +- k) w' / G
            assert j11 * j22 - j12 * j21 == pytest.approx(expected, rel=1e-12)


# -- periods ---------------------------------------------------------------

def test_critical_period_values():
    """T' = sqrt(2) pi / w: 16 h 55.5 min for w = 7.2921e-5; 16 h 58.5 min for the seed's 7.27e-5
    (the seed prints 58.3 min: a slip in its arithmetic)."""
    t1 = critical_period_s(CompassParams(1.0, 0.0, 0.0, 0.0, 7.2921e-5))
    t2 = critical_period_s(CompassParams(1.0, 0.0, 0.0, 0.0, 7.27e-5))
    assert t1 // 3600 == 16 and (t1 % 3600) / 60 == pytest.approx(55.5, abs=0.05)
    assert t2 // 3600 == 16 and (t2 % 3600) / 60 == pytest.approx(58.5, abs=0.05)
    assert abs(t2 / 3600 - 17.0) < 0.1  # "about 17 hours"


@pytest.mark.parametrize("lat", [0.0, 20.0, -40.0])
def test_period_at_k_equal_gamma_w_is_the_critical_period(lat):
    p = CompassParams(3.0, 3.0 * W * math.cos(RAD(lat)), 0.0, lat, W)
    assert period_north_s(p) == pytest.approx(critical_period_s(p), rel=1e-14)


@pytest.mark.parametrize("factor,stable", [(0.999, False), (1.001, True)])
def test_south_stability_switches_at_t_prime(factor, stable):
    """Equator: a period just below T' leaves south unstable; just above, stable."""
    t_crit = critical_period_s(params(0.0, 0.0))
    k = k_from_period(factor * t_crit, 1.0, 0.0, W)
    south = by_name(equilibria(CompassParams(1.0, k, 0.5 * W, 0.0, W)))["south"]
    assert (south.kind == "stable") is stable


# -- Jacobian --------------------------------------------------------------

@pytest.mark.parametrize("lat,kk,hh", [(0.0, 0.5, 1.0), (33.0, 2.0, 0.3), (-70.0, 0.1, 4.0), (55.8, 514.0, 17.0)])
def test_jacobian_matches_finite_differences(lat, kk, hh):
    rhs = CompassRhs(params(kk, hh, lat))
    rng = np.random.default_rng(7)
    for a, b in zip(rng.uniform(-math.pi, math.pi, 20), rng.uniform(-1.4, 1.4, 20)):
        j = np.array(rhs.jacobian(a, b))
        eps = 1e-6
        fd = np.column_stack([
            (np.array(rhs.rates(a + eps, b)) - np.array(rhs.rates(a - eps, b))) / (2 * eps),
            (np.array(rhs.rates(a, b + eps)) - np.array(rhs.rates(a, b - eps))) / (2 * eps),
        ])
        assert np.max(np.abs(j - fd)) <= 1e-7 * np.max(np.abs(j))


def test_seed_eq_11_characteristic_polynomial_at_any_latitude():
    """(11) with w replaced by w': trace and determinant of the Jacobian at every equilibrium."""
    for lat, kk, hh in ((10.0, 0.3, 1.0), (0.0, 0.5, 1.0), (-25.0, 2.0, 0.5)):
        p = params(kk, hh, lat)
        w1 = p.omega_h
        for e in equilibria(p):
            a, b = e.alpha, e.beta
            (j11, j12), (j21, j22) = CompassRhs(p).jacobian(a, b)
            coef1 = (math.sin(a) * math.tan(b) + p.eta / w1 * math.cos(b)) * w1
            coef0 = (p.eta / w1 * math.sin(a) * math.sin(b)
                     + math.cos(a) * (math.cos(a) + p.kappa / w1) / math.cos(b) ** 2) * w1 ** 2
            assert -(j11 + j22) == pytest.approx(coef1, rel=1e-12, abs=1e-12 * W)
            assert j11 * j22 - j12 * j21 == pytest.approx(coef0, rel=1e-12, abs=1e-12 * W * W)


# -- every equilibrium, against an independent search ---------------------

def independent_equilibria(p):
    """scipy.optimize.root on (4) from a 12 x 9 grid on the (alpha, beta) torus, deduplicated."""
    found = []
    for a0 in np.linspace(-math.pi, math.pi, 12, endpoint=False):
        for b0 in np.linspace(-1.4, 1.4, 9):
            sol = root(lambda y: equilibrium_residual(p, y[0], y[1]), [a0, b0], method="hybr", tol=1e-14)
            a, b = sol.x
            # (4) is (3) multiplied by cos(beta): it has spurious zeros at the
            # vertical (here when k^2 + h^2 = G^2 w'^2), where (3) is singular
            if not sol.success or abs(b) >= math.pi / 2 - 1e-6:
                continue
            if max(abs(r) for r in equilibrium_residual(p, a, b)) > 1e-12:
                continue
            a = wrap_angle(a)
            if all(angular_distance(a, b, a2, b2) > 1e-6 for a2, b2 in found):
                found.append((a, b))
    return found


def fd_kind(p, a, b):
    """Kind from a finite-difference Jacobian (independent of CompassRhs.jacobian)."""
    rhs = CompassRhs(p)
    eps = 1e-7
    j = np.column_stack([
        (np.array(rhs.rates(a + eps, b)) - np.array(rhs.rates(a - eps, b))) / (2 * eps),
        (np.array(rhs.rates(a, b + eps)) - np.array(rhs.rates(a, b - eps))) / (2 * eps),
    ])
    ev = np.linalg.eigvals(j)
    if ev.real.max() * ev.real.min() < 0 and abs(ev.imag).max() == 0:
        return "saddle"
    return "stable" if ev.real.max() < 0 else "unstable"


@pytest.mark.parametrize("lat", [0.0, 7.5, 20.0, 45.0, -35.0, 63.0, 85.0])
@pytest.mark.parametrize("kk", [0.2, 0.5, 0.8, 1.3, 4.0])
@pytest.mark.parametrize("hh", [0.1, 0.6, 1.1, 2.5])
def test_quartic_equilibria_match_independent_search(lat, kk, hh):
    """Same set (to 1e-9 rad) and same kinds as a grid of scipy roots with a finite-difference Jacobian."""
    p = params(kk, hh, lat)
    eqs = equilibria(p)
    ref = independent_equilibria(p)
    assert len(eqs) == len(ref), ([(e.alpha_deg, e.beta_deg) for e in eqs], np.degrees(ref))
    for e in eqs:
        assert e.kind in KINDS
        d, (a, b) = min((angular_distance(e.alpha, e.beta, a, b), (a, b)) for a, b in ref)
        assert d < 1e-9
        assert max(abs(r) for r in equilibrium_residual(p, e.alpha, e.beta)) < 1e-12
        assert e.kind == fd_kind(p, a, b)
    # every real root of (9) is accounted for: tan(beta) of the equilibria are its roots
    for e in eqs:
        assert abs(np.polyval(quartic_coefficients(p), math.tan(e.beta))) < 1e-9 * (1 + math.tan(e.beta) ** 4)


@pytest.mark.parametrize("lat", [0.5, 1.0, 2.0])
@pytest.mark.parametrize("kk,hh", [(0.5, 1.0), (2.0, 0.5), (0.3, 0.7)])
def test_closed_forms_5_and_8_are_the_small_angle_limit(lat, kk, hh):
    """Off the equator (5) and (8) are linearised: they differ from the exact equilibria by less
    than twice the cube of their own size (measured: at most 0.86 of it in this range)."""
    p = params(kk, hh, lat)
    named = by_name(equilibria(p))
    n = north_closed_form(p)
    size = max(abs(n[0]), abs(n[1]))
    assert max(abs(named["north"].alpha - n[0]), abs(named["north"].beta - n[1])) < 2 * size ** 3
    s = south_closed_form(p)
    size = max(abs(wrap_angle(s[0] - math.pi)), abs(s[1]))
    assert max(abs(wrap_angle(named["south"].alpha - s[0])), abs(named["south"].beta - s[1])) < 2 * size ** 3


def test_pole_and_undamped_cases():
    """At the pole there is no north (w' = 0): no equilibrium, periods undefined.  With h = 0 the
    north is a centre and nothing is asymptotically stable: the end state is 'none'."""
    p = params(0.5, 1.0, 90.0)
    assert equilibria(p) == [] and period_north_s(p) == math.inf and critical_period_s(p) == math.inf
    d = prediction_dict(resolve({"model": "gyrocompass", "latitude_deg": -90.0, "k": 1e-4, "h": 1e-4}))
    assert d["period_north_s"] is None and d["critical_period_s"] is None and d["equilibria"] == []
    assert d["end_state"]["name"] == "none"
    p = params(2.0, 0.0, 30.0)
    named = by_name(equilibria(p))
    assert named["north"].kind == "centre" and not named["north"].hyperbolic
    assert end_state(p, 0.1, 0.0).name == "none"


def test_classify_reports_eigenvalues():
    p = params(0.5, 1.0)
    kind, ev, hyperbolic = classify(p, 0.0, 0.0)
    # (7): p^2 + w p + 1.5 w^2 = 0  ->  p = w (-1/2 +- i sqrt(5)/2)
    assert kind == "stable" and hyperbolic
    got = np.array(sorted((z.real, z.imag) for z in ev))
    expected = np.array([(-0.5, -math.sqrt(5) / 2), (-0.5, math.sqrt(5) / 2)]) * W
    assert np.allclose(got, expected, rtol=1e-12, atol=0.0)


# -- basins ------------------------------------------------------------------

def _integrate_long(p, a, b, days=40.0):
    rhs = CompassRhs(p)
    sol = solve_ivp(lambda t, y: rhs.rates(y[0], y[1]), (0.0, days * 2 * math.pi / W), [a, b],
                    method="DOP853", rtol=1e-10, atol=1e-12)
    assert sol.success
    return sol.y[0, -1], sol.y[1, -1]


def _nearest(eqs, a, b):
    return min(eqs, key=lambda e: angular_distance(a, b, e.alpha, e.beta))


@pytest.mark.parametrize("kk,hh", [(0.5, 1.0), (0.3, 2.0), (0.8, 0.9)])
@pytest.mark.parametrize("side", [-1.0, 1.0])
@pytest.mark.parametrize("beta0_deg", [-60.0, 0.0, 45.0])
def test_equator_separatrix_decides_the_basin(kk, hh, side, beta0_deg):
    """Starts 2 deg either side of alpha = +-arccos(-k/G w) end where the separatrix rule says."""
    p = params(kk, hh)
    a_sep = separatrix_alpha(p)
    assert a_sep == pytest.approx(math.acos(-kk), abs=1e-15)
    eqs = equilibria(p)
    for sign in (1.0, -1.0):
        a0 = sign * (a_sep + side * RAD(2.0))
        end = end_state(p, a0, RAD(beta0_deg), eqs)
        assert end.method == "separatrix"
        assert end.name == ("south" if side > 0 else "north")
        final = _integrate_long(p, a0, RAD(beta0_deg))
        assert _nearest(eqs, *final).name == end.name
        assert angular_distance(*final, end.equilibrium.alpha, end.equilibrium.beta) < 1e-6


def test_equator_start_on_the_separatrix_ends_at_its_saddle():
    p = params(0.5, 1.0)
    a_sep = separatrix_alpha(p)
    end = end_state(p, a_sep, RAD(10.0))
    assert end.equilibrium.kind == "saddle"
    assert (end.equilibrium.alpha_deg, end.equilibrium.beta_deg) == pytest.approx((120.0, -60.0), abs=1e-7)


def test_no_separatrix_when_k_exceeds_gamma_w():
    p = params(1.5, 0.5)
    assert separatrix_alpha(p) is None and separatrix_alpha(params(0.5, 1.0, 1.0)) is None
    end = end_state(p, RAD(175.0), RAD(5.0))
    assert end.name == "north" and end.method == "integration"


@pytest.mark.parametrize("start_deg", [(-100.0, 0.0), (160.0, 0.0), (0.0, 40.0), (90.0, -30.0), (-150.0, 60.0),
                                       (60.0, 20.0)])
def test_basin_by_integration_off_the_equator(start_deg):
    """Latitude 15 deg, four equilibria: end_state's integration agrees with a 40-day solve_ivp run."""
    p = params(0.3, 1.0, 15.0)
    eqs = equilibria(p)
    assert len(eqs) == 4
    a0, b0 = (RAD(x) for x in start_deg)
    end = end_state(p, a0, b0, eqs)
    assert end.method == "integration" and end.name in ("north", "south")
    final = _integrate_long(p, a0, b0)
    assert angular_distance(*final, end.equilibrium.alpha, end.equilibrium.beta) < 1e-6


def test_both_basins_occur_at_15_deg():
    p = params(0.3, 1.0, 15.0)
    assert end_state(p, RAD(-100.0), 0.0).name == "south"
    assert end_state(p, RAD(-60.0), 0.0).name == "north"


# -- gyro_predict -------------------------------------------------------------

def test_prediction_dict_contract_and_json():
    values = resolve({"model": "gyrocompass", "latitude_deg": 0.0, "k": 0.5 * W, "h": W,
                      "alpha0_deg": 150.0, "beta0_deg": 20.0})
    d = prediction_dict(values)
    json.dumps(d, allow_nan=False)  # strict JSON: no NaN or inf anywhere
    assert {"equilibria", "period_north_s", "critical_period_s", "south_can_settle", "end_state"} <= set(d)
    assert len(d["equilibria"]) == 4
    for e in d["equilibria"]:
        assert {"alpha_deg", "beta_deg", "kind"} <= set(e) and e["kind"] in ("stable", "unstable", "saddle")
    assert d["period_north_s"] == pytest.approx(2 * math.pi / math.sqrt(1.5 * W * W), rel=1e-14)
    assert d["critical_period_s"] == pytest.approx(math.sqrt(2) * math.pi / W, rel=1e-14)
    assert d["south_can_settle"] is True
    assert d["end_state"]["name"] == "south" and d["end_state"]["method"] == "separatrix"
    assert d["separatrix_alpha_deg"] == pytest.approx([120.0, -120.0], abs=1e-9)


def test_prediction_uses_period_north_s():
    values = resolve({"model": "gyrocompass", "latitude_deg": 55.8, "period_north_s": 5064.0, "h": 1e-3})
    d = prediction_dict(values)
    assert d["period_north_s"] == pytest.approx(5064.0, rel=1e-12)
    assert d["k"] == pytest.approx(k_from_period(5064.0, 1.0, 55.8, W), rel=1e-15)
    assert d["south_can_settle"] is False


def test_format_prediction_table():
    values = resolve({"model": "gyrocompass", "latitude_deg": 0.0, "k": 0.5 * W, "h": W,
                      "alpha0_deg": 150.0, "beta0_deg": 20.0})
    text = format_prediction(values)
    assert "critical period T'    60927.2 s (16 h 55.5 min)" in text
    assert "south can settle (T > T'): yes" in text
    assert "  other     120.00000   -60.00000  saddle" in text
    assert "separatrices: alpha = +-120.00000 deg" in text
    assert "ends: south (180.00000, 0.00000) deg [by separatrix]" in text


@pytest.mark.parametrize("lat,kk,hh_fold", [(20.0, 0.1, 1.2859951068608044), (10.0, 0.1, 2.4926198766729364),
                                            (-30.0, 0.1, 0.9056177203715928)])
def test_equilibria_next_to_a_fold(lat, kk, hh_fold):
    """Just before a saddle-node (h found by bisection on the equilibrium count), two equilibria lie
    ~1e-4 rad apart: the quartic + polishing still separates them, as the independent search does."""
    p = params(kk, hh_fold * (1 - 1e-8), lat)
    eqs = equilibria(p)
    ref = independent_equilibria(p)
    assert len(eqs) == len(ref) == 4
    for e in eqs:
        assert min(angular_distance(e.alpha, e.beta, a, b) for a, b in ref) < 1e-9
    gap = min(angular_distance(a.alpha, a.beta, b.alpha, b.beta) for i, a in enumerate(eqs) for b in eqs[i + 1:])
    assert 1e-6 < gap < 1e-3
    assert len(equilibria(params(kk, hh_fold * (1 + 1e-8), lat))) == 2  # past the fold the pair is gone


def test_integration_time_limit_gives_undecided():
    p = params(0.3, 1.0, 15.0)
    end = end_state(p, RAD(-100.0), 0.0, max_time_s=3600.0)
    assert end.name == "undecided" and end.equilibrium is None and end.t_s >= 3600.0
