"""furniture_dsm.ros.convert: messages <-> numpy at the edge (no ROS graph needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from furniture_msgs.msg import AgentDescription
from geometry_msgs.msg import Point, PoseStamped
from rclpy.serialization import deserialize_message, serialize_message

from furniture_dsm.ros import convert as rc
from furniture_dsm.errors import ConfigError
from furniture_dsm.law import Circle, Rectangle

YAWS = [0.0, 0.3, -0.3, math.pi / 2, -math.pi / 2, 3.0, -3.0, math.pi, -math.pi + 1e-12, 1e-300]


@pytest.mark.parametrize("yaw", YAWS)
def test_quaternion_round_trip(yaw):
    back = rc.quaternion_to_yaw(rc.yaw_to_quaternion(yaw))
    expected = math.pi if yaw == -math.pi else yaw
    assert -math.pi < back <= math.pi
    assert back == pytest.approx(expected, abs=1e-15)


def test_quaternion_to_yaw_accepts_a_non_unit_quaternion():
    q = rc.yaw_to_quaternion(1.0)
    q.z, q.w = 3 * q.z, 3 * q.w
    assert rc.quaternion_to_yaw(q) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("stamp_ns", [0, 1, 999_999_999, 1_000_000_000, 15_150_000_000])
def test_stamp_round_trip(stamp_ns):
    t = rc.ns_to_stamp(stamp_ns)
    assert 0 <= t.nanosec < 1_000_000_000
    assert rc.stamp_to_ns(t) == stamp_ns


def test_odometry_carries_the_twist_in_the_child_frame():
    """REP 105: heading +y and moving along +y in map is +x in the body frame."""
    msg = rc.odometry_msg("bed1", 5, [1.0, 2.0, math.pi / 2], [0.0, 0.5, 0.1])
    assert (msg.header.frame_id, msg.child_frame_id) == ("map", "bed1/base_link")
    assert msg.twist.twist.linear.x == pytest.approx(0.5)
    assert msg.twist.twist.linear.y == pytest.approx(0.0, abs=1e-16)
    assert msg.twist.twist.angular.z == 0.1
    stamp, pose, twist = rc.odometry_state(msg)
    assert stamp == 5
    np.testing.assert_allclose(pose, [1.0, 2.0, math.pi / 2], atol=1e-15)
    np.testing.assert_allclose(twist, [0.0, 0.5, 0.1], atol=1e-15)


@pytest.mark.parametrize("name", ["a", "ab", "abc", "bed1", "bed10", "a_very_long_agent_name_17"])
@pytest.mark.parametrize("yaw", [0.0, 2.5, -math.pi / 3, math.pi])
def test_odometry_state_cdr_equals_deserialization(name, yaw):
    msg = rc.odometry_msg(name, 123_456_789_012, [1.5, -2.25, yaw], [0.1, -0.2, 0.3])
    for frame in ("map", "", "w"):
        msg.header.frame_id = frame
        a = rc.odometry_state(msg)
        b = rc.odometry_state_cdr(serialize_message(msg))
        assert a[0] == b[0]
        assert np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])


def test_twist_message_is_planar_body_frame():
    msg = rc.twist_msg([0.5, -0.25, 0.75])
    assert (msg.linear.x, msg.linear.y, msg.linear.z) == (0.5, -0.25, 0.0)
    assert (msg.angular.x, msg.angular.y, msg.angular.z) == (0.0, 0.0, 0.75)
    np.testing.assert_array_equal(rc.twist_body(msg), [0.5, -0.25, 0.75])


def test_goal_from_pose_stamped():
    np.testing.assert_allclose(rc.goal_from_pose_stamped(rc.pose_stamped_msg([1.0, 2.0, -0.5])), [1.0, 2.0, -0.5])
    unframed = rc.pose_stamped_msg([1.0, 2.0, 0.0])
    unframed.header.frame_id = ""
    np.testing.assert_allclose(rc.goal_from_pose_stamped(unframed), [1.0, 2.0, 0.0])
    other = PoseStamped()
    other.header.frame_id = "odom"
    with pytest.raises(ConfigError, match="header.frame_id: must be 'map', got 'odom'"):
        rc.goal_from_pose_stamped(other)
    nan = rc.pose_stamped_msg([float("nan"), 0.0, 0.0])
    with pytest.raises(ConfigError, match="pose: must be finite"):
        rc.goal_from_pose_stamped(nan)


@pytest.mark.parametrize("footprint, priority, law", [
    (Rectangle(2.0, 1.0, 0.9), 1.0, "yield-hdsm"),
    (Rectangle(1.0, 0.6, 0.0, [(0.3, 0.1)]), 2.5, "safe-hdsm"),
    (Circle(0.3, 0.4), 0.5, ""),
])
def test_description_round_trip_through_the_wire(footprint, priority, law):
    gid = bytes(range(3, 3 + rc.GID_BYTES))
    msg = rc.description_msg("bed1", footprint, priority, law, stamp_ns=1_500_000_000, cmd_vel_gid=gid)
    assert msg.protocol_version == rc.PROTOCOL_VERSION == AgentDescription.PROTOCOL_VERSION
    assert msg.header.frame_id == "bed1/base_link" and rc.stamp_to_ns(msg.header.stamp) == 1_500_000_000
    assert msg.shape == footprint.kind and list(msg.dimension_names) == list(footprint.dimension_names())
    back = deserialize_message(serialize_message(msg), AgentDescription)
    assert rc.description_from_msg(back, "bed1") == (footprint, priority, law, gid)
    assert rc.description_from_msg(rc.description_msg("bed1", footprint, priority), "bed1").cmd_vel_gid == b""


def _bad(**change):
    msg = rc.description_msg("bed1", Rectangle(2.0, 1.0, 0.9), 1.0, "safe-hdsm")
    for key, value in change.items():
        setattr(msg, key, value)
    return msg


@pytest.mark.parametrize("change, field", [
    (dict(protocol_version=rc.PROTOCOL_VERSION + 1), "protocol_version"),
    (dict(shape="hexagon"), "shape"),
    (dict(dimensions=[-1.0, 1.0]), "length"),
    (dict(dimensions=[2.0]), "dimensions"),
    (dict(dimension_names=["length", "length"]), "dimensions"),
    (dict(dimension_names=["radius", "width"]), "radius"),
    (dict(margin=-0.1), "margin"),
    (dict(priority=0.0), "priority"),
    (dict(priority=float("nan")), "priority"),
    (dict(control_points=[Point(x=float("nan"))]), "control_points[0][0]"),
    (dict(control_points=[Point()] * (rc.MAX_CONTROL_POINTS + 1)), "control_points"),
    (dict(algorithm="x" * (rc.MAX_LAW_CHARS + 1)), "algorithm"),
    (dict(cmd_vel_publisher_gid=b"\x01\x02"), "cmd_vel_publisher_gid"),
])
def test_bad_description_names_its_field(change, field):
    with pytest.raises(ConfigError) as err:
        rc.description_from_msg(_bad(**change), "bed1", "/bed1/description")
    assert err.value.source == "/bed1/description" and err.value.field == field


def test_description_of_another_agent_frame_is_rejected():
    with pytest.raises(ConfigError, match="header.frame_id: must be 'bed2/base_link', got 'bed1/base_link'"):
        rc.description_from_msg(_bad(), "bed2")


def test_tf_message_places_every_body_in_map():
    msg = rc.tf_msg(2_000_000_000, ["bed1", "nurse"], np.array([[1.0, 2.0, 0.5], [-1.0, 0.0, -3.0]]))
    assert [(t.header.frame_id, t.child_frame_id) for t in msg.transforms] == [("map", "bed1/base_link"),
                                                                              ("map", "nurse/base_link")]
    t = msg.transforms[0]
    assert rc.stamp_to_ns(t.header.stamp) == 2_000_000_000
    assert (t.transform.translation.x, t.transform.translation.y, t.transform.translation.z) == (1.0, 2.0, 0.0)
    assert rc.quaternion_to_yaw(t.transform.rotation) == pytest.approx(0.5, abs=1e-15)


def test_footprint_polygon_is_in_the_body_frame():
    poly = rc.footprint_polygon_msg("bed2", Rectangle(2.0, 1.0, 0.9))
    assert poly.header.frame_id == "bed2/base_link"
    pts = {(p.x, p.y) for p in poly.polygon.points}
    assert pts == {(1.0, 0.5), (-1.0, 0.5), (-1.0, -0.5), (1.0, -0.5)}


@pytest.mark.parametrize("topic, suffix, name", [
    ("/bed1/odom", "odom", "bed1"),
    ("/bed1/odom", "description", None),
    ("/a/b/odom", "odom", None),
    ("bed1/odom", "odom", None),
    ("//odom", "odom", None),
])
def test_agent_of_topic(topic, suffix, name):
    assert rc.agent_of_topic(topic, suffix) == name


# -- bad odometry is dropped, never obeyed (docs/reliability.md) --------------------------------------


def _odom_bytes(**change):
    msg = rc.odometry_msg("bed1", 5, [1.0, 2.0, 0.3], [0.2, 0.0, 0.1])
    for path, value in change.items():
        obj = msg
        *parents, leaf = path.split("__")
        for p in parents:
            obj = getattr(obj, p)
        setattr(obj, leaf, value)
    return serialize_message(msg)


def test_checked_odometry_accepts_a_good_message():
    stamp, pose, twist = rc.odometry_checked_cdr(_odom_bytes(), "bed1")
    assert stamp == 5
    np.testing.assert_allclose(pose, [1.0, 2.0, 0.3])
    np.testing.assert_allclose(twist, [0.2, 0.0, 0.1], atol=1e-15)  # back in the map frame


@pytest.mark.parametrize("change, field", [
    (dict(header__frame_id="odom"), "header.frame_id"),
    (dict(child_frame_id="bed2/base_link"), "child_frame_id"),
    (dict(pose__pose__position__x=float("nan")), "pose"),
    (dict(pose__pose__orientation__w=float("inf")), "pose"),
    (dict(twist__twist__linear__y=float("-inf")), "twist"),
    (dict(pose__pose__position__y=1e9), "pose.position"),
    (dict(pose__pose__orientation__z=0.0, pose__pose__orientation__w=0.0), "pose.orientation"),
    (dict(twist__twist__linear__x=1e3), "twist.linear"),
    (dict(twist__twist__angular__z=-1e3), "twist.angular.z"),
])
def test_checked_odometry_rejects(change, field):
    with pytest.raises(ConfigError) as err:
        rc.odometry_checked_cdr(_odom_bytes(**change), "bed1", "/bed1/odom")
    assert (err.value.source, err.value.field) == ("/bed1/odom", field)


@pytest.mark.parametrize("cut", [0, 3, 10, 40, 100, 300])
def test_checked_odometry_rejects_truncated_bytes(cut):
    with pytest.raises(ConfigError, match="malformed"):
        rc.odometry_checked_cdr(_odom_bytes()[:cut], "bed1")


@pytest.mark.parametrize("x, qz, qw, field", [
    (1e6, 0.0, 1.0, "pose.position"),
    (0.0, 0.0, 0.0, "pose.orientation"),
    (float("nan"), 0.0, 1.0, "pose"),
])
def test_absurd_goal_is_rejected(x, qz, qw, field):
    msg = rc.pose_stamped_msg([0.0, 0.0, 0.0])
    msg.pose.position.x = x
    msg.pose.orientation.z, msg.pose.orientation.w = qz, qw
    with pytest.raises(ConfigError) as err:
        rc.goal_from_pose_stamped(msg)
    assert err.value.field == field


@pytest.mark.parametrize("kind", sorted(rc.MAX_MESSAGE_BYTES))
def test_message_size_is_checked_before_parsing(kind):
    limit = rc.MAX_MESSAGE_BYTES[kind]
    rc.check_size(b"\0" * limit, kind, f"/bed1/{kind}")
    with pytest.raises(ConfigError) as err:
        rc.check_size(b"\0" * (limit + 1), kind, f"/bed1/{kind}")
    assert (err.value.source, err.value.field) == (f"/bed1/{kind}", "size")
    assert err.value.problem == f"{limit + 1} bytes, more than {limit}: dropped unread"


def test_real_messages_are_far_below_the_size_limits():
    """The limits leave room: the largest description and footprint this repository can make."""
    many = Rectangle(2.0, 1.0, 0.9, [(0.01 * i, 0.0) for i in range(rc.MAX_CONTROL_POINTS)])
    desc = rc.description_msg("a_long_agent_name_bed_0001", many, 1.0, "x" * rc.MAX_LAW_CHARS,
                              cmd_vel_gid=bytes(rc.GID_BYTES))
    assert len(serialize_message(desc)) < rc.MAX_MESSAGE_BYTES["description"] / 4
    for footprint in (many, Circle(0.3, 0.4)):
        poly = serialize_message(rc.footprint_polygon_msg("bed1", footprint))
        assert len(poly) < rc.MAX_MESSAGE_BYTES["footprint"] / 4
    odom = serialize_message(rc.odometry_msg("a_long_agent_name_bed_0001", 10**18, [1.0, 2.0, 3.0], [0.0] * 3))
    assert len(odom) < rc.MAX_MESSAGE_BYTES["odom"] / 4
    assert len(serialize_message(rc.twist_msg([1.0, 0.0, 0.0]))) < rc.MAX_MESSAGE_BYTES["cmd_vel"] / 4
    assert len(serialize_message(rc.pose_stamped_msg([1.0, 2.0, 3.0]))) < rc.MAX_MESSAGE_BYTES["goal"] / 4


def test_decode_checks_size_then_bytes_then_fields():
    """rc.decode: every fault of a received message is one ConfigError naming the topic and what failed."""
    msg = PoseStamped()
    msg.header.frame_id = "map"
    msg.pose.orientation.w = 1.0
    msg.pose.position.x = 2.0
    data = serialize_message(msg)
    goal = rc.decode(data, "goal", PoseStamped, "/b/goal", lambda m: rc.goal_from_pose_stamped(m, "/b/goal"))
    assert goal.tolist() == [2.0, 0.0, 0.0]
    assert rc.decode(data, "goal", PoseStamped, "/b/goal").pose.position.x == 2.0  # no converter: the message
    with pytest.raises(ConfigError) as err:  # too large: not parsed at all
        rc.decode(b"\0" * (rc.MAX_MESSAGE_BYTES["goal"] + 1), "goal", PoseStamped, "/b/goal")
    assert (err.value.source, err.value.field) == ("/b/goal", "size")
    with pytest.raises(ConfigError) as err:  # not a PoseStamped
        rc.decode(data[:9], "goal", PoseStamped, "/b/goal")
    assert (err.value.source, err.value.field) == ("/b/goal", "malformed") and "PoseStamped" in str(err.value)
    msg.pose.position.x = math.nan
    with pytest.raises(ConfigError) as err:  # the converter's own error passes through
        rc.decode(serialize_message(msg), "goal", PoseStamped, "/b/goal",
                  lambda m: rc.goal_from_pose_stamped(m, "/b/goal"))
    assert err.value.field.startswith("pose")


def test_run_status_texts():
    from furniture_dsm.ros.run_status import RUNNING, ended_text, parse_run

    assert parse_run(RUNNING) is None and parse_run(ended_text("converged")) == "converged"
    for bad in ("", "ended: ", "done", "ENDED: converged"):
        with pytest.raises(ValueError):
            parse_run(bad)
