"""The non-contact (electrostatic) gyroscope in a two-axis gimbal.

Seed 000 (Gubarenko & Kuzmenko, 1993), eqs. (2.1), (4.1)-(4.2), (7.1)-(7.4);
vector form and conventions in docs/model.md section 1.  Everything here is dimensionless: time is
``tau = U t`` and torques are divided by ``H U``.

Frames (all vectors are 3-tuples of floats):

* xi   -- Earth frame at the test site: xi3 along Earth's rotation ``u``,
  xi1 in the meridian plane pointing away from Earth's axis.
* zeta -- base of the gimbal (zeta1 = outer-ring axis); ``k_zeta = S k_xi``.
* x    -- platform: x2 = inner-ring axis, x3 = k (the spin axis).

The hot path (:class:`EsgRhs`) is written with scalar ``math`` on purpose:
for a 2- or 3-component state, numpy's per-call overhead costs more than
the arithmetic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence, Tuple

Vec3 = Tuple[float, float, float]
Mat3 = Tuple[Vec3, Vec3, Vec3]

__all__ = [
    "TORQUE_NAMES",
    "spin_rate_array_fn",
    "EsgParams",
    "EsgRhs",
    "BASES",
    "base_matrix",
    "rpy_matrix",
    "k_from_rho_sigma",
    "rho_sigma_from_k",
    "gimbal_axis",
    "k_from_alpha",
    "alpha_from_k",
    "vector_rhs_numpy",
    "mat_vec",
    "mat_t_vec",
]

BASES = ("polar", "equatorial", "custom")
#: The drift torques (seed 000, eq. 4.2) and the body torques (eq. 7.2), in the order the seed writes them.
TORQUE_NAMES = ("m11", "m12", "m21", "m22", "mc1", "mc2")

_IDENTITY: Mat3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
# Seed 000, section 7, scheme 2: s31 = -s22 = 1, u_zeta = (1, 0, 0).
_EQUATORIAL: Mat3 = ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0))


def rpy_matrix(roll_deg: float, pitch_deg: float, yaw_deg: float) -> Mat3:
    """Rotation ``S`` (``k_zeta = S k_xi``) from roll/pitch/yaw in degrees.

    The base frame zeta is the Earth frame xi turned by ``R = Rz(yaw) Ry(pitch)
    Rx(roll)`` (the REP-103 / tf2 convention, fixed axes x, y, z); a vector's
    zeta coordinates are then ``S = R^T`` times its xi coordinates.
    """
    r, p, y = (math.radians(a) for a in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rot = (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )
    return transpose(rot)


def transpose(m: Mat3) -> Mat3:
    return (
        (m[0][0], m[1][0], m[2][0]),
        (m[0][1], m[1][1], m[2][1]),
        (m[0][2], m[1][2], m[2][2]),
    )


def base_matrix(base: str, base_rpy_deg: Sequence[float] = (0.0, 0.0, 0.0)) -> Mat3:
    """``S`` with ``k_zeta = S k_xi`` for a named base scheme."""
    if base == "polar":
        return _IDENTITY
    if base == "equatorial":
        return _EQUATORIAL
    if base == "custom":
        if len(base_rpy_deg) != 3:
            raise ValueError(f"base_rpy_deg needs 3 angles (roll, pitch, yaw), got {list(base_rpy_deg)!r}")
        return rpy_matrix(*base_rpy_deg)
    raise ValueError(f"unknown base {base!r}; expected one of {', '.join(BASES)}")


def mat_vec(m: Mat3, v: Vec3) -> Vec3:
    return (
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    )


def mat_t_vec(m: Mat3, v: Vec3) -> Vec3:
    """``m^T v``: for a rotation, the inverse map."""
    return (
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    )


@dataclass(frozen=True)
class EsgParams:
    """Parameters of seed 000's model; torques dimensionless (eq. 4.2, 7.2)."""

    latitude_deg: float = 55.8
    base: str = "polar"
    base_rpy_deg: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    m11: float = 0.0
    m12: float = 0.0
    m21: float = 0.1
    m22: float = 0.1
    mc1: float = 0.0
    mc2: float = 0.0

    def __post_init__(self) -> None:
        for name in ("latitude_deg", *TORQUE_NAMES):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        if not -90.0 <= self.latitude_deg <= 90.0:
            raise ValueError(f"latitude_deg must be in [-90, 90], got {self.latitude_deg!r}")
        base_matrix(self.base, self.base_rpy_deg)  # validates base and rpy

    @property
    def matrix(self) -> Mat3:
        return base_matrix(self.base, self.base_rpy_deg)

    @property
    def h_xi(self) -> Vec3:
        """Local vertical in the Earth frame, seed 000 eq. (4.3)."""
        phi = math.radians(self.latitude_deg)
        return (math.cos(phi), 0.0, math.sin(phi))

    @property
    def epsilon(self) -> float:
        """Size of the disturbance: the largest torque coefficient."""
        return max(abs(v) for v in (self.m11, self.m12, self.m21, self.m22, self.mc1, self.mc2))


U_XI: Vec3 = (0.0, 0.0, 1.0)


def k_from_rho_sigma(rho: float, sigma: float) -> Vec3:
    """Seed 000 eq. (2.2): spin axis in xi from cone angle and phase."""
    s = math.sin(rho)
    return (s * math.cos(sigma), s * math.sin(sigma), math.cos(rho))


def rho_sigma_from_k(k_xi: Vec3) -> Tuple[float, float]:
    """Inverse of (2.2); accurate near the poles too (atan2, not acos)."""
    r = math.hypot(k_xi[0], k_xi[1])
    return math.atan2(r, k_xi[2]), math.atan2(k_xi[1], k_xi[0])


def gimbal_axis(s1: Any, c1: Any, s2: Any, c2: Any) -> Tuple[Any, Any, Any]:
    """Seed 000 eq. (7.4): ``x3 = k`` in base (zeta) coordinates from the sines and cosines of the
    gimbal angles ``alpha1, alpha2``.

    The one place of the formula: arithmetic only, so floats (the simulator's
    right-hand sides, which have the sines and cosines already) and numpy
    arrays, real or complex (the fit's complex-step copies), go through it alike.
    """
    return s2, -s1 * c2, c1 * c2


def k_from_alpha(alpha1: Any, alpha2: Any) -> Tuple[Any, Any, Any]:
    """:func:`gimbal_axis` of the gimbal angles: floats, or numpy arrays (real or complex)."""
    if isinstance(alpha1, (int, float)) and isinstance(alpha2, (int, float)):
        sin, cos = math.sin, math.cos
    else:
        import numpy as np

        sin, cos = np.sin, np.cos
    return gimbal_axis(sin(alpha1), cos(alpha1), sin(alpha2), cos(alpha2))


def alpha_from_k(k_zeta: Sequence[Any], alpha1_near: Any = 0.0) -> Tuple[Any, Any]:
    """Gimbal angles of a spin axis given in base coordinates (inverse of eq. 7.4).

    ``alpha2`` is in [-pi/2, pi/2]; ``alpha1`` is taken on the branch
    nearest ``alpha1_near`` so that a continuous motion keeps continuous
    ring angles.  At gimbal lock (k along zeta1) ``alpha1`` is undefined and
    ``alpha1_near`` is kept.  The components are floats, or real numpy arrays
    (with ``alpha1_near`` a scalar or an array of their shape).
    """
    k1, k2, k3 = k_zeta[0], k_zeta[1], k_zeta[2]
    scalar = isinstance(k1, (int, float))
    if scalar:
        atan2, rnd = math.atan2, round
        r = math.hypot(k2, k3)
    else:
        import numpy as np

        atan2, rnd = np.arctan2, np.round
        r = np.sqrt(k2 * k2 + k3 * k3)  # as the fit's Jacobian has it (cycle_fit.residuals.predict)
    alpha2 = atan2(k1, r)
    a1 = atan2(-k2, k3)
    a1 = a1 + 2.0 * math.pi * rnd((alpha1_near - a1) / (2.0 * math.pi))
    if scalar:
        return (alpha1_near, alpha2) if r == 0.0 else (a1, alpha2)
    return np.where(r == 0.0, alpha1_near, a1), alpha2


@dataclass
class EsgRhs:
    """Right-hand sides of the gyroscope in base (zeta) coordinates.

    ``spin_rate(k)`` is ``w = dk/dtau = m - u x k`` (seed 000 eq. 2.1 with
    the torques of 4.2 and 7.2); :meth:`alpha_rate` projects it on the
    gimbal axes (7.1) in a *chart*: the real gimbal (``chart = 0``) or a
    virtual one whose outer axis is the base's zeta3 (``chart = 1``), which
    the integrator uses to pass through the real gimbal's lock.
    """

    params: EsgParams
    u: Vec3 = field(init=False)
    h: Vec3 = field(init=False)

    def __post_init__(self) -> None:
        s = self.params.matrix
        self.u = mat_vec(s, U_XI)
        self.h = mat_vec(s, self.params.h_xi)

    def spin_rate_fn(self) -> Callable[[float, float, float], Vec3]:
        """``w(k) = dk/dtau`` in zeta coordinates, for a unit ``k`` in zeta coordinates.

        Returned as a closure over plain floats: this is the integrator's
        inner loop.
        """
        p = self.params
        u1, u2, u3 = self.u
        h1, h2, h3 = self.h
        m11, m12, m21, m22, mc1, mc2 = p.m11, p.m12, p.m21, p.m22, p.mc1, p.mc2
        body = bool(mc1 or mc2)
        sqrt = math.sqrt

        def spin_rate(k1: float, k2: float, k3: float) -> Vec3:
            c = h1 * k1 + h2 * k2 + h3 * k3  # cos(gamma), seed eq. (4.1)
            # e1 sin(gamma) = h x k, e2 sin(gamma) = k x (h x k): no 1/sin(gamma)
            a1, a2, a3 = h2 * k3 - h3 * k2, h3 * k1 - h1 * k3, h1 * k2 - h2 * k1
            f1 = m11 - 2.0 * m12 * c  # seed eq. (4.2)
            f2 = m21 - 2.0 * m22 * c
            w1 = f1 * a1 + f2 * (k2 * a3 - k3 * a2) - (u2 * k3 - u3 * k2)
            w2 = f1 * a2 + f2 * (k3 * a1 - k1 * a3) - (u3 * k1 - u1 * k3)
            w3 = f1 * a3 + f2 * (k1 * a2 - k2 * a1) - (u1 * k2 - u2 * k1)
            if body:
                # Body torques on the platform axes, seed eq. (7.2): x2 is the
                # inner axis, perpendicular to the outer axis zeta1 and to k;
                # x1 = x2 x k.  Both are undefined only at gimbal lock itself.
                r = sqrt(k2 * k2 + k3 * k3)  # = cos(alpha2) >= 0
                if r > 0.0:
                    w1 += mc1 * r
                    w2 += (mc2 * k3 - mc1 * k1 * k2) / r
                    w3 += (-mc2 * k2 - mc1 * k1 * k3) / r
            return w1, w2, w3

        return spin_rate

    def spin_rate(self, k1: float, k2: float, k3: float) -> Vec3:
        return self.spin_rate_fn()(k1, k2, k3)

    def alpha_rate_fn(self, chart: int = 0) -> Callable[[float, float], Tuple[float, float]]:
        """Seed eqs. (7.1)-(7.4): ``(alpha1', alpha2')`` in the given chart.

        Chart 1 coordinates are ``(k3, k1, k2)`` of zeta (a cyclic
        permutation): a gimbal whose outer axis is zeta3.
        """
        w = self.spin_rate_fn()
        sin, cos, axis = math.sin, math.cos, gimbal_axis

        def alpha_rate(alpha1: float, alpha2: float) -> Tuple[float, float]:
            s1, c1 = sin(alpha1), cos(alpha1)
            s2, c2 = sin(alpha2), cos(alpha2)
            # k = x3 (gimbal_axis); x1 = (c2, s1 s2, -c1 s2); x2 = (0, c1, s1)
            a, b, c = axis(s1, c1, s2, c2)
            if chart == 0:
                w1, w2, w3 = w(a, b, c)
            else:
                w2, w3, w1 = w(b, c, a)
            return -(w2 * c1 + w3 * s1) / c2, w1 * c2 + w2 * s1 * s2 - w3 * c1 * s2

        return alpha_rate

    def alpha_rate(self, alpha1: float, alpha2: float, chart: int = 0) -> Tuple[float, float]:
        return self.alpha_rate_fn(chart)(alpha1, alpha2)


def chart_to_zeta(k_chart: Vec3, chart: int) -> Vec3:
    """Zeta coordinates of a vector given in chart coordinates."""
    if chart == 0:
        return k_chart
    return (k_chart[1], k_chart[2], k_chart[0])


def zeta_to_chart(k_zeta: Vec3, chart: int) -> Vec3:
    if chart == 0:
        return k_zeta
    return (k_zeta[2], k_zeta[0], k_zeta[1])


def vector_rhs_numpy(params: EsgParams) -> Callable:
    """The vector form on the sphere in Earth coordinates, written with numpy.

    An independent formulation of the same model (no gimbal angles, no
    charts): ``dk/dtau = -u x k + m_drift + m_body`` with ``k`` in xi.  The
    inner gimbal axis is ``x2 = (k x e1) / |k x e1|`` for the outer-ring axis
    ``e1``; ``x1 = x2 x k``.  Used as the reference in tests and as the
    baseline in the integration benchmark.
    """
    import numpy as np

    u = np.array(U_XI)
    h = np.array(params.h_xi)
    e1 = np.array(mat_t_vec(params.matrix, (1.0, 0.0, 0.0)))
    m11, m12, m21, m22, mc1, mc2 = (params.m11, params.m12, params.m21, params.m22, params.mc1, params.mc2)

    def rhs(_tau: float, k: "np.ndarray") -> "np.ndarray":
        c = h @ k
        hk = np.cross(h, k)
        dk = (m11 - 2 * m12 * c) * hk + (m21 - 2 * m22 * c) * np.cross(k, hk) - np.cross(u, k)
        if mc1 or mc2:
            ke = np.cross(k, e1)
            x2 = ke / np.linalg.norm(ke)
            dk = dk + mc1 * np.cross(x2, k) + mc2 * x2
        return dk

    return rhs


def _cross_matrix(v: Sequence[float]) -> Any:
    """``[v]x``: ``_cross_matrix(v) @ k = v x k``."""
    import numpy as _np

    return _np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def spin_rate_array_fn(params: EsgParams, torques: Sequence[Any]) -> Callable[[Any], Any]:
    """``w(k) = dk/dtau`` in zeta coordinates for arrays of vectors ``k`` of shape ``(..., 3, M)``.

    The same equations as :meth:`gyro_sim.model.esg.EsgRhs.spin_rate_fn`
    (seed 000 eqs. 2.1, 4.2 and 7.2), written for numpy arrays, real or
    complex, with each torque of ``torques = (m11, m12, m21, m22, mc1, mc2)``
    a scalar or an ``(M,)`` array: the monitor's fit runs many copies of the
    state (the complex-step derivatives) through one call, the batched
    exact-cycle search (:mod:`gyro_sim.theory.section_map`) many parameter sets.  Only analytic
    operations are used, so that complex steps differentiate it exactly.
    The body torques are skipped when both are zero (the simulator does the
    same).
    """
    import numpy as _np

    s = params.matrix
    u, h = mat_vec(s, U_XI), mat_vec(s, params.h_xi)
    h_col = _np.array(h)[:, None]
    m11, m12, m21, m22, mc1, mc2 = torques
    # f1 = m11 - 2 m12 c multiplies h x k: with both zero (the conservative torques alone, most
    # runs) neither that product nor h x k is computed
    nonconservative = bool(_np.any(m11 != 0.0) or _np.any(m12 != 0.0))
    # One product gives -u x k (rows 0-2), c = h.k (row 3) and, where f1 acts, h x k (rows 4-6).
    rows = [-_cross_matrix(u), _np.array(h)[None, :]] + ([_cross_matrix(h)] if nonconservative else [])
    linear = _np.vstack(rows)
    m12x2, m22x2 = 2.0 * m12, 2.0 * m22
    body = bool(_np.any(mc1 != 0.0) or _np.any(mc2 != 0.0))

    def w(k: _np.ndarray) -> _np.ndarray:
        g = linear @ k
        c = g[..., 3:4, :]  # cos(gamma), seed eq. (4.1), as (..., 1, M)
        f2 = m21 - m22x2 * c  # seed eq. (4.2)
        # k x (h x k) = h (k.k) - k (k.h): an identity, so the field stays tangent.
        kk = (k * k).sum(axis=-2, keepdims=True)
        out = g[..., 0:3, :] + f2 * (kk * h_col - c * k)
        if nonconservative:
            out += (m11 - m12x2 * c) * g[..., 4:7, :]
        if body:
            # Body torques on the platform axes, seed eq. (7.2): x1 = (r, -k1 k2 / r,
            # -k1 k3 / r), x2 = (0, k3 / r, -k2 / r), r = cos(alpha2).
            k1, k2, k3 = k[..., 0, :], k[..., 1, :], k[..., 2, :]
            r = _np.sqrt(k2 * k2 + k3 * k3)
            q1, q2 = mc1 * k1 / r, mc2 / r
            out[..., 0, :] += mc1 * r
            out[..., 1, :] += q2 * k3 - q1 * k2
            out[..., 2, :] -= q2 * k2 + q1 * k3
        return out

    return w
