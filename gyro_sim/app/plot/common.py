"""gyro_plot's shared pieces: figure set-up and saving, descriptions, time axes, constants."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING, Any, Dict, Mapping, Optional, Tuple, Union

import numpy as np

from gyro_monitor.verdict import LEVEL_NAMES
from gyro_sim.errors import GyroSimError, ParamsError
from gyro_sim.model.esg import TORQUE_NAMES
from gyro_sim.model.gyrocompass import CompassParams
from gyro_sim.theory.compass_equilibria import (
    critical_period_s,
    period_north_s,
)

if TYPE_CHECKING:  # matplotlib and Pillow load when a figure is made (_figure, _save), not with the
    # package: a gyro_plot that refuses its input or prints its help has no use for them
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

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
#: ``gyro_plot sweep``: the figure's name in the campaign's directory unless -o names one
SWEEP_FIGURE = "sweep.png"

_LEVEL_COLOURS = {0: "#1a7f37", 1: "#b35900", 2: "#c62828"}
_EXACT_COLOUR = "#c62828"
_DATA_COLOUR = "#6a1b9a"
_FIT_COLOUR = "#00897b"
_FIELD_COLOUR = "#4f8fc7"


# -- common pieces -----------------------------------------------------------
def _figure(width: float, height: float) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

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
    from PIL import Image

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
