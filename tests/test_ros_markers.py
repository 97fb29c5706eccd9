"""furniture_dsm.ros.markers: the /markers MarkerArray of a scene."""

from __future__ import annotations

import numpy as np
from visualization_msgs.msg import Marker

from furniture_dsm.law import Circle, Rectangle
from furniture_dsm.ros.convert import stamp_to_ns
from furniture_dsm.ros.markers import MARKERS_PER_AGENT, PATH_MAX_POINTS, PATH_MIN_STEP_M, SceneMarkers, scene_markers


def test_scene_markers_shapes_and_frames():
    fps = [Rectangle(2.0, 1.0, 0.9), Circle(0.3, 0.4)]
    poses = np.array([[0.0, 0.0, 0.3], [3.0, 1.0, 0.0]])
    goals = np.array([[5.0, 5.0, 0.0], [3.0, 1.0, 0.0]])
    arr = scene_markers(["bed1", "nurse"], fps, poses, goals, 2_500_000_000, controlled=[True, False])
    m = arr.markers
    assert len(m) == MARKERS_PER_AGENT * 2
    assert [x.id for x in m] == list(range(10))
    assert [x.ns for x in m] == ["bed1"] * 5 + ["nurse"] * 5
    assert {x.header.frame_id for x in m} == {"map"}
    assert {stamp_to_ns(x.header.stamp) for x in m} == {2_500_000_000}
    for strip in (m[0], m[1], m[2], m[5], m[6]):
        assert strip.type == Marker.LINE_STRIP and strip.points[0] == strip.points[-1]  # closed
    assert m[3].type == Marker.TEXT_VIEW_FACING and m[3].text == "bed1"
    assert (m[3].pose.position.x, m[3].pose.position.y) == (0.0, 0.0)
    assert m[7].action == Marker.DELETE  # no goal for an uncontrolled body
    assert m[4].type == m[9].type == Marker.LINE_STRIP and len(m[4].points) == 2  # a path: where it started
    goal_xy = np.array([[p.x, p.y] for p in m[2].points])
    np.testing.assert_allclose(goal_xy.mean(axis=0), [5.0, 5.0], atol=0.6)


def test_path_follows_the_body_and_stays_bounded():
    markers = SceneMarkers(["bed1"], [Rectangle(2.0, 1.0, 0.9)])
    goal = np.array([[9.0, 0.0, 0.0]])
    xs = np.arange(0.0, 3 * PATH_MAX_POINTS * PATH_MIN_STEP_M, 0.5 * PATH_MIN_STEP_M)  # half a step per update
    for k, x in enumerate(xs):
        path = markers.update(np.array([[x, 1.0, 0.0]]), goal, k).markers[4]
        assert len(path.points) <= PATH_MAX_POINTS + 1
    pts = np.array([[p.x, p.y] for p in path.points])
    assert pts[0].tolist() == [0.0, 1.0] and pts[-1, 0] >= xs[-1] - PATH_MIN_STEP_M  # the whole path, start to now
    assert np.all(np.diff(pts[1:, 0]) >= PATH_MIN_STEP_M - 1e-12) and np.all(pts[:, 1] == 1.0)
