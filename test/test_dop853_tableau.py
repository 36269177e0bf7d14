"""The DOP853 tableau the simulator carries, against scipy's copy, and the generated steps' orders.

scipy's table lives in a private module (``scipy.integrate._ivp``); only this
test imports it.  Should scipy move or change it, this test fails and says so.
"""

from __future__ import annotations

import math

import pytest

from gyro_sim.model import dop853_tableau as ours
from gyro_sim.model.dop853 import dense_at, dop853_dense, dop853_step, rk8_step


def _scipy_table():
    try:
        from scipy.integrate._ivp import dop853_coefficients
    except ImportError as exc:  # pragma: no cover - only if scipy reorganises
        pytest.fail(f"scipy.integrate._ivp.dop853_coefficients is gone ({exc}): compare the tableau with "
                    "Hairer, Norsett & Wanner's dop853 by hand")
    return dop853_coefficients


def test_tableau_equals_scipys_entry_for_entry():
    sc = _scipy_table()
    assert (ours.N_STAGES, ours.N_STAGES_EXTENDED, ours.INTERPOLATOR_POWER) == (
        sc.N_STAGES, sc.N_STAGES_EXTENDED, sc.INTERPOLATOR_POWER)
    assert list(ours.C) == [float(c) for c in sc.C]
    assert sc.A.shape == (16, 16)
    for i in range(16):
        full = list(ours.A[i]) + [0.0] * (16 - i)
        assert full == [float(a) for a in sc.A[i]], f"row {i} of A"
    assert list(ours.B) == [float(b) for b in sc.B]
    assert list(ours.E3) == [float(e) for e in sc.E3]
    assert list(ours.E5) == [float(e) for e in sc.E5]
    assert len(ours.D) == sc.D.shape[0]
    for r, row in enumerate(ours.D):
        assert list(row) == [float(d) for d in sc.D[r]], f"row {r} of D"


def test_rows_sum_to_their_nodes():
    """Consistency of every stage (sum_j a_ij = c_i): catches a literal lost in the transcription."""
    for i, row in enumerate(ours.A):
        assert sum(row) == pytest.approx(ours.C[i], abs=1e-14), f"row {i}"
    assert sum(ours.B) == pytest.approx(1.0, abs=1e-14)


def _oscillator(t, y0, y1):
    return y1, -y0


def _exact(t):
    return math.sin(t), math.cos(t)


def test_generated_steps_have_orders_8_and_7():
    """y'' = -y from (0, 1): halving the step divides the step's error by 2^9 (local order 8) and the
    dense output's by at least 2^8 (order 7); the error estimate shrinks with the step."""
    errs, dense_errs, estimates = [], [], []
    for h in (0.8, 0.4):
        p0, q0 = _oscillator(0.0, 0.0, 1.0)
        n0, n1, err, P, Q = dop853_step(_oscillator, 0.0, 0.0, 1.0, h, p0, q0, 1e-12)
        errs.append(max(abs(a - b) for a, b in zip((n0, n1), _exact(h))))
        assert (n0, n1) == rk8_step(lambda a, b: _oscillator(0.0, a, b), 0.0, 1.0, h)
        r = dop853_dense(_oscillator, 0.0, 0.0, 1.0, h, n0, n1, P, Q, *_oscillator(h, n0, n1))
        dense_errs.append(max(abs(a - b) for x in (0.25, 0.5, 0.75)
                              for a, b in zip(dense_at(0.0, 1.0, r, x), _exact(x * h))))
        assert dense_at(0.0, 1.0, r, 1.0) == pytest.approx((n0, n1), abs=1e-15)
        estimates.append(err)
    assert 2 ** 8.5 < errs[0] / errs[1] < 2 ** 9.5
    assert dense_errs[0] / dense_errs[1] > 2 ** 7.5
    assert estimates[0] > estimates[1] > 0.0


def test_the_array_view_is_scipys_arrays():
    """The fit's vectorised integrator takes the tableau as arrays: the same numbers, scipy's shapes."""
    import numpy as np
    from scipy.integrate._ivp import dop853_coefficients as scipy_dop853

    from gyro_sim.model.dop853_tableau import as_arrays

    arrays = as_arrays()
    for name in ("A", "B", "C", "D"):
        assert np.array_equal(arrays[name], getattr(scipy_dop853, name)), name


def test_the_lane_path_takes_the_scalar_paths_steps():
    """lane_step and lane_error with a step per lane (as the cycle search steps), lane_dense and
    dense_eval with one step for all lanes (as the fit does), on lanes of the oscillator, real and
    complex with a zero imaginary part, against the unrolled scalar step of each lane, to rounding
    (1e-14: the sums are ordered differently)."""
    import numpy as np

    from gyro_sim.model.dop853 import dense_eval, lane_dense, lane_error, lane_step

    def rates(_t, y):  # y: (..., 2, lanes); the dense output adds a leading axis of steps
        return np.stack([y[..., 1, :], -y[..., 0, :]], axis=-2)

    y0 = np.array([[0.0, 0.3, -1.0], [1.0, 0.5, 0.2]])
    atol = 1e-12
    for dtype in (float, complex):
        y = y0.astype(dtype)
        for h in (np.array([0.8, 0.4, -0.6]), np.full(3, 0.4)):
            y_new, k = lane_step(rates, 0.0, y, h, rates(0.0, y), h)
            err = lane_error(k, h, np.full(y.shape, atol))
            for lane in range(3):
                a, b = y0[:, lane]
                n0, n1, e, P, Q = dop853_step(_oscillator, 0.0, a, b, h[lane], b, -a, atol)
                assert y_new[:, lane] == pytest.approx([n0, n1], abs=1e-14)
                assert err[lane] == pytest.approx(e, rel=1e-6)  # an estimate: a difference of near equals
        coeffs = lane_dense(rates, np.zeros(1), np.array([0.4]), y[None], y_new[None], k[None])
        for lane in range(3):
            a, b = y0[:, lane]
            n0, n1, _, P, Q = dop853_step(_oscillator, 0.0, a, b, 0.4, b, -a, atol)
            r = dop853_dense(_oscillator, 0.0, a, b, 0.4, n0, n1, P, Q, *_oscillator(0.4, n0, n1))
            for x in (0.25, 0.5, 1.0):
                got = dense_eval(coeffs, y[None], np.array([x]))[0, :, lane]
                assert got == pytest.approx(dense_at(a, b, r, x), abs=1e-14), (dtype, lane, x)
