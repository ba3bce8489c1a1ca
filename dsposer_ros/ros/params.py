"""Declaring parameters with descriptors in one line each."""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

ParameterType = Parameter.Type

_TYPES = {
    bool: ParameterType.BOOL,
    int: ParameterType.INTEGER,
    float: ParameterType.DOUBLE,
    str: ParameterType.STRING,
}


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    *,
    min_value: float | None = None,
    max_value: float | None = None,
    read_only: bool = False,
    string_array: bool = False,
) -> Any:
    """Declare one parameter with a descriptor and return its value."""
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if string_array:
        descriptor.type = ParameterType.STRING_ARRAY.value
    elif type(default) in _TYPES:
        descriptor.type = _TYPES[type(default)].value
    if min_value is not None or max_value is not None:
        lo = -1e300 if min_value is None else min_value
        hi = 1e300 if max_value is None else max_value
        if isinstance(default, int) and not isinstance(default, bool):
            descriptor.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        else:
            descriptor.floating_point_range = [
                FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)
            ]
    if string_array:
        # An empty list has no type of its own: declare the type, then apply the default.
        value = node.declare_parameter(name, ParameterType.STRING_ARRAY, descriptor).value
        return list(default) if value is None else list(value)
    return node.declare_parameter(name, default, descriptor).value


def steady_timer(node: Node, period_s: float, callback: Any) -> Any:
    """A timer on the steady clock: it fires even while a use_sim_time clock stands still."""
    from rclpy.clock import Clock, ClockType

    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))
