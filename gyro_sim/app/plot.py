"""``gyro_plot``: the project's figures as PNG (matplotlib, Agg backend, no display).

Subcommands::

    gyro_plot fmu   [--scenario NAME | --params FILE] -o OUT.png   f(mu) with its cycles
    gyro_plot fig1  -o OUT.png                                      seed 000, Fig. 1 (polar base)
    gyro_plot fig2  -o OUT.png                                      seed 000, Fig. 2 (equatorial, 4 curves)
    gyro_plot bag   DIR -o OUT.png                                  rho(t) of a recording vs the theory
    gyro_plot phase [--scenario NAME | --params FILE] [--bag DIR] -o OUT.png
                                                                    gyrocompass phase portrait (seed 002)
    gyro_plot sweep DIR [-o OUT.png]                                maps of a gyro_sweep campaign
    gyro_plot docs  [-d DIR] [--bag DIR]                            the README's figures

The README's figures (``docs/figures/fig1.png``, ``fig2.png``,
``moscow_stable_rho.png``, ``gyrocompass_phase.png``) are regenerated from
the repository root by one command::

    gyro_plot docs          # = python -m gyro_sim.app.plot docs -d docs/figures --bag bags/moscow_stable

(``python -m gyro_sim.app.plot ...`` runs the checkout's code; the ``gyro_plot``
console script runs the installed package.)

What is drawn:

* f(mu) (seed 000, eq. 5.1 on a polar base or without body torques, 7.7 on
  an equatorial one, the numerical average of ``u . w`` on a custom base):
  first-order cycles, the zeros of f (6.1), filled if stable (``df/dmu < 0``,
  6.4), open if not; the full model's closed orbits (fixed points of the
  return map on sigma = 0, :mod:`gyro_sim.theory.exact`) as ticks at their
  section mu, filled/open the same way.
* A bag: the offline monitor (:func:`gyro_sim.app.monitor.analyse_bag`) over the
  recording.  Gyroscope: the instantaneous cone angle rho(t), the estimator's
  per-revolution means (cut at the section, not at fixed 2 pi windows), the
  first-order, exact and data-only predictions and the verdict.
  Gyrocompass: alpha(t), beta(t) and the distance to the attractor.
* The gyrocompass on (alpha, beta) (seed 002, Figs. 4, 5): trajectories of
  equations (3) integrated with the model, the equilibria of (4) by kind
  (linearisation (11)), the separatrices -- at the equator the great
  circles ``alpha = +-arccos(-k / Gamma w)`` with the south basin hatched,
  elsewhere the saddles' stable manifolds, integrated backwards in time.

Time on the x axes is in sidereal days (``2 pi / earth_rate``: one revolution
of the gyroscope's phase sigma), with hours on the top axis.

The plot functions return the :class:`matplotlib.figure.Figure`; each artist
that shows a number carries a ``gid`` (e.g. ``first_order_stable``) so that
tests and notebooks can read the drawn data back.
"""

from __future__ import annotations

import argparse
import math
import sys
import textwrap
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure
from matplotlib.transforms import offset_copy
from PIL import Image

from gyro_monitor.verdict import LEVEL_NAMES
from gyro_sim.campaign.store import read_results
from gyro_sim.cli import ArgumentParser, add_scenario_args, run, scenario_values
from gyro_sim.errors import GyroSimError, ParamsError
from gyro_sim.model.esg import TORQUE_NAMES
from gyro_sim.model.gyrocompass import CompassParams, CompassRhs, compass_params
from gyro_sim.model.stepper import esg_params
from gyro_sim.params import resolve
from gyro_sim.theory import ExactCycle, FirstOrderCycle, exact, first_order
from gyro_sim.theory.compass_phase import saddle_separatrices, time_scales, trajectory
from gyro_sim.theory.first_order import existence_ratio
from gyro_sim.theory.gyrocompass import (
    Equilibrium,
    angular_distance,
    critical_period_s,
    equilibria,
    period_north_s,
    separatrix_alpha,
    wrap_angle,
)

__all__ = [
    "main",
    "plot_fmu",
    "plot_seed_figure",
    "plot_bag",
    "plot_phase",
    "plot_sweep",
    "grid_maps",
    "boundary_m22",
    "QUANTILES",
    "quantile_interval",
    "write_docs_figures",
    "SEED_FIGURES",
    "DOCS_FIGURES",
    "DPI",
]

PROG = "gyro_plot"
#: Resolution of every PNG: ~900 x 600 px figures stay well below 200 kB.
DPI = 110
_PathLike = Union[str, Path]

#: Seed 000's figures: (title, base, curves as (label, torques)), phi = 55.8 deg (Moscow).
#: Fig. 1 after eq. (6.4); Fig. 2 after eq. (7.7), curves numbered as in the seed.
SEED_FIGURES: Dict[int, Tuple[str, str, Tuple[Tuple[str, Dict[str, float]], ...]]] = {
    1: ("Seed 000, Fig. 1: f(μ) of eq. (5.1), polar base", "polar", (
        ("1: m21 = m22 = 0.1", {"m21": 0.1, "m22": 0.1}),
        ("2: m21 = −m22 = 0.1", {"m21": 0.1, "m22": -0.1}),
    )),
    2: ("Seed 000, Fig. 2: f(μ) of eq. (7.7), equatorial base", "equatorial", (
        ("1: m21 = m22 = mc1 = 0.1", {"m21": 0.1, "m22": 0.1, "mc1": 0.1}),
        ("2: m21 = −m22 = mc1 = 0.1", {"m21": 0.1, "m22": -0.1, "mc1": 0.1}),
        ("3: m21 = m22 = −mc1 = 0.1", {"m21": 0.1, "m22": 0.1, "mc1": -0.1}),
        ("4: m21 = −m22 = −mc1 = 0.1", {"m21": 0.1, "m22": -0.1, "mc1": -0.1}),
    )),
}
_SEED_LATITUDE_DEG = 55.8

#: ``gyro_plot docs``: file name -> what it shows.
DOCS_FIGURES = {
    "fig1.png": "seed 000, Fig. 1",
    "fig2.png": "seed 000, Fig. 2",
    "moscow_stable_rho.png": "rho(t) of the example bag bags/moscow_stable",
    "gyrocompass_phase.png": "phase portrait of scenario gyrocompass_equator_17h (seed 002, Fig. 5), "
                             "with the recorded run bags/gyrocompass_equator_17h if present",
}
DOCS_BAG = Path("bags/moscow_stable")
DOCS_PHASE_SCENARIO = "gyrocompass_equator_17h"
#: overlaid on the docs' phase portrait when present (the same scenario, recorded)
DOCS_PHASE_BAG = Path("bags/gyrocompass_equator_17h")

_LEVEL_COLOURS = {0: "#1a7f37", 1: "#b35900", 2: "#c62828"}
_EXACT_COLOUR = "#c62828"
_DATA_COLOUR = "#6a1b9a"
_FIT_COLOUR = "#00897b"
_FIELD_COLOUR = "#4f8fc7"


# -- common pieces -----------------------------------------------------------
def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _check_output(out: _PathLike) -> Path:
    """``out`` as a path a PNG can be written to (checked before any work is done)."""
    path = Path(out)
    if path.suffix.lower() != ".png":
        raise ParamsError(f"{path}: the output must be a .png file")
    if not path.parent.is_dir():
        raise GyroSimError(f"{path}: cannot write the figure: no such directory {str(path.parent)!r}")
    return path


def _save(fig: Figure, out: Optional[_PathLike]) -> None:
    if out is None:
        return
    path = _check_output(out)
    # Line art needs far fewer than 2^24 colours: a 128-colour palette
    # (no dithering, which would only add noise) makes the PNGs 3-4 times
    # smaller with no visible change; Pillow comes with matplotlib.
    fig.canvas.draw()
    image = Image.fromarray(np.asarray(fig.canvas.buffer_rgba())).convert("RGB")
    image = image.quantize(colors=128, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    try:
        image.save(path, format="PNG", optimize=True, dpi=(DPI, DPI))
    except OSError as exc:
        raise GyroSimError(f"{path}: cannot write the figure: {exc.strerror or exc}") from None


def _num(x: float, spec: str = "g") -> str:
    """``x`` formatted with ``spec``, with a typographic minus as on the tick labels."""
    return format(x, spec).replace("-", "\u2212")


def _esg_description(values: Mapping[str, Any]) -> str:
    """``polar base, φ = 55.8°, m21 = 0.1, m22 = 0.1``: the parameters that shape f and the run."""
    parts = [f"{values['base']} base"]
    if values["base"] == "custom":
        parts[0] += " (rpy " + ", ".join(_num(v) for v in values["base_rpy_deg"]) + "°)"
    parts.append(f"φ = {_num(values['latitude_deg'])}°")
    torques = [f"{n} = {_num(values[n])}" for n in TORQUE_NAMES if values[n] != 0.0]
    parts.append(", ".join(torques) if torques else "no torques")
    return ", ".join(parts)


def _compass_description(values: Mapping[str, Any], p: CompassParams) -> str:
    gw = p.gamma * p.earth_rate
    t = period_north_s(p)
    text = (f"φ = {_num(p.latitude_deg)}°, k = {p.k / gw:.3g} Γω, h = {p.h / gw:.3g} Γω, "
            f"T = {_hours(t)}")
    crit = critical_period_s(p)
    if math.isfinite(crit):
        text += f" {'>' if t > crit else '<'} T' = {_hours(crit)}"
    return text


def _hours(t_s: float) -> str:
    if not math.isfinite(t_s):
        return "∞"
    return f"{t_s / 3600.0:.2f} h"


def _time_axes(ax: Axes, earth_rate: float) -> None:
    """x in sidereal days (one revolution of sigma), hours on the top axis."""
    day_h = 2.0 * math.pi / earth_rate / 3600.0
    ax.set_xlabel("t, sidereal days (= revolutions)")
    top = ax.secondary_xaxis("top", functions=(lambda d: d * day_h, lambda h: h / day_h))
    top.set_xlabel("t, hours")


def _verdict_text(summary: Mapping[str, Any], width: int) -> str:
    level = summary.get("level")
    head = f"verdict {summary.get('verdict', '?')}"
    if level in LEVEL_NAMES:
        head += f" ({LEVEL_NAMES[level]})"
    return textwrap.fill(f"{head}: {summary.get('message', '')}", width)


# -- f(mu) -------------------------------------------------------------------
def _mu_grid(params: Any) -> np.ndarray:
    # Uniform in rho: f carries (1 - mu^2) and sqrt(1 - mu^2), which are
    # steepest near the poles.  A custom base averages numerically (256
    # nodes a point), so it gets fewer points.
    n = 801 if first_order.closed_form_applies(params) else 181
    return np.cos(np.linspace(math.pi, 0.0, n))


def _cycle_markers(ax: Axes, cycles: Sequence[FirstOrderCycle], colour: str, gid: str) -> None:
    """Zeros of f on the axis: filled = stable (df/dmu < 0), open = unstable (seed 000, 6.4)."""
    for stable in (True, False):
        mus = [c.mu for c in cycles if c.stable == stable]
        if not mus:
            continue
        (line,) = ax.plot(mus, [0.0] * len(mus), "o", ms=9, mec=colour, mew=1.8,
                          mfc=colour if stable else "white", zorder=5, linestyle="none")
        line.set_gid(f"{gid}_{'stable' if stable else 'unstable'}")


def _exact_markers(ax: Axes, cycles: Sequence[ExactCycle]) -> None:
    """The full model's cycles as ticks across the axis at their section mu."""
    for stable in (True, False):
        mus = [c.section_mu for c in cycles if c.stable == stable]
        if not mus:
            continue
        # offset upwards in points (the data stay at y = 0): at eps = 0.1 the
        # full model's cycle is a few 1e-3 in mu from the first-order one
        (line,) = ax.plot(mus, [0.0] * len(mus), "v", ms=8, mec=_EXACT_COLOUR, mew=1.4,
                          mfc=_EXACT_COLOUR if stable else "white", zorder=6, linestyle="none",
                          transform=offset_copy(ax.transData, fig=ax.figure, y=11, units="points"))
        line.set_gid(f"exact_{'stable' if stable else 'unstable'}")


def _mu_axes(ax: Axes) -> None:
    ax.axhline(0.0, color="0.3", lw=0.8, zorder=1)
    ax.set_xlim(-1.0, 1.0)
    ax.set_xlabel("μ = cos ρ")
    ax.set_ylabel("f(μ) = dμ/dτ, first order")
    ax.grid(True, color="0.9")
    top = ax.secondary_xaxis("top", functions=(lambda mu: np.degrees(np.arccos(np.clip(mu, -1.0, 1.0))),
                                               lambda rho: np.cos(np.radians(rho))))
    top.set_xticks([180, 150, 120, 90, 60, 30, 0])
    top.set_xlabel("cone angle ρ, deg")


def _legend_handles(ax: Axes, colour: str, with_exact: bool) -> None:
    """Proxy entries explaining the marker code once, whatever the curves."""
    kw = dict(linestyle="none", mew=1.8)
    ax.plot([], [], "o", ms=8, mec=colour, mfc=colour, label="stable cycle (first order)", **kw)
    ax.plot([], [], "o", ms=8, mec=colour, mfc="white", label="unstable cycle (first order)", **kw)
    if with_exact:
        ax.plot([], [], "v", ms=8, mec=_EXACT_COLOUR, mfc=_EXACT_COLOUR,
                label="full model's cycle: μ where it crosses σ = 0 (open: unstable)", **kw)


def _mu_figure(legend_rows: int, text_rows: int) -> Tuple[Figure, Axes, Axes, Optional[Axes]]:
    """A figure with the f(mu) axes and, below, panels for the legend and the numbers.

    Inside the axes a legend would hide a curve or a cycle marker.
    """
    heights = [5.0, 0.21 * legend_rows] + ([0.15 * text_rows] if text_rows else [])  # inches
    fig = _figure(8.0, sum(heights) + 0.1)
    axes = fig.subplots(len(heights), 1, height_ratios=heights)
    for extra in axes[1:]:
        extra.axis("off")
    return fig, axes[0], axes[1], (axes[2] if text_rows else None)


def _legend_below(ax: Axes, info: Axes, ncol: int) -> None:
    handles, labels = ax.get_legend_handles_labels()
    info.legend(handles, labels, loc="upper left", ncol=ncol, fontsize=8.5, frameon=False,
                borderaxespad=0.0, columnspacing=2.0)


def plot_fmu(values: Mapping[str, Any], out: Optional[_PathLike] = None, with_exact: bool = True) -> Figure:
    """f(mu) of one gyroscope configuration with its cycles; written to ``out`` (PNG) if given.

    ``values``: simulator parameters (defaults fill the rest, as
    :func:`gyro_sim.params.resolve`).  First-order cycles (seed 000, eqs.
    6.1, 6.4) are circles on the axis, the full model's (``with_exact``)
    diamonds at their section mu; a table lists both with rho.
    """
    values = resolve(dict(values))
    if values["model"] != "esg":
        raise ParamsError(f"f(mu) is defined for the gyroscope (model esg), not model {values['model']!r}")
    params = esg_params(values)
    mu = _mu_grid(params)
    fo = first_order.cycles(params)
    ex = exact.cycles(params) if with_exact else []
    text_rows = max(1, len(fo)) + (max(1, len(ex)) if with_exact else 0)
    fig, ax, info, table = _mu_figure(2, text_rows)
    (curve,) = ax.plot(mu, first_order.f(params, mu), color="C0", lw=2.0,
                       label="f(μ), eq. " + ("(7.7)" if values["base"] == "equatorial" else "(5.1)"))
    curve.set_gid("f")
    _cycle_markers(ax, fo, "C0", "first_order")
    _exact_markers(ax, ex)
    _legend_handles(ax, "C0", with_exact)
    _mu_axes(ax)
    ax.set_title(f"f(μ): {_esg_description(values)}", fontsize=11)
    rows = [f"first order:  μ = {_num(c.mu, '+.4f')}, ρ = {c.rho_deg:7.3f}°, "
            f"{'stable' if c.stable else 'unstable'} (df/dμ = {_num(c.slope, '+.4f')})"
            for c in fo] or ["first order:  no cycle in (−1, 1)"]
    if with_exact:
        rows += [f"full model:   μ = {_num(c.section_mu, '+.4f')} at σ = 0, mean ρ = {c.mean_rho_deg:7.3f}°, "
                 f"{'stable' if c.stable else 'unstable'} (multiplier {c.multiplier:.3f})"
                 for c in ex] or ["full model:   no closed orbit"]
    _legend_below(ax, info, ncol=2)
    assert table is not None
    table.text(0.0, 1.0, "\n".join(rows), transform=table.transAxes, ha="left", va="top", fontsize=8,
               family="monospace")
    _save(fig, out)
    return fig


def _label_positions(curves: Sequence[np.ndarray], mu: np.ndarray) -> List[int]:
    """For each curve, the grid index (|mu| < 0.9) where it is farthest from all the others."""
    inside = np.flatnonzero(np.abs(mu) < 0.9)
    out = []
    for i, y in enumerate(curves):
        others = [c for j, c in enumerate(curves) if j != i]
        if not others:
            out.append(int(inside[np.argmax(np.abs(y[inside]))]))
            continue
        gap = np.min(np.abs(np.array(others)[:, inside] - y[inside]), axis=0)
        out.append(int(inside[np.argmax(gap)]))
    return out


def plot_seed_figure(n: int, out: Optional[_PathLike] = None) -> Figure:
    """Seed 000's Fig. ``n`` (1 or 2): every curve of f(mu) with its cycles, x = mu in [-1, 1].

    Fig. 1: polar base, Moscow, m21 = m22 = 0.1 (stable cycle mu ~ 0.786) and
    m21 = -m22 = 0.1 (unstable, mu ~ -0.786).  Fig. 2: equatorial base, the
    four curves of (7.7) numbered as in the seed; 1 and 2 have no cycle, 3
    and 4 one stable and one unstable each (docs/model.md has the roots).
    """
    if n not in SEED_FIGURES:
        raise ParamsError(f"seed 000 has figures {', '.join(map(str, SEED_FIGURES))} of f(mu), not {n!r}")
    title, base, specs = SEED_FIGURES[n]
    fig, ax, info, _ = _mu_figure(len(specs) + 2, 0)
    mu = np.cos(np.linspace(math.pi, 0.0, 801))
    ys = []
    for i, (label, torques) in enumerate(specs):
        values = resolve({"latitude_deg": _SEED_LATITUDE_DEG, "base": base, "m21": 0.0, "m22": 0.0, **torques})
        params = esg_params(values)
        y = first_order.f(params, mu)
        ys.append(y)
        colour = f"C{i}"
        cycles = first_order.cycles(params)
        if cycles:
            label += "   cycles: " + ", ".join(f"μ = {_num(c.mu, '+.3f')} ({'s' if c.stable else 'uns'}table)"
                                         for c in cycles)
        else:
            label += "   no cycle"
        (curve,) = ax.plot(mu, y, color=colour, lw=2.0, label=label)
        curve.set_gid(f"curve{i + 1}")
        _cycle_markers(ax, cycles, colour, f"curve{i + 1}")
    for i, k in enumerate(_label_positions(ys, mu)):
        # the seed labels its curves by number next to them
        ax.annotate(str(i + 1), (mu[k], ys[i][k]), xytext=(0, 7), textcoords="offset points", ha="center",
                    fontsize=12, fontweight="bold", color=f"C{i}")
    _legend_handles(ax, "0.2", with_exact=False)
    _mu_axes(ax)
    ax.set_title(f"{title}, φ = {_num(_SEED_LATITUDE_DEG)}° (Moscow)", fontsize=11)
    _legend_below(ax, info, ncol=1)
    _save(fig, out)
    return fig


# -- a recorded run ------------------------------------------------------------
class _Trace:
    """What :func:`analyse_bag` shows the observer: every sample, and the estimator at the end."""

    def __init__(self) -> None:
        self.t_ns: List[int] = []
        self.positions: List[Tuple[float, ...]] = []
        self.instantaneous_deg: List[float] = []
        self.estimator: Any = None
        self.bag: Optional[Path] = None

    def __call__(self, t_ns: int, positions: Tuple[float, ...], est: Any) -> None:
        self.t_ns.append(t_ns)
        self.positions.append(tuple(positions))
        self.instantaneous_deg.append(est.instantaneous_deg())
        self.estimator = est

    def days(self, earth_rate: float) -> np.ndarray:
        return np.asarray(self.t_ns, dtype=float) * 1e-9 * earth_rate / (2.0 * math.pi)


def _analyse(bag_dir: _PathLike) -> Tuple[Dict[str, Any], _Trace]:
    from gyro_sim.app.monitor import analyse_bag  # the offline monitor: one bag analysis for every front end

    trace = _Trace()
    trace.bag = Path(bag_dir)
    summary = analyse_bag(Path(bag_dir), observe=trace)
    if trace.estimator is None:
        raise GyroSimError(f"{bag_dir}: no gimbal sample the monitor could use")
    return summary, trace


def _hline(ax: Axes, y: Optional[float], gid: str, label: str, **kw: Any) -> None:
    if y is None or not math.isfinite(y):
        return
    line = ax.axhline(y, label=f"{label} {y:.3f}°", **kw)
    line.set_gid(gid)


def _esg_predictions(ax: Axes, summary: Mapping[str, Any], values: Mapping[str, Any]) -> None:
    pred = summary.get("predicted") or {}
    for c in (pred.get("first_order") or {}).get("cycles", []):
        _hline(ax, c["rho_deg"], f"first_order_{'stable' if c['stable'] else 'unstable'}",
               f"first-order {'stable' if c['stable'] else 'unstable'} cycle ρ*", color="0.25", lw=1.4,
               ls="--" if c["stable"] else ":")
    for c in (pred.get("exact") or {}).get("cycles", []):
        _hline(ax, c["mean_rho_deg"], f"exact_{'stable' if c['stable'] else 'unstable'}",
               f"full model's {'stable' if c['stable'] else 'unstable'} cycle, mean ρ", color=_EXACT_COLOUR,
               lw=1.4, ls="-" if c["stable"] else ":")
    data = summary.get("data_only") or {}
    _hline(ax, data.get("mean_rho_deg"), "data_only", "data only (revolution map)", color=_DATA_COLOUR,
           lw=1.2, ls=(0, (6, 4)), zorder=3)
    _band(ax, data.get("mean_rho_ci95_deg"), "data_only_band", "data only, 95%", _DATA_COLOUR)
    fit = summary.get("fitted_cycle") or {}
    if fit.get("status") == "ok":
        _hline(ax, fit.get("mean_rho_deg"), "fitted", "fitted cycle (full model)", color=_FIT_COLOUR, lw=1.2,
               zorder=3)
        _band(ax, fit.get("ci95_deg"), "fitted_band", "fitted cycle, 95%", _FIT_COLOUR)


def _band(ax: Axes, interval: Optional[Sequence[float]], gid: str, label: str, colour: str) -> None:
    """A 95% interval as a band across the plot (drawn at least a hair wide, so that it shows)."""
    if not interval or any(v is None or not math.isfinite(v) for v in interval):
        return
    lo, hi = float(interval[0]), float(interval[1])
    band = ax.axhspan(lo, hi, color=colour, alpha=0.25, lw=0.0, zorder=2,
                      label=f"{label} [{lo:.3f}, {hi:.3f}]°")
    band.set_gid(gid)


def _truth_rho_deg(bag_dir: _PathLike, values: Mapping[str, Any]) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """(t_ns, rho deg) of the bag's noise-free truth (/gyro/gimbal_truth), if it was recorded."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from gyro_sim.model.esg import base_matrix, k_from_alpha, mat_t_vec
    from gyro_sim.recording.reader import open_bag
    from gyro_sim.stamps import stamp_ns
    from gyro_sim.topics import GIMBAL_TRUTH

    with open_bag(Path(bag_dir), salvage=True) as bag:
        if GIMBAL_TRUTH.name not in bag.topics:
            return None
        s = base_matrix(values["base"], values["base_rpy_deg"])
        t_ns, rho = [], []
        for m in bag.messages([GIMBAL_TRUTH.name]):
            msg = deserialize_message(m.data, JointState)
            k = mat_t_vec(s, k_from_alpha(msg.position[0], msg.position[1]))
            t_ns.append(stamp_ns(msg.header.stamp))
            rho.append(math.degrees(math.atan2(math.hypot(k[0], k[1]), k[2])))
    return np.asarray(t_ns, dtype=float), np.asarray(rho)


def _revolution_means(ax: Axes, history: Sequence[Any], earth_rate: float) -> None:
    """Per-revolution means as steps over each revolution, dots at the middle."""
    revs = [r for r in history if r.mean_rho_deg is not None]
    if not revs:
        return
    day_s = 2.0 * math.pi / earth_rate
    x0 = np.array([r.start_s for r in revs]) / day_s
    x1 = np.array([r.end_s for r in revs]) / day_s
    y = np.array([r.mean_rho_deg for r in revs])
    steps = ax.hlines(y, x0, x1, color="C1", lw=2.2, zorder=4)
    steps.set_gid("revolution_steps")
    (dots,) = ax.plot(0.5 * (x0 + x1), y, "o", color="C1", ms=3.5, zorder=5, linestyle="none",
                      label="mean ρ per revolution (monitor)")
    dots.set_gid("revolution_means")


def _plot_esg_bag(fig: Figure, summary: Mapping[str, Any], trace: _Trace, name: str) -> None:
    est = trace.estimator
    values = est.values
    rate = float(values["earth_rate"])
    t = trace.days(rate)
    rho = np.asarray(trace.instantaneous_deg)
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    (line,) = top.plot(t, rho, color="C0", lw=0.8, label="ρ(t), instantaneous")
    line.set_gid("rho")
    truth = _truth_rho_deg(trace.bag, values) if trace.bag is not None else None
    if truth is not None:
        (tline,) = top.plot(truth[0] * 1e-9 * rate / (2.0 * math.pi), truth[1], color="k", lw=0.6,
                            label="ρ(t) of the truth (/gyro/gimbal_truth)", zorder=6)
        tline.set_gid("truth")
    for ax in (top, bottom):
        _revolution_means(ax, est.history, rate)
        _esg_predictions(ax, summary, values)
        ax.grid(True, color="0.9")
        ax.set_ylabel("cone angle ρ, deg")
    top.legend(loc="best", fontsize=8, framealpha=0.9)
    _time_axes(top, rate)
    top.set_xlabel("")
    bottom.set_xlabel("t, sidereal days (= revolutions)")
    # The lower panel zooms on the means: the gap between first order and
    # the full model (docs/model.md, "Beyond first order") is tenths of a degree, far below
    # the wobble of rho within a revolution.
    means = [r.mean_rho_deg for r in est.history if r.mean_rho_deg is not None]
    targets = [v for v in (est.verdict().values.get(k) for k in ("first_order_rho_deg", "exact_rho_deg"))
               if isinstance(v, float) and math.isfinite(v)]
    if means or targets:
        tail = means[len(means) // 3:] if len(means) > 3 else means
        lo, hi = min(tail + targets), max(tail + targets)
        pad = max(0.05, 0.25 * (hi - lo))
        bottom.set_ylim(lo - pad, hi + pad)
        bottom.set_title("zoom on the per-revolution means", fontsize=9, loc="left")
    fig.suptitle(f"{name}: gyroscope, {_esg_description(values)}, ρ0 = {_num(values['rho0_deg'])}°\n"
                 f"{_verdict_text(summary, 110)}", fontsize=10,
                 color=_LEVEL_COLOURS.get(summary.get("level"), "black"))


def _unwrap_near(target: float, data: np.ndarray) -> float:
    """``target + 2 pi n`` closest to the last of ``data`` (alpha is reported continuous)."""
    return target + 2.0 * math.pi * round((data[-1] - target) / (2.0 * math.pi))


def _plot_compass_bag(fig: Figure, summary: Mapping[str, Any], trace: _Trace, name: str) -> None:
    est = trace.estimator
    values = est.values
    p = est.params
    rate = p.earth_rate
    t = trace.days(rate)
    pos = np.asarray(trace.positions, dtype=float)
    axes = fig.subplots(3, 1, sharex=True)
    att = est.attractor
    for ax, col, symbol, label, gid in ((axes[0], 0, "α", "azimuth α, deg", "alpha"),
                                        (axes[1], 1, "β", "elevation β, deg", "beta")):
        (line,) = ax.plot(t, np.degrees(pos[:, col]), color="C0", lw=1.2, label=f"recorded {symbol}(t)")
        line.set_gid(gid)
        ax.set_ylabel(label)
        if att is not None:
            target = _unwrap_near(att.alpha, pos[:, 0]) if col == 0 else att.beta
            ref = ax.axhline(math.degrees(target), color=_EXACT_COLOUR, lw=1.2, ls="--",
                             label=f"attractor: {att.name} ({att.alpha_deg:.3f}°, {att.beta_deg:.3f}°)")
            ref.set_gid(f"attractor_{gid}")
        ax.grid(True, color="0.9")
    axes[0].legend(loc="best", fontsize=8)
    dist = np.asarray(trace.instantaneous_deg, dtype=float)
    (line,) = axes[2].semilogy(t, np.where(dist > 0.0, dist, np.nan), color="C2", lw=1.2)
    line.set_gid("distance")
    tol = axes[2].axhline(est.tolerance_deg, color="0.3", ls=":", lw=1.2, label=f"tolerance {est.tolerance_deg:g}°")
    tol.set_gid("tolerance")
    axes[2].set_ylabel("distance to\nattractor, deg")
    axes[2].legend(loc="best", fontsize=8)
    axes[2].grid(True, color="0.9", which="both")
    _time_axes(axes[0], rate)
    axes[0].set_xlabel("")
    axes[2].set_xlabel("t, sidereal days")
    fig.suptitle(f"{name}: gyrocompass, {_compass_description(values, p)}, start "
                 f"({_num(values['alpha0_deg'])}°, {_num(values['beta0_deg'])}°)\n"
                 f"{_verdict_text(summary, 110)}", fontsize=10,
                 color=_LEVEL_COLOURS.get(summary.get("level"), "black"))


def plot_bag(bag_dir: _PathLike, out: Optional[_PathLike] = None,
             summary: Optional[Mapping[str, Any]] = None) -> Figure:
    """The figure of a recorded run; written to ``out`` (PNG) if given.

    The bag is analysed by the offline monitor (:func:`gyro_sim.app.monitor.analyse_bag`),
    which also yields every sample.  ``summary``, if given (``gyro_stack``'s
    live result), is the verdict shown in the title; otherwise the offline one.
    Gyroscope: rho(t), per-revolution means, predictions; gyrocompass:
    alpha(t), beta(t), distance to the attractor.
    """
    offline, trace = _analyse(bag_dir)
    shown = dict(offline)
    if summary is not None:
        shown.update({k: summary[k] for k in ("verdict", "level", "message") if k in summary})
    name = Path(bag_dir).name
    fig = _figure(9.0, 6.6)
    if trace.estimator.values.get("model") == "gyrocompass":
        _plot_compass_bag(fig, shown, trace, name)
    else:
        _plot_esg_bag(fig, shown, trace, name)
    _save(fig, out)
    return fig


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
        _summary, trace = _analyse(bag_dir)
        if trace.estimator.values.get("model") != "gyrocompass":
            raise ParamsError(f"{bag_dir}: a bag of model {trace.estimator.values.get('model')!r}, "
                              "not of the gyrocompass")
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


# -- gyro_sweep's maps -----------------------------------------------------------------
QUANTILES = (0.05, 0.5, 0.95)
#: default figure beside the results
SWEEP_FIGURE = "sweep.png"
_CYCLE_LABELS = ("no cycle", "unstable only", "stable")
_CYCLE_COLOURS = ("#d9d9d9", "#ef8a62", "#67a9cf")
_VERDICTS = ("CONVERGED", "DIVERGING", "NO_CYCLE", "POLAR_FOCUS", "GIMBAL_LOCK", "CONVERGING", "WAITING")


def _column(table: Any, name: str) -> List[Any]:
    return table.column(name).to_pylist() if name in table.column_names else [None] * table.num_rows


def boundary_m22(m21: np.ndarray, latitude_deg: float) -> Tuple[np.ndarray, np.ndarray]:
    """The two lines of seed (6.3)'s boundary, ``m22 = +ratio m21`` and ``m22 = -ratio m21``."""
    r = existence_ratio(latitude_deg)
    return r * m21, -r * m21


def _single(table: Any, name: str) -> Optional[Any]:
    vals = set(_column(table, name))
    return vals.pop() if len(vals) == 1 else None


def _eq63_applies(table: Any) -> bool:
    if _single(table, "params.base") == "polar":
        return True
    return _single(table, "params.mc1") == 0.0 and _single(table, "params.mc2") == 0.0


def grid_maps(table: Any, x: Mapping[str, Any], y: Mapping[str, Any]) -> Dict[str, np.ndarray]:
    """The 2-D arrays a grid map draws, indexed [y, x] in the axes' value order."""
    xs, ys = list(x["values"]), list(y["values"])
    xi = {v: i for i, v in enumerate(xs)}
    yi = {v: i for i, v in enumerate(ys)}
    shape = (len(ys), len(xs))
    out = {k: np.full(shape, np.nan) for k in ("cycles", "rho_star", "gap", "multiplier", "verdict", "rho_sim")}
    px, py = _column(table, f"params.{x['name']}"), _column(table, f"params.{y['name']}")
    exists, stable = _column(table, "summary.cycle_exists"), _column(table, "summary.stable_cycle")
    rho, gap, mult = (_column(table, f"summary.{k}") for k in ("rho_star_deg", "gap_deg", "multiplier"))
    verdict, rho_sim = _column(table, "sim.verdict"), _column(table, "sim.rho_mean_deg")
    status = _column(table, "status")
    for k in range(table.num_rows):
        i, j = yi.get(py[k]), xi.get(px[k])
        if i is None or j is None:
            continue
        if exists[k] is not None:
            out["cycles"][i, j] = 2 if stable[k] else (1 if exists[k] else 0)
        for key, col in (("rho_star", rho), ("gap", gap), ("multiplier", mult), ("rho_sim", rho_sim)):
            if col[k] is not None:
                out[key][i, j] = col[k]
        if verdict[k] in _VERDICTS and status[k] == "ok":
            out["verdict"][i, j] = _VERDICTS.index(verdict[k])
    return out


def _edges(values: Sequence[float]) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def _draw_boundary(ax: Axes, x: Mapping[str, Any], y: Mapping[str, Any], latitude: float) -> None:
    """Seed (6.3)'s boundary in whichever orientation the axes have."""
    if x["name"] == "m21":
        m21 = np.linspace(min(x["values"]), max(x["values"]), 200)
        for k, m22 in enumerate(boundary_m22(m21, latitude)):
            ax.plot(m21, m22, color="k", lw=1.4, ls="--", gid="eq63_boundary",
                    label="seed (6.3) boundary" if k == 0 else None)
    else:
        m21 = np.linspace(min(y["values"]), max(y["values"]), 200)
        for k, m22 in enumerate(boundary_m22(m21, latitude)):
            ax.plot(m22, m21, color="k", lw=1.4, ls="--", gid="eq63_boundary",
                    label="seed (6.3) boundary" if k == 0 else None)
    ax.set_xlim(_edges(x["values"])[[0, -1]])
    ax.set_ylim(_edges(y["values"])[[0, -1]])


def _map(fig: Figure, ax: Axes, x: Mapping[str, Any], y: Mapping[str, Any], data: np.ndarray, title: str,
         gid: str, label: str, cmap: Any = "viridis", norm: Any = None, ticks: Optional[Sequence[str]] = None) -> None:
    mesh = ax.pcolormesh(_edges(x["values"]), _edges(y["values"]), np.ma.masked_invalid(data), cmap=cmap,
                         norm=norm, shading="flat", gid=gid)
    bar = fig.colorbar(mesh, ax=ax, label=label)
    if ticks is not None:
        bar.set_ticks(range(len(ticks)))
        bar.set_ticklabels(ticks)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel(x["name"])
    ax.set_ylabel(y["name"])


def _plot_grid(fig: Figure, table: Any, x: Mapping[str, Any], y: Mapping[str, Any], mode: str) -> None:
    maps = grid_maps(table, x, y)
    boundary = {x["name"], y["name"]} == {"m21", "m22"} and _eq63_applies(table)
    latitude = _single(table, "params.latitude_deg")
    axs = fig.subplots(2, 2)
    cat = ListedColormap(_CYCLE_COLOURS)
    if mode == "sim":
        names = _VERDICTS
        vcmap = ListedColormap(["#1a7f37", "#c62828", "#9e9e9e", "#6a1b9a", "#b35900", "#fdd835", "#ffffff"])
        _map(fig, axs[0, 0], x, y, maps["verdict"], "monitor's verdict", "verdict", "", vcmap,
             BoundaryNorm(np.arange(-0.5, len(names)), len(names)), names)
        _map(fig, axs[0, 1], x, y, maps["rho_sim"], "measured mean ρ, deg", "rho_sim", "deg")
        for ax in axs[1]:
            ax.set_visible(False)
    else:
        _map(fig, axs[0, 0], x, y, maps["cycles"], "full model's closed orbits", "cycles", "", cat,
             BoundaryNorm([-0.5, 0.5, 1.5, 2.5], 3), _CYCLE_LABELS)
        _map(fig, axs[0, 1], x, y, maps["rho_star"], "stable cycle: exact mean ρ*, deg", "rho_star", "deg")
        _map(fig, axs[1, 0], x, y, maps["gap"], "exact − first-order ρ*, deg", "gap", "deg", "coolwarm")
        _map(fig, axs[1, 1], x, y, maps["multiplier"], "multiplier P′(μ*)", "multiplier", "")
    if boundary and latitude is not None:
        for ax in axs.flat:
            if ax.get_visible():
                _draw_boundary(ax, x, y, latitude)
        axs[0, 0].legend(loc="lower left", fontsize=8, framealpha=0.9)


def _rho_values(table: Any, mode: str) -> Tuple[np.ndarray, str]:
    if mode in ("theory", "both"):
        vals = [v for v in _column(table, "summary.rho_star_deg") if v is not None]
        return np.asarray(vals, dtype=float), "exact mean ρ* of the stable cycle, deg"
    vals = [r for r, c in zip(_column(table, "sim.rho_mean_deg"), _column(table, "sim.converged"))
            if c and r is not None]
    return np.asarray(vals, dtype=float), "measured mean ρ of the converged runs, deg"


def quantile_interval(values: Sequence[float], q: float, confidence: float = 0.95
                      ) -> Tuple[Optional[float], Optional[float]]:
    """A distribution-free interval for the ``q`` quantile of the population the sample
    ``values`` was drawn from: order statistics ``x_(r) <= xi_q <= x_(s)`` with
    ``r = F^-1(a/2)`` and ``s = F^-1(1 - a/2) + 1`` of Binomial(n, q), which cover it with
    probability >= ``confidence``.  None for a side the sample is too small to bound."""
    from scipy.stats import binom

    x = np.sort(np.asarray(values, dtype=float))
    n = len(x)
    a = 1.0 - confidence
    r = int(binom.ppf(a / 2.0, n, q))
    s = int(binom.ppf(1.0 - a / 2.0, n, q)) + 1
    return (float(x[r - 1]) if r >= 1 else None), (float(x[s - 1]) if s <= n else None)


def _plot_monte_carlo(fig: Figure, table: Any, meta: Mapping[str, Any]) -> None:
    ax = fig.subplots()
    rho, label = _rho_values(table, meta["mode"])
    n = table.num_rows
    if rho.size == 0:
        raise GyroSimError("no point of this campaign has a stable cycle: nothing to draw")
    ax.hist(rho, bins=max(5, min(60, int(math.sqrt(rho.size)) * 2)), color="#67a9cf", edgecolor="white",
            gid="rho_histogram")
    qs = np.quantile(rho, QUANTILES)
    for q, v in zip(QUANTILES, qs):
        lo, hi = quantile_interval(rho, q)
        pct = int(round(q * 100))
        ci = f"[{'−∞' if lo is None else f'{lo:.2f}'}, {'∞' if hi is None else f'{hi:.2f}'}]"
        ax.axvline(v, color="k", ls="--" if q != 0.5 else "-", lw=1.2, gid=f"quantile_{pct}",
                   label=f"{pct} %: {v:.3f}° (95 % CI {ci})")
        ax.axvspan(rho.min() if lo is None else lo, rho.max() if hi is None else hi, color="0.5", alpha=0.12,
                   gid=f"quantile_{pct}_ci")
    random = ", ".join(f"{a['name']} ~ {a['kind']}({a['args'][0]:g}, {a['args'][1]:g})"
                       for a in meta["axes"] if a["kind"] in ("uniform", "normal"))
    ax.set_title(f"Monte Carlo: {random}; {rho.size} of {n} points with a stable cycle (seed {meta.get('seed')})",
                 fontsize=10)
    ax.set_xlabel(label)
    ax.set_ylabel("points")
    ax.legend(fontsize=8.5)


def _plot_line(fig: Figure, table: Any, x: Mapping[str, Any], mode: str) -> None:
    ax = fig.subplots()
    px = np.asarray(_column(table, f"params.{x['name']}"), dtype=float)
    order = np.argsort(px)
    if mode == "sim":
        series = (("sim.rho_mean_deg", "measured mean ρ", "rho_sim"),)
    else:
        series = (("summary.rho_star_deg", "exact mean ρ*", "rho_star"),
                  ("summary.rho_star_first_order_deg", "first-order ρ*", "rho_star_first_order"))
    for col, label, gid in series:
        y = np.asarray([np.nan if v is None else v for v in _column(table, col)], dtype=float)
        ax.plot(px[order], y[order], marker="o", ms=3, label=label, gid=gid)
    ax.set_xlabel(x["name"])
    ax.set_ylabel("ρ, deg")
    ax.legend()


def plot_sweep(directory: _PathLike, out: Optional[_PathLike] = None) -> Figure:
    """The maps of the campaign in ``directory`` (see the module); written to ``out`` if given."""
    table, meta = read_results(directory)
    if not meta:
        raise GyroSimError(f"{directory}: the results table has no campaign description (not from gyro_sweep)")
    axes = meta["axes"]
    grid = [a for a in axes if a["kind"] not in ("uniform", "normal") and len(a["values"]) > 1]
    random = [a for a in axes if a["kind"] in ("uniform", "normal")]
    mode = meta["mode"]
    if random:
        fig = _figure(8.0, 5.0)
        _plot_monte_carlo(fig, table, meta)
    elif len(grid) == 2:
        fig = _figure(11.0, 8.5)
        _plot_grid(fig, table, grid[0], grid[1], mode)
        fig.suptitle(f"{table.num_rows} points, {mode}", fontsize=10)
    elif len(grid) == 1:
        fig = _figure(8.0, 5.0)
        _plot_line(fig, table, grid[0], mode)
    else:
        raise GyroSimError(f"{directory}: maps need one or two grid axes with several values, or random axes; "
                           f"this campaign has {len(grid)} grid axes")
    _save(fig, out)
    return fig


# -- the README's figures ----------------------------------------------------------
def write_docs_figures(directory: _PathLike = Path("docs/figures"), bag_dir: _PathLike = DOCS_BAG) -> List[Path]:
    """Every figure of :data:`DOCS_FIGURES` into ``directory``; returns the paths written."""
    from gyro_sim.params import load_params_file
    from gyro_sim.resources import scenario_file

    directory = Path(directory)
    if not Path(bag_dir).exists():
        raise GyroSimError(f"{bag_dir}: no such bag; record it first (gyro_stack --scenario moscow_stable) "
                           "or name another with --bag")
    directory.mkdir(parents=True, exist_ok=True)
    out = [directory / name for name in DOCS_FIGURES]
    plot_seed_figure(1, out[0])
    plot_seed_figure(2, out[1])
    plot_bag(bag_dir, out[2])
    phase_bag = DOCS_PHASE_BAG if (DOCS_PHASE_BAG / "metadata.yaml").is_file() else None
    plot_phase(load_params_file(scenario_file(DOCS_PHASE_SCENARIO)), out[3], bag_dir=phase_bag)
    return out


# -- the command line --------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog=PROG, description="Figures (PNG) of the gyroscopes' theory and of recorded runs.",
                            epilog="README figures: gyro_plot docs (from the repository root)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=ArgumentParser)

    def output(p: argparse.ArgumentParser) -> None:
        p.add_argument("-o", "--output", metavar="OUT.png", type=Path, required=True, help="the PNG to write")

    p = sub.add_parser("fmu", help="f(mu) of one configuration with its cycles (seed 000, eqs. 5.1/7.7)")
    add_scenario_args(p, default="moscow_stable")
    p.add_argument("--no-exact", action="store_true", help="skip the full model's cycles (the return-map search)")
    output(p)
    for n in SEED_FIGURES:
        p = sub.add_parser(f"fig{n}", help=f"{SEED_FIGURES[n][0]} (all curves)")
        output(p)
    p = sub.add_parser("bag", help="rho(t) of a recorded run against the theory (gyrocompass: alpha, beta)")
    p.add_argument("bag", metavar="DIR", type=Path, help="a bag directory")
    output(p)
    p = sub.add_parser("phase", help="gyrocompass phase portrait on (alpha, beta) (seed 002, Figs. 4, 5)")
    add_scenario_args(p, default=DOCS_PHASE_SCENARIO)
    p.add_argument("--bag", metavar="DIR", type=Path, default=None, help="overlay a recorded gyrocompass run")
    output(p)
    p = sub.add_parser("sweep", help="maps of a gyro_sweep campaign: cycles, rho*, gap over a 2-D grid "
                                      "with seed (6.3)'s boundary; Monte Carlo: the distribution of rho*")
    p.add_argument("directory", metavar="DIR", type=Path, help="a gyro_sweep results directory")
    p.add_argument("-o", "--output", metavar="OUT.png", type=Path, default=None,
                   help=f"the PNG to write (default: DIR/{SWEEP_FIGURE})")
    p = sub.add_parser("docs", help="the README's figures: " + ", ".join(DOCS_FIGURES))
    p.add_argument("-d", "--directory", metavar="DIR", type=Path, default=Path("docs/figures"),
                   help="where to write them (default: docs/figures)")
    p.add_argument("--bag", metavar="DIR", type=Path, default=DOCS_BAG,
                   help=f"the gyroscope bag to draw (default: {DOCS_BAG})")
    return parser


def main(argv: Optional[Sequence[str]] = None) -> None:
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))

    def body() -> None:
        if args.command == "sweep" and args.output is None:
            args.output = args.directory / SWEEP_FIGURE
        if args.command != "docs":
            _check_output(args.output)
        if args.command == "fmu":
            plot_fmu(scenario_values(args), args.output, with_exact=not args.no_exact)
        elif args.command.startswith("fig"):
            plot_seed_figure(int(args.command[3:]), args.output)
        elif args.command == "bag":
            plot_bag(args.bag, args.output)
        elif args.command == "sweep":
            plot_sweep(args.directory, args.output)
        elif args.command == "phase":
            plot_phase(scenario_values(args), args.output, bag_dir=args.bag)
        else:
            for path in write_docs_figures(args.directory, args.bag):
                print(path)
            return
        print(args.output)

    run(PROG, body)


if __name__ == "__main__":
    main()
