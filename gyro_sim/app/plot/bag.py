"""A run against the theory: rho(t) (gyroscope) or alpha, beta (gyrocompass).

A recorded run is analysed by the offline monitor (:func:`plot_bag`); a live one
(``gyro_stack``) is drawn from what its own monitor saw (:func:`plot_run`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from gyro_sim.errors import GyroSimError

if TYPE_CHECKING:  # matplotlib loads with the first figure (common._figure): a bag refused loads none
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

from .common import (
    _DATA_COLOUR,
    _EXACT_COLOUR,
    _FIT_COLOUR,
    _LEVEL_COLOURS,
    _compass_description,
    _esg_description,
    _figure,
    _num,
    _PathLike,
    _save,
    _time_axes,
    _verdict_text,
)


# -- a recorded run ------------------------------------------------------------
class RunTrace:
    """What a monitor session shows its observer (``MonitorSession(observe=...)``): every
    sample it took, and the estimator at the end.  :func:`plot_bag` collects one offline;
    ``gyro_stack`` collects one from its live monitor."""

    def __init__(self) -> None:
        self.t_ns: List[int] = []
        self.positions: List[Tuple[float, ...]] = []
        self.instantaneous_deg: List[float] = []
        self.estimator: Any = None
        self.bag: Optional[Path] = None
        #: the namespace of the bag's instrument
        self.namespace = "/"

    def __call__(self, t_ns: int, positions: Tuple[float, ...], est: Any) -> None:
        self.t_ns.append(t_ns)
        self.positions.append(tuple(positions))
        self.instantaneous_deg.append(est.instantaneous_deg())
        self.estimator = est

    def days(self, earth_rate: float) -> np.ndarray:
        return np.asarray(self.t_ns, dtype=float) * 1e-9 * earth_rate / (2.0 * math.pi)


def analyse_run(bag_dir: _PathLike, model: Optional[str] = None) -> Tuple[Dict[str, Any], RunTrace]:
    """The offline monitor's summary of a bag and its :class:`RunTrace`: what :func:`plot_run` draws.
    With ``model``, a bag of another model is refused before its samples are analysed."""
    from gyro_sim.app.monitor import analyse_bag  # the offline monitor: one bag analysis for every front end

    trace = RunTrace()
    trace.bag = Path(bag_dir)
    summary = analyse_bag(Path(bag_dir), observe=trace, model=model)
    trace.namespace = summary.get("namespace", "/")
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


def _truth_rho_deg(bag_dir: _PathLike, values: Mapping[str, Any],
                   namespace: str = "/") -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """(t_ns, rho deg) of the bag's noise-free truth (gyro/gimbal_truth in ``namespace``), if it was recorded."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from gyro_sim.model.esg import base_matrix, k_from_alpha, mat_t_vec
    from gyro_sim.recording.reader import open_bag
    from gyro_sim.stamps import stamp_ns
    from gyro_sim.topics import GIMBAL_TRUTH, full_name

    truth_topic = full_name(GIMBAL_TRUTH.name, namespace)
    with open_bag(Path(bag_dir), salvage=True) as bag:
        if truth_topic not in bag.topics:
            return None
        s = base_matrix(values["base"], values["base_rpy_deg"])
        t_ns, rho = [], []
        for m in bag.messages([truth_topic]):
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


def _plot_esg_bag(fig: Figure, summary: Mapping[str, Any], trace: RunTrace, name: str) -> None:
    est = trace.estimator
    values = est.values
    rate = float(values["earth_rate"])
    t = trace.days(rate)
    rho = np.asarray(trace.instantaneous_deg)
    adev = _residual_adev(summary)
    if adev:
        grid = fig.add_gridspec(3, 1, height_ratios=(3, 2, 2), hspace=0.45)
        top = fig.add_subplot(grid[0])
        bottom = fig.add_subplot(grid[1], sharex=top)
        _adev_panel(fig.add_subplot(grid[2]), adev)
    else:
        top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    (line,) = top.plot(t, rho, color="C0", lw=0.8, label="ρ(t), instantaneous")
    line.set_gid("rho")
    truth = _truth_rho_deg(trace.bag, values, trace.namespace) if trace.bag is not None else None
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


def _residual_adev(summary: Mapping[str, Any]) -> Sequence[Mapping[str, Any]]:
    """The fitted cycle's residual Allan deviations (docs/outputs.md ``fitted_cycle.residual_adev``), or none."""
    return (summary.get("fitted_cycle") or {}).get("residual_adev") or ()


def _adev_panel(ax: Axes, adev: Sequence[Mapping[str, Any]]) -> None:
    """Log-log panel: each angle's overlapping Allan deviation of the fit's residuals with its 95% interval."""
    for i, a in enumerate(adev):
        tau = np.asarray(a["tau_s"], dtype=float)
        dev = np.asarray(a["adev_rad"], dtype=float)
        lo = np.asarray(a["ci95_low_rad"], dtype=float)
        hi = np.asarray(a["ci95_high_rad"], dtype=float)
        colour = f"C{i + 2}"
        (line,) = ax.loglog(tau, dev, "o-", color=colour, ms=3, lw=0.8,
                            label=f"α{i + 1} residuals ({a.get('sampling', '')})")
        line.set_gid(f"adev{i + 1}")
        ax.fill_between(tau, lo, hi, color=colour, alpha=0.2, lw=0)
    ax.grid(True, which="both", color="0.9")
    ax.set_xlabel("averaging time τ, s")
    ax.set_ylabel("Allan deviation, rad")
    ax.set_title("the fit's residuals: overlapping Allan deviation, 95% intervals (docs/noise.md)",
                 fontsize=9, loc="left")
    ax.legend(loc="best", fontsize=8, framealpha=0.9)


def _unwrap_near(target: float, data: np.ndarray) -> float:
    """``target + 2 pi n`` closest to the last of ``data`` (alpha is reported continuous)."""
    return target + 2.0 * math.pi * round((data[-1] - target) / (2.0 * math.pi))


def _plot_compass_bag(fig: Figure, summary: Mapping[str, Any], trace: RunTrace, name: str) -> None:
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


def plot_bag(bag_dir: _PathLike, out: Optional[_PathLike] = None) -> Figure:
    """The figure of a recorded run (:func:`plot_run`); written to ``out`` (PNG) if given.

    The bag is analysed by the offline monitor (:func:`gyro_sim.app.monitor.analyse_bag`),
    which also yields every sample.
    """
    offline, trace = analyse_run(bag_dir)
    return plot_run(offline, trace, Path(bag_dir).name, out)


def plot_run(summary: Mapping[str, Any], trace: RunTrace, name: str, out: Optional[_PathLike] = None) -> Figure:
    """The figure of a run: ``summary`` the monitor's result (docs/outputs.md), ``trace`` what
    it saw; written to ``out`` (PNG) if given.  Gyroscope: rho(t) (and the truth's, from
    ``trace.bag`` when it holds /gyro/gimbal_truth), per-revolution means, predictions, the
    residuals' Allan deviation; gyrocompass: alpha(t), beta(t), distance to the attractor.
    """
    if trace.estimator is None:
        raise GyroSimError(f"{name}: no gimbal sample the monitor could use")
    fig = _figure(9.0, 8.8 if _residual_adev(summary) else 6.6)
    if trace.estimator.values.get("model") == "gyrocompass":
        _plot_compass_bag(fig, summary, trace, name)
    else:
        _plot_esg_bag(fig, summary, trace, name)
    _save(fig, out)
    return fig
