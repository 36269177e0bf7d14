"""gyro_sweep's maps: a 2-D grid (existence, rho*, gap, multiplier, with eq. 6.3) or a Monte Carlo histogram."""

from __future__ import annotations

import math
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure

from gyro_sim.campaign.store import read_results
from gyro_sim.errors import GyroSimError
from gyro_sim.theory.first_order import existence_ratio

from .common import (
    _figure,
    _PathLike,
    _save,
)

# -- gyro_sweep's maps -----------------------------------------------------------------
QUANTILES = (0.05, 0.5, 0.95)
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
