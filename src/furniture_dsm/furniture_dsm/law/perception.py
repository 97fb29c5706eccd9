"""Which neighbours an agent takes into account: an optional sensing range.

Not in the paper: its law modulates by every neighbour, each weighted by its distance (Eq 5-6),
so a far neighbour still changes the modulated velocity a little. A sensing range leaves out
the neighbours whose centre is farther than ``PerceptionParams.range_m`` from the agent's centre
(off by default: ``range_m = 0``); docs/interpretation.md #36 gives the reason and what it does
to the law (docs/scale.md, "Sensing range").
"""

from __future__ import annotations

import math

import numpy as np

from .jit import njit

__all__ = ["in_range", "bounding_radius"]


@njit
def _in_range(agents_xy, obstacles_xy, range_m, out):
    for i in range(agents_xy.shape[0]):
        for j in range(obstacles_xy.shape[0]):
            out[i, j] = (math.hypot(obstacles_xy[j, 0] - agents_xy[i, 0], obstacles_xy[j, 1] - agents_xy[i, 1])
                         <= range_m)


def in_range(agents_pose, obstacles_pose, range_m: float) -> np.ndarray:
    """(n, m) bool: obstacle j's centre is within ``range_m`` (m) of agent i's centre; every pair for
    ``range_m <= 0`` (unlimited). ``agents_pose`` (n, >=2) and ``obstacles_pose`` (m, >=2): map frame, m.
    A non-finite centre is in range (the law's input check then stops the agent: a neighbour with a
    broken state is never silently left out)."""
    a = np.ascontiguousarray(np.asarray(agents_pose, float)[:, :2])
    b = np.ascontiguousarray(np.asarray(obstacles_pose, float)[:, :2])
    out = np.ones((len(a), len(b)), np.bool_)
    if range_m > 0.0:
        _in_range(a, b, float(range_m), out)
        out |= ~np.isfinite(b).all(axis=1)[None, :]
    return out


def bounding_radius(shape_params) -> np.ndarray:
    """(N,) m: the radius around each body's centre that holds its true footprint (``Bodies.shape_params``
    (N, 3): rounded-box half extents and corner radius). Two bodies whose centres are farther apart than
    the sum of theirs cannot touch."""
    sp = np.asarray(shape_params, float).reshape(-1, 3)
    return np.hypot(sp[:, 0], sp[:, 1]) + sp[:, 2]
