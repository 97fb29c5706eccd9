"""The law's input bounds (``params.inputs``) applied where inputs arrive: scenario files, node
parameters, descriptions and odometry.

The compiled law checks every visible neighbour against the same bounds
(:func:`furniture_dsm.law.stages.plausible`) and stops the agent on a violation
(``Command.bad_input``): a neighbour that is never ignored. These functions apply those bounds at
every door first, so that an absurd input is dropped and named (the neighbour, the field) instead
of stopping the swarm (docs/security.md). What passes here passes ``plausible``; what fails here
fails it (``tests/test_inputs.py``).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from .params import InputParams
from .shapes import Shape
from .shapes.base import basis_problem

__all__ = ["check_body", "check_state"]


def check_body(footprint: Shape, priority: float, inputs: InputParams, source: str, prefix: str = "") -> None:
    """Raise :class:`ConfigError` ``source: <prefix>FIELD: PROBLEM`` when ``footprint`` or ``priority`` is
    outside ``inputs``: a size (dimension, margin, control-point arm, m) beyond ``max_size``, a footprint
    too thin for its length (:func:`~furniture_dsm.law.shapes.base.basis_problem`), or a priority
    outside ``[1 / priority_range, priority_range]``."""
    size = inputs.max_size
    params = np.asarray(footprint.kernel_params, float)
    if not (np.all(np.isfinite(params)) and np.all(params >= 0.0) and np.all(params <= size)):
        extent = float(np.max(footprint.extents))
        raise ConfigError(source, f"{prefix}dimensions", f"a {extent:g} m footprint is beyond params.inputs.max_size "
                                                         f"({size:g} m)")
    margin = float(footprint.margin)
    if not (math.isfinite(margin) and 0.0 <= margin <= size):
        raise ConfigError(source, f"{prefix}margin", f"{margin:g} m is beyond params.inputs.max_size ({size:g} m)")
    if not float(params.sum()) + margin > 0.0:
        raise ConfigError(source, f"{prefix}dimensions", "a footprint of zero size with no margin")
    problem = basis_problem(footprint)  # too thin for its length: Eq 4's floor would act on its boundary
    if problem is not None:
        raise ConfigError(source, f"{prefix}margin", problem)
    arms = np.asarray(footprint.control_points_array, float)
    if arms.size and not (np.all(np.isfinite(arms)) and np.max(np.abs(arms)) <= size):
        raise ConfigError(source, f"{prefix}control_points", f"a control point beyond params.inputs.max_size "
                                                             f"({size:g} m) from the centre")
    low, high = 1.0 / inputs.priority_range, inputs.priority_range
    priority = float(priority)
    if not (math.isfinite(priority) and low <= priority <= high):
        raise ConfigError(source, f"{prefix}priority", f"{priority:g} is outside [{low:g}, {high:g}] "
                                                       "(params.inputs.priority_range)")


def check_state(pose, twist, inputs: InputParams, source: str, prefix: str = "") -> None:
    """Raise :class:`ConfigError` ``source: <prefix>FIELD: PROBLEM`` when a state is outside ``inputs``:
    ``pose`` (3,) [x, y, yaw] (m, rad; |x|, |y| beyond ``max_abs_position``, |yaw| beyond
    ``max_abs_yaw``), ``twist`` (3,) [vx, vy, omega] (m/s, rad/s; speed beyond ``max_linear_speed``,
    |omega| beyond ``max_angular_speed``). Non-finite values fail too."""
    x, y, yaw = (float(v) for v in np.asarray(pose, float).reshape(3))
    vx, vy, omega = (float(v) for v in np.asarray(twist, float).reshape(3))
    if not (math.isfinite(x) and math.isfinite(y) and abs(x) <= inputs.max_abs_position
            and abs(y) <= inputs.max_abs_position):
        raise ConfigError(source, f"{prefix}position", f"({x:g}, {y:g}) m is beyond params.inputs.max_abs_position "
                                                       f"({inputs.max_abs_position:g} m)")
    if not (math.isfinite(yaw) and abs(yaw) <= inputs.max_abs_yaw):
        raise ConfigError(source, f"{prefix}yaw", f"{yaw:g} rad is beyond params.inputs.max_abs_yaw "
                                                  f"({inputs.max_abs_yaw:g} rad)")
    speed = math.hypot(vx, vy)
    if not (math.isfinite(speed) and speed <= inputs.max_linear_speed):
        raise ConfigError(source, f"{prefix}twist", f"a speed of {speed:g} m/s is beyond "
                                                    f"params.inputs.max_linear_speed ({inputs.max_linear_speed:g} m/s)")
    if not (math.isfinite(omega) and abs(omega) <= inputs.max_angular_speed):
        raise ConfigError(source, f"{prefix}twist", f"|omega| {abs(omega):g} rad/s is beyond "
                                                    f"params.inputs.max_angular_speed "
                                                    f"({inputs.max_angular_speed:g} rad/s)")
