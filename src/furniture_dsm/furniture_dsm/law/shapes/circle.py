"""Circles: people, round tables (a rounded box of zero extents rounded by the radius)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...spec import Spec
from .base import Shape, register
from .rounded_box import ROUNDED_BOX

__all__ = ["Circle"]


@register
@dataclass(frozen=True)
class Circle(Shape):
    """A circle of ``radius`` (m) with one control point at its centre by default."""

    kind = "circle"
    DIMENSIONS = (Spec("radius", "float", 0.3, "m", "radius", gt=0.0),)
    kernel = ROUNDED_BOX
    pi_symmetric = False

    radius: float
    margin: float
    control_points: tuple = ()

    def __post_init__(self):
        self._validate()

    @property
    def half_extents(self) -> np.ndarray:
        return np.zeros(2)

    @property
    def body_rounding(self) -> float:
        return float(self.radius)

    def default_control_points(self) -> tuple:
        return ((0.0, 0.0),)
