"""furniture_dsm.ros.markers: the /markers MarkerArray of a scene."""

from __future__ import annotations

import numpy as np
from visualization_msgs.msg import Marker

from furniture_dsm.law import Circle, Rectangle
from furniture_dsm.ros.convert import stamp_to_ns
from furniture_dsm.ros.markers import MARKERS_PER_AGENT, scene_markers


def test_scene_markers_shapes_and_frames():
    fps = [Rectangle(2.0, 1.0, 0.9), Circle(0.3, 0.4)]
    poses = np.array([[0.0, 0.0, 0.3], [3.0, 1.0, 0.0]])
    goals = np.array([[5.0, 5.0, 0.0], [3.0, 1.0, 0.0]])
    arr = scene_markers(["bed1", "nurse"], fps, poses, goals, 2_500_000_000, controlled=[True, False])
    m = arr.markers
    assert len(m) == MARKERS_PER_AGENT * 2
    assert [x.id for x in m] == list(range(8))
    assert [x.ns for x in m] == ["bed1"] * 4 + ["nurse"] * 4
    assert {x.header.frame_id for x in m} == {"map"}
    assert {stamp_to_ns(x.header.stamp) for x in m} == {2_500_000_000}
    for strip in (m[0], m[1], m[2], m[4], m[5]):
        assert strip.type == Marker.LINE_STRIP and strip.points[0] == strip.points[-1]  # closed
    assert m[3].type == Marker.TEXT_VIEW_FACING and m[3].text == "bed1"
    assert (m[3].pose.position.x, m[3].pose.position.y) == (0.0, 0.0)
    assert m[6].action == Marker.DELETE  # no goal for an uncontrolled body
    goal_xy = np.array([[p.x, p.y] for p in m[2].points])
    np.testing.assert_allclose(goal_xy.mean(axis=0), [5.0, 5.0], atol=0.6)
