"""Seed 000's model: the gimbal-angle form against the vector form, accuracy, gimbal lock."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from reference import vector_rhs_floats
from scipy.integrate import solve_ivp

from gyro_sim.model.esg import (
    EsgParams,
    EsgRhs,
    alpha_from_k,
    base_matrix,
    k_from_alpha,
    k_from_rho_sigma,
    mat_t_vec,
    mat_vec,
    rho_sigma_from_k,
    vector_rhs_numpy,
)
from gyro_sim.model.integrator import CHART_ENTER, AlphaIntegrator

TWO_PI = 2.0 * math.pi


def run_alpha(params: EsgParams, rho0_deg: float, sigma0_deg: float, revolutions: int, spr: int = 360, **kw):
    """mu and k (Earth frame) on the simulator's sample grid, from the gimbal-angle integrator."""
    k0 = k_from_rho_sigma(math.radians(rho0_deg), math.radians(sigma0_deg))
    it = AlphaIntegrator(params, *alpha_from_k(mat_vec(params.matrix, k0)), **kw)
    ks = np.empty((revolutions * spr, 3))
    for i in range(revolutions * spr):
        it.advance(TWO_PI / spr)
        ks[i] = mat_t_vec(params.matrix, it.k_zeta())
    return ks, it


class ReferenceTooSlow(Exception):
    """scipy's reference took more right-hand-side calls than it was given."""


def run_vector(params: EsgParams, rho0_deg: float, sigma0_deg: float, revolutions: int, spr: int = 360,
               rtol: float = 1e-13, max_rhs: int = 2_000_000):
    """The same grid from the vector form (scipy DOP853 at a tight tolerance; its right-hand side
    in plain floats, test_vector_form_in_floats_is_numpys)."""
    k0 = np.array(k_from_rho_sigma(math.radians(rho0_deg), math.radians(sigma0_deg)))
    taus = np.arange(1, revolutions * spr + 1) * TWO_PI / spr
    rhs, calls = vector_rhs_floats(params), [0]

    def counted(t, k):
        calls[0] += 1
        if calls[0] > max_rhs:
            raise ReferenceTooSlow(f"more than {max_rhs} rhs calls by tau = {t:.6g}")
        return rhs(t, k)

    sol = solve_ivp(counted, (0.0, taus[-1]), k0, method="DOP853", rtol=rtol, atol=rtol * 1e-2, t_eval=taus)
    assert sol.success, sol.message
    return sol.y.T


CASES = [
    # (params, rho0_deg): both schemes, a custom base, drift and body torques, both signs
    (EsgParams(m21=0.1, m22=0.1), 60.0),
    (EsgParams(m21=0.1, m22=-0.1), 139.8),
    (EsgParams(m11=0.05, m12=-0.04, m21=0.1, m22=0.1, mc1=0.02, mc2=-0.03), 60.0),
    (EsgParams(base="equatorial", m21=0.1, m22=-0.1, mc1=-0.1), 60.0),
    (EsgParams(base="equatorial", m11=0.03, m21=0.1, m22=0.1, mc1=-0.1, mc2=0.05), 120.0),
    (EsgParams(base="custom", base_rpy_deg=(10.0, 20.0, 30.0), m21=0.1, m22=0.1, mc1=0.05, mc2=-0.03), 60.0),
    (EsgParams(base="custom", base_rpy_deg=(-70.0, 45.0, 160.0), latitude_deg=-33.9, m12=0.02, m21=-0.05,
               m22=0.08, mc2=0.04), 100.0),
]


@pytest.mark.parametrize("index", range(len(CASES)))
def test_vector_form_in_floats_is_numpys(index, rng):
    """The reference's right-hand side (test/reference.py, floats) is vector_rhs_numpy's, to rounding."""
    params = CASES[index][0]
    floats, numpy_form = vector_rhs_floats(params), vector_rhs_numpy(params)
    gen = np.random.default_rng(rng.seed_value)
    for _ in range(200):
        k = gen.normal(size=3)
        k /= np.linalg.norm(k)
        assert np.max(np.abs(np.array(floats(0.0, k)) - numpy_form(0.0, k))) < 1e-15


@functools.lru_cache(maxsize=None)
def _case_runs(index: int, revolutions: int):
    """Both formulations of one case, computed once for the tests that compare them."""
    params, rho0_deg = CASES[index]
    ks, _ = run_alpha(params, rho0_deg, 0.0, revolutions)
    return ks, run_vector(params, rho0_deg, 0.0, revolutions)


@pytest.mark.parametrize("index", range(len(CASES)))
def test_alpha_form_equals_vector_form_over_50_revolutions(index):
    ks, ref = _case_runs(index, 100 if index < 2 else 50)
    ks, ref = ks[: 50 * 360], ref[: 50 * 360]
    assert np.max(np.abs(ks[:, 2] - ref[:, 2])) <= 1e-8
    assert np.max(np.abs(ks - ref)) <= 1e-8
    # |k| = 1 is exact in the gimbal form and kept by the vector form
    assert np.max(np.abs(np.linalg.norm(ref, axis=1) - 1.0)) <= 1e-10
    assert np.max(np.abs(np.linalg.norm(ks, axis=1) - 1.0)) <= 1e-14


@pytest.mark.parametrize("index", [0, 1])
def test_default_accuracy_over_100_revolutions(index):
    """The documented default: max |error in mu| <= 1e-8 over 100 revolutions at 360 samples per
    revolution, against the vector form at rtol 1e-13 (a stable and an unstable cycle's case)."""
    ks, ref = _case_runs(index, 100)
    assert len(ks) == 100 * 360
    assert np.max(np.abs(ks[:, 2] - ref[:, 2])) <= 1e-8


def test_default_accuracy_holds_at_coarse_sampling():
    """With few samples per revolution (0.52 apart in tau, more than max_step) several steps
    fall between two samples, none longer than max_step: same accuracy."""
    params = CASES[2][0]
    ks, it = run_alpha(params, 60.0, 0.0, 100, spr=12)
    ref = run_vector(params, 60.0, 0.0, 100, spr=12)
    assert np.max(np.abs(ks[:, 2] - ref[:, 2])) <= 1e-8
    assert it.steps >= 100 * TWO_PI / it.max_step > 100 * 12


def test_zero_torque_is_a_rigid_cone():
    """m = 0: rho stays, sigma = sigma0 - tau (seed 000, eq. 3.1)."""
    params = EsgParams(m21=0.0, m22=0.0)
    ks, _ = run_alpha(params, 50.0, 20.0, 3, spr=36)
    taus = np.arange(1, 3 * 36 + 1) * TWO_PI / 36
    for k, tau in zip(ks, taus):
        rho, sigma = rho_sigma_from_k(tuple(k))
        assert rho == pytest.approx(math.radians(50.0), abs=1e-12)
        assert math.remainder(sigma - (math.radians(20.0) - tau), TWO_PI) == pytest.approx(0.0, abs=1e-11)


def test_alpha_rate_is_the_projection_of_the_vector_rate():
    """alpha2' = w . x1, alpha1' = -w . x2 / cos(alpha2) (seed 000's kinematics), checked by finite differences."""
    params = CASES[2][0]
    rhs = EsgRhs(params)
    w = rhs.spin_rate_fn()
    for a1, a2 in [(0.3, -0.4), (2.5, 1.2), (-1.0, 0.05)]:
        d1, d2 = rhs.alpha_rate(a1, a2)
        eps = 1e-6
        k_plus = np.array(k_from_alpha(a1 + eps * d1, a2 + eps * d2))
        k_minus = np.array(k_from_alpha(a1 - eps * d1, a2 - eps * d2))
        assert np.allclose((k_plus - k_minus) / (2 * eps), w(*k_from_alpha(a1, a2)), atol=1e-8)


def test_polar_base_through_gimbal_lock():
    """The polar base passes rho = 90 deg, where k sweeps past the outer-ring axis:
    the angles stay finite and correct (charts), mu agrees with the vector form."""
    params = EsgParams(m21=0.1, m22=0.1)  # from rho0 = 100 deg the axis climbs to the cycle at 38 deg
    ks, it = run_alpha(params, 100.0, 0.0, 12)
    ref = run_vector(params, 100.0, 0.0, 12)
    rho = np.degrees(np.arccos(ref[:, 2]))
    assert rho.max() > 95.0 and rho.min() < 60.0  # really crossed 90 deg
    assert it.chart_switches >= 4
    assert np.all(np.isfinite(ks))
    assert np.max(np.abs(ks - ref)) <= 1e-8
    # the angles reported while in the auxiliary chart are the real gimbal's
    k0 = k_from_rho_sigma(math.radians(100.0), 0.0)
    it2 = AlphaIntegrator(params, *alpha_from_k(mat_vec(params.matrix, k0)))
    closest = 1.0
    for _ in range(3 * 360):
        it2.advance(TWO_PI / 360)
        a1, a2 = it2.alpha()
        d1, d2 = it2.alpha_rates()
        assert math.isfinite(a1) and math.isfinite(a2) and math.isfinite(d1) and math.isfinite(d2)
        assert np.allclose(k_from_alpha(a1, a2), it2.k_zeta(), atol=1e-12)
        closest = min(closest, abs(math.cos(a2)))
    assert closest < CHART_ENTER


def test_starting_exactly_at_gimbal_lock():
    """k along the outer-ring axis at t = 0 (rho0 = 90, sigma0 = 0 on the polar base).

    Drift torques are smooth there and the run matches the vector form.  A
    body torque acts on platform axes that are undefined at lock itself, so
    with one the run must only stay finite and on the sphere.
    """
    params = EsgParams(m21=0.1, m22=0.1, m11=0.02)
    ks, _ = run_alpha(params, 90.0, 0.0, 2)
    ref = run_vector(params, 90.0, 0.0, 2)
    assert np.max(np.abs(ks - ref)) <= 1e-8
    ks, _ = run_alpha(EsgParams(m21=0.1, m22=0.1, mc1=0.02), 90.0, 0.0, 2)
    assert np.all(np.isfinite(ks)) and np.max(np.abs(np.linalg.norm(ks, axis=1) - 1.0)) <= 1e-14


def test_base_matrices_are_rotations_and_equatorial_is_the_seeds():
    for base, rpy in [("polar", (0, 0, 0)), ("equatorial", (0, 0, 0)), ("custom", (12.0, -40.0, 200.0))]:
        s = np.array(base_matrix(base, rpy))
        assert np.allclose(s @ s.T, np.eye(3), atol=1e-15)
        assert np.linalg.det(s) == pytest.approx(1.0)
    s = np.array(base_matrix("equatorial"))
    # seed 000, scheme 2: s31 = -s22 = 1 and u_zeta = (1, 0, 0)
    assert s[2, 0] == 1.0 and s[1, 1] == -1.0 and tuple(s @ [0, 0, 1]) == (1.0, 0.0, 0.0)
    assert np.allclose(base_matrix("custom", (0, 0, 0)), np.eye(3))


@pytest.mark.parametrize("bad,match", [
    (dict(latitude_deg=91.0), "latitude_deg must be in"),
    (dict(m21=float("nan")), "m21 must be a finite number"),
    (dict(base="tilted"), "unknown base 'tilted'"),
    (dict(base="custom", base_rpy_deg=(1.0, 2.0)), "base_rpy_deg needs 3 angles"),
])
def test_params_refuse_bad_values(bad, match):
    with pytest.raises(ValueError, match=match):
        EsgParams(**bad)


@settings(max_examples=15, deadline=None)
@given(
    m=st.lists(st.floats(-0.15, 0.15), min_size=6, max_size=6),
    rpy=st.tuples(st.floats(-180, 180), st.floats(-89, 89), st.floats(-180, 180)),
    latitude=st.floats(-89.0, 89.0),
    rho0=st.floats(5.0, 175.0),
    sigma0=st.floats(-180.0, 180.0),
)
def test_alpha_form_equals_vector_form_hypothesis(m, rpy, latitude, rho0, sigma0):
    params = EsgParams(latitude_deg=latitude, base="custom", base_rpy_deg=rpy, m11=m[0], m12=m[1], m21=m[2],
                       m22=m[3], mc1=m[4], mc2=m[5])
    ks, _ = run_alpha(params, rho0, sigma0, 3, spr=72)
    # Body torques are not smooth at gimbal lock itself, and the vector-form reference crawls
    # through it (a CI run sat in scipy for minutes): trajectories that graze it are not this
    # property's; they are rejected before the reference runs.
    outer = np.array(mat_t_vec(params.matrix, (1.0, 0.0, 0.0)))
    assume(not ((m[4] or m[5]) and np.max(np.abs(ks @ outer)) > 0.999))
    try:  # a normal example takes a few thousand calls; should another kind crawl, it is rejected too
        ref = run_vector(params, rho0, sigma0, 3, spr=72, max_rhs=200_000)
    except ReferenceTooSlow:
        assume(False)
    assert np.max(np.abs(ks[:, 2] - ref[:, 2])) <= 1e-8


def test_accuracy_holds_up_to_the_largest_torques_the_parameters_allow():
    """params.py refuses |m| > 1; at 1 the default step still meets the documented accuracy."""
    from gyro_sim.params import SIM_PARAMS

    bound = max(s.max for s in SIM_PARAMS if s.name in ("m11", "m12", "m21", "m22", "mc1", "mc2"))
    assert bound == 1.0
    params = EsgParams(m11=bound, m12=-bound, m21=bound, m22=bound, mc1=bound / 2, mc2=-bound / 2)
    ks, _ = run_alpha(params, 60.0, 0.0, 3)
    ref = run_vector(params, 60.0, 0.0, 3)
    assert np.max(np.abs(ks[:, 2] - ref[:, 2])) <= 1e-8
