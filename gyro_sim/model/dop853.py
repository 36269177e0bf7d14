"""DOP853 stepping: the one module that reads the tableau and takes its steps.

Two paths over the same coefficients of :mod:`gyro_sim.model.dop853_tableau`
(Hairer, Norsett & Wanner, *Solving ODEs I*, II.5 and II.6):

* the scalar path, for a two-component state in plain floats, unrolled into
  literals (below): the simulator's integrator
  (:mod:`gyro_sim.model.integrator`);
* the lane path, for states that are numpy arrays (real or complex) whose
  leading axis is the components and whose other axes are independent lanes:
  :func:`lane_step` (the 12 stages and the stage at the step's end),
  :func:`lane_error` (the embedded 5th/3rd-order error estimate),
  :func:`lane_dense` and :func:`dense_eval` (the 7th-order dense output of
  many steps at once).  The exact-cycle search steps its lanes with it under
  error control (:mod:`gyro_sim.theory.section_map`), the monitor's fit on
  fixed steps, with complex copies of the state for its Jacobian
  (:mod:`gyro_monitor.cycle_fit.residuals`).

Each caller keeps its own choice of steps (error control or a fixed grid).

The simulator's states have two components (two gimbal angles, or a
compass's azimuth and elevation), and its right-hand sides cost about a
microsecond each in plain Python.  A loop over the sparse tableau, or numpy
arrays of length 2, would cost more than the right-hand sides themselves,
so the three pieces of a DOP853 step are generated once, at import, as
straight-line Python with the coefficients of
:mod:`gyro_sim.model.dop853_tableau` written in as literals:

* :func:`rk8_step` -- one 8th-order step, nothing else (12 evaluations);
* :func:`dop853_step` -- the same step with the embedded 5th/3rd-order error
  estimate, combined and normalised as in Hairer, Norsett & Wanner's code
  ``dop853`` (*Solving ODEs I*, II.5 and II.10): the step is acceptable
  when it is at most 1;
* :func:`dop853_dense` -- the coefficients of the 7th-order dense output of
  an accepted step (three more evaluations), evaluated by :func:`dense_at`.

Each evaluates ``f`` in the same order with the same operands, so results
are bit-identical from run to run.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, Tuple

from . import dop853_tableau as T

__all__ = ["rk8_step", "dop853_step", "dop853_dense", "dense_at", "STAGES", "STEP_CALLS", "DENSE_CALLS",
           "lane_step", "lane_error", "lane_dense", "dense_eval"]

Rates = Callable[[float, float], Tuple[float, float]]

#: Right-hand-side evaluations of :func:`rk8_step`.
STAGES = T.N_STAGES
#: New evaluations of :func:`dop853_step` given the derivative at the step's start.
STEP_CALLS = T.N_STAGES - 1
#: Evaluations of :func:`dop853_dense` (its three extra stages).
DENSE_CALLS = T.N_STAGES_EXTENDED - T.N_STAGES - 1


def _combo(weights, var: str) -> str:
    """``w0 * var0 + w1 * var1 + ...`` over the nonzero weights, as source text."""
    terms = [f"{float(w)!r} * {var}{j}" for j, w in enumerate(weights) if w != 0.0]
    return " + ".join(terms)


def _stage_lines(first: int, last: int, timed: bool) -> list:
    """Source lines evaluating stages ``first..last-1`` from ``y0, y1, h`` and the earlier stages;
    ``timed``: ``f`` also takes the stage's time ``t0 + c_i h`` first."""
    lines = []
    for i in range(first, last):
        t = f"t0 + {float(T.C[i])!r} * h, " if timed else ""
        lines.append(f"    p{i}, q{i} = f({t}y0 + h * ({_combo(T.A[i], 'p')}), y1 + h * ({_combo(T.A[i], 'q')}))")
    return lines


def _compile(name: str, lines: list, doc: str) -> Callable:
    namespace: dict = {}
    exec("\n".join(lines), namespace)  # noqa: S102 - our own generated source
    fn = namespace[name]
    fn.__doc__ = doc
    fn.__module__ = __name__
    return fn


def _generate_rk8_step() -> Callable:
    n = T.N_STAGES
    lines = ["def rk8_step(f, y0, y1, h):", "    p0, q0 = f(y0, y1)", *_stage_lines(1, n, False),
             f"    return (y0 + h * ({_combo(T.B, 'p')}),",
             f"            y1 + h * ({_combo(T.B, 'q')}))"]
    return _compile("rk8_step", lines, "One explicit 8th-order Runge-Kutta step (DOP853's tableau) of "
                    "``(y0, y1)' = f(y0, y1)`` over ``h``; returns the new state.")


def _generate_dop853_step() -> Callable:
    n = T.N_STAGES
    ps = ", ".join(f"p{j}" for j in range(n))
    qs = ", ".join(f"q{j}" for j in range(n))
    lines = [
        "def dop853_step(f, t0, y0, y1, h, p0, q0, atol):",
        *_stage_lines(1, n, True),
        f"    n0 = y0 + h * ({_combo(T.B, 'p')})",
        f"    n1 = y1 + h * ({_combo(T.B, 'q')})",
        # E3 and E5 weigh only stages 0..11 (their entry 12 is zero): a
        # rejected step costs no evaluation at its end point.
        f"    e5a = {_combo(T.E5[:n], 'p')}",
        f"    e5b = {_combo(T.E5[:n], 'q')}",
        f"    e3a = {_combo(T.E3[:n], 'p')}",
        f"    e3b = {_combo(T.E3[:n], 'q')}",
        "    e5 = e5a * e5a + e5b * e5b",
        "    e3 = e3a * e3a + e3b * e3b",
        "    if e5 == 0.0 and e3 == 0.0:",
        "        err = 0.0",
        "    else:",
        "        err = abs(h) * e5 / (atol * (2.0 * (e5 + 0.01 * e3)) ** 0.5)",
        f"    return n0, n1, err, ({ps}), ({qs})",
    ]
    assert T.E3[n] == 0.0 and T.E5[n] == 0.0
    doc = ("One DOP853 step of ``(y0, y1)' = f(t, y0, y1)`` from ``t0`` over ``h``, given the derivative\n"
           "``(p0, q0)`` at its start.  Returns ``(n0, n1, err, P, Q)``: the 8th-order solution, the error estimate\n"
           "in units of ``atol`` (an absolute tolerance on both components; accept the step if\n"
           "``err <= 1``), and the twelve stages of each component for :func:`dop853_dense`.\n"
           "Eleven evaluations of ``f``.")
    return _compile("dop853_step", lines, doc)


def _generate_dop853_dense() -> Callable:
    n, m = T.N_STAGES, T.N_STAGES_EXTENDED
    unpack_p = ", ".join(f"p{j}" for j in range(n))
    unpack_q = ", ".join(f"q{j}" for j in range(n))
    lines = [
        "def dop853_dense(f, t0, y0, y1, h, n0, n1, P, Q, p12, q12):",
        f"    {unpack_p} = P",
        f"    {unpack_q} = Q",
        *_stage_lines(n + 1, m, True),
        "    d0, d1 = n0 - y0, n1 - y1",
    ]
    for comp, (v, y, d, deriv) in enumerate((("p", "y0", "d0", "p"), ("q", "y1", "d1", "q"))):
        lines += [
            f"    {v}r1 = h * {deriv}0 - {d}",
            f"    {v}r2 = 2.0 * {d} - h * ({deriv}12 + {deriv}0)",
        ]
        for r, row in enumerate(T.D):
            lines.append(f"    {v}r{r + 3} = h * ({_combo(row, v)})")
    lines.append("    return (d0, pr1, pr2, pr3, pr4, pr5, pr6, d1, qr1, qr2, qr3, qr4, qr5, qr6)")
    assert len(T.D) == T.INTERPOLATOR_POWER - 3
    doc = ("Dense output of an accepted :func:`dop853_step` from ``(y0, y1)`` to ``(n0, n1)`` over ``h``\n"
           "(``P, Q`` its stages, ``(p12, q12)`` the derivative at its end): the 2 x 7 coefficients\n"
           "that :func:`dense_at` evaluates.  Three evaluations of ``f``.")
    return _compile("dop853_dense", lines, doc)


rk8_step = _generate_rk8_step()
dop853_step = _generate_dop853_step()
dop853_dense = _generate_dop853_dense()


def dense_at(y0: float, y1: float, r: tuple, x: float) -> Tuple[float, float]:
    """The dense-output polynomial of a step at ``x`` in [0, 1] (fraction of the step).

    Hairer, Norsett & Wanner's form, nested in ``x`` and ``1 - x``; at ``x = 1``
    it returns the step's end point up to rounding.
    """
    u = 1.0 - x
    z0 = r[0] + u * (r[1] + x * (r[2] + u * (r[3] + x * (r[4] + u * (r[5] + x * r[6])))))
    z1 = r[7] + u * (r[8] + x * (r[9] + u * (r[10] + x * (r[11] + u * (r[12] + x * r[13])))))
    return y0 + x * z0, y1 + x * z1


# -- the lane path: numpy arrays, real or complex ---------------------------------
LaneRates = Callable[[Any, Any], Any]


@functools.lru_cache(maxsize=None)
def _arrays() -> dict:
    """The tableau as numpy arrays, built on first use (the scalar path needs no numpy)."""
    import numpy as np

    t = T.as_arrays()
    t["A_rows"] = [t["A"][i, :i] for i in range(T.N_STAGES_EXTENDED)]
    t["E3"] = np.asarray(T.E3, dtype=float)
    t["E5"] = np.asarray(T.E5, dtype=float)
    return t


def lane_step(f: LaneRates, t: Any, y: Any, h: Any, k0: Any, t_end: Any) -> Tuple[Any, Any]:
    """One 8th-order step of ``y' = f(t, y)`` for every lane of ``y`` at once.

    ``t`` and ``h`` are scalars or one value per lane (broadcasting against
    ``y``'s trailing axes), ``k0 = f(t, y)``, and ``t_end`` the time of the
    step's end (``t + h`` as the caller rounds it).  Returns ``(y_new, k)``:
    ``k`` holds the stages in rows 0..11, ``f(t_end, y_new)`` in row 12 (the
    error estimate's and the next step's first stage) and room for the dense
    output's three extra stages (:func:`lane_dense`).  Each stage sum is one
    matrix-vector product over the flattened lanes.
    """
    import numpy as np

    tab = _arrays()
    a_rows, b, c = tab["A_rows"], tab["B"], tab["C"]
    n = T.N_STAGES
    k = np.empty((T.N_STAGES_EXTENDED,) + y.shape, dtype=y.dtype)
    kf = k.reshape(T.N_STAGES_EXTENDED, -1)  # a view
    k[0] = k0
    for i in range(1, n):
        k[i] = f(t + h * c[i], y + h * (a_rows[i] @ kf[:i]).reshape(y.shape))
    y_new = y + h * (b @ kf[:n]).reshape(y.shape)
    k[n] = f(t_end, y_new)
    return y_new, k


def lane_error(k: Any, h: Any, scale: Any) -> Any:
    """The error estimate of a :func:`lane_step` per lane, in units of ``scale`` (the tolerance on
    each component, shape of ``y``): the 5th- and 3rd-order estimates combined and normalised as in
    Hairer & Wanner's ``dop853`` (rms over the components); accept the step where it is below 1."""
    import numpy as np

    tab = _arrays()
    kf = k.reshape(T.N_STAGES_EXTENDED, -1)[:T.N_STAGES + 1]
    e5 = (tab["E5"] @ kf).reshape(scale.shape) / scale
    e3 = (tab["E3"] @ kf).reshape(scale.shape) / scale
    e5n, e3n = (e5 * e5).sum(axis=0), (e3 * e3).sum(axis=0)
    zero = (e5n == 0.0) & (e3n == 0.0)
    return np.where(zero, 0.0, np.abs(h) * e5n / np.sqrt((e5n + 0.01 * e3n) * scale.shape[0]))


def lane_dense(f: LaneRates, t: Any, h: Any, y_old: Any, y_new: Any, k: Any) -> Any:
    """Coefficients of the 7th-order dense output of many accepted steps at once.

    ``t``, ``h``: the steps' starts and lengths, shape ``(n,)``; ``y_old``,
    ``y_new``: their start and end states, ``(n,) + shape``; ``k``: their
    :func:`lane_step` stages stacked, ``(n, 16) + shape``.  Rows 13..15 of
    ``k`` are filled here, one call of ``f`` per extra stage for all steps
    (``f`` then gets a leading axis of steps, and ``t`` as a column).
    Returns the coefficients for :func:`dense_eval`, ``(n, 7) + shape``.
    """
    import numpy as np

    tab = _arrays()
    a, c, d = tab["A"], tab["C"], tab["D"]
    n_steps, ns, power = len(t), T.N_STAGES, T.INTERPOLATOR_POWER
    shape = y_old.shape[1:]
    flat = k.reshape(n_steps, T.N_STAGES_EXTENDED, -1)
    hs = h.reshape((n_steps,) + (1,) * len(shape))
    t_col = t.reshape((n_steps,) + (1,) * (len(shape) - 1)) if len(shape) > 1 else t
    h_col = h.reshape(t_col.shape)
    for s_i in range(ns + 1, T.N_STAGES_EXTENDED):
        dy = (a[s_i, :s_i] @ flat[:, :s_i]).reshape(y_old.shape) * hs
        k[:, s_i] = f(t_col + h_col * c[s_i], y_old + dy)
    delta = y_new - y_old
    f_old = k[:, 0]
    f_new = k[:, ns]
    coeffs = np.empty((n_steps, power) + shape, dtype=y_old.dtype)
    coeffs[:, 0] = delta
    coeffs[:, 1] = hs * f_old - delta
    coeffs[:, 2] = 2.0 * delta - hs * (f_new + f_old)
    coeffs[:, 3:] = (d @ flat).reshape((n_steps, power - 3) + shape) * hs[:, None]
    return coeffs


def dense_eval(coeffs: Any, y_old: Any, x: Any) -> Any:
    """The dense-output polynomials of :func:`lane_dense` at fractions ``x`` of their steps
    (one per step, shape ``(n,)``), nested in ``x`` and ``1 - x`` as :func:`dense_at`."""
    import numpy as np

    power = T.INTERPOLATOR_POWER
    x = x[(slice(None),) + (None,) * (y_old.ndim - 1)]
    y = np.zeros_like(y_old)
    for i in range(power):
        y = y + coeffs[:, power - 1 - i]
        y = y * x if i % 2 == 0 else y * (1.0 - x)
    return y + y_old
