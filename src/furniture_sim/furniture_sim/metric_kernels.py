"""Compiled kernels of the run metrics: footprint clearance and Gamma at control points, per step.

The metrics of a run look at every step, agent pair and control point (T x N x N x K): with numpy
that was half the campaign's time (temporaries of shape (T N^2, 4, 4, 2)). These loops compile
with the control law's own :func:`furniture_dsm.law.jit.njit` (same cache, keyed by the law's
source) and evaluate Gamma with the law's own compiled
:func:`furniture_dsm.law.shapes.shape_field`, so a metric measures exactly what the law sees.

- :func:`box_distance` is :func:`furniture_dsm.law.footprint_distance` for one pair (the same
  separating-axis and vertex-to-edge computation, from the geometry alone, independent of Gamma).
- :func:`clearance_series` fills (T, N, N) distances between true footprints.
- :func:`cross_clearance` fills (P, Q) distances between two sets of footprints.
- :func:`gamma_series` fills (T, N, N): the smallest Gamma of agent j's margin at agent i's control
  points.
- :func:`run_extremes`: only what :func:`furniture_sim.metrics.compute_metrics` keeps of both (each
  agent's smallest clearance, the steps with a virtual collision, the smallest Gamma), skipping the
  pairs that cannot change it: exactly the same numbers, several times faster.
- :func:`wall_extremes`: each agent's smallest clearance to the walls' surfaces over a run (from the
  geometry alone, :func:`furniture_dsm.law.walls.box_segment_distance`) and the smallest Gamma of a
  wall at its control points (the law's own :func:`furniture_dsm.law.walls.wall_field`).

:func:`warm_up` compiles (or loads) them; the campaign calls it before it forks its workers.
"""

from __future__ import annotations

import math

import numpy as np

from furniture_dsm.law.jit import njit
from furniture_dsm.law.shapes import shape_field
from furniture_dsm.law.walls import box_segment_distance, point_segment_distance, wall_field

__all__ = ["box_distance", "clearance_series", "cross_clearance", "gamma_series", "run_extremes", "wall_extremes",
           "warm_up"]

#: Corner signs of a box, counter-clockwise (as furniture_dsm.law.shapes.box_vertices).
_SIGNS = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])

#: How far below its computed value a pruning bound is taken, m (and in Gamma). The bounds are exact
#: lower bounds in real arithmetic, but for a circle the bound and the kernel compute the same distance
#: along different roundings (one ulp apart): a bound a rounding above the kernel's value would skip a
#: pair whose value is the minimum. 1 nm is far above that rounding for scenes within 1e6 m of the origin.
_BOUND_SLACK = 1e-9


@njit(inline="always")
def _vertices(x, y, yaw, hx, hy, signs, out):
    c = math.cos(yaw)
    s = math.sin(yaw)
    for v in range(4):
        lx = signs[v, 0] * hx
        ly = signs[v, 1] * hy
        out[v, 0] = c * lx - s * ly + x
        out[v, 1] = s * lx + c * ly + y


@njit(inline="always")
def _edges_distance(va, vb):
    """Smallest distance from a vertex of ``va`` to an edge of ``vb``, both (4, 2)."""
    best = np.inf
    for p in range(4):
        for e in range(4):
            f = (e + 1) % 4
            d = point_segment_distance(va[p, 0], va[p, 1], vb[e, 0], vb[e, 1], vb[f, 0], vb[f, 1])
            if d < best:
                best = d
    return best


@njit
def box_distance(pose_a, he_a, round_a, pose_b, he_b, round_b, signs, va, vb):
    """Signed distance (m) between two true footprints (rounded boxes), from the geometry alone.

    Parameters
    ----------
    pose_a, pose_b : (3,) [x, y, yaw] (m, m, rad). he_a, he_b : (2,) core half extents (m).
    round_a, round_b : corner radii of the true footprints (m).
    signs : (4, 2) corner signs (:data:`_SIGNS`). va, vb : (4, 2) scratch space.

    Returns
    -------
    float: > 0 apart (exact), <= 0 touching or overlapping (minus the separating-axis
    penetration depth), as :func:`furniture_dsm.law.footprint_distance`.
    """
    _vertices(pose_a[0], pose_a[1], pose_a[2], he_a[0], he_a[1], signs, va)
    _vertices(pose_b[0], pose_b[1], pose_b[2], he_b[0], he_b[1], signs, vb)
    separated = False
    penetration = np.inf
    for k in range(4):  # the two boxes' axes: yaw_a, yaw_a + pi/2, yaw_b, yaw_b + pi/2
        angle = (pose_a[2] if k < 2 else pose_b[2]) + (0.5 * math.pi if k % 2 else 0.0)
        ux = math.cos(angle)
        uy = math.sin(angle)
        lo_a = lo_b = np.inf
        hi_a = hi_b = -np.inf
        for v in range(4):
            pa = va[v, 0] * ux + va[v, 1] * uy
            pb = vb[v, 0] * ux + vb[v, 1] * uy
            lo_a = min(lo_a, pa)
            hi_a = max(hi_a, pa)
            lo_b = min(lo_b, pb)
            hi_b = max(hi_b, pb)
        overlap = min(hi_a, hi_b) - max(lo_a, lo_b)
        if overlap < 0.0:
            separated = True
        penetration = min(penetration, overlap)
    if separated:
        core = min(_edges_distance(va, vb), _edges_distance(vb, va))
    else:
        core = -penetration
    return core - round_a - round_b


@njit
def clearance_series(pose, half_extents, rounding, out):
    """Distances between true footprints at every step: ``out[t, i, j]`` (m, symmetric, inf on i = j).

    Parameters
    ----------
    pose : (T, N, 3) [x, y, yaw]. half_extents : (N, 2) m. rounding : (N,) m. out : (T, N, N), written.
    """
    t_len, n = pose.shape[0], pose.shape[1]
    signs = _SIGNS
    va = np.empty((4, 2))
    vb = np.empty((4, 2))
    for t in range(t_len):
        for i in range(n):
            out[t, i, i] = np.inf
            for j in range(i + 1, n):
                d = box_distance(pose[t, i], half_extents[i], rounding[i], pose[t, j], half_extents[j], rounding[j],
                                 signs, va, vb)
                out[t, i, j] = d
                out[t, j, i] = d


@njit
def cross_clearance(pose_a, half_extents_a, rounding_a, pose_b, half_extents_b, rounding_b, out):
    """Distances between every footprint of a set A and every one of a set B: ``out[p, q]`` (m).

    Parameters
    ----------
    pose_a : (P, 3). half_extents_a : (P, 2) m. rounding_a : (P,) m. The same for B, (Q, ...).
    out : (P, Q), written.
    """
    signs = _SIGNS
    va = np.empty((4, 2))
    vb = np.empty((4, 2))
    for p in range(pose_a.shape[0]):
        for q in range(pose_b.shape[0]):
            out[p, q] = box_distance(pose_a[p], half_extents_a[p], rounding_a[p], pose_b[q], half_extents_b[q],
                                     rounding_b[q], signs, va, vb)


@njit
def gamma_series(pose, control_points, n_points, kernel, params, out):
    """Smallest Gamma of agent j's margin at agent i's control points at every step: ``out[t, i, j]``
    (inf on i = j), evaluated by the law's compiled :func:`~furniture_dsm.law.shapes.shape_field`.

    Parameters
    ----------
    pose : (T, N, 3). control_points : (N, K, 2) body frame, m (rows beyond ``n_points[i]`` unused).
    n_points : (N,) int. kernel : (N,) int kernel ids. params : (N, 3) kernel parameters of the
    *inflated* footprints (rounding + margin). out : (T, N, N), written.
    """
    t_len, n = pose.shape[0], pose.shape[1]
    cos_yaw = np.empty(n)
    sin_yaw = np.empty(n)
    for t in range(t_len):
        for i in range(n):
            cos_yaw[i] = math.cos(pose[t, i, 2])
            sin_yaw[i] = math.sin(pose[t, i, 2])
        for i in range(n):
            c = cos_yaw[i]
            s = sin_yaw[i]
            for j in range(n):
                out[t, i, j] = np.inf
            for k in range(n_points[i]):
                bx = control_points[i, k, 0]
                by = control_points[i, k, 1]
                px = c * bx - s * by + pose[t, i, 0]
                py = s * bx + c * by + pose[t, i, 1]
                for j in range(n):
                    if j == i:
                        continue
                    g = shape_field(kernel[j], px, py, pose[t, j, 0], pose[t, j, 1], cos_yaw[j], sin_yaw[j],
                                    params[j, 0], params[j, 1], params[j, 2])[0]
                    if g < out[t, i, j]:
                        out[t, i, j] = g


@njit
def run_extremes(pose, half_extents, rounding, radius, control_points, n_points, kernel, params, radius_inflated,
                 agent_min_clearance, collision_step):
    """What the run metrics keep of :func:`clearance_series` and :func:`gamma_series`, without the
    (T, N, N) arrays and skipping pairs that cannot matter; returns the smallest Gamma.

    A pair's clearance is at least ``|c_i - c_j| - R_i - R_j`` (R: enclosing radii), a point's Gamma
    of footprint j at least ``1 + |p - c_j| - R'_j`` (R': of the inflated footprint). A pair is
    evaluated only when that bound is below what it could change (the agents' smallest clearance so
    far; 1 or the smallest Gamma so far), so the results equal the full computation exactly.

    Parameters
    ----------
    pose, half_extents, rounding : as :func:`clearance_series`. radius : (N,) enclosing radii of the
    true footprints, m. control_points, n_points, kernel, params : as :func:`gamma_series`.
    radius_inflated : (N,) enclosing radii of the inflated footprints, m.
    agent_min_clearance : (N,) written: each agent's smallest clearance to any other, m (inf alone).
    collision_step : (T,) bool written: some control point inside another agent's margin (Gamma < 1).

    Returns
    -------
    float: the smallest Gamma of any agent at any other agent's control point (inf alone).
    """
    t_len, n = pose.shape[0], pose.shape[1]
    signs = _SIGNS
    va = np.empty((4, 2))
    vb = np.empty((4, 2))
    cos_yaw = np.empty(n)
    sin_yaw = np.empty(n)
    min_gamma = np.inf
    for i in range(n):
        agent_min_clearance[i] = np.inf
    for t in range(t_len):
        collision_step[t] = False
        for i in range(n):
            cos_yaw[i] = math.cos(pose[t, i, 2])
            sin_yaw[i] = math.sin(pose[t, i, 2])
        for i in range(n):
            for j in range(i + 1, n):
                bound = (math.hypot(pose[t, i, 0] - pose[t, j, 0], pose[t, i, 1] - pose[t, j, 1])
                         - radius[i] - radius[j] - _BOUND_SLACK)
                if bound < agent_min_clearance[i] or bound < agent_min_clearance[j]:
                    d = box_distance(pose[t, i], half_extents[i], rounding[i], pose[t, j], half_extents[j],
                                     rounding[j], signs, va, vb)
                    agent_min_clearance[i] = min(agent_min_clearance[i], d)
                    agent_min_clearance[j] = min(agent_min_clearance[j], d)
        for i in range(n):
            for k in range(n_points[i]):
                bx = control_points[i, k, 0]
                by = control_points[i, k, 1]
                px = cos_yaw[i] * bx - sin_yaw[i] * by + pose[t, i, 0]
                py = sin_yaw[i] * bx + cos_yaw[i] * by + pose[t, i, 1]
                for j in range(n):
                    if j == i:
                        continue
                    bound = 1.0 + math.hypot(px - pose[t, j, 0], py - pose[t, j, 1]) - radius_inflated[j] - _BOUND_SLACK
                    if bound >= 1.0 and bound >= min_gamma:
                        continue
                    g = shape_field(kernel[j], px, py, pose[t, j, 0], pose[t, j, 1], cos_yaw[j], sin_yaw[j],
                                    params[j, 0], params[j, 1], params[j, 2])[0]
                    if g < 1.0:
                        collision_step[t] = True
                    if g < min_gamma:
                        min_gamma = g
    return min_gamma


@njit
def wall_extremes(pose, half_extents, rounding, control_points, n_points, segments, wall_start,
                  agent_wall_clearance, agent_wall_gamma):
    """Each agent's smallest distance to any wall's surface and smallest wall Gamma over a run.

    Parameters
    ----------
    pose : (T, N, 3). half_extents : (N, 2) m. rounding : (N,) the footprints' body rounding, m.
    control_points, n_points : as :func:`gamma_series`. segments, wall_start : the walls
    (:class:`furniture_dsm.law.walls.PackedWalls`).
    agent_wall_clearance : (N,) written: the smallest distance (m) from agent i's true footprint to a
        wall's true surface (<= 0: touching or overlapping; inf without walls).
    agent_wall_gamma : (N,) written: the smallest Gamma of a wall (inflated by its margin) at agent i's
        control points (< 1: a control point inside a wall's margin; inf without walls).
    """
    t_len, n = pose.shape[0], pose.shape[1]
    n_walls = wall_start.shape[0] - 1
    for i in range(n):
        agent_wall_clearance[i] = np.inf
        agent_wall_gamma[i] = np.inf
    for t in range(t_len):
        for i in range(n):
            x, y, yaw = pose[t, i, 0], pose[t, i, 1], pose[t, i, 2]
            for s in range(segments.shape[0]):
                d = box_segment_distance(x, y, yaw, half_extents[i, 0], half_extents[i, 1], segments[s, 0],
                                         segments[s, 1], segments[s, 2], segments[s, 3]) - segments[s, 4] - rounding[i]
                agent_wall_clearance[i] = min(agent_wall_clearance[i], d)
            c = math.cos(yaw)
            sn = math.sin(yaw)
            for k in range(n_points[i]):
                bx = control_points[i, k, 0]
                by = control_points[i, k, 1]
                px = c * bx - sn * by + x
                py = sn * bx + c * by + y
                for w in range(n_walls):
                    g = wall_field(px, py, segments, wall_start[w], wall_start[w + 1])[0]
                    agent_wall_gamma[i] = min(agent_wall_gamma[i], g)


def warm_up() -> None:
    """Compile (or load from the cache) every kernel of this module on a tiny input."""
    pose = np.zeros((1, 2, 3))
    pose[0, 1, 0] = 3.0
    out = np.empty((1, 2, 2))
    clearance_series(pose, np.ones((2, 2)), np.zeros(2), out)
    cross_clearance(pose[0], np.ones((2, 2)), np.zeros(2), pose[0], np.ones((2, 2)), np.zeros(2), out[0])
    cps, n_points, kernel, params = np.zeros((2, 1, 2)), np.ones(2, np.int64), np.zeros(2, np.int64), np.ones((2, 3))
    gamma_series(pose, cps, n_points, kernel, params, out)
    run_extremes(pose, np.ones((2, 2)), np.zeros(2), np.ones(2), cps, n_points, kernel, params, np.ones(2),
                 np.empty(2), np.empty(1, np.bool_))
    segments = np.array([[-5.0, -5.0, 5.0, -5.0, 0.1, 0.9]])
    wall_extremes(pose, np.ones((2, 2)), np.zeros(2), cps, n_points, segments, np.array([0, 1], np.int64),
                  np.empty(2), np.empty(2))
