"""Footprint kinds behind one Shape protocol, and the geometry the control law evaluates them with.

``Rectangle`` and ``Circle`` are registered here; every module of this package that defines a
registered Shape is imported below, so adding a kind is one module (and its test).
"""

from __future__ import annotations

import importlib
import pkgutil

from .base import (CONTROL_POINT_SPEC, MARGIN_SPEC, ObstacleField, Shape, drag_symmetry_of, obstacle_field, register,
                   shape_class, shape_from_dict, shape_kinds)
from .rectangle import Rectangle  # registered first: the default kind
from .circle import Circle  # noqa: I001 - registration order
from .distance import box_vertices, footprint_distance, shapes_distance
from .kernel import KERNELS, shape_field

_CORE = {"base", "circle", "distance", "kernel", "rectangle", "rounded_box"}
for _m in pkgutil.iter_modules(__path__):
    if _m.name not in _CORE:
        importlib.import_module(f"{__name__}.{_m.name}")

#: The registered footprint kinds (scenario files, node parameters, descriptions).
SHAPES = shape_kinds()

__all__ = ["Shape", "Rectangle", "Circle", "SHAPES", "register", "shape_class", "shape_kinds", "shape_from_dict",
           "ObstacleField", "obstacle_field", "shape_field", "KERNELS", "box_vertices", "footprint_distance",
           "shapes_distance", "drag_symmetry_of", "MARGIN_SPEC", "CONTROL_POINT_SPEC"]
