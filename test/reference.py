"""Reference numbers the tests compare against, each written once, with where it comes from.

Full-model cycles (:data:`CYCLES`): the stable closed orbit of the full
alpha equations of seed 000 (Gubarenko & Kuzmenko 1993), found as the
fixed point of the return map on the section sigma = const by
``gyro_sim.theory.exact.cycles`` at Moscow, phi = 55.8 deg; mean rho over
one period of the orbit, the period in tau and the map's multiplier
(< 1: stable).  They were computed once and written down so that the
tests compare against numbers, not against the code under test;
test_exact.py checks them against an independent integration (solve_ivp
with event location) to the digits given here.

First order: the averaged equation of seed 000, its zero mu* of (6.2)
(rho* = arccos mu*) and the seed's figures, Fig. 1 (polar base) and
Fig. 2 (equatorial base), to the three digits the figures can be read to.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, Union

#: Moscow, the latitude of the seed's figures and of every moscow_* scenario.
MOSCOW_LATITUDE_DEG = 55.8


@dataclass(frozen=True)
class Cycle:
    """One scenario's stable cycle: first order and full model (degrees, tau)."""

    scenario: str
    torques: Dict[str, Union[str, float]] = field(hash=False)
    first_order_rho_deg: float
    mean_rho_deg: float
    period_tau: float
    multiplier: float

    @property
    def first_order_gap_deg(self) -> float:
        """How far first order is off the full model's cycle."""
        return self.first_order_rho_deg - self.mean_rho_deg


MOSCOW_STABLE = Cycle("moscow_stable", dict(base="polar", m21=0.1, m22=0.1), 38.181, 38.347, 6.2976, 0.774)
MOSCOW_REALISTIC = Cycle("moscow_realistic", dict(base="polar", m21=0.01, m22=0.01), 38.181, 38.183, 6.2833, 0.975)
#: the body torque mc2 drops out of first order (rho* unchanged) but not of the full model
MOSCOW_BODY_TORQUE = Cycle("moscow_body_torque", dict(base="polar", m21=0.1, m22=0.1, mc2=-0.03),
                           38.181, 33.149, 6.2965, 0.831)
#: Fig. 2 curve 4; first order 36.792 = arccos 0.801 (the seed's 36.87 is arccos of the rounded 0.8)
EQUATORIAL_FIG2_4 = Cycle("equatorial_fig2_4", dict(base="equatorial", m21=0.1, m22=-0.1, mc1=-0.1),
                          36.792, 36.386, 6.3520, 0.540)

CYCLES = (MOSCOW_STABLE, MOSCOW_REALISTIC, MOSCOW_BODY_TORQUE, EQUATORIAL_FIG2_4)

#: Fig. 1, m21 = m22 = 0.1: the stable zero mu* = m21 sin phi / (m22 (3 sin^2 phi - 1)) of (6.2);
#: with m21 = -m22 = 0.1 the same zero with the sign turned, unstable
FIG1_MU = 0.786
#: Fig. 1's unstable cycle for m21 = -m22 = 0.1: arccos(-0.786)
FIG1_UNSTABLE_RHO_DEG = 141.8
#: Fig. 2's zeros |mu|: curve 3 has unstable -0.801 and stable -0.180; curve 4 unstable 0.180, stable 0.801
FIG2_OUTER_MU = 0.801
FIG2_INNER_MU = 0.180


def vector_rhs_floats(params):
    """The vector form on the sphere in Earth coordinates (gyro_sim.model.esg.vector_rhs_numpy's
    equations: ``dk/dtau = -u x k + m_drift + m_body``, no gimbal angles, no charts) in plain
    floats: the tests' reference integrations call it a million times, where numpy's per-call
    cost on three-vectors made it the slowest part of the quick tier."""
    import math

    from gyro_sim.model.esg import U_XI, mat_t_vec

    ux, uy, uz = U_XI
    hx, hy, hz = params.h_xi
    ex, ey, ez = mat_t_vec(params.matrix, (1.0, 0.0, 0.0))
    m11, m12, m21, m22, mc1, mc2 = (params.m11, params.m12, params.m21, params.m22, params.mc1, params.mc2)
    body = bool(mc1 or mc2)

    def rhs(_tau, k):
        kx, ky, kz = float(k[0]), float(k[1]), float(k[2])
        c = hx * kx + hy * ky + hz * kz
        ax, ay, az = hy * kz - hz * ky, hz * kx - hx * kz, hx * ky - hy * kx  # h x k
        f1, f2 = m11 - 2.0 * m12 * c, m21 - 2.0 * m22 * c
        dx = f1 * ax + f2 * (ky * az - kz * ay) - (uy * kz - uz * ky)
        dy = f1 * ay + f2 * (kz * ax - kx * az) - (uz * kx - ux * kz)
        dz = f1 * az + f2 * (kx * ay - ky * ax) - (ux * ky - uy * kx)
        if body:
            bx, by, bz = ky * ez - kz * ey, kz * ex - kx * ez, kx * ey - ky * ex  # k x e1
            n = math.sqrt(bx * bx + by * by + bz * bz)
            bx, by, bz = bx / n, by / n, bz / n  # x2
            dx += mc1 * (by * kz - bz * ky) + mc2 * bx
            dy += mc1 * (bz * kx - bx * kz) + mc2 * by
            dz += mc1 * (bx * ky - by * kx) + mc2 * bz
        return [dx, dy, dz]

    return rhs
