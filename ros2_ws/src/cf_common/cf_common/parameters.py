"""Declare ROS parameters from the pure packages' ``Spec``s, with descriptors and ranges."""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.node import Node

from cf_core.parameters import Spec, specs

_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}


def descriptor(kind: type, spec: Spec, read_only: bool | None = None) -> ParameterDescriptor:
    """A descriptor with the spec's help text, range and read-only flag."""
    if kind is list:
        return ParameterDescriptor(
            description=spec.help,
            read_only=spec.read_only if read_only is None else read_only,
            type=ParameterType.PARAMETER_STRING_ARRAY,
        )
    text = spec.help + (f" (one of: {', '.join(spec.choices)})" if spec.choices else "")
    out = ParameterDescriptor(
        description=text,
        type=_TYPES[kind],
        read_only=spec.read_only if read_only is None else read_only,
    )
    if kind is float and (spec.minimum is not None or spec.maximum is not None):
        out.floating_point_range = [
            FloatingPointRange(
                from_value=float(spec.minimum if spec.minimum is not None else -1e300),
                to_value=float(spec.maximum if spec.maximum is not None else 1e300),
                step=0.0,
            )
        ]
    if kind is int and (spec.minimum is not None or spec.maximum is not None):
        out.integer_range = [
            IntegerRange(
                from_value=int(spec.minimum if spec.minimum is not None else -(2**62)),
                to_value=int(spec.maximum if spec.maximum is not None else 2**62),
                step=1,
            )
        ]
    return out


def declare_from_specs(
    node: Node,
    cls: type,
    prefix: str = "",
    read_only: bool | None = None,
    defaults: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Declare every parameter of ``cls`` as ``prefix + name``; return the values set.

    Values are returned as given (range checks happen again in the pure ``from_values``,
    which gives the one-line reason).
    """
    values = {}
    for name, (kind, default, spec) in specs(cls).items():
        if defaults and name in defaults:
            default = defaults[name]
        full = prefix + name
        node.declare_parameter(
            full, default, descriptor(kind, spec, read_only), ignore_override=False
        )
        value = node.get_parameter(full).value
        if value != default:
            values[name] = value
    return values


def declare_plain(
    node: Node,
    name: str,
    default: Any,
    help: str,
    read_only: bool = False,
    minimum: float | None = None,
    maximum: float | None = None,
) -> Any:
    """Declare one node-level parameter with a descriptor; return its value."""
    spec = Spec(help=help, minimum=minimum, maximum=maximum, read_only=read_only)
    node.declare_parameter(name, default, descriptor(type(default), spec, read_only))
    return node.get_parameter(name).value
