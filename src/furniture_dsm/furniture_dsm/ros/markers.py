"""The ``/markers`` MarkerArray of a scene (RViz, Foxglove): footprints, margins, goals, labels.

Built once per scene and only placed at each step (the outlines are computed in the body frame
once), so publishing it every step stays cheap. All markers are in ``map``.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from ..law import Shape
from .convert import MAP_FRAME, ns_to_stamp

__all__ = ["SceneMarkers", "scene_markers", "MARKERS_PER_AGENT", "TAB10", "PATH_MIN_STEP_M", "PATH_MAX_POINTS"]

#: Matplotlib's tab10, so that markers and the PNG plots agree on colours.
TAB10 = ((0.122, 0.467, 0.706), (1.0, 0.498, 0.055), (0.173, 0.627, 0.173), (0.839, 0.153, 0.157),
          (0.58, 0.404, 0.741), (0.549, 0.337, 0.294), (0.89, 0.467, 0.761), (0.498, 0.498, 0.498),
          (0.737, 0.741, 0.133), (0.09, 0.745, 0.812))
#: Markers per agent, in id order: footprint, margin, goal, label, path.
MARKERS_PER_AGENT = 5
#: The path gets a point when the body moved at least this far from the previous one (m) ...
PATH_MIN_STEP_M = 0.05
#: ... and keeps at most this many: beyond, every other point is dropped (the whole path, coarser).
PATH_MAX_POINTS = 1000


def _marker(ns: str, marker_id: int, kind: int, colour: ColorRGBA) -> Marker:
    m = Marker()
    m.header.frame_id = MAP_FRAME
    m.ns = ns
    m.id = marker_id
    m.type = kind
    m.action = Marker.ADD
    m.pose.orientation.w = 1.0
    m.color = colour
    return m


def _closed(outline) -> np.ndarray:
    outline = np.asarray(outline, float)
    return np.concatenate((outline, outline[:1]))


def _points(outline_body: np.ndarray, pose) -> list:
    """Closed body-frame outline (V, 2) placed at ``pose``, as geometry_msgs/Point."""
    x, y, yaw = (float(v) for v in pose)
    c, s = math.cos(yaw), math.sin(yaw)
    px = (c * outline_body[:, 0] - s * outline_body[:, 1] + x).tolist()
    py = (s * outline_body[:, 0] + c * outline_body[:, 1] + y).tolist()
    return [Point(x=a, y=b) for a, b in zip(px, py)]


def _extend_path(path: Marker, x: float, y: float) -> None:
    points = path.points
    if not points:
        points.extend((Point(x=x, y=y), Point(x=x, y=y)))  # a LINE_STRIP needs two points
        return
    last = points[-1]
    if math.hypot(x - last.x, y - last.y) < PATH_MIN_STEP_M:
        return
    points.append(Point(x=x, y=y))
    if len(points) > PATH_MAX_POINTS:
        path.points = points[::2] if len(points) % 2 else [*points[::2], points[-1]]


class SceneMarkers:
    """The /markers MarkerArray of a scene, rebuilt cheaply every step.

    Per agent ``i`` (namespace = its name), ids ``5 i + 0..4``: the footprint (LINE_STRIP, solid),
    its margin (LINE_STRIP, thin: Gamma = 1), the footprint at its goal (LINE_STRIP, faint; DELETE
    for uncontrolled bodies), a TEXT label above the centre and the path travelled so far
    (LINE_STRIP of the centre, a point every :data:`PATH_MIN_STEP_M`); all in ``map``. The outlines
    are computed once in the body frame and only placed at each call; a goal marker is rebuilt only
    when the goal changes. The returned array is reused (serialize or copy it before the next call).
    """

    def __init__(self, names: Sequence[str], footprints: Sequence[Shape],
                 controlled: Sequence[bool] | None = None):
        self.names = list(names)
        self._controlled = [True] * len(self.names) if controlled is None else [bool(c) for c in controlled]
        self._body = [_closed(fp.outline()) for fp in footprints]
        self._margin = [_closed(fp.outline(inflated=True, n_arc=8)) for fp in footprints]
        self._goal_of: list = [None] * len(self.names)
        self.array = MarkerArray()
        for i, name in enumerate(self.names):
            r, g, b = TAB10[i % len(TAB10)]
            base = MARKERS_PER_AGENT * i
            body = _marker(name, base, Marker.LINE_STRIP, ColorRGBA(r=r, g=g, b=b, a=1.0))
            body.scale.x = 0.05
            margin = _marker(name, base + 1, Marker.LINE_STRIP, ColorRGBA(r=r, g=g, b=b, a=0.5))
            margin.scale.x = 0.02
            goal = _marker(name, base + 2, Marker.LINE_STRIP, ColorRGBA(r=r, g=g, b=b, a=0.35))
            goal.scale.x = 0.03
            if not self._controlled[i]:
                goal.action = Marker.DELETE
            label = _marker(name, base + 3, Marker.TEXT_VIEW_FACING, ColorRGBA(r=0.0, g=0.0, b=0.0, a=1.0))
            label.pose.position.z = 0.5
            label.scale.z = 0.35
            label.text = name
            path = _marker(name, base + 4, Marker.LINE_STRIP, ColorRGBA(r=r, g=g, b=b, a=0.8))
            path.scale.x = 0.02
            self.array.markers.extend((body, margin, goal, label, path))

    def update(self, poses, goals, stamp_ns: int) -> MarkerArray:
        """The markers at ``poses`` and ``goals`` ((N, 3) [x, y, yaw], map) stamped ``stamp_ns``."""
        stamp = ns_to_stamp(stamp_ns)
        poses = np.asarray(poses, float)
        goals = np.asarray(goals, float)
        markers = self.array.markers
        for i in range(len(self.names)):
            body, margin, goal, label, path = markers[MARKERS_PER_AGENT * i: MARKERS_PER_AGENT * (i + 1)]
            pose = poses[i]
            body.points = _points(self._body[i], pose)
            margin.points = _points(self._margin[i], pose)
            key = tuple(goals[i].tolist())
            if self._controlled[i] and key != self._goal_of[i]:
                goal.points = _points(self._body[i], key)
                self._goal_of[i] = key
            label.pose.position.x = float(pose[0])
            label.pose.position.y = float(pose[1])
            _extend_path(path, float(pose[0]), float(pose[1]))
            for m in (body, margin, goal, label, path):
                m.header.stamp = stamp
        return self.array


def scene_markers(names: Sequence[str], footprints: Sequence[Shape], poses, goals, stamp_ns: int,
                  controlled: Sequence[bool] | None = None) -> MarkerArray:
    """The MarkerArray of :class:`SceneMarkers` for one scene, built from scratch."""
    return SceneMarkers(names, footprints, controlled).update(poses, goals, stamp_ns)
