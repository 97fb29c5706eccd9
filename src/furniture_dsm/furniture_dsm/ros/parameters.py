"""Node parameters from the shared specification: descriptors with descriptions and ranges.

Each node declares its parameters from :class:`~furniture_dsm.spec.Spec` objects (the agent's
:data:`~furniture_dsm.agent.config.AGENT_PARAMETERS`, the simulator's ``SIM_PARAMETERS``): the
description carries the unit, meaning and bounds, numbers get a ROS range (``ros2 param describe``
shows it), and read-only parameters are marked so.

Two steps, so that a bad value given at start-up is reported by the node's own validation as one
line ``parameter: FIELD: PROBLEM`` rather than by rclpy's range check as a traceback:
:func:`declare` (without ranges), the node validates the values, then :func:`finish` (the full
descriptors). At run time rclpy's range check answers first (``Parameter margin out of range Min:
0.0, Max: inf, value: -0.5``); an open bound such as ``> 0`` (the range is closed) and every other
rule are checked by the node's own on-set callback, which rejects the value with its reason.
"""

from __future__ import annotations

import math
from typing import Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.parameter import Parameter

from ..errors import ConfigError
from ..spec import Spec

__all__ = ["descriptor", "declare", "finish", "values", "plain", "STANDARD_PARAMETERS"]

#: Parameters every rclpy node has or may be given (not the node's own).
STANDARD_PARAMETERS = ("use_sim_time", "start_type_description_service")


def descriptor(spec: Spec) -> ParameterDescriptor:
    """The ParameterDescriptor of ``spec`` (dynamic typing: unset lists and ints for floats are allowed)."""
    d = ParameterDescriptor(description=spec.describe(), read_only=spec.read_only, dynamic_typing=True)
    lo = spec.gt if spec.gt is not None else spec.ge
    hi = spec.lt if spec.lt is not None else spec.le
    if spec.kind == "float" and (lo is not None or hi is not None):
        d.floating_point_range = [FloatingPointRange(from_value=float(-math.inf if lo is None else lo),
                                                     to_value=float(math.inf if hi is None else hi), step=0.0)]
    elif spec.kind == "int" and (lo is not None or hi is not None):
        d.integer_range = [IntegerRange(from_value=int(-2**62 if lo is None else lo),
                                        to_value=int(2**62 if hi is None else hi), step=1)]
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(map(str, spec.choices))
    return d


def declare(node, specs: Sequence[Spec], defaults: dict | None = None) -> None:
    """Declare every spec on ``node`` with its description only (``defaults`` overrides some defaults);
    validate the values, then call :func:`finish`.

    Raises
    ------
    ConfigError
        ``parameter: NAME: unknown parameter ...`` for a value given (``-p``, a params file, overrides)
        to a parameter the node does not have: a misspelt ``-p lenght:=3`` must not leave the default.
    """
    known = {spec.name for spec in specs}
    unknown = sorted(n for n in getattr(node, "_parameter_overrides", {})
                     if n not in known and n not in STANDARD_PARAMETERS and not n.startswith("qos_overrides."))
    if unknown:
        raise ConfigError("parameter", unknown[0], f"unknown parameter (expected one of {', '.join(sorted(known))})")
    for spec in specs:
        default = (defaults or {}).get(spec.name, spec.default)
        node.declare_parameter(spec.name, default, ParameterDescriptor(description=spec.describe(),
                                                                       dynamic_typing=True))


def finish(node, specs: Sequence[Spec]) -> None:
    """Give every declared parameter its full descriptor: range, constraints, read-only."""
    for spec in specs:
        node.set_descriptor(spec.name, descriptor(spec))


def plain(p: Parameter):
    """A parameter's value as plain Python (lists as lists, unset as None)."""
    v = p.value
    return list(v) if isinstance(v, (list, tuple)) or hasattr(v, "tolist") else v


def values(node, specs: Sequence[Spec]) -> dict:
    """``{name: value}`` of the declared parameters (lists as lists, unset as None)."""
    return {spec.name: plain(node.get_parameter(spec.name)) for spec in specs}
