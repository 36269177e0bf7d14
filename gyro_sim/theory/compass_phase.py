"""The gyrocompass's phase plane (seed 002, eqs. 3): trajectories, time scales, separatrices (pure).

What ``gyro_plot phase`` draws, computed here: phase trajectories with a
step that follows the motion, the time scales of a portrait, and the
saddles' stable manifolds, which bound the basins of the stable equilibria.
"""

from __future__ import annotations

import math
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np

from gyro_sim.errors import ModelError
from gyro_sim.model.gyrocompass import CompassParams, CompassRhs, integrate

from .compass_equilibria import Equilibrium, angular_distance, equilibria

__all__ = ["Backward", "trajectory", "time_scales", "saddle_separatrices", "BETA_LIMIT"]


class Backward(CompassRhs):
    """Equations (3) with time reversed: traces a saddle's stable manifold away from it."""

    def rates(self, alpha: float, beta: float) -> Tuple[float, float]:
        da, db = super().rates(alpha, beta)
        return -da, -db


#: Phase trajectories stop this close to the vertical (equations (3) are singular there).
BETA_LIMIT = math.radians(88.0)


#: A drawn trajectory advances at most this far (rad, in alpha or beta) between points ...
_DRAW_STEP = math.radians(3.0)
#: ... and has at most this many points (a ring spinning round for hours).
_MAX_POINTS = 3000


def trajectory(rhs: CompassRhs, alpha: float, beta: float, dt_s: float, t_max_s: float,
                stop: Callable[[float, float], bool]) -> np.ndarray:
    """``(alpha, beta)`` at most ``dt_s`` apart until ``t_max_s``, ``stop``, or the vertical.

    Points are closer in time where the state moves fast (near the vertical
    alpha' ~ (k / Gamma) tan(beta) is large), so that the line is smooth.
    """
    pts = [(alpha, beta)]
    t = 0.0
    while t < t_max_s and len(pts) < _MAX_POINTS:
        da, db = rhs.rates(alpha, beta)
        h = min(dt_s, t_max_s - t, _DRAW_STEP / max(abs(da), abs(db), 1e-300))
        try:
            alpha, beta, _ = integrate(rhs, alpha, beta, h)
        except ModelError:
            break
        t += h
        pts.append((alpha, beta))
        if abs(beta) > BETA_LIMIT or stop(alpha, beta):
            break
    return np.array(pts)


def time_scales(p: CompassParams, eqs: Sequence[Equilibrium]) -> Tuple[float, float]:
    """(output step, integration time) for the field: 1/40 of the fastest period, 6 e-folds of the slowest decay."""
    fastest = max([p.earth_rate] + [abs(ev) for e in eqs for ev in e.eigenvalues])
    dt = 2.0 * math.pi / fastest / 40.0
    stable = [e.decay_rate for e in eqs if e.stable]
    horizon = 6.0 / min(stable) if stable else 3.0 * 2.0 * math.pi / p.earth_rate
    return dt, min(horizon, 20.0 * 2.0 * math.pi / p.earth_rate)



def saddle_separatrices(p: CompassParams, eqs: Optional[Sequence[Equilibrium]] = None,
                        dt_s: Optional[float] = None) -> List[np.ndarray]:
    """The stable manifolds of the saddles of (3): ``(alpha, beta)`` arrays, rad, from each saddle out.

    Each branch starts 1e-4 rad from the saddle along the eigenvector of
    the linearisation (11) with the negative eigenvalue and is integrated
    backwards in time for 25 e-folding times of that eigenvalue, or until it
    reaches the vertical or another non-stable equilibrium.  These curves
    bound the basins of the stable equilibria (at the equator they are the
    seed's great circles, :func:`separatrix_alpha`).
    """
    eqs = equilibria(p) if eqs is None else eqs
    if dt_s is None:
        dt_s = time_scales(p, eqs)[0]
    back = Backward(p)
    out = []
    for e in eqs:
        if e.kind != "saddle":
            continue
        w, v = np.linalg.eig(np.array(CompassRhs(p).jacobian(e.alpha, e.beta)))
        j = int(np.argmin(np.real(w)))
        vec = np.real(v[:, j])
        t_max = 25.0 / abs(float(np.real(w[j])))
        others = [q for q in eqs if q is not e and q.kind != "stable"]
        for sign in (1.0, -1.0):
            start = (e.alpha + sign * 1e-4 * vec[0], e.beta + sign * 1e-4 * vec[1])
            path = trajectory(back, *start, dt_s, t_max,
                               lambda a, b: any(angular_distance(a, b, q.alpha, q.beta) < 0.01 for q in others))
            out.append(np.vstack([[e.alpha, e.beta], path]))
    return out
