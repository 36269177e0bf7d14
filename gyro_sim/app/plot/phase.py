"""The gyrocompass on (alpha, beta), seed 002 Figs. 4 and 5: trajectories, equilibria, separatrices."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence, Tuple

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from gyro_sim.errors import ParamsError
from gyro_sim.model.gyrocompass import CompassParams, CompassRhs, compass_params
from gyro_sim.params import resolve
from gyro_sim.theory.compass_equilibria import (
    Equilibrium,
    angular_distance,
    equilibria,
    separatrix_alpha,
    wrap_angle,
)
from gyro_sim.theory.compass_phase import saddle_separatrices, time_scales, trajectory

from .bag import (
    analyse_run,
)
from .common import (
    _FIELD_COLOUR,
    _compass_description,
    _figure,
    _num,
    _PathLike,
    _save,
)


# -- the gyrocompass phase portrait ------------------------------------------------
def _wrapped_deg(path: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Degrees with alpha wrapped to (-180, 180]; NaN breaks the line where it wraps."""
    a = np.degrees(np.array([wrap_angle(x) for x in path[:, 0]]))
    b = np.degrees(path[:, 1])
    jumps = np.flatnonzero(np.abs(np.diff(a)) > 180.0)
    return np.insert(a, jumps + 1, np.nan), np.insert(b, jumps + 1, np.nan)


#: Field starts: every 30 deg of azimuth on the horizon, then rows above and below it.
#: (Odd multiples of 15 deg: none on the equator's separatrices at +-arccos(-k / Gamma w)
#: for the scenarios' k = 0.5 Gamma w.)
_FIELD_ALPHAS = np.radians(np.arange(-165.0, 180.0, 30.0))
_FIELD_ROWS = (-0.8, -0.45, 0.45, 0.8)


def _beta_extent_deg(horizon: Sequence[np.ndarray]) -> float:
    """Half-height of the window in beta: what starts on the horizon reach, with a margin.

    A compass with a short period (k >> Gamma w') keeps beta within a few
    degrees while alpha swings through +-180 (alpha' ~ (k / Gamma) tan(beta),
    eq. 3): drawn on +-90 deg its portrait would be flat lines.
    """
    reach = max((float(np.max(np.abs(path[:, 1]))) for path in horizon), default=0.0)
    extent = 1.25 * math.degrees(reach)
    if extent >= 60.0:
        return 90.0
    ticks = np.array([0.5, 1.0, 2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 45.0, 60.0])
    return float(ticks[np.searchsorted(ticks, max(extent, 0.5))])


def _draw_equilibria(ax: Axes, eqs: Sequence[Equilibrium]) -> None:
    style = {"stable": ("o", "k", "k"), "unstable": ("o", "k", "white"), "saddle": ("X", "k", "#ffb300"),
             "centre": ("D", "k", "white")}
    for kind, (marker, edge, face) in style.items():
        pts = []
        for e in eqs:
            if e.kind != kind:
                continue
            a = e.alpha_deg
            pts.append((a, e.beta_deg))
            if abs(abs(a) - 180.0) < 1e-6:
                pts.append((-a, e.beta_deg))  # +180 and -180 are one point (seed 002, Fig. 5)
        if not pts:
            continue
        xs, ys = zip(*pts)
        (line,) = ax.plot(xs, ys, marker, ms=11, mec=edge, mfc=face, mew=1.6, zorder=8, linestyle="none",
                          clip_on=False, label=f"{kind} equilibrium")
        line.set_gid(f"equilibria_{kind}")
    for e in eqs:
        if e.name != "other":
            ax.annotate(e.name, (e.alpha_deg, e.beta_deg), xytext=(8, 8), textcoords="offset points",
                        fontsize=9, zorder=9, bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))


def _draw_separatrices(ax: Axes, p: CompassParams, eqs: Sequence[Equilibrium], dt: float, t_max: float) -> None:
    a_sep = separatrix_alpha(p)
    if a_sep is not None:
        # seed 002, end of the article: the great circles alpha = +-arccos(-k / Gamma w)
        a = math.degrees(a_sep)
        for sign in (1.0, -1.0):
            line = ax.axvline(sign * a, color="k", lw=3.0, zorder=6,
                              label=f"separatrices α = ±arccos(−k/Γω) = ±{a:.2f}°" if sign > 0 else None)
            line.set_gid("separatrix")
        for lo, hi in ((-180.0, -a), (a, 180.0)):
            ax.axvspan(lo, hi, facecolor="#f3ede4", edgecolor="0.75", hatch="/", lw=0.0, zorder=0,
                       label="south basin (hatched in seed 002, Fig. 4)" if lo < 0 else None)
        return
    for i, path in enumerate(saddle_separatrices(p, eqs, dt)):
        xs, ys = _wrapped_deg(path)
        (line,) = ax.plot(xs, ys, color="k", lw=3.0, zorder=6,
                          label="separatrices (saddles' stable manifolds)" if i == 0 else None)
        line.set_gid("separatrix")


def _arrow(ax: Axes, xs: np.ndarray, ys: np.ndarray, colour: str) -> None:
    """An arrowhead a short way along a trajectory: the direction of time."""
    n = len(xs)
    for i in range(min(n - 2, max(1, n // 6)), n - 1):
        if np.isfinite(xs[i:i + 2]).all() and np.hypot(xs[i + 1] - xs[i], ys[i + 1] - ys[i]) > 0.5:
            ax.annotate("", xy=(xs[i + 1], ys[i + 1]), xytext=(xs[i], ys[i]),
                        arrowprops=dict(arrowstyle="-|>", color=colour, lw=1.0, mutation_scale=11), zorder=4)
            return


def plot_phase(values: Mapping[str, Any], out: Optional[_PathLike] = None,
               bag_dir: Optional[_PathLike] = None) -> Figure:
    """Seed 002's phase portrait on (alpha, beta), degrees; written to ``out`` (PNG) if given.

    A field of trajectories of equations (3) (the model's RK8 integration),
    the configured start's trajectory highlighted, the equilibria of (4) by
    kind, the separatrices, and with ``bag_dir`` the recorded trajectory.
    """
    values = resolve(dict(values))
    if values["model"] != "gyrocompass":
        raise ParamsError(f"the phase portrait is of the gyrocompass (model gyrocompass), "
                          f"not model {values['model']!r}")
    p = compass_params(values)
    recorded = None
    if bag_dir is not None:
        _summary, trace = analyse_run(bag_dir, model="gyrocompass")
        recorded = np.asarray(trace.positions, dtype=float)
    eqs = equilibria(p)
    rhs = CompassRhs(p)
    dt, t_max = time_scales(p, eqs)
    stable = [e for e in eqs if e.stable]

    def captured(a: float, b: float) -> bool:
        return any(angular_distance(a, b, e.alpha, e.beta) < math.radians(0.5) for e in stable)

    fig = _figure(9.0, 6.0)
    ax = fig.add_subplot()
    horizon = [trajectory(rhs, a, 0.0, dt, t_max, captured) for a in _FIELD_ALPHAS]
    beta_lim = _beta_extent_deg(horizon)
    rows = [trajectory(rhs, a, math.radians(f * beta_lim), dt, t_max, captured)
            for f in _FIELD_ROWS for a in _FIELD_ALPHAS]
    for i, path in enumerate(horizon + rows):
        xs, ys = _wrapped_deg(path)
        (line,) = ax.plot(xs, ys, color=_FIELD_COLOUR, lw=0.9, zorder=3,
                          label="trajectories of eq. (3)" if i == 0 else None)
        line.set_gid("trajectory")
        ax.plot(xs[:1], ys[:1], ".", color=_FIELD_COLOUR, ms=3, zorder=3)
        _arrow(ax, xs, ys, _FIELD_COLOUR)
    a0, b0 = math.radians(values["alpha0_deg"]), math.radians(values["beta0_deg"])
    xs, ys = _wrapped_deg(trajectory(rhs, a0, b0, dt, t_max, captured))
    (line,) = ax.plot(xs, ys, color="C1", lw=2.2, zorder=7,
                      label=f"configured start ({_num(values['alpha0_deg'])}°, {_num(values['beta0_deg'])}°)")
    line.set_gid("start_trajectory")
    ax.plot(xs[:1], ys[:1], "s", color="C1", ms=7, zorder=7)
    _arrow(ax, xs, ys, "C1")
    if recorded is not None:
        bx, by = _wrapped_deg(recorded)
        (line,) = ax.plot(bx, by, color="C2", lw=1.6, ls="--", zorder=7, label=f"recorded: {Path(bag_dir).name}")
        line.set_gid("bag_trajectory")
    _draw_separatrices(ax, p, eqs, dt, t_max)
    _draw_equilibria(ax, eqs)
    ax.set_xlim(-180.0, 180.0)
    ax.set_ylim(-beta_lim, beta_lim)
    ax.set_xticks(np.arange(-180, 181, 30))
    if beta_lim == 90.0:
        ax.set_yticks(np.arange(-90, 91, 30))
    ax.set_xlabel("azimuth α of the outer ring, deg (0 = north, positive towards west)")
    ax.set_ylabel("elevation β of the spin axis, deg")
    ax.grid(True, color="0.88", zorder=0)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, fontsize=8.5, framealpha=0.95)
    ax.set_title(f"Gyrocompass phase portrait (seed 002, Fig. 5): {_compass_description(values, p)}", fontsize=10)
    _save(fig, out)
    return fig
