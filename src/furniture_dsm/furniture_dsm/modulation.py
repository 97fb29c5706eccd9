"""Obstacle avoidance by modulation of a velocity, with priorities (Eq 2-5, 7, 8).

Pure numpy, vectorised over any leading shape of points and over obstacles. The
basis ``E = [r, t]`` (Eq 4) is inverted in closed form: with ``t = J n`` (the tangent,
perpendicular to the normal ``n``), ``det E = r . n > 0`` for the convex footprints we
use, ``a_r = (v . n) / (r . n)`` and ``a_e = (r x v) / (r . n)``.
"""

from __future__ import annotations

import numpy as np

from .geometry import ObstacleField
from .params import ModulationParams

__all__ = ["eigenvalue_delta", "modulate_each", "combine", "modulate", "obstacle_point_velocity"]

#: Floor of det E = r . n. On and outside the inflated footprints it is >= 0.5 for any footprint
#: we accept (a 3:1 rectangle has ~0.6 at its flattest corner); it only falls below deep inside a
#: rectangle's core, on its long axis, where the basis degenerates and the repulsion would overflow.
_MIN_BASIS_DETERMINANT = 0.05


def eigenvalue_delta(gamma, priority_ratio, params: ModulationParams):
    """delta = (1 / Gamma) ^ (p_self / p_other) (Eq 7); lambda_r = 1 - delta, lambda_e = 1 + delta.

    ``gamma`` (...,) with ``inf`` for unseen obstacles (delta = 0); ``priority_ratio`` broadcasts.
    Gamma is floored at ``gamma_floor`` (inside an obstacle delta > 1, a bounded repulsion) and the
    ratio capped at ``priority_exponent_max`` (beyond it D = I to double precision).
    With ratio 1 this is Eq 5; at Gamma = 1, delta = 1 whatever the ratio, hence Eq 8.
    """
    g = np.maximum(gamma, params.gamma_floor)
    p = np.minimum(priority_ratio, params.priority_exponent_max)
    return np.power(g, -p)


def obstacle_point_velocity(field: ObstacleField, centre, twist):
    """Velocity (m/s, map frame) of each obstacle as seen from each point, ``(..., M, 2)``.

    The obstacle's linear velocity (the moving frame of Eq 2). Its rotation is left out on
    purpose: adding omega x (surface - centre) couples neighbours' rotations through a one-step
    delay and made pairs of beds oscillate at the speed limits (docs/interpretation.md).
    """
    return np.broadcast_to(twist[:, :2], field.gamma.shape + (2,))


def modulate_each(velocity, field: ObstacleField, obstacle_velocity, priority_ratio, params: ModulationParams):
    """Modulate ``velocity`` separately against each obstacle in its moving frame (Eq 2, 3, 7).

    Parameters
    ----------
    velocity : (..., 2) initial velocity f(x) at each point (m/s).
    field : ObstacleField with ``gamma`` (..., M).
    obstacle_velocity : (..., M, 2) each obstacle's velocity at the point's contact (m/s).
    priority_ratio : (..., M) or broadcastable, p_self / p_other.

    Returns
    -------
    (..., M, 2) modulated velocities, one per obstacle:
    ``M(x) (f - v_o) + v_o`` with ``M = E diag(lambda_r, lambda_e) E^-1``.

    Notes
    -----
    No tail effect (spec-notes): when the relative velocity leaves the surface
    (``v_rel . n > 0``) lambda_r = 1. We test against the normal rather than r, so that at a
    rectangle's corner, where r and n differ, a velocity entering the obstacle is always
    modulated (Eq 8 holds everywhere; docs/interpretation.md).
    """
    v_rel = velocity[..., None, :] - obstacle_velocity
    r = field.reference
    n = field.normal
    delta = eigenvalue_delta(field.gamma, priority_ratio, params)
    vn = v_rel[..., 0] * n[..., 0] + v_rel[..., 1] * n[..., 1]
    det = r[..., 0] * n[..., 0] + r[..., 1] * n[..., 1]
    det = np.maximum(det, _MIN_BASIS_DETERMINANT)
    a_r = vn / det
    a_e = (r[..., 0] * v_rel[..., 1] - r[..., 1] * v_rel[..., 0]) / det
    lam_r = 1.0 - delta
    if not params.tail_effect:
        lam_r = np.where(vn > 0.0, 1.0, lam_r)
    ar = lam_r * a_r
    ae = (1.0 + delta) * a_e
    # t = J n = (-n_y, n_x)
    return np.stack(
        (ar * r[..., 0] - ae * n[..., 1] + obstacle_velocity[..., 0],
         ar * r[..., 1] + ae * n[..., 0] + obstacle_velocity[..., 1]),
        axis=-1,
    )


def combine(velocity, modulated, gamma, params: ModulationParams):
    """Fuse per-obstacle modulated velocities into one (spec-notes, 'Several obstacles').

    Weights ``w_o ~ (Gamma_o - 1)^-2``, normalised, favour the closest obstacle; the direction
    is that of the weighted mean vector and the magnitude the weighted mean magnitude (a
    weighted average of directions that does not shrink the speed where directions differ).
    At contact with one obstacle (Gamma_o -> 1) its weight tends to 1, so Eq 8 survives the
    fusion. With no obstacle seen (all Gamma infinite) ``velocity`` is returned unchanged.

    Parameters
    ----------
    velocity : (..., 2) initial velocity. modulated : (..., M, 2). gamma : (..., M).
    """
    w = 1.0 / np.square(np.maximum(gamma - 1.0, params.weight_epsilon))
    total = w.sum(axis=-1)
    seen = total > 0.0
    w = w / np.where(seen, total, 1.0)[..., None]
    mean = np.einsum("...m,...mi->...i", w, modulated)
    speed = np.einsum("...m,...m->...", w, np.hypot(modulated[..., 0], modulated[..., 1]))
    norm = np.hypot(mean[..., 0], mean[..., 1])
    fused = mean * (speed / np.where(norm > 0.0, norm, 1.0))[..., None]
    return np.where(seen[..., None], fused, velocity)


def modulate(velocity, field: ObstacleField, obstacle_velocity, priority_ratio, params: ModulationParams):
    """Modulated velocity at each point against all obstacles (Eq 2-5, 7), ``(..., 2)`` m/s."""
    each = modulate_each(velocity, field, obstacle_velocity, priority_ratio, params)
    return combine(velocity, each, field.gamma, params)
