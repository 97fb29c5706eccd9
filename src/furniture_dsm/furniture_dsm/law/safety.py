"""The safety module and the stops (Eq 13-16, Sec VI), with priorities (docs/interpretation.md #23).

Compiled kernels composed by :mod:`furniture_dsm.law.controller`:

- :func:`critical_gamma` (Eq 13), :func:`priority_factor` (the priority-aware module),
  :func:`safety_push` (Eq 14-16, with the strength b of docs/interpretation.md #16);
- :func:`one_sided_stop`: remove only the motion that takes a stop-zone pair deeper (the
  neighbour-side stop of safe-hdsm, #22, and yield-hdsm's stop); the printed emergency stop
  (v = 0, omega = 0 when a control point has Gamma <= Gamma_stop) is applied by the law itself.
"""

from __future__ import annotations

import math

from .jit import njit

__all__ = ["critical_gamma", "priority_factor", "safety_push", "one_sided_stop", "STOP_TOLERANCE"]

#: A constraint a . v >= 0 counts as met down to this (m/s), after the projections.
STOP_TOLERANCE = 1e-9


@njit
def critical_gamma(distance, gamma_min, gamma_max, d_c):
    """Gamma_c(d) of Eq 13: ``Gamma_max`` beyond ``d_c``, shrinking linearly to ``Gamma_min`` at the
    goal (d the centre-to-goal distance, m)."""
    if distance > d_c:
        return gamma_max
    return gamma_min + distance / d_c * (gamma_max - gamma_min)


@njit
def priority_factor(p_self, p_other, gain_per_decade, gain_max):
    """f_o of the priority-aware safety module (departure, docs/interpretation.md #23).

    ``1 + g log10(p_other / p_self)`` for a more important neighbour, ``1 / (1 + g log10(p_self /
    p_other))`` for a less important one, clipped to ``[1 / gain_max, gain_max]``: a person (10^6
    times a bed's priority) counts 4, an urgent bed (x100) 2. Equal priorities give 1 (Eq 13-16
    exactly), and so does ``gain_max = 1`` (the paper's priority-blind module).
    """
    if gain_max == 1.0 or gain_per_decade == 0.0 or p_other == p_self:
        return 1.0
    decades = gain_per_decade * math.log10(p_other / p_self)
    f = 1.0 + decades if decades >= 0.0 else 1.0 / (1.0 - decades)
    return min(max(f, 1.0 / gain_max), gain_max)


@njit
def safety_push(gamma, normal, factor, count, points, gamma_c, arm, weights, gamma_floor, weight_epsilon):
    """The safety module's push ``(dvx, dvy, domega, active)`` (Eq 14-16).

    Parameters
    ----------
    gamma : (P, M) Gamma of the first ``count`` obstacles at the centre (row 0) and the ``points - 1``
        control points. normal : (P, M, 2) their outward normals. factor : (M,) :func:`priority_factor`.
    gamma_c : the critical Gamma of Eq 13. arm : (K, 2) x_i - x_c. weights : (K,) of Eq 6.

    Each obstacle o has its critical Gamma ``1 + f_o (Gamma_c - 1)``. Eq 14: n_tot at a point is the
    ``f_o / Gamma_o``-weighted mean of the outward normals of its critical obstacles (each its own
    normal; the authors used the nearest one's for all). Eq 15: ``v += b n_tot(centre)`` with ``b`` the
    largest ``f_o (1 / (Gamma_o - 1) - 1 / (Gamma_c,o - 1))`` over critical pairs: zero on entering the
    critical region, unbounded at contact, as the text says (the printed product vanishes there;
    #16). Eq 16: ``omega += b sum_i w_i arm_i x n_tot(x_i)``, the signed cross product. The result
    is bounded by the speed limits afterwards.
    """
    b = 0.0
    active = False
    push_x = push_y = turn = 0.0
    for p in range(points):
        wsum = 0.0
        nx = ny = 0.0
        for j in range(count):
            g = gamma[p, j]
            gc = 1.0 + factor[j] * (gamma_c - 1.0)
            if g < gc:
                active = True
                w = factor[j] / max(g, gamma_floor)
                wsum += w
                nx += w * normal[p, j, 0]
                ny += w * normal[p, j, 1]
                strength = factor[j] * (1.0 / max(g - 1.0, weight_epsilon) - 1.0 / (gc - 1.0))
                b = max(b, strength)
        if wsum > 0.0:
            nx /= wsum
            ny /= wsum
        if p == 0:
            push_x, push_y = nx, ny
        else:
            turn += weights[p - 1] * (arm[p - 1, 0] * ny - arm[p - 1, 1] * nx)
    return b * push_x, b * push_y, b * turn, active


@njit
def one_sided_stop(vx, vy, omega, constraints, count, iterations, reach, scale_back=False):
    """Remove the motion that violates ``c . (vx, vy, omega) + h >= 0`` for the first ``count`` rows
    ``(c_x, c_y, c_w, h)`` of ``constraints`` (C, 4); returns ``(vx, vy, omega, stopped)``.

    Each row is one pair of a point of the body (``arm`` from the centre) and a neighbour near the
    stop zone: ``a`` is the neighbour's outward normal at one's own control point (or minus one's
    own outward normal at a neighbour's control point), ``c = (a_x, a_y, arm x a)`` so that ``c . t``
    is the rate at which the pair's Gamma changes, and ``h >= 0`` the approach still allowed (zero
    in the stop zone). The worst violation is projected out ``iterations`` times, in the metric
    ``|v|^2 + (reach omega)^2`` (``reach`` m: rotating by omega moves the body's far points by about
    ``reach omega``); an agent whose constraints still conflict stops completely (as the printed
    emergency stop), or with ``scale_back`` (yield-hdsm: docs/interpretation.md #44) moves along the
    projected motion scaled back to the largest fraction every row allows: ``t`` scaled by ``s`` meets
    a row when ``s (c . t) + h >= 0``, so ``s = min(1, h / -(c . t))`` over the rows ``t`` still violates
    (zero motion meets every row, ``h >= 0``), and it stops only where such a row allows no approach
    (``h = 0``).
    """
    if count == 0:
        return vx, vy, omega, False
    r2 = reach * reach if reach > 0.0 else 1.0
    for _ in range(iterations):
        worst = 0.0
        k = -1
        for c in range(count):
            cv = constraints[c, 0] * vx + constraints[c, 1] * vy + constraints[c, 2] * omega + constraints[c, 3]
            if k < 0 or cv < worst:
                worst = cv
                k = c
        if worst < 0.0:
            ax, ay, aw = constraints[k, 0], constraints[k, 1], constraints[k, 2] / r2
            norm = constraints[k, 0] * ax + constraints[k, 1] * ay + constraints[k, 2] * aw
            if norm > 0.0:
                vx -= worst / norm * ax
                vy -= worst / norm * ay
                omega -= worst / norm * aw
    scale = 1.0
    for c in range(count):
        rate = constraints[c, 0] * vx + constraints[c, 1] * vy + constraints[c, 2] * omega
        if rate + constraints[c, 3] < -STOP_TOLERANCE:
            if not scale_back or constraints[c, 3] <= 0.0:
                return 0.0, 0.0, 0.0, True
            scale = min(scale, constraints[c, 3] / -rate)
    return vx * scale, vy * scale, omega * scale, False
