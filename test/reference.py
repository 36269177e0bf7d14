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
