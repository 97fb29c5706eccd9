"""Angles and frames (REP 103): wrapping, heading errors, rotations, body <-> map twists.

Metres, radians, yaw counter-clockwise from +x; a pose is ``[x, y, yaw]`` in the map frame, a
twist ``[vx, vy, omega]``. Arrays are ``(..., 2)`` or ``(..., 3)``, never ``(2, ...)``.

The scalar kernels (:func:`wrap`, :func:`heading_error_kernel`) are what the compiled law calls;
:func:`wrap_angle` and :func:`heading_error` are the same functions as numpy ufuncs.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import njit, vectorize

__all__ = [
    "wrap",
    "wrap_angle",
    "heading_error_kernel",
    "heading_error",
    "quaternion_yaw",
    "rotate",
    "points_to_map",
    "body_to_map_twist",
    "map_to_body_twist",
    "advance_poses",
]

HALF_PI = 0.5 * math.pi


@njit
def wrap(angle):
    """The angle in (-pi, pi] (correct on both sides of +-pi, unlike the authors' wrap)."""
    return math.pi - (math.pi - angle) % (2.0 * math.pi)


@njit
def heading_error_kernel(yaw, goal_yaw, symmetric):
    """``goal - yaw`` wrapped to (-pi, pi]; with ``symmetric`` (a pi-symmetric rectangle) the error to
    the nearer of goal and goal + pi, in (-pi/2, pi/2]."""
    err = wrap(goal_yaw - yaw)
    if symmetric:
        return HALF_PI - (HALF_PI - err) % math.pi
    return err


# The ufuncs call the kernels (distinct functions: numba caches by function name, one entry each).
def _wrap_elementwise(angle):
    return wrap(angle)


def _heading_error_elementwise(yaw, goal_yaw, symmetric):
    return heading_error_kernel(yaw, goal_yaw, symmetric)


_wrap_ufunc = vectorize(_wrap_elementwise)
_heading_error_ufunc = vectorize(_heading_error_elementwise)


def wrap_angle(angle):
    """Angles wrapped to ``(-pi, pi]`` rad (any shape; a float for a scalar)."""
    out = _wrap_ufunc(np.asarray(angle, float))
    return float(out) if np.ndim(out) == 0 else out


def heading_error(yaw, goal_yaw, symmetric=False):
    """Signed heading error ``goal - yaw`` wrapped to ``(-pi, pi]``; ``symmetric`` (broadcasts):
    the error to the nearer of goal and goal + pi, in ``(-pi/2, pi/2]`` (pi-symmetric rectangles)."""
    out = _heading_error_ufunc(np.asarray(yaw, float), np.asarray(goal_yaw, float), np.asarray(symmetric, bool))
    return float(out) if np.ndim(out) == 0 else out


def quaternion_yaw(q) -> float:
    """Yaw (rad, ``(-pi, pi]``) of a planar quaternion: any object with ``x, y, z, w`` (a ROS message,
    a rosbags message). A non-unit quaternion is accepted; roll and pitch, if any, are ignored."""
    if q.x == 0.0 and q.y == 0.0:  # planar: the half-angle form rounds once, not twice
        yaw = 2.0 * math.atan2(q.z, q.w)
    else:
        yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    if yaw > math.pi:
        yaw -= 2.0 * math.pi
    elif yaw <= -math.pi:
        yaw += 2.0 * math.pi
    return yaw


def rotate(vectors, yaw):
    """Rotate ``(..., 2)`` vectors by ``yaw`` (rad, broadcast over the leading axes)."""
    v = np.asarray(vectors, float)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack((c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]), axis=-1)


def points_to_map(pose, points_body):
    """Body-frame points ``(N, K, 2)`` (m; NaN padding stays NaN) at poses ``(N, 3)`` -> map frame ``(N, K, 2)``."""
    pose = np.asarray(pose, float)
    return rotate(points_body, pose[:, None, 2]) + pose[:, None, :2]


def body_to_map_twist(twist_body, yaw):
    """``[vx, vy, omega]`` in the body frame (geometry_msgs/Twist, REP 103) to the map frame."""
    t = np.asarray(twist_body, float)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack((c * t[..., 0] - s * t[..., 1], s * t[..., 0] + c * t[..., 1], t[..., 2]), axis=-1)


def map_to_body_twist(twist_map, yaw):
    """``[vx, vy, omega]`` in the map frame to the body frame."""
    t = np.asarray(twist_map, float)
    if t.ndim == 1 and np.ndim(yaw) == 0:  # one agent's command, every control period: no array stacking
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array((c * t[0] + s * t[1], -s * t[0] + c * t[1], t[2]))
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack((c * t[..., 0] + s * t[..., 1], -s * t[..., 0] + c * t[..., 1], t[..., 2]), axis=-1)


def advance_poses(pose, twist, dt):
    """Poses ``(N, 3)`` moved by map-frame twists ``(N, 3)`` for ``dt`` s (a scalar or ``(N,)``, one per body):
    explicit Euler, holonomic, yaw wrapped to (-pi, pi].

    The simulator's integration step, and the agent's prediction of where the bodies are when its
    command takes effect (docs/latency.md): one function, so that the agent predicts with the
    plant's own model.
    """
    h = np.asarray(dt, float)
    out = np.asarray(pose, float) + np.asarray(twist, float) * (h[..., None] if h.ndim else h)
    out[..., 2] = wrap_angle(out[..., 2])
    return out
