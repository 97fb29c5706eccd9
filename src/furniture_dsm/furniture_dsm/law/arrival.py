"""When a body has arrived: one definition for the simulator, the agents, the metrics, ORCA's loop and
the evaluation (Sec VII-A: "an agent converges when it reaches its goal").

A body has arrived when its centre is within ``convergence.position_tolerance`` (m) of its goal and
its heading within ``convergence.yaw_tolerance`` (rad) of the goal heading; a pi-symmetric rectangle
(``symmetric``) may face either way along its goal axis. ``position_only`` leaves the heading out
(the evaluation's "converged_position" column).

:func:`arrived_kernel` is what compiled loops call (one body); :func:`arrived` is the same function
as a numpy ufunc (any shape: ``(N,)`` bodies, ``(T, N)`` a trajectory).
"""

from __future__ import annotations

import math

import numpy as np

from .frames import heading_error_kernel
from .jit import njit, vectorize
from .params import ConvergenceParams

__all__ = ["arrived_kernel", "arrived"]


@njit
def arrived_kernel(x, y, yaw, goal_x, goal_y, goal_yaw, symmetric, position_tolerance, yaw_tolerance,
                   position_only):
    """One body at its goal (metres, radians, map frame); see the module."""
    if math.hypot(x - goal_x, y - goal_y) > position_tolerance:
        return False
    return position_only or abs(heading_error_kernel(yaw, goal_yaw, symmetric)) <= yaw_tolerance


# the ufunc calls the kernel (a distinct function: numba caches by function name)
def _arrived_elementwise(x, y, yaw, goal_x, goal_y, goal_yaw, symmetric, position_tolerance, yaw_tolerance,
                         position_only):
    return arrived_kernel(x, y, yaw, goal_x, goal_y, goal_yaw, symmetric, position_tolerance, yaw_tolerance,
                          position_only)


_arrived_ufunc = vectorize(_arrived_elementwise)


def arrived(pose, goal, symmetric, convergence: ConvergenceParams, position_only: bool = False):
    """``pose`` (..., 3) and ``goal`` (..., 3) [x, y, yaw] (broadcast against each other, e.g. a
    trajectory ``(T, N, 3)`` against ``(N, 3)`` goals), ``symmetric`` broadcasting to ``(...)``: which
    bodies are at their goals, a bool array of the broadcast shape (a bool for one body)."""
    pose, goal = np.asarray(pose, float), np.asarray(goal, float)
    out = _arrived_ufunc(pose[..., 0], pose[..., 1], pose[..., 2], goal[..., 0], goal[..., 1], goal[..., 2],
                         np.asarray(symmetric, bool), float(convergence.position_tolerance),
                         float(convergence.yaw_tolerance), bool(position_only))
    return bool(out) if np.ndim(out) == 0 else np.asarray(out, bool)
