"""ROS parameters from :class:`gyro_sim.params.ParamSpec` tables: descriptors and validation.

One code path for both nodes: every spec becomes a declared parameter with a
descriptor (description, range, read-only) and its table type, and a set
request is checked against the spec, so that a refusal names the parameter
and the value.

The types are static: a descriptor with ``dynamic_typing`` would take the
type of every value offered, refused or not (``ros2 param set /gyro_sim m21
abc`` left ``ros2 param describe`` saying ``Type: string``).  rclpy refuses a
wrong type before the node's on-set callback runs, with a reason that names
neither the parameter nor the value, so :class:`TypedParameters` answers
those requests itself (see there).

One exception: a string array whose default is empty (``unknown_torques``).
rclpy types a declared value from the value itself and takes ``[]`` for a
byte array, so such a parameter cannot be declared as a string array and
still accept a non-empty start-up value; it is declared with dynamic typing
instead.  Only read-only ones are (checked below), so no value is ever set
on it while the node runs and its type cannot drift.  rcl reads ``[]`` in a
params file as "not set": at start-up that is the empty list.
"""

from __future__ import annotations

from typing import Callable, Dict, List, Mapping, Optional

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from gyro_sim.errors import ParamsError
from gyro_sim.params import ParamSpec
from gyro_sim.ros import internals

__all__ = ["descriptor", "declared_type", "check_parameters", "as_declared_type", "TypedParameters", "coerced"]

_TYPES = {
    "bool": Parameter.Type.BOOL,
    "integer": Parameter.Type.INTEGER,
    "double": Parameter.Type.DOUBLE,
    "string": Parameter.Type.STRING,
    "double[]": Parameter.Type.DOUBLE_ARRAY,
    "string[]": Parameter.Type.STRING_ARRAY,
}


def declared_type(spec: ParamSpec) -> Parameter.Type:
    """The ROS parameter type of a spec's kind."""
    return _TYPES[spec.kind]


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """A ROS parameter descriptor (description, type, ranges, read-only) for one spec."""
    d = ParameterDescriptor(description=spec.description, read_only=spec.read_only,
                            type=declared_type(spec).value)
    if _untyped_default(spec):
        d.dynamic_typing = True  # see the module doc
    when = ("read-only: set it at start-up (-p NAME:=VALUE or a params file)" if spec.read_only
            else "may change at runtime: takes effect at the next integration step")
    if spec.choices and spec.kind == "string[]":
        d.additional_constraints = "each, at most once, one of: " + ", ".join(spec.choices) + "; " + when
    elif spec.choices:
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


def _untyped_default(spec: ParamSpec) -> bool:
    """An empty string-array default, which rclpy cannot declare statically typed (module doc)."""
    if spec.kind != "string[]" or spec.default:
        return False
    if not spec.read_only:
        raise ValueError(f"{spec.name}: a string array with an empty default must be read-only (module doc)")
    return True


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


def as_declared_type(p: Parameter, spec: ParamSpec) -> Optional[Parameter]:
    """``p`` in its spec's declared type: itself, or converted where the spec accepts the value
    (an integer for a double, ``m21:=1``; integers for a double array); None where the value
    is not of a type the spec accepts (then ``spec.check`` says why)."""
    want = declared_type(spec)
    if p.type_ in (want, Parameter.Type.NOT_SET):
        return p  # NOT_SET: an attempt to undeclare, which rclpy refuses in its own words
    if spec.check(p.value) is None:
        return Parameter(p.name, want, spec.coerce(p.value))
    return None


class TypedParameters:
    """Statically typed parameters whose every refusal is the spec's reason.

    Install before declaring (it converts the start-up overrides too).  The
    pre-set callback converts a value to the declared type where the spec
    accepts it; a value of a type the spec refuses is swapped for the
    parameter's current value, so that rclpy's type check lets the request
    through to the on-set callback, which then refuses it with the spec's
    reason (naming the parameter and the value).  rclpy calls the two
    callbacks in turn for each set request (``Node._set_parameters_atomically``).

    ``validate`` is the node's own on-set check, for requests of the right type.
    """

    def __init__(self, node: Node, specs: Mapping[str, ParamSpec],
                 validate: Callable[[List[Parameter]], SetParametersResult]):
        self._node = node
        self._specs = specs
        self._validate = validate
        #: reasons for the wrongly typed values of the request in progress, by parameter name
        self._refused: Dict[str, str] = {}
        node.add_pre_set_parameters_callback(self._pre_set)
        node.add_on_set_parameters_callback(self._on_set)
        # Start-up values (-p, params files, parameter_overrides) do not pass the pre-set
        # callback; rclpy keeps them in this dict until they are declared.
        overrides = internals.parameter_overrides(node)
        for name, p in list(overrides.items()):
            spec = specs.get(name)
            if spec is None:
                continue
            if _untyped_default(spec) and p.type_ == Parameter.Type.NOT_SET:
                p = Parameter(name, value=[])  # rcl's reading of ``[]`` (module doc)
            typed = as_declared_type(p, spec)
            if typed is None:
                raise ParamsError(spec.check(p.value) or f"{name}: wrong type")
            overrides[name] = typed

    def _pre_set(self, params: List[Parameter]) -> List[Parameter]:
        self._refused.clear()
        out = []
        for p in params:
            spec = self._specs.get(p.name)
            typed = p if spec is None else as_declared_type(p, spec)
            if typed is None:
                self._refused[p.name] = spec.check(p.value) or f"{p.name}: wrong type"
                typed = self._node.get_parameter(p.name)
            out.append(typed)
        return out

    def _on_set(self, params: List[Parameter]) -> SetParametersResult:
        for p in params:
            reason = self._refused.pop(p.name, None)
            if reason is not None:
                self._refused.clear()
                return SetParametersResult(successful=False, reason=reason)
        return self._validate(params)


def coerced(params: List[Parameter], specs: Mapping[str, ParamSpec]) -> Dict[str, object]:
    """The accepted values of ``params`` that ``specs`` know, coerced to their spec's type."""
    return {p.name: specs[p.name].coerce(p.value) for p in params if p.name in specs}
