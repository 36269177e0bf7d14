"""f(mu) of seed 000 (eqs. 5.1, 7.7) with its first-order and exact cycles, and the seed's Figs. 1 and 2."""

from __future__ import annotations

import math
from typing import Any, List, Mapping, Optional, Sequence, Tuple

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.transforms import offset_copy

from gyro_sim.errors import ParamsError
from gyro_sim.model.stepper import esg_params
from gyro_sim.params import resolve
from gyro_sim.theory import ExactCycle, FirstOrderCycle, exact, first_order

from .common import (
    _EXACT_COLOUR,
    _SEED_LATITUDE_DEG,
    SEED_FIGURES,
    _esg_description,
    _figure,
    _num,
    _PathLike,
    _save,
)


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
