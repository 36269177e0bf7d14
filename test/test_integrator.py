"""AlphaIntegrator's contract: steps sized by the dynamics, not by the sample grid; bit-identical
runs; a torque change acts from the sample where it is made, with no step across it.

Accuracy against the vector form is test_model.py's.
"""

from __future__ import annotations

import math

import pytest

from gyro_sim.model.esg import EsgParams, alpha_from_k, k_from_rho_sigma, mat_vec
from gyro_sim.model.integrator import AlphaIntegrator

TWO_PI = 2.0 * math.pi
MOSCOW = EsgParams(m21=0.1, m22=0.1)


def _start(params: EsgParams, rho0_deg: float = 60.0, **kw) -> AlphaIntegrator:
    k0 = k_from_rho_sigma(math.radians(rho0_deg), 0.0)
    return AlphaIntegrator(params, *alpha_from_k(mat_vec(params.matrix, k0)), **kw)


def _samples(it: AlphaIntegrator, n: int, spr: int = 360):
    out = []
    for _ in range(n):
        it.advance(TWO_PI / spr)
        out.append((it.k_zeta(), it.alpha(), it.alpha_rates()))
    return out


def test_same_parameters_give_bit_identical_samples():
    params = EsgParams(base="custom", base_rpy_deg=(10.0, 20.0, 30.0), m21=0.1, m22=0.1, mc1=0.05, mc2=-0.03)
    a, b = _start(params), _start(params)
    assert _samples(a, 3 * 360) == _samples(b, 3 * 360)
    assert a.calls == b.calls and a.steps == b.steps


def test_steps_do_not_depend_on_the_sample_grid():
    """One advance over two revolutions takes the same steps as 720 samples, and lands on the same
    axis up to rounding; the steps are several sample intervals long."""
    a, b = _start(MOSCOW), _start(MOSCOW)
    _samples(a, 720)
    b.advance(2 * TWO_PI)
    assert a.steps == b.steps
    assert b.calls < a.calls  # dense output only for the step that holds the one sample
    assert max(abs(x - y) for x, y in zip(a.k_zeta(), b.k_zeta())) <= 1e-14
    assert a.steps < 720 / 5  # more than five samples per step on average
    assert a.tau == pytest.approx(b.tau, abs=1e-12)


def test_max_step_caps_every_step():
    it = _start(MOSCOW, max_step=0.05)
    _samples(it, 360)
    assert it.steps >= TWO_PI / 0.05


def test_a_torque_change_restarts_at_the_sample():
    """set_params after sample 200: samples up to it are the unchanged run's, bit for bit; after it they
    are those of a run started afresh from sample 200's state with the new torques (a step reaching
    across the change would differ by the torque change times the step's reach, ~1e-3)."""
    new = EsgParams(m21=0.05, m22=0.1)
    ref, changed = _start(MOSCOW), _start(MOSCOW)
    before = _samples(ref, 200)
    assert _samples(changed, 200) == before
    changed.set_params(new)
    fresh = AlphaIntegrator(new, *changed.alpha())
    old_run = _samples(ref, 400)
    after, after_fresh = _samples(changed, 400), _samples(fresh, 400)
    worst = max(abs(x - y) for (k, _, _), (kf, _, _) in zip(after, after_fresh) for x, y in zip(k, kf))
    assert worst <= 1e-11
    moved = max(abs(x - y) for (k, _, _), (ko, _, _) in zip(after, old_run) for x, y in zip(k, ko))
    assert moved > 1e-4  # the change did act


def test_the_same_parameters_again_change_nothing():
    a, b = _start(MOSCOW), _start(MOSCOW)
    _samples(a, 100)
    _samples(b, 100)
    b.set_params(EsgParams(m21=0.1, m22=0.1))  # equal, not the same object
    assert _samples(a, 300) == _samples(b, 300)


def test_advance_refuses_non_positive_steps_and_bad_settings():
    it = _start(MOSCOW)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="dtau must be positive"):
            it.advance(bad)
    with pytest.raises(ValueError, match="max_step"):
        _start(MOSCOW, max_step=0.0)
    with pytest.raises(ValueError, match="tolerance"):
        _start(MOSCOW, tolerance=float("inf"))
