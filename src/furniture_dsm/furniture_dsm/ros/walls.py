"""The ward's static walls on ROS: ``/ward/walls`` (furniture_msgs/Walls), latched, and their markers.

The state source (the simulator) publishes the scenario's walls once, latched, as it publishes the
ward state; an agent takes them only from its verified state source, so an agent started without the
scenario avoids them all the same (issue 26). :func:`walls_from_msg` checks a message as every
message is checked (sizes, finite numbers, the law's input bounds), and refuses the whole message
on the first bad field: a wall half-read would be a wall missing.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from furniture_msgs.msg import Walls
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from ..errors import ConfigError
from ..law.params import InputParams
from ..law.walls import Wall, walls_from_arrays
from .convert import MAP_FRAME, ns_to_stamp

__all__ = ["WALLS_TOPIC", "WALLS_TYPE", "WALL_MARKERS_TOPIC", "MAX_WALL_POINTS", "walls_msg", "walls_from_msg",
           "wall_markers"]

#: Where the state source publishes the walls (latched).
WALLS_TOPIC = "/ward/walls"
WALLS_TYPE = "furniture_msgs/msg/Walls"
#: The walls as RViz/Foxglove markers (latched): each wall's body and its margin.
WALL_MARKERS_TOPIC = "/ward/wall_markers"
#: A walls message with more points is refused (a bound on the message, as every message has).
MAX_WALL_POINTS = 100_000
#: Marker colours: the wall's body (dark grey) and its margin (light, translucent).
_BODY_RGBA = (0.25, 0.25, 0.25, 1.0)
_MARGIN_RGBA = (0.5, 0.5, 0.5, 0.25)


def walls_msg(walls: Sequence[Wall], stamp_ns: int = 0) -> Walls:
    """The ``furniture_msgs/Walls`` of ``walls`` (a struct of arrays; see the message), stamped ``stamp_ns``.

    The simulator publishes none without walls: rclpy serializes a message whose ``float64[]`` are all
    empty with 16 trailing bytes more than its content (measured), which rosbags' reader refuses."""
    msg = Walls()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = MAP_FRAME
    points = [w.points_array for w in walls]
    msg.start = [int(v) for v in np.concatenate(([0], np.cumsum([len(p) for p in points])))]
    flat = np.concatenate(points) if points else np.empty((0, 2))
    msg.x = [float(v) for v in flat[:, 0]]
    msg.y = [float(v) for v in flat[:, 1]]
    msg.thickness = [float(w.thickness) for w in walls]
    msg.margin = [float(w.margin) for w in walls]
    return msg


def walls_from_msg(msg, source: str = WALLS_TOPIC, inputs: InputParams = InputParams()) -> tuple[Wall, ...]:
    """The walls of a ``furniture_msgs/Walls`` message (an rclpy message, or a rosbags one from a bag):
    its frame must be ``map``, its arrays are checked by :func:`furniture_dsm.law.walls.walls_from_arrays`.

    Raises
    ------
    ConfigError
        ``source: FIELD: PROBLEM`` on the first bad field (``header.frame_id`` or those of
        :func:`~furniture_dsm.law.walls.walls_from_arrays`). Drop such a message.
    """
    frame = str(msg.header.frame_id)
    if frame != MAP_FRAME:
        raise ConfigError(source, "header.frame_id", f"must be {MAP_FRAME!r}, got {frame[:40]!r}")
    return walls_from_arrays(msg.start, msg.x, msg.y, msg.thickness, msg.margin, source, inputs, MAX_WALL_POINTS)


def _outline_marker(ns: str, marker_id: int, rgba, outline) -> Marker:
    m = Marker()
    m.header.frame_id = MAP_FRAME
    m.ns, m.id, m.type, m.action = ns, marker_id, Marker.LINE_STRIP, Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x = 0.03
    m.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
    closed = np.concatenate((outline, outline[:1]))
    m.points = [Point(x=float(px), y=float(py), z=0.0) for px, py in closed]
    return m


def wall_markers(walls: Sequence[Wall], stamp_ns: int = 0) -> MarkerArray:
    """Every wall segment's capsule outline (ns ``walls``) and its margin's (ns ``wall_margins``), in map."""
    out, k = MarkerArray(), 0
    for wall in walls:
        for body, inflated in zip(wall.outline(), wall.outline(inflated=True)):
            out.markers.append(_outline_marker("walls", k, _BODY_RGBA, body))
            out.markers.append(_outline_marker("wall_margins", k, _MARGIN_RGBA, inflated))
            k += 1
    for m in out.markers:
        m.header.stamp = ns_to_stamp(stamp_ns)
    return out
