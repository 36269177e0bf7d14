"""ROS parameters from :class:`gyro_sim.params.ParamSpec` tables: descriptors and validation.

One code path for both nodes: every spec becomes a declared parameter with a
descriptor (description, range, read-only), and a set request is checked
against the spec, so that a refusal names the parameter and the value.
"""

from __future__ import annotations

from typing import Dict, List, Mapping

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.parameter import Parameter

from gyro_sim.params import ParamSpec

__all__ = ["descriptor", "check_parameters", "as_declared_types", "coerced"]


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """A ROS parameter descriptor (description, ranges, read-only) for one spec."""
    # Types are checked by the spec (dynamic_typing), so that a refusal names the
    # parameter and the value, and an integer is accepted where a double is due.
    d = ParameterDescriptor(description=spec.description, read_only=spec.read_only, dynamic_typing=True)
    when = ("read-only: set it at start-up (-p NAME:=VALUE or a params file)" if spec.read_only
            else "may change at runtime: takes effect at the next integration step")
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices) + "; " + when
    elif spec.kind == "double[]" and spec.range_text():
        d.additional_constraints = f"{spec.length} values in {spec.range_text()}; {when}"
    else:
        d.additional_constraints = when
    if spec.kind == "double" and spec.min is not None and spec.max is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.min), to_value=float(spec.max), step=0.0)]
    elif spec.kind == "integer" and spec.min is not None and spec.max is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.min), to_value=int(spec.max), step=1)]
    return d


def check_parameters(params: List[Parameter], specs: Mapping[str, ParamSpec],
                     running: bool = True, role: str = "node") -> SetParametersResult:
    """The on-set callback's answer: the first refused value's reason, or success.

    Parameters outside ``specs`` (``use_sim_time``, rclpy's own) are not ours to
    police; a read-only one is refused once the node runs.
    """
    result = SetParametersResult(successful=True)
    for p in params:
        spec = specs.get(p.name)
        if spec is None:
            continue
        if running and spec.read_only:
            result.successful, result.reason = False, f"{p.name} is read-only while the {role} runs"
            return result
        reason = spec.check(p.value)
        if reason:
            result.successful, result.reason = False, reason
            return result
    return result


def as_declared_types(params: List[Parameter], specs: Mapping[str, ParamSpec]) -> List[Parameter]:
    """An integer given for a double parameter (``m21:=1``) becomes a double, and integers for
    a double array (``bias_rad:=[0, 0]``) doubles, so that tools see the type the table declares."""
    out = []
    for p in params:
        spec = specs.get(p.name)
        if spec is not None and spec.kind == "double" and p.type_ == Parameter.Type.INTEGER:
            p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
        elif spec is not None and spec.kind == "double[]" and p.type_ == Parameter.Type.INTEGER_ARRAY:
            p = Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in p.value])
        out.append(p)
    return out


def coerced(params: List[Parameter], specs: Mapping[str, ParamSpec]) -> Dict[str, object]:
    """The accepted values of ``params`` that ``specs`` know, coerced to their spec's type."""
    return {p.name: specs[p.name].coerce(p.value) for p in params if p.name in specs}
