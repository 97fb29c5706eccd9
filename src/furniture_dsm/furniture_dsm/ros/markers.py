"""The ``/markers`` MarkerArray of a scene (RViz, Foxglove): footprints, margins, goals, labels.

Built once per scene and only placed at each step (the outlines are computed in the body frame
once), so publishing it every step stays cheap. All markers are in ``map``. The simulator publishes
:meth:`SceneMarkers.update_cdr`'s bytes (the same markers, written without ``geometry_msgs/Point``
objects: rclpy's conversion of a 100-bed array of them took 70-300 ms, a third of the simulator's time,
docs/scale.md).
"""

from __future__ import annotations

import math
import struct
from typing import Sequence

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from ..law import Shape
from .cdr import ENCAPSULATION, U32, CdrPiece, stamp_cdr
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


_NO_POINTS = np.zeros((0, 3))


def _placed(outline_body: np.ndarray, pose) -> np.ndarray:
    """:func:`_points` as a (V, 3) float64 array (z = 0): the same numbers."""
    x, y, yaw = (float(v) for v in pose)
    c, s = math.cos(yaw), math.sin(yaw)
    out = np.zeros((len(outline_body), 3))
    out[:, 0] = c * outline_body[:, 0] - s * outline_body[:, 1] + x
    out[:, 1] = s * outline_body[:, 0] + c * outline_body[:, 1] + y
    return out


def _path_points(path: list) -> np.ndarray:
    """A path's ``[x, y]`` as (K, 3) float64 (z = 0)."""
    out = np.zeros((len(path), 3))
    out[:, :2] = path
    return out


def _path_step(path: list, x: float, y: float) -> list:
    """:func:`_extend_path` on a list of ``[x, y]`` (the bytes' path): the same points."""
    if not path:
        return [[x, y], [x, y]]
    last = path[-1]
    if math.hypot(x - last[0], y - last[1]) < PATH_MIN_STEP_M:
        return path
    path.append([x, y])
    if len(path) > PATH_MAX_POINTS:
        path = path[::2] if len(path) % 2 else [*path[::2], path[-1]]
    return path


_POSE_SCALE = struct.Struct("<10d")
_ZEROS = bytes(8)


def _marker_pieces(m: Marker) -> tuple[bytes, bytes, bytes]:
    """A marker's fixed bytes: after its stamp (frame_id, ns, id, type, action), after its pose and scale
    (color, lifetime, frame_locked) and after its points (the rest: empty colours, texture, UV
    coordinates and mesh file, its text)."""
    head = CdrPiece()
    head.string(m.header.frame_id)
    head.string(m.ns)
    head.put("iii", m.id, m.type, m.action)
    middle = CdrPiece()  # starts 8-aligned, after 10 float64
    c = m.color
    middle.put("4f", c.r, c.g, c.b, c.a)
    middle.put("iI", m.lifetime.sec, m.lifetime.nanosec)
    middle.put("B", bool(m.frame_locked), align=1)
    if len(m.colors) or len(m.uv_coordinates) or len(m.texture.data) or len(m.mesh_file.data):
        raise ValueError("a scene marker has no colours, texture, UV coordinates or mesh data")
    tail = CdrPiece()
    tail.put("I", 0)  # colors
    tail.string(m.texture_resource)
    tail.put("iI", m.texture.header.stamp.sec, m.texture.header.stamp.nanosec)
    tail.string(m.texture.header.frame_id)
    tail.string(m.texture.format)
    tail.put("I", 0)  # texture data
    tail.put("I", 0)  # uv_coordinates
    tail.string(m.text)
    tail.string(m.mesh_resource)
    tail.string(m.mesh_file.filename)
    tail.put("I", 0)  # mesh data
    tail.put("B", bool(m.mesh_use_embedded_materials), align=1)
    return head.bytes(), middle.bytes(), tail.bytes()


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
        self._cdr = None  # update_cdr's fixed bytes, goal outlines and paths (made at its first call)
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

    def update_cdr(self, poses, goals, stamp_ns: int) -> bytes:
        """:meth:`update`'s MarkerArray as serialized bytes (little-endian plain CDR), written without
        message objects: what rclpy's serialization of :meth:`update` gives (to its padding bytes, which
        are zero here; tested). Keeps its own paths: drive one SceneMarkers through one of the two."""
        if self._cdr is None:
            self._cdr = ([_marker_pieces(m) for m in self.array.markers], [None] * len(self.names),
                         [[] for _ in self.names])
        pieces, goal_points, paths = self._cdr
        poses = np.asarray(poses, float)
        goals = np.asarray(goals, float)
        stamp = stamp_cdr(int(stamp_ns))
        out = [ENCAPSULATION, U32.pack(len(pieces))]
        off = 4  # from after the encapsulation header, as CDR aligns
        markers = self.array.markers
        for i in range(len(self.names)):
            pose = poses[i]
            key = tuple(goals[i].tolist())
            if self._controlled[i] and (goal_points[i] is None or goal_points[i][0] != key):
                goal_points[i] = (key, _placed(self._body[i], key))
            paths[i] = _path_step(paths[i], float(pose[0]), float(pose[1]))
            base = MARKERS_PER_AGENT * i
            points = (_placed(self._body[i], pose), _placed(self._margin[i], pose),
                      goal_points[i][1] if goal_points[i] is not None else _NO_POINTS, _NO_POINTS,
                      _path_points(paths[i]))
            for k in range(MARKERS_PER_AGENT):
                m = markers[base + k]
                head, middle, tail = pieces[base + k]
                p, q, sc = m.pose.position, m.pose.orientation, m.scale
                x, y = (float(pose[0]), float(pose[1])) if k == 3 else (p.x, p.y)  # the label follows the body
                pts = points[k]
                count = len(pts)
                pad0 = -off % 4  # a marker starts 4-aligned (its stamp)
                off += pad0 + 8 + len(head)
                pad1 = -off % 8  # the pose's float64
                off += pad1 + 80 + len(middle)
                pad2 = -off % 4  # the points' count
                off += pad2 + 4
                pad3 = -off % 8 if count else 0  # the points' float64
                off += pad3 + 24 * count + len(tail)
                out += [_ZEROS[:pad0], stamp, head, _ZEROS[:pad1],
                        _POSE_SCALE.pack(x, y, p.z, q.x, q.y, q.z, q.w, sc.x, sc.y, sc.z), middle, _ZEROS[:pad2],
                        U32.pack(count), _ZEROS[:pad3], pts.tobytes() if count else b"", tail]
        return b"".join(out)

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
