"""Obstacle avoidance by modulation of a velocity, with priorities (Eq 2-5, 7, 8).

Pure numpy, vectorised over any leading shape of points and over obstacles. The
basis ``E = [r, t]`` (Eq 4) is inverted in closed form: with ``t = J n`` (the tangent,
perpendicular to the normal ``n``), ``det E = r . n > 0`` for the convex footprints we
use, ``a_r = (v . n) / (r . n)`` and ``a_e = (r x v) / (r . n)``.
"""

from __future__ import annotations

import numpy as np

from .geometry import ObstacleField, _components_first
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

    The moving frame of Eq 2, reduced to what matters for avoidance: the part of the obstacle's
    linear velocity that approaches the point, along the obstacle's outward normal there,
    ``max(v_o . n, 0) n``. An agent thus yields to a neighbour coming at it (Eq 8 holds in that
    neighbour's frame), but neither follows one that leaves nor reflects one that slides past:
    feeding the tangential part back, with a one-step delay between neighbours, made beds jitter
    near their goals (docs/interpretation.md #5). The rotation is left out for the same reason.
    """
    v = np.asarray(twist, float)[:, :2]
    n = field.normal
    approach = np.maximum(n[..., 0] * v[:, 0] + n[..., 1] * v[:, 1], 0.0)
    return n * approach[..., None]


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
    v, vo, n, r = _components_first((np.asarray(velocity, float)[..., None, :], obstacle_velocity, field.normal,
                                     field.reference))
    delta = eigenvalue_delta(field.gamma, priority_ratio, params)
    lam_r, lam_e = 1.0 - delta, 1.0 + delta
    # a C-contiguous (..., M, 2) result, as combine()'s einsum sums in an order that depends on it
    out = np.empty(np.broadcast_shapes(lam_r.shape, v.shape[1:], vo.shape[1:], n.shape[1:], r.shape[1:]) + (2,))
    _modulate_each(v, vo, n, r, _det(n, r), lam_r, lam_e, params.tail_effect, np.moveaxis(out, -1, 0))
    return out


def combine(velocity, modulated, gamma, params: ModulationParams):
    """Fuse per-obstacle modulated velocities into one (spec-notes, 'Several obstacles').

    Weights ``w_o ~ (Gamma_o - 1)^-2``, normalised, favour the closest obstacle; the result is
    the weighted mean of the per-obstacle velocities. (We first restored the weighted mean
    *magnitude* along the mean's direction, a stand-in for the authors' averaging of angles; it
    amplified small asymmetries between opposite neighbours into jitter at the goals, see
    docs/interpretation.md #8.) At contact with one obstacle (Gamma_o -> 1) its weight tends to
    1, so Eq 8 survives the fusion. With no obstacle seen (all Gamma infinite) ``velocity`` is
    returned unchanged.

    Parameters
    ----------
    velocity : (..., 2) initial velocity. modulated : (..., M, 2). gamma : (..., M).
    """
    w, seen = _combine_weights(gamma, params.weight_epsilon)
    return _combine(velocity, np.asarray(modulated, float), w, seen)


def modulate(velocity, field: ObstacleField, obstacle_velocity, priority_ratio, params: ModulationParams):
    """Modulated velocity at each point against all obstacles (Eq 2-5, 7), ``(..., 2)`` m/s."""
    each = modulate_each(velocity, field, obstacle_velocity, priority_ratio, params)
    return combine(velocity, each, field.gamma, params)


# --- Kernels shared with the controller's hot path -------------------------------------------------
# Vectors have their x/y components on a LEADING axis here, (2, ..., M), so that one numpy call
# serves both. The controller evaluates the geometry-only factors (delta, det, the fusion
# weights) once for the centre and all control points, then modulates twice (centre, then
# control points, Eq 9-10). Element by element the arithmetic is the one of the public
# functions above, so the results are the same to the last bit.


def _det(n, r):
    """det E = r . n (Eq 4), floored at ``_MIN_BASIS_DETERMINANT``; n, r (2, ..., M)."""
    rn = r * n
    return np.maximum(rn[0] + rn[1], _MIN_BASIS_DETERMINANT)


def _combine_weights(gamma, weight_epsilon):
    """Normalised fusion weights ``w_o ~ (Gamma_o - 1)^-2`` (..., M) and ``seen`` (...,): any obstacle."""
    w = 1.0 / np.square(np.maximum(gamma - 1.0, weight_epsilon))
    total = w.sum(axis=-1)
    seen = total > 0.0
    return w / np.where(seen, total, 1.0)[..., None], seen


def _modulate_each(v, vo, n, r, det, lam_r, lam_e, tail_effect, out=None):
    """:func:`modulate_each` on components: ``v`` (2, ..., 1), ``vo, n, r`` (2, ..., M) or broadcasting.

    ``det`` from :func:`_det`, ``lam_r = 1 - delta``, ``lam_e = 1 + delta`` (Eq 5, 7). Returns the
    (2, ..., M) modulated velocities, written into ``out`` if given (e.g. a (2, ...)-view of the
    (..., M, 2) buffer that :func:`_combine` reads).
    """
    v_rel = v - vo  # the obstacle's moving frame (Eq 2)
    vn = v_rel * n
    vn = vn[0] + vn[1]
    a_r = vn / det  # coordinates in E = [r, t] (closed-form inverse)
    a_e = r * v_rel[::-1]
    a_e = (a_e[0] - a_e[1]) / det
    a_r_mod = lam_r * a_r
    if not tail_effect:
        # lambda_r = 1 where v_rel . n > 0, i.e. a_r > 0 (det > 0). As lambda_r <= 1 this is
        # max(a_r, lambda_r a_r) whatever the sign of a_r (rounding is monotone).
        a_r_mod = np.maximum(a_r, a_r_mod)
    a_e = lam_e * a_e
    if out is None:
        out = np.empty((2,) + np.broadcast_shapes(a_e.shape, r.shape[1:], n.shape[1:], vo.shape[1:]))
    # a_r r + a_e t + v_o with t = J n = (-n_y, n_x), component by component (cheaper than
    # broadcasting a_r, a_e across the component axis)
    np.add(a_r_mod * r[0] - a_e * n[1], vo[0], out=out[0])
    np.add(a_r_mod * r[1] + a_e * n[0], vo[1], out=out[1])
    return out


def _combine(velocity, modulated, w, seen):
    """:func:`combine` from the normalised weights: ``velocity`` (..., 2), ``modulated`` (..., M, 2),
    ``w`` and ``seen`` from :func:`_combine_weights`."""
    mean = np.einsum("...m,...mi->...i", w, modulated)
    if seen.all() and mean.shape == np.shape(velocity):
        return mean
    return np.where(seen[..., None], mean, velocity)
