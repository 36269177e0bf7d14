"""Theory of seed 002's gyrocompass (pure: numpy/math only).

Everything the seed derives, at any latitude, for the model in
:mod:`gyro_sim.model.gyrocompass`:

* every equilibrium, from the quartic (9) in ``u = tan(beta)``
  (:func:`quartic_coefficients`, :func:`equilibria`), each one polished on
  the equilibrium equations (4) and kept only if it satisfies them;
* its kind from the linearisation (11) (:func:`classify`);
* the seed's closed forms: north (5), south (8), the equatorial saddles and
  separatrices ``alpha = +-arccos(-k / (Gamma w))`` (after (10) and Fig. 4);
* the undamped period about north ``T`` and the critical period
  ``T' = sqrt(2) pi / w'`` above which the south equilibrium is stable;
* the end state of a start (:func:`end_state`): by the separatrices at the
  equator, by integrating the model elsewhere;
* :func:`prediction_dict` / :func:`format_prediction` for ``gyro_predict``.

Angles are radians unless the name says ``_deg``; rates are 1/s.  The
pole (``w' = 0``) has no isolated equilibria (a gyrocompass has no north
there): :func:`equilibria` returns none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from ..model.gyrocompass import (
    CompassParams,
    CompassRhs,
    compass_params,
    integrate,
    spin_axis_enu,
)

__all__ = [
    "KINDS",
    "Equilibrium",
    "EndState",
    "quartic_coefficients",
    "equilibrium_residual",
    "equilibria",
    "classify",
    "north_closed_form",
    "south_closed_form",
    "equator_saddles",
    "separatrix_alpha",
    "period_north_s",
    "critical_period_s",
    "south_can_settle",
    "angular_distance",
    "wrap_angle",
    "capture_radius",
    "end_state",
    "prediction_dict",
    "format_prediction",
]

#: ``centre`` (eigenvalues on the imaginary axis: ``h = 0``) is the one kind
#: beyond the seed's three; a non-hyperbolic point with a zero eigenvalue
#: (``k = Gamma w'`` exactly: the saddles merge into south) is ``unstable``
#: with ``hyperbolic = False``, as the seed says ("unstable for k >= Gamma w'").
KINDS = ("stable", "unstable", "saddle", "centre")

# Residual of (4), in units of Gamma w, below which a polished point is an equilibrium.
_RESIDUAL_TOL = 1e-10
# Two equilibria closer than this (rad, on the sphere) are one.
_SAME_TOL = 1e-7
# det and trace of J / w below this count as zero (non-hyperbolic).
_HYPERBOLIC_TOL = 1e-10


def wrap_angle(a: float) -> float:
    """``a`` in (-pi, pi]."""
    w = math.remainder(a, 2.0 * math.pi)
    return math.pi if w == -math.pi else w


def angular_distance(alpha1: float, beta1: float, alpha2: float, beta2: float) -> float:
    """Angle between the two spin axes, rad (atan2 form: accurate near 0 and pi)."""
    s1, s2 = spin_axis_enu(alpha1, beta1), spin_axis_enu(alpha2, beta2)
    cx = s1[1] * s2[2] - s1[2] * s2[1]
    cy = s1[2] * s2[0] - s1[0] * s2[2]
    cz = s1[0] * s2[1] - s1[1] * s2[0]
    return math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), s1[0] * s2[0] + s1[1] * s2[1] + s1[2] * s2[2])


@dataclass(frozen=True)
class Equilibrium:
    """A rest point of equations (3)."""

    #: azimuth, wrapped to (-pi, pi]
    alpha: float
    #: elevation, in (-pi/2, pi/2)
    beta: float
    #: one of :data:`KINDS`
    kind: str
    #: eigenvalues of the linearisation (11), 1/s
    eigenvalues: Tuple[complex, complex]
    hyperbolic: bool
    #: ``north``, ``south`` or ``other``
    name: str = "other"

    @property
    def alpha_deg(self) -> float:
        return math.degrees(self.alpha)

    @property
    def beta_deg(self) -> float:
        return math.degrees(self.beta)

    @property
    def stable(self) -> bool:
        return self.kind == "stable"

    @property
    def decay_rate(self) -> float:
        """``-max Re(lambda)``, 1/s: > 0 for a stable equilibrium."""
        return -max(ev.real for ev in self.eigenvalues)

    def as_dict(self) -> Dict[str, Any]:
        return {
            "name": self.name,
            "alpha_deg": self.alpha_deg,
            "beta_deg": self.beta_deg,
            "kind": self.kind,
            "hyperbolic": self.hyperbolic,
            "eigenvalues": [[ev.real, ev.imag] for ev in self.eigenvalues],
        }


# -- equilibria ------------------------------------------------------------

def _scaled(p: CompassParams) -> Tuple[float, float, float, float]:
    """``(w'/w, w''/w, k/(Gamma w), h/(Gamma w))``: the equations divided by Gamma w."""
    w = p.earth_rate
    return p.omega_h / w, p.omega_v / w, p.kappa / w, p.eta / w


def quartic_coefficients(p: CompassParams) -> Tuple[float, float, float, float, float]:
    """Seed 002 eq. (9) divided by ``(Gamma w)^2``, highest power of ``u = tan(beta)`` first::

        (k^2 + h^2 - G^2 w'^2) u^4 - 2 G w'' k u^3 + (k^2 + G^2 w''^2 - G^2 w'^2) u^2
        - 2 G w'' k u + G^2 w''^2 = 0
    """
    c, s, kk, hh = _scaled(p)
    return (kk * kk + hh * hh - c * c, -2.0 * s * kk, kk * kk + s * s - c * c, -2.0 * s * kk, s * s)


def equilibrium_residual(p: CompassParams, alpha: float, beta: float) -> Tuple[float, float]:
    """Equations (3) at rest, i.e. (4), divided by ``Gamma w``; zero at an equilibrium.

    (The first of (3) multiplied through, so that it stays finite at any beta.)
    """
    c, s, kk, hh = _scaled(p)
    return ((c * math.cos(alpha) + kk) * math.sin(beta) - s * math.cos(beta),
            c * math.sin(alpha) + hh * math.sin(beta))


def _polish(p: CompassParams, alpha: float, beta: float) -> Tuple[float, float]:
    """Newton's method on (4) with its exact Jacobian; a few steps from a quartic root suffice."""
    c, s, kk, hh = _scaled(p)
    for _ in range(30):
        r1, r2 = equilibrium_residual(p, alpha, beta)
        sa, ca, sb, cb = math.sin(alpha), math.cos(alpha), math.sin(beta), math.cos(beta)
        a11, a12 = -c * sa * sb, (c * ca + kk) * cb + s * sb
        a21, a22 = c * ca, hh * cb
        det = a11 * a22 - a12 * a21
        if det == 0.0 or not math.isfinite(det):
            break
        da = (r1 * a22 - r2 * a12) / det
        db = (a11 * r2 - a21 * r1) / det
        alpha, beta = alpha - da, beta - db
        if abs(da) + abs(db) < 1e-15:
            break
    return alpha, beta


def classify(p: CompassParams, alpha: float, beta: float) -> Tuple[str, Tuple[complex, complex], bool]:
    """Kind, eigenvalues (1/s) and hyperbolicity of the rest point ``(alpha, beta)``.

    From the Jacobian of (3) (:meth:`CompassRhs.jacobian`), whose
    characteristic polynomial is the seed's (11):
    ``det < 0`` saddle; ``det > 0`` stable / unstable by the sign of the
    trace, centre if it is zero; ``det = 0`` non-hyperbolic, reported unstable.
    """
    (j11, j12), (j21, j22) = CompassRhs(p).jacobian(alpha, beta)
    w = p.earth_rate
    tr = (j11 + j22) / w
    det = (j11 * j22 - j12 * j21) / (w * w)
    eig = np.linalg.eigvals(np.array([[j11, j12], [j21, j22]]))
    eigenvalues = (complex(eig[0]), complex(eig[1]))
    scale = 1.0 + abs(j11 / w) + abs(j12 / w) + abs(j21 / w) + abs(j22 / w)
    tol = _HYPERBOLIC_TOL * scale * scale
    if det < -tol:
        return "saddle", eigenvalues, True
    if det <= tol:
        return "unstable", eigenvalues, False
    if abs(tr) <= _HYPERBOLIC_TOL * scale:
        return "centre", eigenvalues, False
    return ("stable" if tr < 0.0 else "unstable"), eigenvalues, True


def _alpha_candidates(p: CompassParams, beta: float) -> List[float]:
    """Azimuths that go with ``beta``: the second of (4) gives sin(alpha), the first picks the branch."""
    c, _s, _kk, hh = _scaled(p)
    sin_a = max(-1.0, min(1.0, -hh * math.sin(beta) / c))
    a = math.asin(sin_a)
    return [a, math.pi - a]


def _name(eqs: List[Equilibrium]) -> List[Equilibrium]:
    """Name the equilibrium whose spin axis points most nearly north (south) ``north`` (``south``)."""
    if not eqs:
        return eqs
    northness = [math.cos(e.beta) * math.cos(e.alpha) for e in eqs]
    names = ["other"] * len(eqs)
    i_n = int(np.argmax(northness))
    i_s = int(np.argmin(northness))
    if northness[i_n] > 0.0:
        names[i_n] = "north"
    if northness[i_s] < 0.0:
        names[i_s] = "south"
    out = [Equilibrium(e.alpha, e.beta, e.kind, e.eigenvalues, e.hyperbolic, n) for e, n in zip(eqs, names)]
    order = {"north": 0, "south": 1, "other": 2}
    return sorted(out, key=lambda e: (order[e.name], e.alpha, e.beta))


def equilibria(p: CompassParams) -> List[Equilibrium]:
    """Every isolated equilibrium of (3), classified and named.

    The real roots of the quartic (9) give ``beta``; (4) gives ``alpha``.
    Each candidate is polished by Newton's method on (4) and kept only if
    its residual is below 1e-10 (in units of ``Gamma w``): squaring in the
    derivation of (9) and near-double roots make spurious candidates.
    """
    c, s, _kk, _hh = _scaled(p)
    if c <= 0.0:
        return []
    coeffs = np.array(quartic_coefficients(p))
    if np.all(np.abs(coeffs) < 1e-15):
        # equator with k = Gamma w and h = 0: alpha = pi is a line of rest
        # points; only u = 0 is isolated
        roots = np.array([0.0])
    else:
        roots = np.roots(coeffs)
    found: List[Tuple[float, float]] = []
    for u in roots:
        # near-double roots come out with imaginary parts ~ sqrt(eps);
        # polishing below decides whether they are real
        if abs(u.imag) > 1e-5 * (1.0 + abs(u)):
            continue
        beta = math.atan(u.real)
        for alpha in _alpha_candidates(p, beta):
            if max(abs(r) for r in equilibrium_residual(p, alpha, beta)) > 1e-4:
                continue
            a, b = _polish(p, alpha, beta)
            if not (math.isfinite(a) and math.isfinite(b)) or abs(b) >= math.pi / 2:
                continue
            if max(abs(r) for r in equilibrium_residual(p, a, b)) > _RESIDUAL_TOL:
                continue
            a = wrap_angle(a)
            if all(angular_distance(a, b, a2, b2) > _SAME_TOL for a2, b2 in found):
                found.append((a, b))
    eqs = []
    for a, b in found:
        kind, ev, hyp = classify(p, a, b)
        eqs.append(Equilibrium(a, b, kind, ev, hyp))
    return _name(eqs)


# -- the seed's closed forms ------------------------------------------------

def north_closed_form(p: CompassParams) -> Optional[Tuple[float, float]]:
    """Seed 002 eq. (5), the small-angle north equilibrium::

        alpha0 = -h / (Gamma w' + k) * w'' / w',   beta0 = Gamma w'' / (Gamma w' + k)

    Exact at the equator (0, 0); elsewhere first-order in ``w'' / w'``.
    ``None`` at the pole.
    """
    wh, wv = p.omega_h, p.omega_v
    if wh <= 0.0:
        return None
    d = p.gamma * wh + p.k
    return -p.h / d * wv / wh, p.gamma * wv / d


def south_closed_form(p: CompassParams) -> Optional[Tuple[float, float]]:
    """Seed 002 eq. (8), the small-angle south equilibrium, with ``alpha = pi - alpha0'``::

        alpha0' = -h / (k - Gamma w') * w'' / w',   beta0 = Gamma w'' / (k - Gamma w')

    Exact at the equator (pi, 0); ``None`` at the pole and where ``k = Gamma w'``
    (away from the equator the small-angle form has no solution there).
    """
    wh, wv = p.omega_h, p.omega_v
    if wh <= 0.0:
        return None
    d = p.k - p.gamma * wh
    if d == 0.0:
        return (math.pi, 0.0) if wv == 0.0 else None
    return wrap_angle(math.pi + p.h / d * wv / wh), p.gamma * wv / d


def separatrix_alpha(p: CompassParams) -> Optional[float]:
    """At the equator with ``k < Gamma w``: ``arccos(-k / (Gamma w))`` in (pi/2, pi].

    The lines ``alpha = +-`` this are invariant (alpha' = 0 on them, eq. (3)
    with w'' = 0) and separate the north basin ``|alpha| <`` it from the
    south basin (seed 002, end of the article, Fig. 4).  ``None`` elsewhere.
    """
    if p.latitude_deg != 0.0:
        return None
    x = p.k / (p.gamma * p.earth_rate)
    if x >= 1.0:
        return None
    return math.acos(-x)


def equator_saddles(p: CompassParams) -> List[Tuple[float, float]]:
    """The seed's saddles at the equator, after (10)::

        (arccos(-k / G w), -arcsin(sqrt(G^2 w^2 - k^2) / h)),  (-arccos(-k / G w), +arcsin(...))

    Present when ``k < Gamma w`` and ``sqrt(Gamma^2 w^2 - k^2) <= h``; else empty.
    """
    a = separatrix_alpha(p)
    if a is None:
        return []
    gw = p.gamma * p.earth_rate
    q = math.sqrt(gw * gw - p.k * p.k)
    if p.h <= 0.0 or q > p.h:
        return []
    b = math.asin(q / p.h)
    return [(a, -b), (-a, b)]


def period_north_s(p: CompassParams) -> float:
    """Undamped period about north, s (seed 002 after (7)): ``2 pi / sqrt((Gamma w' + k) w' / Gamma)``;
    inf at the pole."""
    x = (p.gamma * p.omega_h + p.k) * p.omega_h / p.gamma
    return 2.0 * math.pi / math.sqrt(x) if x > 0.0 else math.inf


def critical_period_s(p: CompassParams) -> float:
    """``T' = sqrt(2) pi / w'``, s: the period (k = Gamma w') above which south is stable; inf at the pole."""
    return math.sqrt(2.0) * math.pi / p.omega_h if p.omega_h > 0.0 else math.inf


def south_can_settle(p: CompassParams) -> bool:
    """``T > T'``, i.e. ``k < Gamma w'``: the south equilibrium (8) is stable (given ``h > 0``)."""
    return p.omega_h > 0.0 and p.k < p.gamma * p.omega_h


# -- where a start ends ---------------------------------------------------

@dataclass(frozen=True)
class EndState:
    """Where a start ends: an equilibrium's name (``north``, ``south``, ``other``),
    ``none`` (no asymptotically stable equilibrium), or ``undecided``."""

    name: str
    equilibrium: Optional[Equilibrium]
    #: ``separatrix`` (equator), ``integration`` or ``none`` (nothing is stable)
    method: str
    #: integration only: model time until captured, s
    t_s: Optional[float] = None

    def as_dict(self) -> Dict[str, Any]:
        e = self.equilibrium
        return {
            "name": self.name,
            "alpha_deg": None if e is None else e.alpha_deg,
            "beta_deg": None if e is None else e.beta_deg,
            "kind": None if e is None else e.kind,
            "method": self.method,
            "t_s": self.t_s,
        }


def capture_radius(eqs: Sequence[Equilibrium]) -> float:
    """Distance (rad) from a stable equilibrium inside which a start counts as captured:
    0.01, or a quarter of the closest pair of equilibria if that is smaller."""
    r = 0.01
    for i, a in enumerate(eqs):
        for b in eqs[i + 1:]:
            r = min(r, 0.25 * angular_distance(a.alpha, a.beta, b.alpha, b.beta))
    return r


def end_state(p: CompassParams, alpha: float, beta: float,
              eqs: Optional[Sequence[Equilibrium]] = None, max_time_s: Optional[float] = None) -> EndState:
    """The equilibrium the start ``(alpha, beta)`` settles at.

    At the equator with ``k < Gamma w`` the invariant lines
    ``alpha = +-arccos(-k / Gamma w)`` decide it (:func:`separatrix_alpha`);
    a start on a line ends at that line's saddle.  Otherwise the model is
    integrated until the state stays within :func:`capture_radius` of a
    stable equilibrium for two consecutive checks (a fifth of the fastest
    period apart), or ``max_time_s`` (default: 60 e-folding times of the
    slowest stable equilibrium plus 10 sidereal days) runs out: ``undecided``.
    """
    eqs = list(equilibria(p) if eqs is None else eqs)
    stable = [e for e in eqs if e.stable]
    if not stable:
        return EndState("none", None, "none")
    a_sep = separatrix_alpha(p)
    if a_sep is not None:
        by_name = {e.name: e for e in eqs}
        d = abs(wrap_angle(alpha)) - a_sep
        if abs(d) <= 1e-12:
            sign = 1.0 if wrap_angle(alpha) > 0.0 else -1.0
            for e in eqs:
                if abs(e.alpha - sign * a_sep) < 1e-9:
                    return EndState(e.name, e, "separatrix")
            return EndState("none", None, "separatrix")
        name = "north" if d < 0.0 else "south"
        if name in by_name and by_name[name].stable:
            return EndState(name, by_name[name], "separatrix")
    # Elsewhere integrate even when only one equilibrium is stable: a
    # rotation of the ring (alpha running on forever) can coexist with it.
    return _end_by_integration(p, alpha, beta, eqs, stable, max_time_s)


def _end_by_integration(p: CompassParams, alpha: float, beta: float, eqs: Sequence[Equilibrium],
                        stable: Sequence[Equilibrium], max_time_s: Optional[float]) -> EndState:
    fastest = max([p.earth_rate] + [abs(ev) for e in eqs for ev in e.eigenvalues])
    chunk_s = 0.2 * 2.0 * math.pi / fastest
    if max_time_s is None:
        slowest = min(e.decay_rate for e in stable)
        max_time_s = 60.0 / slowest + 10.0 * 2.0 * math.pi / p.earth_rate
    radius = capture_radius(eqs)
    rhs = CompassRhs(p)
    t = 0.0
    near: Optional[Equilibrium] = None
    while t < max_time_s:
        hit = None
        for e in stable:
            if angular_distance(alpha, beta, e.alpha, e.beta) < radius:
                hit = e
                break
        if hit is not None and hit is near:
            return EndState(hit.name, hit, "integration", t)
        near = hit
        alpha, beta, _ = integrate(rhs, alpha, beta, chunk_s)
        t += chunk_s
    return EndState("undecided", None, "integration", t)


# -- gyro_predict ---------------------------------------------------------

def _finite_or_none(x: float) -> Optional[float]:
    return x if math.isfinite(x) else None


def _angles_dict(pair: Optional[Tuple[float, float]]) -> Optional[Dict[str, float]]:
    if pair is None:
        return None
    return {"alpha_deg": math.degrees(pair[0]), "beta_deg": math.degrees(pair[1])}


def prediction_dict(values: Mapping[str, Any]) -> Dict[str, Any]:
    """JSON-ready theory for a parameter set (``gyro_sim.params.resolve`` output).

    Keys (docs/outputs.md, ``gyro_predict --json``): ``equilibria[]`` (``name``,
    ``alpha_deg``, ``beta_deg``, ``kind``, ``hyperbolic``, ``eigenvalues``
    as ``[re, im]`` in 1/s), ``period_north_s``, ``critical_period_s``
    (``null`` at the pole), ``south_can_settle`` (T > T', the seed's
    criterion), ``south_stable`` (from the classification), ``end_state`` for
    the configured start, the seed's ``closed_form`` north (5) / south (8),
    ``separatrix_alpha_deg`` (equator) and the resolved parameters.
    """
    p = compass_params(values)
    eqs = equilibria(p)
    alpha0, beta0 = math.radians(float(values["alpha0_deg"])), math.radians(float(values["beta0_deg"]))
    end = end_state(p, alpha0, beta0, eqs)
    a_sep = separatrix_alpha(p)
    return {
        "model": "gyrocompass",
        "gamma": p.gamma,
        "k": p.k,
        "h": p.h,
        "latitude_deg": p.latitude_deg,
        "earth_rate": p.earth_rate,
        "equilibria": [e.as_dict() for e in eqs],
        "period_north_s": _finite_or_none(period_north_s(p)),
        "critical_period_s": _finite_or_none(critical_period_s(p)),
        "south_can_settle": south_can_settle(p),
        # the seed's criterion T > T' is exact at the equator only; this is
        # the classification of the equilibrium actually named south
        "south_stable": any(e.name == "south" and e.stable for e in eqs),
        "closed_form": {"north": _angles_dict(north_closed_form(p)), "south": _angles_dict(south_closed_form(p))},
        "separatrix_alpha_deg": None if a_sep is None else [math.degrees(a_sep), -math.degrees(a_sep)],
        "start": {"alpha_deg": math.degrees(alpha0), "beta_deg": math.degrees(beta0)},
        "end_state": end.as_dict(),
    }


def _hours(t_s: Optional[float]) -> str:
    if t_s is None:
        return "-"
    return f"{t_s:.1f} s ({int(t_s // 3600)} h {t_s % 3600 / 60:.1f} min)"


def format_prediction(values: Mapping[str, Any]) -> str:
    """:func:`prediction_dict` as a table for people."""
    d = prediction_dict(values)
    lines = [
        "gyrocompass (seed 002)",
        f"  latitude {d['latitude_deg']:g} deg, Gamma {d['gamma']:g} N m s, k {d['k']:.6g} N m, h {d['h']:.6g} N m",
        f"  period about north T  {_hours(d['period_north_s'])}",
        f"  critical period T'    {_hours(d['critical_period_s'])}",
        f"  south can settle (T > T'): {'yes' if d['south_can_settle'] else 'no'}",
        "",
        f"  {'name':<7} {'alpha_deg':>11} {'beta_deg':>11}  kind",
    ]
    for e in d["equilibria"]:
        extra = "" if e["hyperbolic"] else " (non-hyperbolic)"
        lines.append(f"  {e['name']:<7} {e['alpha_deg']:11.5f} {e['beta_deg']:11.5f}  {e['kind']}{extra}")
    if not d["equilibria"]:
        lines.append("  (no isolated equilibrium)")
    if d["separatrix_alpha_deg"] is not None:
        lines.append(f"  separatrices: alpha = +-{d['separatrix_alpha_deg'][0]:.5f} deg")
    s, e = d["start"], d["end_state"]
    where = e["name"] if e["alpha_deg"] is None else \
        f"{e['name']} ({e['alpha_deg']:.5f}, {e['beta_deg']:.5f}) deg"
    lines.append(f"  start ({s['alpha_deg']:g}, {s['beta_deg']:g}) deg ends: {where} [by {e['method']}]")
    return "\n".join(lines)
