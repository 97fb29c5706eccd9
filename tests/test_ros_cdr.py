"""furniture_dsm.ros.cdr: the raw-CDR Odometry reader equals rclpy's deserialization; the Twist, Odometry and
TFMessage writers its serialization."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from tf2_msgs.msg import TFMessage
from rclpy.serialization import deserialize_message, serialize_message

from furniture_dsm.ros import convert as rc
from furniture_dsm.ros.cdr import (OdometryWriter, is_plain_little_endian, odometry_fields, tf_cdr, twist_cdr,
                                 twist_from_cdr)
from furniture_dsm.ros.convert import twist_msg

finite = st.floats(-1e6, 1e6, allow_nan=False)
frame = st.text(st.characters(min_codepoint=33, max_codepoint=126), max_size=40)


def _odometry(stamp_ns, frame_id, child, values):
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.header.frame_id, msg.child_frame_id = frame_id, child
    p, q, t = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    p.x, p.y, q.x, q.y, q.z, q.w, t.linear.x, t.linear.y, t.angular.z = values
    p.z, t.linear.z, t.angular.x = 7.0, 8.0, 9.0  # fields the reader must skip
    msg.pose.covariance[35] = msg.twist.covariance[0] = 3.0
    return msg


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31 * 10**9 - 1), frame, frame, st.tuples(*[finite] * 9))
def test_fields_equal_the_message(stamp_ns, frame_id, child, values):
    data = serialize_message(_odometry(stamp_ns, frame_id, child, values))
    assert is_plain_little_endian(data)
    f = odometry_fields(data)
    assert f.stamp_ns == stamp_ns
    assert (f.frame_id.decode(), f.child_frame_id.decode()) == (frame_id, child)
    assert f.pose == values[:6] and f.twist == values[6:]


def test_too_short_bytes_raise():
    data = serialize_message(_odometry(5, "map", "bed1/base_link", (0.0,) * 9))
    with pytest.raises(struct.error):
        odometry_fields(data[: len(data) // 2])
    assert not is_plain_little_endian(b"\x00\x00" + data[2:])  # big-endian encapsulation
    assert math.isfinite(odometry_fields(data).pose[0])


@settings(max_examples=200, deadline=None)
@given(st.tuples(*[st.floats(allow_nan=True, allow_infinity=True)] * 3))
def test_twist_bytes_are_rclpy_s_serialization(twist):
    data = twist_cdr(twist)
    assert data == serialize_message(twist_msg(twist))  # byte for byte what the message object gives
    msg = deserialize_message(data, Twist)
    got = (msg.linear.x, msg.linear.y, msg.angular.z)
    assert all(a == b or (math.isnan(a) and math.isnan(b)) for a, b in zip(got, twist))
    assert (msg.linear.z, msg.angular.x, msg.angular.y) == (0.0, 0.0, 0.0)


agent_name = st.from_regex(r"[a-z][a-z0-9_]{0,20}", fullmatch=True)
state = st.tuples(*[st.floats(-50, 50, allow_nan=False)] * 3)


@settings(max_examples=100, deadline=None)
@given(st.lists(agent_name, max_size=12, unique=True), st.integers(0, 2**31 * 10**9 - 1), st.data())
def test_the_simulators_odometry_and_tf_bytes_are_the_messages_convert_builds(names, stamp_ns, data):
    """OdometryWriter and tf_cdr (the simulator's every step) read back as rc.odometry_msg and rc.tf_msg, at
    the same length as rclpy's serialization (its padding bytes are not initialised, so bytes are compared
    through the message; the writers' padding is zero)."""
    pose = np.array([data.draw(state) for _ in names]).reshape(-1, 3)
    twist = np.array([data.draw(state) for _ in names]).reshape(-1, 3)
    frames = [rc.body_frame(n) for n in names]
    odoms = OdometryWriter(rc.MAP_FRAME, frames)(stamp_ns, pose, twist)
    assert len(odoms) == len(names)
    for i, (name, got) in enumerate(zip(names, odoms)):
        want = rc.odometry_msg(name, stamp_ns, pose[i], twist[i])
        assert deserialize_message(got, Odometry) == want
        assert len(got) == len(serialize_message(want)) and is_plain_little_endian(got)
        assert odometry_fields(got).child_frame_id == frames[i].encode()
    tf = tf_cdr(stamp_ns, rc.MAP_FRAME, frames, pose)
    want = rc.tf_msg(stamp_ns, names, pose)
    assert deserialize_message(tf, TFMessage) == want and len(tf) == len(serialize_message(want))


@given(st.tuples(*[st.floats(allow_nan=True, allow_infinity=True)] * 6))
def test_a_twists_bytes_read_at_their_offsets_are_the_message(values):
    """twist_from_cdr (the simulator's N commands per step) reads rclpy's serialization of any Twist as
    twist_body does (NaN and infinity included: the simulator's policing sees them); bytes of another size
    or encapsulation are left to the ordinary path."""
    msg = Twist()
    (msg.linear.x, msg.linear.y, msg.linear.z, msg.angular.x, msg.angular.y, msg.angular.z) = values
    data = serialize_message(msg)
    got = np.array(twist_from_cdr(data))
    np.testing.assert_array_equal(got, rc.twist_body(deserialize_message(data, Twist)))
    assert twist_from_cdr(data + b"\x00") is None and twist_from_cdr(b"\x01\x00" + data[2:]) is None
