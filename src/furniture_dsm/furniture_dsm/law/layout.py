"""The packed layouts the compiled law reads, each declared once: the body row (its columns, from
:data:`furniture_dsm.law.bodies.PACKED_FIELDS`) and the parameter vector (:data:`PACKED_PARAMS`).

The index constants (``X``, ``MARGIN``, ``GAIN``, ...) are looked up by name from the declarations,
so the kernels index plain integers (numba compiles them as constants) and a new field or parameter
is one entry in its declaration.
"""

from __future__ import annotations

import numpy as np

from .bodies import PACKED_FIELDS
from .params import Params

__all__ = ["PACKED_PARAMS", "pack_params", "ALPHA", "ANGULAR_GAIN", "APPROACH_RATE", "DRAG", "DRAG_K", "DRAG_SYMMETRY",
           "D_C", "FIRST_POINT", "GAIN", "GAIN_DECADE", "GAIN_MAX", "GAMMA_FLOOR", "GAMMA_MAX", "GAMMA_MIN",
           "GAMMA_STOP", "IN_OMEGA", "IN_POSITION", "IN_PRIORITY", "IN_SIZE", "IN_SPEED", "IN_YAW",
           "ITERATIONS", "KERNEL", "LONG_AXIS", "MARGIN", "MIN_SPEED", "NPOINTS", "OMEGA", "PA", "PB", "PC",
           "PRIORITY", "RATIO_MAX", "SYMMETRIC", "TAIL", "TOLERANCE", "VMAX", "VX", "VY", "WALL_FACTOR",
           "WEIGHT_EPS", "WMAX", "X", "Y", "YAW"]

# Columns of Bodies.packed, named from bodies.PACKED_FIELDS (plain ints: numba compiles them as constants).
_COLUMN = {name: i for i, name in enumerate(PACKED_FIELDS)}
X, Y, YAW, VX, VY, OMEGA = (_COLUMN[f] for f in ("x", "y", "yaw", "vx", "vy", "omega"))
KERNEL, PA, PB, PC, MARGIN, PRIORITY = (_COLUMN[f] for f in ("kernel", "a", "b", "c", "margin", "priority"))
DRAG, LONG_AXIS, DRAG_SYMMETRY = _COLUMN["drag_factor"], _COLUMN["long_axis_yaw"], _COLUMN["drag_symmetry"]
SYMMETRIC, NPOINTS = _COLUMN["symmetric"], _COLUMN["n_points"]
FIRST_POINT = len(PACKED_FIELDS)

#: The packed parameter vector the compiled law reads, declared once: each entry's index name and where
#: its value is in :class:`Params` (``group.field``). :func:`pack_params` packs it, the index constants
#: below are looked up here by name (plain ints: numba compiles them as constants), and
#: ``tests/test_controller.py`` unpacks every entry by name.
PACKED_PARAMS: tuple[tuple[str, str], ...] = (
    ("GAIN", "modulation.linear_gain"), ("GAMMA_FLOOR", "modulation.gamma_floor"),
    ("WEIGHT_EPS", "modulation.weight_epsilon"), ("RATIO_MAX", "modulation.priority_exponent_max"),
    ("TAIL", "modulation.tail_effect"), ("ANGULAR_GAIN", "drag.angular_gain"), ("ALPHA", "drag.alpha"),
    ("DRAG_K", "drag.k"), ("MIN_SPEED", "drag.min_speed_for_heading"), ("GAMMA_STOP", "safety.gamma_stop"),
    ("GAMMA_MIN", "safety.gamma_min"), ("GAMMA_MAX", "safety.gamma_max"), ("D_C", "safety.d_c"),
    ("GAIN_MAX", "safety.priority_gain_max"), ("GAIN_DECADE", "safety.priority_gain_per_decade"),
    ("ITERATIONS", "urgency.stop_projection_iterations"), ("VMAX", "limits.max_linear_speed"),
    ("WMAX", "limits.max_angular_speed"), ("IN_POSITION", "inputs.max_abs_position"),
    ("IN_SPEED", "inputs.max_linear_speed"), ("IN_OMEGA", "inputs.max_angular_speed"), ("IN_SIZE", "inputs.max_size"),
    ("IN_PRIORITY", "inputs.priority_range"), ("TOLERANCE", "convergence.position_tolerance"),
    ("APPROACH_RATE", "safety.stop_approach_rate"), ("IN_YAW", "inputs.max_abs_yaw"),
    ("WALL_FACTOR", "safety.wall_factor"),
)
_PARAM = {name: i for i, (name, _) in enumerate(PACKED_PARAMS)}
GAIN, GAMMA_FLOOR, WEIGHT_EPS, RATIO_MAX, TAIL = (_PARAM[n] for n in ("GAIN", "GAMMA_FLOOR", "WEIGHT_EPS",
                                                                     "RATIO_MAX", "TAIL"))
ANGULAR_GAIN, ALPHA, DRAG_K, MIN_SPEED = (_PARAM[n] for n in ("ANGULAR_GAIN", "ALPHA", "DRAG_K", "MIN_SPEED"))
GAMMA_STOP, GAMMA_MIN, GAMMA_MAX, D_C = (_PARAM[n] for n in ("GAMMA_STOP", "GAMMA_MIN", "GAMMA_MAX", "D_C"))
GAIN_MAX, GAIN_DECADE, ITERATIONS, APPROACH_RATE = (_PARAM[n] for n in ("GAIN_MAX", "GAIN_DECADE", "ITERATIONS",
                                                                       "APPROACH_RATE"))
VMAX, WMAX, TOLERANCE, WALL_FACTOR = (_PARAM[n] for n in ("VMAX", "WMAX", "TOLERANCE", "WALL_FACTOR"))
IN_POSITION, IN_SPEED, IN_OMEGA, IN_SIZE, IN_PRIORITY, IN_YAW = (_PARAM[n] for n in (
    "IN_POSITION", "IN_SPEED", "IN_OMEGA", "IN_SIZE", "IN_PRIORITY", "IN_YAW"))


def pack_params(params: Params) -> np.ndarray:
    """The numbers the compiled law reads, as one float64 vector (:data:`PACKED_PARAMS`, in its order)."""
    values = []
    for _, path in PACKED_PARAMS:
        group, name = path.split(".")
        values.append(float(getattr(getattr(params, group), name)))
    return np.array(values, float)
