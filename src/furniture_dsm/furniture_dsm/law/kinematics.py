"""Kinematics of the rigid body: attractors, soft decoupling, virtual drag, the rigid-body fit.

Compiled scalar kernels (Eq 1, 6, 9-12) composed by :mod:`furniture_dsm.law.controller`.
Map frame, metres, radians; a twist is ``(vx, vy, omega)``.
"""

from __future__ import annotations

import math

import numpy as np

from .frames import heading_error_kernel, wrap
from .jit import njit

__all__ = ["FIT_REGULARISATION", "speed_scale", "attractor_velocity", "drag_blend", "drag_heading",
           "target_heading", "turn_rate", "rigid_point_velocity", "control_point_weights", "rigid_body_fit",
           "clip_kernel", "clip_twist"]

#: Tikhonov weight pulling omega toward its prior in the rigid-body fit (Eq 6). It decides omega
#: only where the control points cannot (one point, e.g. a circle); elsewhere it changes nothing
#: measurable, and in free space the fit stays exact.
FIT_REGULARISATION = 1e-9


@njit
def speed_scale(speed, vmax):
    """``min(1, vmax / speed)``: the factor bounding a speed by ``vmax`` (1 at speed 0)."""
    return min(1.0, vmax / max(speed, vmax * 2.0 ** -1000))


@njit
def attractor_velocity(x, y, gx, gy, gain, vmax):
    """Linear attractor ``f(x) = -k (x - x^a)`` (Eq 1, 9), bounded by ``vmax`` (direction kept)."""
    vx = gain * (gx - x)
    vy = gain * (gy - y)
    scale = speed_scale(math.hypot(vx, vy), vmax)
    return vx * scale, vy * scale


@njit
def drag_blend(distance, drag_factor, alpha, k):
    """a1 of Eq 12: ``1/2 d/(d + k) (1 + tanh(mu (d - alpha)))``; a2 = 1 - a1. ``d`` the goal
    distance (m), ``mu`` the drag factor (Eq 11)."""
    return 0.5 * distance / (distance + k) * (1.0 + math.tanh(drag_factor * (distance - alpha)))


@njit
def drag_heading(yaw, vx, vy, long_axis_yaw, symmetry, min_speed):
    """phi_d (Sec V-B): the heading nearest ``yaw`` that aligns the long axis with the motion ``(vx, vy)``.

    ``symmetry`` (rad) is the turn that leaves the footprint's drag unchanged: pi for a rectangle (the
    nearer of two headings), pi/2 for a square (the nearest of four: an axis along the motion), 0 for
    a circle, whose drag is the same at every heading (Sec V-A: "invariant to rotation"), so its drag
    angle is zero where it stands and ``phi_d = yaw``. Also ``yaw`` below ``min_speed``
    (docs/interpretation.md #34).
    """
    if symmetry <= 0.0 or math.hypot(vx, vy) <= min_speed:
        return yaw
    half = 0.5 * symmetry
    return yaw + (half - (half - wrap(math.atan2(vy, vx) - long_axis_yaw - yaw)) % symmetry)


@njit
def target_heading(yaw, goal_yaw, symmetric, phi_d, a1):
    """phi~ of Eq 12: ``a1 phi_d + a2 phi_a``, blended along the short arc from the goal heading
    (the nearer of goal and goal + pi for a pi-symmetric body)."""
    goal = yaw + heading_error_kernel(yaw, goal_yaw, symmetric)
    return goal + a1 * wrap(phi_d - goal)


@njit
def turn_rate(yaw, phi_target, gain):
    """omega = K wrap(phi~ - phi) (Eq 9; K = 3 s^-1, the authors' gain)."""
    return gain * wrap(phi_target - yaw)


@njit
def rigid_point_velocity(vx, vy, omega, armx, army):
    """Velocity of a point of the rigid body at ``arm = x_i - x_c`` (Eq 10): ``v + omega J arm``."""
    return vx - omega * army, vy + omega * armx


@njit
def control_point_weights(gamma_min, count, weight_epsilon, out):
    """The weights w_i of Eq 6 into ``out[:count]``: ``~ 1 / (Gamma_i - 1)`` (Gamma_i the smallest
    Gamma at point i), normalised; equal weights when no obstacle is seen (all Gamma_i infinite).
    Larger for the points closer to collision."""
    total = 0.0
    for i in range(count):
        out[i] = 1.0 / max(gamma_min[i] - 1.0, weight_epsilon)
        total += out[i]
    for i in range(count):
        out[i] = out[i] / total if total > 0.0 else 1.0 / count


@njit
def rigid_body_fit(arm, velocity, weights, count, omega_prior):
    """The rigid-body velocity ``(vx, vy, omega)`` that best explains the point velocities (Eq 6).

    Weighted least squares of ``v + omega J arm_i ~ u_i`` over the first ``count`` points (``arm``,
    ``velocity`` (K, 2), ``weights`` (K,) summing to 1), in closed form. Where the ``u_i`` come from
    one rigid motion (free space, Eq 10) it returns that motion exactly; with a single point omega
    keeps ``omega_prior`` (:data:`FIT_REGULARISATION`).
    """
    cx = cy = ux = uy = s = t = 0.0
    for i in range(count):
        w = weights[i]
        jx = -arm[i, 1]
        jy = arm[i, 0]
        cx += w * jx
        cy += w * jy
        ux += w * velocity[i, 0]
        uy += w * velocity[i, 1]
        s += w * (arm[i, 0] * arm[i, 0] + arm[i, 1] * arm[i, 1])
        t += w * (jx * velocity[i, 0] + jy * velocity[i, 1])
    eps = FIT_REGULARISATION
    omega = (t + eps * omega_prior - (cx * ux + cy * uy)) / (s - (cx * cx + cy * cy) + eps)
    return ux - omega * cx, uy - omega * cy, omega


@njit
def clip_kernel(vx, vy, omega, max_linear, max_angular):
    """Bound ``|v| <= max_linear`` (scaled, direction kept) and ``|omega| <= max_angular``
    (Sec VI: "stretched to have a magnitude within the desired bounds")."""
    scale = speed_scale(math.hypot(vx, vy), max_linear)
    return vx * scale, vy * scale, min(max(omega, -max_angular), max_angular)


@njit
def _clip_rows(t, max_linear, max_angular, out):
    for i in range(t.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = clip_kernel(t[i, 0], t[i, 1], t[i, 2], max_linear, max_angular)


def clip_twist(twist, max_linear: float, max_angular: float) -> np.ndarray:
    """:func:`clip_kernel` on ``(..., 3)`` twists ``[vx, vy, omega]`` (any frame)."""
    t = np.asarray(twist, float)
    flat = np.ascontiguousarray(t.reshape(-1, 3))
    out = np.empty_like(flat)
    _clip_rows(flat, float(max_linear), float(max_angular), out)
    return out.reshape(t.shape)
