"""Rectangles: beds, tables, chairs (a rounded box rounded by 0)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...spec import Spec
from .base import Shape, register
from .rounded_box import ROUNDED_BOX

__all__ = ["Rectangle", "DEFAULT_CONTROL_FRACTION"]

#: Default control points of a rectangle: on the long axis at +-this fraction of its length (spec notes:
#: a 2 m bed has two, at +-0.4 m).
DEFAULT_CONTROL_FRACTION = 0.2


@register
@dataclass(frozen=True)
class Rectangle(Shape):
    """A ``length`` x ``width`` rectangle (m), length along body x; pi-symmetric."""

    kind = "rectangle"
    DIMENSIONS = (Spec("length", "float", 2.0, "m", "side along body x", gt=0.0),
                  Spec("width", "float", 1.0, "m", "side along body y", gt=0.0))
    kernel = ROUNDED_BOX
    pi_symmetric = True

    length: float
    width: float
    margin: float
    control_points: tuple = ()

    def __post_init__(self):
        self._validate()

    @property
    def half_extents(self) -> np.ndarray:
        return np.array([self.length / 2.0, self.width / 2.0])

    @property
    def body_rounding(self) -> float:
        return 0.0

    def default_control_points(self) -> tuple:
        a = DEFAULT_CONTROL_FRACTION * max(self.length, self.width)
        return ((a, 0.0), (-a, 0.0)) if self.length >= self.width else ((0.0, a), (0.0, -a))
