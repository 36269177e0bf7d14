"""Encoder angles onto the model's branch: alpha2 within [-pi/2, pi/2], alpha1 continuous.

An encoder reports its ring's angle wrapped, in (-180, 180] or [0, 360)
degrees.  The model's gimbal angles (seed 000, eq. 7.4, ``k_from_alpha`` in
:mod:`gyro_sim.model.esg`) are on the branch where ``|alpha2| <= pi/2`` and
alpha1 moves continuously.  The spin axis
``k = (sin a2, -sin a1 cos a2, cos a1 cos a2)`` is the same at
``(a1 + pi, pi - a2)``, so an inner ring past 90 degrees maps to that pose.

alpha1 is unwrapped from one sample to the next by the nearest turn.  That
is safe while it moves less than half a turn between samples; it moves about
one turn a sidereal day, so across a gap whose expected motion exceeds a
quarter turn (:data:`GAP_TURNS`) the data alone cannot say how many turns
passed: a predictor (the model's alpha1 at a time) chooses the turn, and
without one, the torque-free motion of the spin axis (the Earth turning under
an inertially fixed axis, seed 000 eq. 2.1 with no torque) does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional, Tuple

import numpy as np

from gyro_sim.model.esg import U_XI, Mat3, alpha_from_k, base_matrix, k_from_alpha, mat_vec
from gyro_sim.params import SIM_PARAMS

__all__ = ["GAP_TURNS", "BranchTracker", "Predictor", "Unwrapping", "onto_branch", "free_rotation_change"]

TWO_PI = 2.0 * math.pi
#: a step whose expected alpha1 motion (Earth rate times its length) exceeds this many turns is a gap
GAP_TURNS = 0.25
#: the largest rotation of one step of the torque-free prediction: alpha1's branch is tracked through it
_MAX_ROTATION = math.pi / 16.0
_EARTH_RATE = next(s.default for s in SIM_PARAMS if s.name == "earth_rate")

#: the expected alpha1 (rad, on the model's branch) at a time (s, on the series' own clock: stamps_ns / 1e9)
Predictor = Callable[[float], float]


@dataclass(frozen=True)
class Unwrapping:
    """What unwrapping needs to know of the instrument, and the optional prediction."""

    #: Earth's rate U, rad/s
    earth_rate: float = _EARTH_RATE
    #: ``S`` with ``k_zeta = S k_xi`` (:func:`gyro_sim.model.esg.base_matrix`)
    base: Mat3 = field(default_factory=lambda: base_matrix("polar"))
    #: the model's alpha1 at a time; None: the torque-free motion chooses the turn across gaps
    predictor: Optional[Predictor] = None

    @property
    def gap_s(self) -> float:
        """The longest step that is unwrapped from the data alone, s."""
        return GAP_TURNS * TWO_PI / self.earth_rate


def free_rotation_change(alpha1: float, alpha2: float, dt_s: float, earth_rate: float, base: Mat3) -> float:
    """How far alpha1 moves in ``dt_s`` from the pose ``(alpha1, alpha2)`` with no torque.

    With no torque ``dk/dtau = -u x k`` (seed 000, eq. 2.1): in base coordinates the
    spin axis turns about Earth's axis ``u`` by ``-U dt``.  Followed in steps of at most
    pi/16 so that alpha1's branch is tracked through whole turns.
    """
    u = mat_vec(base, U_XI)
    k = np.array(k_from_alpha(alpha1, alpha2))
    uv = np.array(u)
    angle = -earth_rate * dt_s
    steps = max(1, math.ceil(abs(angle) / _MAX_ROTATION))
    c, s = math.cos(angle / steps), math.sin(angle / steps)
    a1 = alpha1
    for _ in range(steps):
        k = k * c + np.cross(uv, k) * s + uv * float(uv @ k) * (1.0 - c)  # Rodrigues
        a1, _a2 = alpha_from_k((float(k[0]), float(k[1]), float(k[2])), a1)
    return a1 - alpha1


def _on_branch(a2: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """alpha2 on the branch and the shift that takes the encoder's alpha1 there (module doc)."""
    a2w = np.mod(a2 + math.pi, TWO_PI) - math.pi  # [-pi, pi)
    flip = np.abs(a2w) > math.pi / 2.0
    # (a1, a2) and (a1 + pi, pi - a2) are one spin axis (module doc); pi - a2, wrapped, is sign(a2) pi - a2
    return np.where(flip, np.copysign(math.pi, a2w) - a2w, a2w), np.where(flip, math.pi, 0.0)


def _gap_turns(t0: float, t1: float, a1_raw0: float, d: float, shift0: float, shift1: float, a2_0: float,
               how: Unwrapping) -> float:
    """The encoder's turns across a gap from ``t0`` to ``t1``: those that match the prediction."""
    before = a1_raw0 + shift0
    if how.predictor is not None:
        expected = float(how.predictor(t1)) - float(how.predictor(t0))
    else:
        expected = free_rotation_change(before, a2_0, t1 - t0, how.earth_rate, how.base)
    # the encoder's step that matches: the branch's step less the change of shift
    want = expected - (shift1 - shift0)
    return float(np.round((want - d) / TWO_PI))


def _start_turns(t0: float, a1: float, how: Unwrapping) -> float:
    """Whole turns that put the first sample's alpha1 nearest the predictor's, or in (-pi, pi]."""
    start = float(how.predictor(t0)) if how.predictor is not None else math.remainder(a1, TWO_PI)
    return float(round((start - a1) / TWO_PI))


def onto_branch(t_s: np.ndarray, alpha1: np.ndarray, alpha2: np.ndarray,
                how: Unwrapping = Unwrapping()) -> Tuple[np.ndarray, np.ndarray]:
    """``(alpha1, alpha2)`` on the model's branch from wrapped encoder angles, rad.

    ``t_s`` increasing (any origin: the predictor is called on it).  The first
    sample's alpha1 is taken on the turn nearest the predictor's, or in [-pi, pi]
    (``math.remainder``: an angle on the seam stays where the encoder put it, +pi or -pi).
    :class:`BranchTracker` does the same one sample at a time.
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    a1_raw = np.asarray(alpha1, dtype=np.float64)
    a2 = np.asarray(alpha2, dtype=np.float64)
    if not len(t_s):
        return a1_raw.copy(), a2.copy()
    a2_out, shift = _on_branch(a2)  # alpha1 on the branch = encoder alpha1 + shift

    # The encoder's alpha1 is continuous (its ring turns): unwrap it by the nearest turn,
    # then shift it onto the branch.  Turns counted as integers, so that nothing accumulates.
    d = np.diff(a1_raw)
    turns = -np.round(d / TWO_PI)
    gaps = np.flatnonzero(np.diff(t_s) > how.gap_s)
    for i in gaps:  # the step from sample i to i + 1
        turns[i] = _gap_turns(float(t_s[i]), float(t_s[i + 1]), float(a1_raw[i]), float(d[i]), float(shift[i]),
                              float(shift[i + 1]), float(a2_out[i]), how)
    count = np.concatenate(([0.0], np.cumsum(turns)))
    a1 = a1_raw + shift + TWO_PI * count
    a1 += TWO_PI * _start_turns(float(t_s[0]), float(a1[0]), how)
    return a1, a2_out


class BranchTracker:
    """:func:`onto_branch` one sample at a time, for a live topic: the same turns, the same branch.

    Call it with each sample in increasing time; it returns that sample's ``(alpha1, alpha2)``.
    """

    def __init__(self, how: Unwrapping = Unwrapping()):
        self.how = how
        #: the last sample: t_s, encoder alpha1, its shift, alpha2 on the branch
        self._last: Optional[Tuple[float, float, float, float]] = None
        self._count = 0.0
        self._start = 0.0

    def __call__(self, t_s: float, alpha1: float, alpha2: float) -> Tuple[float, float]:
        a2_arr, shift_arr = _on_branch(np.float64(alpha2))
        a2_out, shift = float(a2_arr), float(shift_arr)
        last = self._last
        if last is not None:
            t0, a1_raw0, shift0, a2_0 = last
            d = alpha1 - a1_raw0
            if t_s - t0 > self.how.gap_s:
                self._count += _gap_turns(t0, t_s, a1_raw0, d, shift0, shift, a2_0, self.how)
            else:
                self._count += -float(np.round(d / TWO_PI))
        a1 = alpha1 + shift + TWO_PI * self._count
        if last is None:
            self._start = _start_turns(t_s, a1, self.how)
        self._last = (t_s, alpha1, shift, a2_out)
        return a1 + TWO_PI * self._start, a2_out
