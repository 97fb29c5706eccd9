"""Obstacle avoidance by modulation of a velocity, with priorities (Eq 2-5, 7, 8).

Compiled scalar kernels, one per equation, composed by the law
(:mod:`furniture_dsm.law.controller`) and tested one by one. The basis ``E = [r, t]`` (Eq 4) is
inverted in closed form: with ``t = J n`` (the tangent, perpendicular to the outward normal
``n``), ``det E = r . n``, which is >= 0.5 on and outside every footprint we accept; it is floored
at :data:`MIN_BASIS_DETERMINANT` (deep inside a rectangle's core the basis degenerates).
"""

from __future__ import annotations

from .jit import njit

__all__ = ["MIN_BASIS_DETERMINANT", "eigenvalue_delta", "approaching_velocity", "modulate", "fusion_weight",
           "modulate_point"]

#: Floor of det E = r . n (Eq 4). On and outside the inflated footprint r . n is at least
#: :attr:`~furniture_dsm.law.shapes.Shape.basis_determinant_min` (the flattest point: the end of a
#: flat side), and no footprint whose minimum is below this floor is accepted (a 10 x 0.2 m plank
#: without margin has 0.02: refused, with the margin that would make it acceptable). So the floor
#: only acts inside a footprint, deep in a long core, where the basis degenerates and the repulsion
#: would overflow; outside, the inversion is exact (a modulation with delta = 0 is the identity).
MIN_BASIS_DETERMINANT = 0.05


@njit
def eigenvalue_delta(gamma, priority_ratio, gamma_floor, ratio_max):
    """delta = (1 / Gamma) ^ (p_self / p_other) (Eq 7; Eq 5 with ratio 1); lambda_r = 1 - delta,
    lambda_e = 1 + delta.

    Gamma is floored at ``gamma_floor`` (inside an obstacle delta > 1: a bounded repulsion) and the
    ratio capped at ``ratio_max`` (beyond it D = I to double precision). At Gamma = 1 delta = 1
    whatever the ratio, hence Eq 8 (lambda_r = 0 on the boundary); Gamma = inf gives 0 (D = I).
    Inside an obstacle (Gamma < 1, which the law never leads to but a fault or a bad start can) the
    exponent is at most 1: the repulsion stays below 1 / gamma_floor whatever the priorities (an
    exponent of 50 made it 1e28 at Gamma = 0.28, and the rigid-body fit of such velocities turned
    rounding into a flip of omega between -1 and +1 rad/s).
    """
    p = min(priority_ratio, ratio_max)
    if gamma < 1.0:
        p = min(p, 1.0)
    return max(gamma, gamma_floor) ** (-p)


@njit
def approaching_velocity(vox, voy, nx, ny):
    """The obstacle velocity of the moving frame (Eq 2), reduced to what matters for avoidance:
    the part of the obstacle's linear velocity that approaches the point, ``max(v_o . n, 0) n``
    (docs/interpretation.md #5). An agent yields to a neighbour coming at it, but neither follows
    one that leaves nor reflects one that slides past."""
    a = max(vox * nx + voy * ny, 0.0)
    return a * nx, a * ny


@njit
def modulate(vx, vy, vox, voy, nx, ny, rx, ry, delta, tail_effect):
    """``M (f - v_o) + v_o`` with ``M = E diag(lambda_r, lambda_e) E^-1`` (Eq 2, 3, 4, 5/7).

    Parameters
    ----------
    vx, vy : the initial velocity f(x) (m/s). vox, voy : the obstacle's velocity in the moving
    frame (:func:`approaching_velocity`). nx, ny : unit outward normal; rx, ry : unit reference
    direction (Eq 4). delta : :func:`eigenvalue_delta`. tail_effect : keep modulating a relative
    velocity that already leaves the surface (False: lambda_r = 1 there, the spec notes' "no tail
    effect"; tested with the normal, so that Eq 8 holds at a rectangle's corner too,
    docs/interpretation.md #7).
    """
    relx = vx - vox
    rely = vy - voy
    det = max(rx * nx + ry * ny, MIN_BASIS_DETERMINANT)
    a_r = (relx * nx + rely * ny) / det  # coordinates in E = [r, J n]
    a_e = (rx * rely - ry * relx) / det
    a_r_mod = (1.0 - delta) * a_r
    if not tail_effect:
        # lambda_r = 1 where the relative velocity leaves (a_r > 0); as lambda_r <= 1 this is the larger
        a_r_mod = max(a_r, a_r_mod)
    a_e = (1.0 + delta) * a_e
    return a_r_mod * rx - a_e * ny + vox, a_r_mod * ry + a_e * nx + voy


@njit
def fusion_weight(gamma, weight_epsilon):
    """Weight of an obstacle in the fusion of several (spec notes, 'Several obstacles'):
    ``(Gamma - 1)^-2``, ``Gamma - 1`` floored at ``weight_epsilon``. The closest dominates; at
    contact (Gamma -> 1) its share tends to 1, so Eq 8 survives the fusion."""
    d = max(gamma - 1.0, weight_epsilon)
    return 1.0 / (d * d)


@njit
def modulate_point(vx, vy, gamma, normal, reference, obstacle_velocity, priority_ratio, count, gamma_floor,
                   ratio_max, weight_epsilon, tail_effect):
    """The modulated velocity at one point against ``count`` obstacles (Eq 2-5, 7 and the fusion).

    ``gamma`` (M,), ``normal``/``reference``/``obstacle_velocity`` (M, 2) (the obstacles' linear
    velocities), ``priority_ratio`` (M,) p_self / p_other; the first ``count`` entries are used.
    Each obstacle modulates ``(vx, vy)`` in its own moving frame; the results are averaged with
    :func:`fusion_weight`. With no obstacle the velocity is returned unchanged.
    """
    total = 0.0
    sx = 0.0
    sy = 0.0
    for j in range(count):
        w = fusion_weight(gamma[j], weight_epsilon)
        nx = normal[j, 0]
        ny = normal[j, 1]
        vox, voy = approaching_velocity(obstacle_velocity[j, 0], obstacle_velocity[j, 1], nx, ny)
        delta = eigenvalue_delta(gamma[j], priority_ratio[j], gamma_floor, ratio_max)
        mx, my = modulate(vx, vy, vox, voy, nx, ny, reference[j, 0], reference[j, 1], delta, tail_effect)
        total += w
        sx += w * mx
        sy += w * my
    if total > 0.0:
        return sx / total, sy / total
    return vx, vy

