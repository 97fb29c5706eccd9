"""furniture_dsm.ros.markers: the /markers MarkerArray of a scene."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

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


@settings(max_examples=25, deadline=None)
@given(n=st.integers(0, 6), seed=st.integers(0, 2**32 - 1), steps=st.integers(1, 60), stride=st.floats(0.0, 2.0))
def test_the_markers_bytes_are_the_serialized_marker_array(n, seed, steps, stride):
    """update_cdr (what the simulator publishes and records) reads back as update()'s MarkerArray does
    through rclpy (float32 colours rounded alike) at the same length, step after step: bodies of both kinds,
    uncontrolled ones, goals that change, paths that grow past PATH_MAX_POINTS and are thinned."""
    rng = np.random.default_rng(seed)
    names = [f"b{i}" for i in range(n)]
    fps = [Rectangle(2.0, 1.0, 0.9) if i % 2 else Circle(0.3, 0.4) for i in range(n)]
    controlled = [bool(rng.integers(2)) for _ in range(n)]
    built, written = SceneMarkers(names, fps, controlled), SceneMarkers(names, fps, controlled)
    poses, goals = rng.uniform(-20, 20, (n, 3)), rng.uniform(-20, 20, (n, 3))
    for k in range(steps):
        poses = poses + rng.normal(0.0, stride, (n, 3))
        if rng.random() < 0.1:
            goals = rng.uniform(-20, 20, (n, 3))
        want = serialize_message(built.update(poses, goals, k * 50_000_000 + 7))
        got = written.update_cdr(poses, goals, k * 50_000_000 + 7)
        assert len(got) == len(want)
        assert deserialize_message(got, MarkerArray) == deserialize_message(want, MarkerArray)


def test_a_path_past_its_bound_is_thinned_alike_in_the_bytes():
    built, written = SceneMarkers(["b"], [Circle(0.3, 0.4)]), SceneMarkers(["b"], [Circle(0.3, 0.4)])
    for k in range(PATH_MAX_POINTS + 300):
        pose = np.array([[k * 2 * PATH_MIN_STEP_M, 0.0, 0.0]])
        want = serialize_message(built.update(pose, pose, k))
        got = written.update_cdr(pose, pose, k)
    assert len(built.array.markers[4].points) < PATH_MAX_POINTS
    assert deserialize_message(got, MarkerArray) == deserialize_message(want, MarkerArray)
