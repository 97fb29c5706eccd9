"""The field of any footprint at a point, dispatched on its kernel id (compiled).

Every footprint kind (a :class:`~furniture_dsm.law.shapes.base.Shape` subclass) names the
geometric kernel it compiles to and three numbers for it (``Shape.kernel_params``). Today every
kind is a rounded box; a kind that needs other geometry (an ellipse, a polygon) adds its kernel
here: one function and one branch.
"""

from __future__ import annotations

import numpy as np

from ..jit import njit
from .rounded_box import ROUNDED_BOX, rounded_box_field

__all__ = ["KERNELS", "shape_field", "field_grid"]

#: Kernel ids, by name.
KERNELS = {"rounded_box": ROUNDED_BOX}


@njit
def shape_field(kernel, px, py, cx, cy, cos_yaw, sin_yaw, a, b, c):
    """``(gamma, sd, nx, ny, rx, ry)`` of a footprint with kernel id ``kernel`` and parameters
    ``(a, b, c)`` (the rounded box: ``hx, hy, rounding``) at point ``(px, py)``.

    An unknown kernel id gives NaN, which the law treats as bad input (the agent stops).
    """
    if kernel == ROUNDED_BOX:
        return rounded_box_field(px, py, cx, cy, cos_yaw, sin_yaw, a, b, c)
    nan = np.nan
    return nan, nan, nan, nan, nan, nan


@njit
def field_grid(points, centre, yaw, kernel, params, out_gamma, out_sd, out_normal, out_reference):
    """Every footprint at every point: ``points`` (P, 2); footprints ``centre`` (M, 2), ``yaw`` (M,),
    ``kernel`` (M,) int, ``params`` (M, 3) with the *inflated* rounding. Writes (P, M) and (P, M, 2)."""
    for j in range(centre.shape[0]):
        c = np.cos(yaw[j])
        s = np.sin(yaw[j])
        for p in range(points.shape[0]):
            g, sd, nx, ny, rx, ry = shape_field(kernel[j], points[p, 0], points[p, 1], centre[j, 0], centre[j, 1],
                                                c, s, params[j, 0], params[j, 1], params[j, 2])
            out_gamma[p, j] = g
            out_sd[p, j] = sd
            out_normal[p, j, 0] = nx
            out_normal[p, j, 1] = ny
            out_reference[p, j, 0] = rx
            out_reference[p, j, 1] = ry
