"""The monitor's own parameters: one table for the estimator, the node and the docs.

The same concept as :mod:`gyro_sim.params` (the simulator's table), one layer up: the
estimation layer's parameters, so the two modules share a name on purpose.

Same :class:`~gyro_sim.params.ParamSpec` type as the simulator's table, so
the node turns each entry into a declared ROS parameter with a descriptor
(:func:`gyro_sim.ros.sim_node.descriptor`) and the estimator resolves its
``options`` against the same defaults and ranges.
"""

from __future__ import annotations

from typing import Any, Dict, Mapping

from gyro_sim.params import ParamSpec, resolve

__all__ = ["MONITOR_NODE", "MONITOR_PARAMS", "NODE_ONLY", "resolve_options"]

MONITOR_NODE = "gyro_monitor"

MONITOR_PARAMS = (
    ParamSpec("tolerance_deg", 0.05, "converged when the mean cone angle of a revolution is within this of "
              "the exact stable cycle's mean, degrees", 1e-9, 90.0),
    ParamSpec("hold_revolutions", 3, "revolutions in a row within tolerance_deg before CONVERGED", 1, 1_000_000),
    ParamSpec("gimbal_lock_margin_deg", 2.0, "GIMBAL_LOCK once alpha2 comes within this of +-90 degrees "
              "(cos(alpha2) = 0, spin axis along the outer-ring axis)", 0.0, 45.0),
    ParamSpec("polar_rho_deg", 10.0, "polar base: below this cone angle the axis is in the polar-focus "
              "regime of seed 000 section 8, degrees", 0.0, 90.0),
    ParamSpec("reset_jump_samples", 10, "a stamp this many sample periods earlier than the last one is a "
              "restart or replay (reset); a smaller step back is an out-of-order sample (dropped)", 1, 1_000_000),
    ParamSpec("fit_mode", "auto", "fitted cycle: the full model fitted to the samples so far, refitted every "
              "revolution; auto = on another core in a live node, in line offline (gyro_monitor --bag); "
              "disabled = not fitted (not 'off': YAML reads that as false)",
              choices=("auto", "inline", "background", "disabled")),
    ParamSpec("fit_window_revolutions", 10.0, "fitted cycle: the most recent revolutions of samples the fit uses "
              "(the cost of a refit stops growing there)", 1.0, 1000.0),
    ParamSpec("max_hole_samples", 3, "a hole of up to this many missing samples (dropouts) is interpolated over: "
              "its revolution keeps its mean; a longer one makes the revolution incomplete", 0, 1000),
    ParamSpec("diagnostics_period_s", 1.0, "node: /diagnostics at least this often (wall clock), s", 0.01, 3600.0),
    ParamSpec("config_timeout_s", 5.0, "node: without /gyro/config after this long (wall clock), run on the "
              "simulator's defaults plus this node's own overrides, s", 0.0, 1e6),
    ParamSpec("instrument", "", "node: a rig's instrument file (docs/rig-data.md); configures the monitor from it "
              "instead of /gyro/config, which it then neither needs nor reads; empty: none", read_only=True),
    ParamSpec("joints", [], "node, with instrument: the outer and inner ring joints of the JointState topic "
              "(remap gyro/gimbal to the driver's), by name; empty: alpha1, alpha2", read_only=True),
    ParamSpec("idle_fit_s", 2.0, "node, with instrument: once its topic has been quiet this long (wall clock), "
              "the fitted cycle is fitted to every sample so far (a run's final answer), s", 0.01, 1e6),
)
#: the parameters only a node reads (an offline analysis takes its own flags for them)
NODE_ONLY = ("instrument", "joints")


def resolve_options(options: Mapping[str, Any]) -> Dict[str, Any]:
    """The monitor's defaults updated by ``options`` (checked; ParamsError names a bad value).

    Names outside :data:`MONITOR_PARAMS` are ignored so that a node may pass
    its whole parameter set.
    """
    names = {s.name for s in MONITOR_PARAMS}
    return resolve({k: v for k, v in options.items() if k in names}, MONITOR_PARAMS)
