"""The instrument file: what a rig knows of its gyroscope, in the simulator's params file format.

A ROS 2 params file (``gyro_sim: ros__parameters:``), read and checked by
:func:`gyro_sim.params.load_params_file`: ``model`` (``esg`` only, for now),
``latitude_deg``, ``base`` (and ``base_rpy_deg``), ``earth_rate``, and the
torques ``m11 m12 m21 m22 mc1 mc2``.  A torque the file names is a nominal
value; one it does not name is unknown, even where the simulator, reading
the same file, would take its default; so is one listed under
``unknown_torques`` (what an imported bag's ``/gyro/config`` carries, where
every torque has a value).  Other simulator parameters the file may set
(``rho0_deg``, the sensor's) are what a simulator would do, not what the rig
knows: they are accepted and left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Tuple, Union

from gyro_sim.errors import ParamsError
from gyro_sim.model.esg import TORQUE_NAMES, base_matrix
from gyro_sim.params import SIM_NODE, load_params_file, resolve

from .unwrap import Predictor, Unwrapping

__all__ = ["Instrument", "load_instrument", "instrument_from_values"]

#: what the rig knows besides its torques: the parameters the instrument keeps from its file
KNOWN = ("model", "latitude_deg", "base", "base_rpy_deg", "earth_rate")


@dataclass(frozen=True)
class Instrument:
    """The rig's gyroscope: its site, its base, and what it knows of its torques."""

    #: the full, checked parameter set of the model: the file's values, defaults for what it leaves
    #: out, every unknown torque at 0 (where a fit starts it) and listed under ``unknown_torques``
    values: Dict[str, Any]
    #: torques with a nominal value, by name, in TORQUE_NAMES order
    torques_nominal: Dict[str, float]
    #: torques the rig does not know, in TORQUE_NAMES order
    torques_unknown: Tuple[str, ...]
    #: where it came from, for messages
    source: str

    @property
    def model(self) -> str:
        return self.values["model"]

    @property
    def latitude_deg(self) -> float:
        return self.values["latitude_deg"]

    @property
    def base(self) -> str:
        return self.values["base"]

    @property
    def base_rpy_deg(self) -> Tuple[float, float, float]:
        return tuple(self.values["base_rpy_deg"])

    @property
    def earth_rate(self) -> float:
        return self.values["earth_rate"]

    def monitor_values(self, sample_interval_s: float) -> Dict[str, Any]:
        """The estimator's parameter set for data sampled about every ``sample_interval_s``: the
        instrument's, with the nominal sample period that interval (the estimator's hole and
        reset thresholds scale with it; nothing else assumes a period)."""
        values = dict(self.values)
        per_rev = 2.0 * math.pi / (values["earth_rate"] * sample_interval_s)
        values["samples_per_revolution"] = int(min(max(round(per_rev), 4), 100000))
        return resolve(values)

    def unwrapping(self, predictor: Optional[Predictor] = None) -> Unwrapping:
        """How to bring this instrument's encoder angles onto the model's branch."""
        return Unwrapping(earth_rate=self.earth_rate, base=base_matrix(self.base, self.base_rpy_deg),
                          predictor=predictor)


def instrument_from_values(values: Mapping[str, Any], source: str) -> Instrument:
    """The instrument from the parameters a source sets (checked, as ``load_params_file`` returns them).

    ``source`` names the file or topic in the messages.
    """
    model = values.get("model", "esg")
    if model != "esg":
        raise ParamsError(f"{source}: model {model!r}: rig data is read for the electrostatic gyroscope "
                          f"(model: esg) only")
    listed = set(values.get("unknown_torques", ()))
    unknown = tuple(n for n in TORQUE_NAMES if n not in values or n in listed)
    nominal = {n: float(values[n]) for n in TORQUE_NAMES if n not in unknown}
    kept = {k: values[k] for k in KNOWN if k in values}
    full = resolve({**kept, **nominal, **{n: 0.0 for n in unknown}, "unknown_torques": list(unknown)})
    return Instrument(values=full, torques_nominal=nominal, torques_unknown=unknown, source=source)


def load_instrument(path: Union[str, Path], node: str = SIM_NODE) -> Instrument:
    """The instrument a params file describes (its ``node`` section, ``gyro_sim`` by default).

    Raises :class:`ParamsError` (one line, naming the file) for a file the
    simulator would refuse, and for a model other than ``esg``.
    """
    return instrument_from_values(load_params_file(path, node), str(path))
