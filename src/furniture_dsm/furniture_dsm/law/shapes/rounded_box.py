"""The rounded box: the geometric primitive every footprint kind compiles to (Sec II-B).

A rounded box is a core box of half extents ``(hx, hy)`` (body frame, x along the long axis)
whose corners are rounded by a radius. A rectangle is a box rounded by 0, a circle of radius R a
box of zero extents rounded by R; inflating a footprint by its margin adds the margin to the
rounding, which gives exactly the "footprint inflated by the margin, with rounded corners" of
the spec notes. Gamma is ``1 +`` the signed distance to the inflated boundary outside (1 on it),
and ``1 + sd / (rounding + min(hx, hy))`` inside: 0 at the centre, continuous and monotone, so
"inside" is always detectable (the authors' inside values were erratic).
"""

from __future__ import annotations

import math

from ..jit import njit

__all__ = ["ROUNDED_BOX", "rounded_box_field"]

#: Kernel id of the rounded box (the only kernel so far; see shapes.field_kernel).
ROUNDED_BOX = 0


@njit
def rounded_box_field(px, py, cx, cy, cos_yaw, sin_yaw, hx, hy, rounding):
    """Gamma, signed distance, outward normal and reference direction of a rounded box at a point.

    Parameters
    ----------
    px, py : the point, m, map frame. cx, cy : the box centre (the reference point x^r of Eq 4).
    cos_yaw, sin_yaw : of the box's yaw. hx, hy : core half extents, m (>= 0).
    rounding : corner radius of the inflated box (body rounding + margin), m; ``rounding +
        min(hx, hy) > 0``.

    Returns
    -------
    gamma, sd (m, signed distance to the inflated boundary, < 0 inside), nx, ny (unit outward
    normal: the gradient of sd; inside the core, along the nearer face), rx, ry (unit reference
    direction r = (x - c) / |x - c| of Eq 4; at the centre itself, the normal).
    """
    dx = px - cx
    dy = py - cy
    lx = cos_yaw * dx + sin_yaw * dy  # the point in the box's frame
    ly = cos_yaw * dy - sin_yaw * dx
    qx = abs(lx) - hx
    qy = abs(ly) - hy
    ex = max(qx, 0.0)
    ey = max(qy, 0.0)
    out_len = math.hypot(ex, ey)
    if out_len > 0.0:  # outside the core box: along the excess
        nlx = ex / out_len
        nly = ey / out_len
    elif qx >= qy:  # inside it: along the axis of the nearer face
        nlx = 1.0
        nly = 0.0
    else:
        nlx = 0.0
        nly = 1.0
    nlx = math.copysign(nlx, lx + 0.0)  # sign(+-0) = +1 (+0.0 turns -0.0 into +0.0)
    nly = math.copysign(nly, ly + 0.0)
    sd = out_len + min(max(qx, qy), 0.0) - rounding
    if sd >= 0.0:
        gamma = 1.0 + sd
    else:
        gamma = 1.0 + sd / (rounding + min(hx, hy))
    nx = cos_yaw * nlx - sin_yaw * nly
    ny = sin_yaw * nlx + cos_yaw * nly
    dist = math.hypot(dx, dy)
    if dist <= 0.0:
        rx = nx
        ry = ny
    else:
        rx = dx / dist
        ry = dy / dist
    return gamma, sd, nx, ny, rx, ry
