"""DOP853 for a two-component state, with the tableau unrolled into literals.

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

from typing import Callable, Tuple

from . import dop853_tableau as T

__all__ = ["rk8_step", "dop853_step", "dop853_dense", "dense_at", "STAGES", "STEP_CALLS", "DENSE_CALLS"]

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
