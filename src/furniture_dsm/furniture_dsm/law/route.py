"""Routes through rooms: the point an agent's attractor heads for when its goal is behind a wall
(issue 26; not in the paper: docs/interpretation.md #43), pure numpy.

The modulation avoids what lies on the way to the goal; it does not plan. Behind a wall, the goal is
a rest point of the modulated field on the wall's margin (the attractor normal to the wall leaves no
tangent speed): a bed sent through a door whose straight line passes near a jamb slides along the
wall to where the goal is straight behind it and stays there (the rooms family: 5 of 33 door scenes
under yield-hdsm). Walls are static map knowledge, so an agent plans over them as a ROS robot's global
planner does under its local controller: a visibility roadmap of the walls, the goal's cost-to-go over
it, and, at every snapshot, the attractor's point (``aim``):

- **clear**: a straight line is clear of the walls if it keeps every segment's inflated radius
  rho = thickness / 2 + margin from its centreline (a centre on it has Gamma >= 1 there).
- **nodes**: around each end of each wall segment, ``routing.directions`` points at R = rho +
  ``routing.clearance_m`` (the first one along the segment, beyond its end: into a door), and the
  midpoint of every two segment ends less than 4 R apart (a door's centre) with a point R before
  and after it along the gap's normal (the way through a door is straight across it); a node is
  kept if it is at least every segment's R from its centreline (room around it).
- **edges**: the straight line between two nodes if it is clear; the route lengths
  between all nodes once per set of walls (Floyd-Warshall, vectorised); a goal's
  cost-to-go at every node, once per goal.
- **the aim**, stateless (from the snapshot alone, as the law is): the goal itself if the straight
  line to it is clear, otherwise the clear node of least ``|p - node| + cost_to_go(node)`` (on a tie
  the one nearer the goal along the route), moved along the line to it as far as the route's length
  (the attractor saturates as for a goal that far: it slows for the goal, not at each node); no clear
  node or no route: the goal (the law as without routing). Clear from a point (or to a goal) nearer
  a wall than rho (the modulation keeps control points at the margin, not the centre) means never
  nearer that wall than the point is: a bed sliding along a wall still sees the goal ahead along it.

Without walls, or with ``routing.enabled`` false, the aim is the goal: every command is what it was.
Only the attractor's point moves (Eq 1, 9): the goal's yaw, the drag blend's goal distance (Eq 11),
the safety module's goal region (Eq 13) and arrival stay with the goal.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .jit import njit
from .shapes.distance import point_segment_distances
from .walls import PackedWalls, point_segment_distance

__all__ = ["Roadmap", "roadmap", "route_aims", "segment_distances", "clear_lines"]

#: Distance tolerance of the clearance tests (m): a node placed at exactly R is clear.
_TOL = 1e-9
#: Roadmaps kept (one per set of walls and routing parameters) and cost-to-go vectors per roadmap.
_ROADMAPS_KEPT = 16
_GOALS_KEPT = 256


@njit(inline="always")
def _segment_distance(px, py, qx, qy, ax, ay, bx, by):
    """Distance (m) between the segments p-q and a-b: 0 where they cross, else the least of the four
    end-to-segment distances."""
    o1 = (qx - px) * (ay - py) - (qy - py) * (ax - px)
    o2 = (qx - px) * (by - py) - (qy - py) * (bx - px)
    o3 = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
    o4 = (bx - ax) * (qy - ay) - (by - ay) * (qx - ax)
    if o1 * o2 < 0.0 and o3 * o4 < 0.0:
        return 0.0
    return min(min(point_segment_distance(px, py, ax, ay, bx, by), point_segment_distance(qx, qy, ax, ay, bx, by)),
               min(point_segment_distance(ax, ay, px, py, qx, qy), point_segment_distance(bx, by, px, py, qx, qy)))


@njit
def _clear_pairs(p, q, segments, radius, out):
    """``out[i]``: the line p[i]-q[i] keeps ``min(rho_s, d_s(p[i]), d_s(q[i]))`` from every segment s."""
    for i in range(p.shape[0]):
        ok = True
        for s in range(segments.shape[0]):
            ax, ay, bx, by = segments[s, 0], segments[s, 1], segments[s, 2], segments[s, 3]
            need = min(radius[s], min(point_segment_distance(p[i, 0], p[i, 1], ax, ay, bx, by),
                                      point_segment_distance(q[i, 0], q[i, 1], ax, ay, bx, by)))
            if _segment_distance(p[i, 0], p[i, 1], q[i, 0], q[i, 1], ax, ay, bx, by) < need - _TOL:
                ok = False
                break
        out[i] = ok


@njit
def _segment_distances(p, q, a, b, out):
    for i in range(p.shape[0]):
        out[i] = _segment_distance(p[i, 0], p[i, 1], q[i, 0], q[i, 1], a[i, 0], a[i, 1], b[i, 0], b[i, 1])


def _flat(*arrays):
    """The arrays (..., 2) broadcast together, as contiguous (P, 2) rows, and their common shape."""
    arrays = np.broadcast_arrays(*(np.asarray(v, float) for v in arrays))
    shape = arrays[0].shape[:-1]
    return [np.ascontiguousarray(v.reshape(-1, 2)) for v in arrays], shape


def segment_distances(p, q, a, b) -> np.ndarray:
    """Distance (m) between segments ``p``-``q`` and ``a``-``b`` (arrays (..., 2) broadcast together): 0
    where they cross, else the least of the four end-to-segment distances."""
    (p, q, a, b), shape = _flat(p, q, a, b)
    out = np.empty(p.shape[0])
    _segment_distances(p, q, a, b, out)
    return out.reshape(shape)


def clear_lines(p, q, segments: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Whether each straight line ``p``-``q`` ((..., 2) m, broadcast) keeps clear of every wall segment:
    at least ``min(rho_s, d_s(p), d_s(q))`` from segment s's centreline, rho = ``radius`` (S,) and d_s the
    ends' own distances (an end nearer a wall than rho: the line may not come nearer than that end). (...) bool."""
    (p, q), shape = _flat(p, q)
    out = np.empty(p.shape[0], np.bool_)
    _clear_pairs(p, q, np.ascontiguousarray(segments, float), np.ascontiguousarray(radius, float), out)
    return out.reshape(shape)


@dataclass(eq=False)
class Roadmap:
    """The visibility roadmap of a set of walls (see the module).

    Attributes
    ----------
    segments : (S, 6) the walls' segments (:data:`~furniture_dsm.law.walls.SEGMENT_COLUMNS`).
    radius : (S,) m, each segment's inflated radius rho = thickness / 2 + margin: a clear line keeps it.
    nodes : (K, 2) m, map frame. between : (K, K) m, route length between two nodes (inf: no route).
    """

    segments: np.ndarray
    radius: np.ndarray
    nodes: np.ndarray
    between: np.ndarray
    _cost: "OrderedDict[tuple, np.ndarray]" = field(default_factory=OrderedDict, repr=False)

    @classmethod
    def build(cls, segments: np.ndarray, clearance_m: float, directions: int) -> "Roadmap":
        """The roadmap of ``segments`` (S, 6) with ``routing.clearance_m`` and ``routing.directions``."""
        segments = np.ascontiguousarray(segments, float).reshape(-1, 6)
        radius = segments[:, 4] + segments[:, 5]  # lines: the control points' margin (Gamma >= 1 on the way)
        placed = radius + float(clearance_m)  # nodes: that much farther, so that a route has room
        nodes = _candidate_nodes(segments, placed, int(directions))
        if nodes.shape[0]:
            a, b = segments[:, 0:2], segments[:, 2:4]
            keep = (point_segment_distances(nodes[:, None, :], a, b) >= placed - _TOL).all(axis=1)
            nodes = nodes[keep]
        k = nodes.shape[0]
        if k == 0:
            return cls(segments, radius, nodes, np.zeros((0, 0)))
        seen = clear_lines(nodes[:, None, :], nodes[None, :, :], segments, radius)
        length = np.hypot(*np.moveaxis(nodes[:, None, :] - nodes[None, :, :], -1, 0))
        between = np.where(seen, length, np.inf)
        np.fill_diagonal(between, 0.0)
        for via in range(k):  # Floyd-Warshall, once per set of walls (K is tens to a few hundred nodes)
            np.minimum(between, between[:, via, None] + between[None, via, :], out=between)
        return cls(segments, radius, nodes, between)

    def cost_to_go(self, goal) -> np.ndarray:
        """(K,) m: the route length from each node to ``goal`` (x, y) (inf: none), cached per goal."""
        key = (float(goal[0]), float(goal[1]))
        cost = self._cost.get(key)
        if cost is None:
            g = np.asarray(key)
            direct = np.where(clear_lines(self.nodes, g, self.segments, self.radius),
                              np.hypot(*(self.nodes - g).T), np.inf)
            cost = (self.between + direct[None, :]).min(axis=1) if self.nodes.shape[0] else direct
            if len(self._cost) >= _GOALS_KEPT:
                self._cost.popitem(last=False)
            self._cost[key] = cost
        return cost

    def aims(self, points, goals) -> np.ndarray:
        """(n, 2) m: the attractor's point of agents at ``points`` (n, 2) with goals ``goals`` (n, 2)."""
        points = np.asarray(points, float).reshape(-1, 2)
        goals = np.asarray(goals, float).reshape(-1, 2)
        out = goals.copy()
        blocked = np.flatnonzero(~clear_lines(points, goals, self.segments, self.radius))
        if blocked.size == 0 or self.nodes.shape[0] == 0:
            return out
        seen = clear_lines(points[blocked, None, :], self.nodes[None, :, :], self.segments, self.radius)
        for row, i in enumerate(blocked):
            cost = self.cost_to_go(goals[i])
            reach = np.hypot(*(self.nodes - points[i]).T)
            score = np.where(seen[row], reach + cost, np.inf)
            best = score.min()
            if not np.isfinite(best):
                continue  # no route from here: the goal, as without routing
            tied = np.flatnonzero(score <= best + 1e-6)
            k = tied[np.argmin(cost[tied])]
            # towards the node, as far as the route's length: the attractor (Eq 1, 9) slows for the goal
            # only, not at every node
            out[i] = points[i] + (self.nodes[k] - points[i]) * (best / max(reach[k], 1e-9))
        return out


def _candidate_nodes(segments: np.ndarray, radius: np.ndarray, directions: int) -> np.ndarray:
    """Ring points around every segment end and midpoints of close segment ends, before the clearance test."""
    rows = []
    for s in range(segments.shape[0]):
        a, b = segments[s, 0:2], segments[s, 2:4]
        axis = b - a
        heading = np.arctan2(axis[1], axis[0]) if np.any(axis) else 0.0
        angles = heading + 2.0 * np.pi * np.arange(directions) / directions
        ring = np.column_stack([np.cos(angles), np.sin(angles)]) * radius[s]
        rows.append(b + ring)  # the first beyond b, along the segment
        rows.append(a - ring)  # the first beyond a
    ends = np.concatenate([segments[:, 0:2], segments[:, 2:4]])
    reach = np.concatenate([radius, radius])
    i, j = np.triu_indices(ends.shape[0], 1)
    gap = np.hypot(*(ends[i] - ends[j]).T)
    close = (gap > _TOL) & (gap < 2.0 * (reach[i] + reach[j]))
    i, j, gap = i[close], j[close], gap[close]
    centre = 0.5 * (ends[i] + ends[j])
    across = (ends[j] - ends[i])[:, ::-1] * np.array([1.0, -1.0]) / gap[:, None]  # the gap's normal
    depth = np.maximum(reach[i], reach[j])[:, None]
    rows.extend([centre, centre + depth * across, centre - depth * across])  # a door's centre, before and after it
    nodes = np.concatenate(rows) if rows else np.empty((0, 2))
    return np.unique(np.round(nodes, 9), axis=0)


_ROADMAPS: "OrderedDict[tuple, Roadmap]" = OrderedDict()


def roadmap(walls: PackedWalls, clearance_m: float, directions: int) -> Roadmap:
    """The :class:`Roadmap` of ``walls``, built once per set of walls and parameters (cached)."""
    key = (walls.segments.tobytes(), float(clearance_m), int(directions))
    rm = _ROADMAPS.get(key)
    if rm is None:
        rm = Roadmap.build(walls.segments, clearance_m, directions)
        if len(_ROADMAPS) >= _ROADMAPS_KEPT:
            _ROADMAPS.popitem(last=False)
        _ROADMAPS[key] = rm
    else:
        _ROADMAPS.move_to_end(key)
    return rm


def route_aims(walls: PackedWalls, poses, goals, routing) -> Optional[np.ndarray]:
    """The attractor's points (n, 2) m of agents at ``poses`` (n, >= 2: x, y first) heading for ``goals``
    (n, >= 2); None (the goals themselves) without walls or with ``routing.enabled`` false (nothing
    sliced or copied then: the law's path without walls). ``routing``:
    :class:`~furniture_dsm.law.params.RoutingParams`."""
    if len(walls) == 0 or not routing.enabled:
        return None
    poses, goals = np.asarray(poses, float), np.asarray(goals, float)
    return roadmap(walls, routing.clearance_m, routing.directions).aims(poses[:, :2], goals[:, :2])
