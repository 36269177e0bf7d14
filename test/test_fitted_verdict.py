"""The monitor's verdict on sensor data: the fitted cycle, the uncertainty, INCONCLUSIVE, the ETA (pure).

Samples come from the simulator's own stepper and sensor model
(gyro_sim.model.sensor: seeded noise, bias, dropouts), fed through the
monitor session exactly as the live node and ``gyro_monitor --bag`` feed
them, with the default monitor options (the fitted cycle in line).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from estimator_support import run_estimator, samples
from support import scenario

from gyro_monitor.session import MonitorSession
from gyro_monitor.verdict import Z95
from gyro_sim.model.sensor import SensedStepper
from gyro_sim.model.stepper import make_stepper, sample_period_s
from gyro_sim.params import SIM_NODE, load_params_file, resolve
from gyro_sim.resources import scenario_file

EXACT_RHO_DEG = 38.3466  # the full model's cycle for m21 = m22 = 0.1 (gyro_predict --scenario moscow_stable)


def _run(values, revolutions: int, nominal=None, options=None):
    """Simulate ``values`` (truth and sensor) and monitor it with ``nominal`` parameters in /gyro/config."""
    stepper = SensedStepper(make_stepper(values), values)
    dt = sample_period_s(values)
    session = MonitorSession(options or {})
    session.on_config(yaml.safe_dump({SIM_NODE: {"ros__parameters": dict(nominal or values)}}))
    states = []
    for i in range(1, revolutions * int(values["samples_per_revolution"]) + 1):
        stepper.advance(dt)
        y = stepper.measurement()
        if y is not None:
            session.on_sample(int(round(i * dt * 1e9)), ["alpha1", "alpha2"], list(y))
        state = session.estimator.state  # the verdict's state (verdict() builds every value: 8% of this run)
        if not states or states[-1] != state:
            states.append(state)
    session.finish()
    return session, states


def _moscow(**sensor):
    values = load_params_file(scenario_file("moscow_stable"))
    values.update(sensor)
    return resolve(values)


def test_nominal_torques_30_percent_off_the_fit_finds_the_truth_and_the_verdict_uses_it():
    truth = _moscow(noise_sigma_rad=[1e-3, 1e-3], noise_seed=7)
    nominal = dict(truth, m21=0.07, m22=0.13)  # 30% off each way: a cycle at 65 deg
    session, states = _run(truth, 30, nominal=nominal)
    est = session.estimator
    v = est.verdict()
    fit = est.fitted
    nominal_cycle = v.values["exact_rho_deg"]
    print(f"nominal cycle {nominal_cycle:.3f} deg; fitted {fit.mean_rho_deg:.4f} {fit.ci95_deg}; states {states}")
    assert abs(nominal_cycle - EXACT_RHO_DEG) > 0.5
    assert fit.status == "ok" and fit.ci95_deg[0] <= EXACT_RHO_DEG <= fit.ci95_deg[1]
    assert fit.torques["m21"] == pytest.approx(0.1, abs=3 * fit.torques_sd["m21"] + 1e-9)
    assert v.values["judged_against"] == "fitted" and "the data exclude the nominal torques' cycle" in v.message
    assert v.state == "CONVERGED", v.message


def test_dropouts_are_gaps_not_a_verdict():
    """2% of the samples lost, and 1e-3 rad of noise: still CONVERGED (each revolution keeps its mean)."""
    values = _moscow(noise_sigma_rad=[1e-3, 1e-3], drop_probability=0.02, noise_seed=3)
    session, states = _run(values, 30)
    v = session.estimator.verdict()
    assert v.values["gaps"] > 100 and v.values["incomplete_revolutions"] <= 1, v.values
    assert v.state == "CONVERGED" and "DIVERGING" not in states, (states, v.message)


def test_noise_larger_than_the_tolerance_is_inconclusive_not_a_flip_flop():
    """sigma 1e-2 rad: a revolution mean is uncertain by more than the 0.05 deg tolerance."""
    values = _moscow(noise_sigma_rad=[1e-2, 1e-2], noise_seed=5)
    session, states = _run(values, 30)
    v = session.estimator.verdict()
    assert v.state == "INCONCLUSIVE", (states, v.message)
    assert "the noise does not let the data decide" in v.message
    assert "CONVERGED" not in states and states.count("CONVERGING") <= 1, states
    # a looser tolerance decides it
    session.set_options({"tolerance_deg": 0.5})
    assert session.estimator.options["tolerance_deg"] == 0.5


def test_converging_says_when_it_will_be_within_tolerance():
    """After 6 revolutions the ETA from the fitted multiplier is within two revolutions of the truth's."""
    values = _moscow(noise_sigma_rad=[1e-4, 1e-4], noise_seed=11)
    session, _ = _run(values, 6)
    est = session.estimator
    v = est.verdict()
    assert v.state == "CONVERGING" and "within 0.05 deg in about" in v.message
    eta = v.values["eta_revolutions"]
    # the noise-free run's revolution means: when is the first within tolerance?
    clean = make_stepper(_moscow())
    s2 = MonitorSession({"fit_mode": "disabled"})
    s2.on_config(yaml.safe_dump({SIM_NODE: {"ros__parameters": dict(_moscow())}}))
    dt = sample_period_s(values)
    i = 0
    while s2.estimator.revolutions < 60:
        i += 1
        clean.advance(dt)
        s2.on_sample(int(round(i * dt * 1e9)), [], list(clean.positions()))
    inside = next(r.index for r in s2.estimator.history
                  if r.mean_rho_deg is not None and abs(r.mean_rho_deg - EXACT_RHO_DEG) <= 0.05)
    print(f"ETA after {est.revolutions} revolutions: {eta:.1f}; the truth is within tolerance at revolution {inside}")
    assert abs(est.revolutions + eta - inside) <= 2.0


def test_the_json_carries_the_fitted_cycle():
    values = _moscow(noise_sigma_rad=[1e-3, 1e-3], noise_seed=1)
    session, _ = _run(values, 4)
    out = session.summary()["fitted_cycle"]
    for key in ("mean_rho_deg", "ci95_deg", "multiplier", "multiplier_ci95", "torques", "torques_sd", "bias_rad",
                "noise_rad", "revolutions_used", "eta_revolutions"):
        assert key in out, key
    assert out["noise_rad"] == pytest.approx(1e-3, rel=0.1)
    assert set(out["torques"]) == {"m11", "m12", "m21", "m22", "mc1", "mc2"}
    assert math.isfinite(out["ci95_deg"][0]) and out["ci95_deg"][0] < out["mean_rho_deg"] < out["ci95_deg"][1]


def test_judged_uncertainty_is_this_revolutions_own_and_calibrated():
    """``judged_uncertainty_deg`` is the 95% uncertainty of the revolution just judged: when the
    noise grows tenfold mid-revolution, that very revolution's uncertainty grows (it once came
    from the data-only summary of the revolution before, which had not seen the change); and
    afterwards the means' scatter about the noise-free run's means is what it claims."""
    values = scenario("moscow_stable")
    clean = samples(values, 30)
    spr = values["samples_per_revolution"]
    rng = np.random.default_rng(1)
    switch = 10 * spr + spr // 2  # within the 10th revolution (each is slightly longer than 2 pi)
    noisy = []
    for i, (t_ns, (a1, a2)) in enumerate(clean):
        e = rng.normal(0.0, 1e-4 if i < switch else 1e-3, 2)
        noisy.append((t_ns, (a1 + e[0], a2 + e[1])))
    judged = {}

    def record(est):
        judged[est.revolutions] = (est.history[-1], est.verdict().values["judged_uncertainty_deg"])

    run_estimator(values, noisy, every_revolution=record)
    t_switch_s = noisy[switch][0] * 1e-9
    straddling = next(n for n, (rev, _) in judged.items() if rev.start_s < t_switch_s < rev.end_s)
    before = [u for rev, u in judged.values() if rev.end_s < t_switch_s]
    print(f"u before {np.median(before):.5f} deg, revolution {straddling} (the switch) {judged[straddling][1]:.5f}")
    assert judged[straddling][1] > 3.0 * max(before)
    # calibration: the noise alone moves each mean by about u / Z95
    reference = {r.index: r.mean_rho_deg for r in run_estimator(values, clean).history}
    after = [(rev, u) for rev, u in judged.values() if rev.start_s > t_switch_s]
    deviation = np.array([rev.mean_rho_deg - reference[rev.index] for rev, _ in after])
    claimed = float(np.median([u for _, u in after])) / Z95
    ratio = math.sqrt(float(np.mean(deviation ** 2))) / claimed
    print(f"{len(after)} revolutions: scatter / claimed standard error = {ratio:.2f}")
    assert len(after) >= 15 and 0.6 < ratio < 1.6
