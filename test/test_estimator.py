"""The monitor's estimator on data from the real model, against the reference numbers.

Reference numbers (test/reference.py, full-model cycles at phi = 55.8 deg):
moscow_stable 38.347 deg (multiplier 0.774), moscow_body_torque 33.149 deg
(first order 38.181), equatorial Fig. 2 curve 4 36.386 deg.  They are quoted
to 3 decimals, so comparisons with them carry +-0.0005 deg on top of the
stated tolerance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from estimator_support import cached_predict, run_estimator, samples
from reference import EQUATORIAL_FIG2_4, MOSCOW_BODY_TORQUE, MOSCOW_REALISTIC, MOSCOW_STABLE
from scipy.integrate import solve_ivp
from support import scenario

from gyro_monitor.esg_estimator import EsgEstimator
from gyro_monitor.estimators import make_estimator
from gyro_monitor.interp import cubic_integral, cubic_root, cubic_value
from gyro_monitor.polar_regime import fit_spiral
from gyro_monitor.verdict import ERROR, OK, WARN
from gyro_sim.model.esg import k_from_rho_sigma, vector_rhs_numpy
from gyro_sim.model.stepper import EsgStepper, esg_params, sample_period_s
from gyro_sim.params import resolve

TWO_PI = 2 * math.pi


def states_by_sample(est: EsgEstimator, data):
    """Feed ``data``; return the list of (sample index, revolutions, state) at every state change."""
    changes = []
    for i, (t_ns, pos) in enumerate(data):
        est.update(t_ns, pos)
        if not changes or changes[-1][2] != est.state:
            changes.append((i, est.revolutions, est.state))
    return changes


# -- numerical pieces -----------------------------------------------------
def test_cubic_pieces_are_exact_for_cubics_on_uneven_points():
    x = np.array([0.3, 1.1, 1.7, 3.0])
    p = np.poly1d([0.5, -2.0, 0.25, 1.0])
    y = p(x)
    exact = p.integ()(1.5) - p.integ()(1.2)
    assert cubic_integral(x[None], y[None], [1.2], [1.5])[0] == pytest.approx(exact, rel=1e-13)
    assert cubic_value(x, y, 1.4) == pytest.approx(p(1.4), rel=1e-13)
    q = np.poly1d([1.0, 0.0, 0.0, -1.5])  # root 1.5^(1/3) = 1.1447 between x[1] and x[2]
    assert cubic_root(x, q(x)) == pytest.approx(1.5 ** (1 / 3), abs=1e-13)


def test_spiral_fit_recovers_eq_8_2():
    """Synthetic (8.2): z - zc = A exp((-lambda - i nu) tau) on z = alpha1 + i alpha2."""
    dtau = TWO_PI / 360
    tau = np.arange(400) * dtau
    lam, nu, zc = 0.02, 0.99, 0.0195 - 0.012j
    z = zc + 0.08 * np.exp((-lam - 1j * nu) * tau)
    fit = fit_spiral(z.real, z.imag, dtau)
    assert (fit.alpha1c, fit.alpha2c) == (pytest.approx(zc.real, abs=1e-12), pytest.approx(zc.imag, abs=1e-12))
    assert fit.lam == pytest.approx(lam, rel=1e-9)
    assert fit.nu == pytest.approx(nu, rel=1e-9)


def test_spiral_fit_on_a_jittered_clock_with_a_gap():
    """A rig's samples: each interval 0.8 to 1.2 of the nominal one and a stop of 30 of them. The map
    z_{n+1} = q z_n + d needs equal steps, so the fit resamples onto the nominal grid first (the
    angles taken at their own times, as fitted without the times, are 20 times further off)."""
    dtau = TWO_PI / 360
    rng = np.random.default_rng(3)
    steps = dtau * rng.uniform(0.8, 1.2, 399)
    steps[200] = 30 * dtau  # the stop: a hole before sample 201
    tau = np.concatenate([[0.0], np.cumsum(steps)])
    ok = np.ones(399, dtype=bool)
    ok[200] = False
    lam, nu, zc = 0.02, 0.99, 0.0195 - 0.012j
    z = zc + 0.08 * np.exp((-lam - 1j * nu) * tau)
    fit = fit_spiral(z.real, z.imag, dtau, ok, tau)
    err = max(abs(fit.lam - lam) / lam, abs(fit.nu - nu) / nu)
    assert err < 1e-3, (fit.lam, fit.nu)
    assert abs(complex(fit.alpha1c, fit.alpha2c) - zc) < 1e-5
    as_if_regular = fit_spiral(z.real, z.imag, dtau, ok)
    assert max(abs(as_if_regular.lam - lam) / lam, abs(as_if_regular.nu - nu) / nu) > 20 * err
    # on the grid (holes allowed) the samples are fitted as they are: the same numbers as without tau
    grid = np.delete(np.arange(401) * dtau, [150])
    zg = zc + 0.08 * np.exp((-lam - 1j * nu) * grid)
    holes = np.diff(grid) < 1.5 * dtau
    assert fit_spiral(zg.real, zg.imag, dtau, holes, grid) == fit_spiral(zg.real, zg.imag, dtau, holes)


# -- interpolation accuracy against a dense reference ----------------------
def _reference_means(values, revolutions):
    """Section-to-section mean rho from the vector form with tight tolerances (an independent
    formulation: no gimbal angles, event location for the section, rho integrated as a state)."""
    params = esg_params(values)
    rhs = vector_rhs_numpy(params)

    def f(tau, y):
        k = y[:3]
        return np.concatenate([rhs(tau, k), [math.atan2(math.hypot(k[0], k[1]), k[2])]])

    def section(tau, y):
        return y[1]
    section.direction = -1  # k2 from + to -: sigma decreasing through 0

    k0 = k_from_rho_sigma(math.radians(values["rho0_deg"]), math.radians(values["sigma0_deg"]))
    sol = solve_ivp(f, (0, TWO_PI * revolutions), [*k0, 0.0], method="DOP853", rtol=1e-12, atol=1e-13,
                    events=section)
    tau_e = sol.t_events[0]
    y_e = sol.y_events[0]
    keep = y_e[:, 0] > 0  # the k1 > 0 half-plane
    tau_e, y_e = tau_e[keep], y_e[keep]
    return [math.degrees((y_e[i + 1, 3] - y_e[i, 3]) / (tau_e[i + 1] - tau_e[i])) for i in range(len(tau_e) - 1)]


@pytest.mark.parametrize("spr, bound_deg", [(360, 1e-8), (36, 1e-4)])
def test_mean_rho_interpolation_error_against_dense_reference(spr, bound_deg):
    """Cubic crossings, ends and quadrature vs the dense reference, moscow_stable from 60 deg.

    Measured max error over 6 revolutions (deg), cubic / linear crossing + trapezoid:
    360 samples/rev 5.3e-10 / 7.8e-7; 90: 1.7e-7 / 1.6e-5; 36: 5.8e-6 / 6.9e-5;
    12: 9.6e-5 / 1.5e-3 (h^4 vs h^2).  Required: well under 0.05 deg at 360.
    """
    values = scenario("moscow_stable", samples_per_revolution=spr)
    ref = _reference_means(values, 8)[1:]  # the reference also starts on the section at tau = 0
    data = samples(values, 8)
    est = run_estimator(values, data)
    got = [r.mean_rho_deg for r in est.history]
    assert len(got) == len(ref) == 6
    err = np.abs(np.array(got) - np.array(ref))
    lin_err = np.abs(np.array(_linear_means(values, data)[:6]) - np.array(ref))
    print(f"{spr} samples/rev: max |mean rho - dense reference| cubic {err.max():.2e} deg, "
          f"linear {lin_err.max():.2e} deg")
    assert err.max() < bound_deg
    assert err.max() < lin_err.max() / 5


def _linear_means(values, data):
    """Naive segmentation for comparison: linear crossing times, trapezoid integral."""
    from gyro_sim.model.esg import base_matrix, k_from_alpha, mat_t_vec

    s = base_matrix(values["base"], values["base_rpy_deg"])
    tau = np.array([t * 1e-9 * values["earth_rate"] for t, _ in data])
    k = np.array([mat_t_vec(s, k_from_alpha(*p)) for _, p in data])
    rho = np.arctan2(np.hypot(k[:, 0], k[:, 1]), k[:, 2])
    idx = np.nonzero((k[:-1, 1] > 0) & (k[1:, 1] <= 0) & (k[:-1, 0] > 0))[0]
    tc = tau[idx] - k[idx, 1] * (tau[idx + 1] - tau[idx]) / (k[idx + 1, 1] - k[idx, 1])
    rc = rho[idx] + (rho[idx + 1] - rho[idx]) * (tc - tau[idx]) / (tau[idx + 1] - tau[idx])
    out = []
    for j in range(len(idx) - 1):
        a, b = idx[j] + 1, idx[j + 1]
        ts = np.concatenate([[tc[j]], tau[a:b + 1], [tc[j + 1]]])
        rs = np.concatenate([[rc[j]], rho[a:b + 1], [rc[j + 1]]])
        out.append(math.degrees(np.trapezoid(rs, ts) / (tc[j + 1] - tc[j])))
    return out


# -- acceptance on the scenarios ---------------------------------------------
def test_moscow_stable_converges_to_the_exact_cycle():
    """From rho0 = 60 deg: CONVERGED at the reference's 38.347 deg, flagged within 3 revolutions
    of the first revolution mean inside the tolerance."""
    values = scenario("moscow_stable")
    est = EsgEstimator(values, {}, predictor=cached_predict)
    first_converged = None
    for t_ns, pos in samples(values, 30):
        est.update(t_ns, pos)
        if est.state == "CONVERGED" and first_converged is None:
            first_converged = est.revolutions
    v = est.verdict()
    assert v.state == "CONVERGED" and v.converged and v.level == OK
    assert v.values["rho_mean_deg"] == pytest.approx(MOSCOW_STABLE.mean_rho_deg, abs=0.05)
    tol = est.options["tolerance_deg"]
    entered = next(r.index for r in est.history if abs(r.mean_rho_deg - v.values["exact_rho_deg"]) <= tol)
    assert first_converged is not None and first_converged <= entered + 3
    # every later revolution stays converged; the exact theory agrees with the reference
    assert v.values["exact_rho_deg"] == pytest.approx(MOSCOW_STABLE.mean_rho_deg, abs=5e-4)
    assert v.values["first_order_rho_deg"] == pytest.approx(MOSCOW_STABLE.first_order_rho_deg, abs=5e-4)
    assert v.values["first_order_gap_deg"] == pytest.approx(MOSCOW_STABLE.first_order_gap_deg, abs=1e-3)
    # data-only multiplier against the return map's
    assert v.values["data_only_multiplier"] == pytest.approx(MOSCOW_STABLE.multiplier, abs=0.005)
    # the default configuration fits the full model too: on clean data it finds the nominal cycle
    fit = est.fitted
    assert fit.status == "ok" and fit.ci95_deg[0] - 1e-6 <= 38.34662 <= fit.ci95_deg[1] + 1e-6
    assert fit.multiplier == pytest.approx(0.7737, abs=1e-4) and fit.torques["m21"] == pytest.approx(0.1, abs=1e-6)
    assert v.values["judged_against"] == "nominal" and v.values["eta_revolutions"] == 0.0
    # revolutions last longer than 2 pi: the cycle's period 6.2976 (approached from above)
    assert v.values["revolution_period_tau"] == pytest.approx(MOSCOW_STABLE.period_tau, abs=2e-4)


def test_moscow_stable_data_only_prediction_from_the_first_revolutions():
    """The data-only prediction says "not enough data" until it has six revolution means, then
    gives the cycle with an interval that holds it (noise-free: the interval is tiny)."""
    values = scenario("moscow_stable")
    seen = {}
    run_estimator(values, samples(values, 12),
                  every_revolution=lambda e: seen.setdefault(e.revolutions, e.data_only))
    assert seen[2].status == "not_enough_data" and seen[2].multiplier is None and seen[2].mean_rho_deg is None
    first = min(n for n, d in seen.items() if d.ok)
    d = seen[first]
    print(f"first answer after {first} revolutions: mean rho {d.mean_rho_deg:.4f} deg "
          f"{d.mean_rho_ci95_deg}, q = {d.multiplier:.4f} {d.multiplier_ci95}")
    assert first <= 9  # eight revolution means: the first boundary comes one turn in
    # noise-free, the interval is the interpolation's error alone: it holds the cycle to 1e-3 deg
    assert d.mean_rho_ci95_deg[0] - 1e-3 <= 38.34662 <= d.mean_rho_ci95_deg[1] + 1e-3
    assert d.mean_rho_deg == pytest.approx(38.34662, abs=1e-3)
    assert d.multiplier == pytest.approx(0.77369, abs=1e-3)


def test_body_torque_cycle_is_far_from_first_order():
    """mc2 = -0.03: the full model's cycle is 33.149 deg, first order still says 38.181."""
    values = scenario("moscow_body_torque")
    est = run_estimator(values, samples(values, 50))
    v = est.verdict()
    assert v.state == "CONVERGED"
    assert v.values["rho_mean_deg"] == pytest.approx(MOSCOW_BODY_TORQUE.mean_rho_deg, abs=0.05)
    assert v.values["first_order_rho_deg"] == pytest.approx(MOSCOW_BODY_TORQUE.first_order_rho_deg, abs=5e-4)
    assert v.values["first_order_gap_deg"] == pytest.approx(MOSCOW_BODY_TORQUE.first_order_gap_deg, abs=2e-3)
    assert "first order 38.181 deg is +5.032 deg off the exact cycle" in v.message


def test_moscow_unstable_is_diverging():
    """Started 2 deg inside the unstable cycle at 141.8 deg: the axis leaves it."""
    values = scenario("moscow_unstable")
    est = EsgEstimator(values, {"fit_mode": "disabled"}, predictor=cached_predict)
    changes = states_by_sample(est, samples(values, 4))
    assert [s for _, _, s in changes] == ["WAITING", "DIVERGING"]
    v = est.verdict()
    assert v.level == ERROR and not v.converged
    assert "leaving the unstable cycle at 141.6" in v.message
    assert v.values["rho_mean_deg"] < 139.8


def test_equatorial_fig2_1_has_no_cycle_and_reaches_gimbal_lock():
    """Fig. 2 curve 1: no cycle; the axis heads for the pole, which on an equatorial base is
    the outer-ring axis: the verdict stays NO_CYCLE and says when gimbal lock was reached."""
    values = scenario("equatorial_fig2_1")
    est = EsgEstimator(values, {"fit_mode": "disabled"}, predictor=cached_predict)
    assert est.predictions.exact == () and est.predictions.first_order == ()
    changes = states_by_sample(est, samples(values, 3))
    assert [s for _, _, s in changes] == ["WAITING", "NO_CYCLE"]
    v = est.verdict()
    assert v.level == ERROR and v.values["gimbal_lock_samples"] > 0
    assert "no cycle exists" in v.message and "gimbal lock reached at t =" in v.message


def test_gimbal_lock_without_a_pole_in_sight_is_the_error_state():
    """A polar base crossing rho = 90 deg passes the outer-ring axis: GIMBAL_LOCK (ERROR)."""
    values = resolve(dict(scenario("moscow_stable"), rho0_deg=91.0))
    est = EsgEstimator(values, {"gimbal_lock_margin_deg": 2.0, "fit_mode": "disabled"}, predictor=cached_predict)
    states = [s for _, _, s in states_by_sample(est, samples(values, 1))]
    assert "GIMBAL_LOCK" in states
    assert est.verdict().level == ERROR and "gimbal lock" in est.verdict().message


def test_no_cycle_verdict():
    values = scenario("equatorial_fig2_1")
    est = EsgEstimator(values, {"fit_mode": "disabled"}, predictor=cached_predict)
    data = samples(values, 1)
    for t_ns, pos in data[:200]:
        est.update(t_ns, pos)
    v = est.verdict()
    assert v.state == "NO_CYCLE" and v.level == ERROR
    assert "no cycle exists" in v.message


def test_equatorial_fig2_4_converges_to_exact_stable_cycle():
    values = scenario("equatorial_fig2_4", rho0_deg=60.0)
    est = run_estimator(values, samples(values, 16))
    v = est.verdict()
    assert v.state == "CONVERGED"
    assert v.values["exact_rho_deg"] == pytest.approx(EQUATORIAL_FIG2_4.mean_rho_deg, abs=5e-4)
    assert v.values["rho_mean_deg"] == pytest.approx(EQUATORIAL_FIG2_4.mean_rho_deg, abs=0.05)
    assert v.values["first_order_gap_deg"] == pytest.approx(EQUATORIAL_FIG2_4.first_order_gap_deg, abs=2e-3)
    assert v.values["data_only_rho_deg"] == pytest.approx(EQUATORIAL_FIG2_4.mean_rho_deg, abs=0.01)


def test_identification_on_realistic_drift():
    """epsilon = 0.01 (m21 = m22 = 0.01) over 150 revolutions: both within 5 %."""
    values = scenario("moscow_realistic")
    est = run_estimator(values, samples(values, 150))
    ident = est.identification
    m21, m22 = ident.values
    print(f"identified m21 = {m21:.6f}, m22 = {m22:.6f}, residual {ident.residual:.2e}, {ident.returns} returns")
    assert m21 == pytest.approx(0.01, rel=0.05)
    assert m22 == pytest.approx(0.01, rel=0.05)
    # the cycle the identified torques predict: first order, 38.181 deg for the true ones
    stable = [c for c in ident.cycles if c.stable]
    assert stable and stable[0].rho_deg == pytest.approx(MOSCOW_REALISTIC.first_order_rho_deg, abs=0.5)
    v = est.verdict()
    assert v.values["identified_m21"] == m21 and "identified_residual" in v.values


def test_polar_focus_fit_against_section_8():
    """polar_focus: spiral fit vs seed 000's polar focus (first order, with the corrected alpha2c)."""
    values = scenario("polar_focus")
    est = run_estimator(values, samples(values, 3))
    v = est.verdict()
    assert v.state == "POLAR_FOCUS" and v.level == OK and not v.converged
    phi = math.radians(values["latitude_deg"])
    s = math.sin(phi)
    m = values
    a1c = m["mc1"] + m["m21"] * math.cos(phi) - m["m22"] * math.sin(2 * phi)
    a2c = m["mc2"] - m["m11"] * math.cos(phi) + m["m12"] * math.sin(2 * phi)
    lam = m["m21"] * s + m["m22"] * (1 - 3 * s * s)
    nu = 1 - m["m11"] * s - m["m12"] * (1 - 3 * s * s)
    fit = est.spiral
    print(f"fit: centre ({math.degrees(fit.alpha1c):.4f}, {math.degrees(fit.alpha2c):.4f}) deg, "
          f"lambda {fit.lam:.5f}, nu {fit.nu:.5f}; section 8: ({math.degrees(a1c):.4f}, "
          f"{math.degrees(a2c):.4f}) deg, {lam:.5f}, {nu:.5f}")
    # first order in epsilon = 0.05: the centre to a few % of epsilon, rates to O(eps^2)
    assert fit.alpha1c == pytest.approx(a1c, abs=2e-3)
    assert fit.alpha2c == pytest.approx(a2c, abs=2e-3)
    assert fit.lam == pytest.approx(lam, abs=2e-3)
    assert fit.nu == pytest.approx(nu, abs=2e-3)
    assert "spiralling in" in v.message
    # the full model's equilibrium and rates (gyro_sim.theory.polar.focus_exact): closer still;
    # what is left comes from the spiral's 1-5 deg radius (the fit sees the nonlinear sphere)
    fx = est.predictions.polar_focus_exact
    assert fit.alpha1c == pytest.approx(fx.alpha1c, abs=3e-4)
    assert fit.alpha2c == pytest.approx(fx.alpha2c, abs=3e-4)
    assert fit.lam == pytest.approx(fx.lam, abs=3e-4)
    assert fit.nu == pytest.approx(fx.nu, abs=3e-4)
    assert v.values["theory_exact_lambda"] == fx.lam


def test_torque_change_mid_run_moves_the_target():
    """set_values: new predictions, convergence recounted, CONVERGED again at the new cycle."""
    values = scenario("moscow_stable", rho0_deg=38.4)
    stepper = EsgStepper(values)
    dt = sample_period_s(values)
    est = EsgEstimator(values, {"fit_mode": "disabled"}, predictor=cached_predict)
    spr = values["samples_per_revolution"]
    i = 0

    def run(revs):
        nonlocal i
        for _ in range(revs * spr):
            i += 1
            stepper.advance(dt)
            est.update(int(round(i * dt * 1e9)), stepper.positions())

    run(8)
    assert est.state == "CONVERGED"
    assert est.verdict().values["exact_rho_deg"] == pytest.approx(MOSCOW_STABLE.mean_rho_deg, abs=5e-4)
    stepper.set_values({"mc2": -0.03})
    est.set_values({"mc2": -0.03})
    assert est.state == "CONVERGING"
    assert est.verdict().values["exact_rho_deg"] == pytest.approx(MOSCOW_BODY_TORQUE.mean_rho_deg, abs=5e-4)
    run(45)
    v = est.verdict()
    assert v.state == "CONVERGED"
    assert v.values["rho_mean_deg"] == pytest.approx(MOSCOW_BODY_TORQUE.mean_rho_deg, abs=0.05)


def test_make_estimator_and_summary_keys():
    values = scenario("moscow_stable")
    est = make_estimator(values, {"tolerance_deg": 0.1})
    assert isinstance(est, EsgEstimator) and est.options["tolerance_deg"] == 0.1
    for t_ns, pos in samples(values, 5):
        est.update(t_ns, pos)
    s = est.summary()
    for key in ("verdict", "converged", "revolutions", "rho_mean_deg", "predicted", "data_only", "identified",
                "counters"):
        assert key in s
    # the first crossing is about 2 pi in, and the period exceeds 2 pi: 3 full revolutions
    assert s["verdict"] == "CONVERGING" and s["revolutions"] == 3 == len(est.history)
    assert s["predicted"]["exact"]["cycles"][0]["mean_rho_deg"] == pytest.approx(MOSCOW_STABLE.mean_rho_deg, abs=5e-4)
    assert (s["predicted"]["first_order"]["cycles"][0]["rho_deg"]
            == pytest.approx(MOSCOW_STABLE.first_order_rho_deg, abs=5e-4))
    v = est.verdict()
    assert v.level == WARN and est.instantaneous_deg() == pytest.approx(v.values["rho_deg"])
    import json

    json.dumps(s)  # JSON-ready


def test_grid_is_the_simulators():
    """First sample at t = dt, sample i at i * dt (gyro_sim/sim_node.py's stamps)."""
    values = scenario("moscow_stable")
    data = samples(values, 1)
    dt_ns = sample_period_s(values) * 1e9
    assert len(data) == 360
    assert data[0][0] == round(dt_ns)
    assert data[-1][0] == round(360 * dt_ns)
    # one sidereal day per revolution: 2 pi / U seconds
    assert data[-1][0] * 1e-9 == pytest.approx(2 * math.pi / 7.292115e-5, rel=1e-12)
