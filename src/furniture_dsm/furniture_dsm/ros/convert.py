"""ROS 2 messages <-> the numpy conventions of the core: the edge between ROS and the maths.

This module builds and reads messages; it holds no node, no publisher and no state, so
it is tested without a ROS graph. The scene markers are in :mod:`furniture_dsm.ros.markers`, the
raw-CDR odometry reader in :mod:`furniture_dsm.ros.cdr`. The control law (:mod:`furniture_dsm.law`) never sees a
message.

Conventions
-----------
- Topics of agent ``<name>`` (in the default namespace; a ward pushed into one has them under it,
  :mod:`furniture_dsm.ros.names`): ``/<name>/description`` (furniture_msgs/AgentDescription, latched),
  ``/<name>/footprint`` (geometry_msgs/PolygonStamped, latched, body frame),
  ``/<name>/odom`` (nav_msgs/Odometry), ``/<name>/goal`` (geometry_msgs/PoseStamped),
  ``/<name>/cmd_vel`` (geometry_msgs/Twist, body frame).
- Frames: the world frame is ``map``; agent ``<name>``'s body frame is ``<name>/base_link``
  (x forward along the footprint's ``length``, y left, z up: REP 103).
- ``nav_msgs/Odometry``: pose in ``header.frame_id`` (``map``), twist in ``child_frame_id``
  (the body frame, REP 105). The core wants map-frame twists, so :func:`odometry_msg` rotates
  map -> body and :func:`odometry_state` body -> map.
- Times are integer nanoseconds (``stamp_ns``); a pose is ``(x, y, yaw)`` in m, m, rad with yaw in
  ``(-pi, pi]``; a twist ``(vx, vy, omega)`` in m/s, m/s, rad/s.

Single messages are converted with :mod:`math` on Python floats (numpy's per-call overhead
dominates at this size); arrays come back as ``(3,)`` float64.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from furniture_msgs.msg import AgentDescription
from geometry_msgs.msg import Point, Point32, PolygonStamped, PoseStamped, Quaternion, TransformStamped, Twist
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from tf2_msgs.msg import TFMessage

from ..errors import ConfigError
from ..law import Shape, quaternion_yaw, shape_from_dict
from ..law.inputs import check_body
from ..spec import MAX_QUOTED
from ..scenario import NAME_PATTERN
from .cdr import is_plain_little_endian, odometry_fields
from .names import WARD_DESCRIPTIONS_TOPIC, agent_of_topic, agent_topic  # (their home: names; see __all__)

__all__ = [
    "decode",
    "MAP_FRAME",
    "DESCRIPTION_TYPE",
    "PROTOCOL_VERSION",
    "body_frame",
    "WARD_DESCRIPTIONS_TOPIC",
    "description_name",
    "agent_topic",
    "agent_of_topic",
    "ns_to_stamp",
    "stamp_to_ns",
    "yaw_to_quaternion",
    "quaternion_to_yaw",
    "odometry_msg",
    "odometry_state",
    "odometry_state_cdr",
    "odometry_checked_cdr",
    "MAX_ABS_POSITION_M",
    "MAX_LINEAR_SPEED_M_S",
    "MAX_ANGULAR_SPEED_RAD_S",
    "QUATERNION_NORM_RANGE",
    "twist_msg",
    "twist_body",
    "goal_from_pose_stamped",
    "pose_stamped_msg",
    "Description",
    "description_msg",
    "description_from_msg",
    "MAX_MESSAGE_BYTES",
    "check_size",
    "GID_BYTES",
    "footprint_polygon_msg",
    "clock_msg",
    "tf_msg",
]

#: The world frame of every pose and marker.
MAP_FRAME = "map"
#: The type of ``/<name>/description``.
DESCRIPTION_TYPE = "furniture_msgs/msg/AgentDescription"
#: The wire protocol version this build speaks (``AgentDescription.PROTOCOL_VERSION``).
PROTOCOL_VERSION = AgentDescription.PROTOCOL_VERSION
NS_PER_S = 1_000_000_000


def body_frame(name: str) -> str:
    """The body frame of agent ``name``: ``<name>/base_link``."""
    return f"{name}/base_link"


#: The one topic every description is published on too, and the one agents read them from: each agent
#: its own, the simulator those of the bodies nobody controls (O(N) endpoints in the ward, not the
#: N x N of one subscription per neighbour's /<name>/description; docs/scale.md "Descriptions").
#: Whose a description is: its header.frame_id (<name>/base_link); whether its publisher may say so:
#: the same check as on /<name>/description (the publisher's node, by GID).
_BODY_FRAME_SUFFIX = "/base_link"


def description_name(msg, source: str = WARD_DESCRIPTIONS_TOPIC) -> str:
    """The body an ``AgentDescription`` describes, from its ``header.frame_id`` (``<name>/base_link``).

    Raises
    ------
    ConfigError
        ``source: header.frame_id: ...`` when it is not the body frame of an agent name.
    """
    frame = str(msg.header.frame_id)
    name = frame[: -len(_BODY_FRAME_SUFFIX)] if frame.endswith(_BODY_FRAME_SUFFIX) else ""
    if not NAME_PATTERN.match(name):
        raise ConfigError(source, "header.frame_id", f"must be <name>/base_link of an agent name, got "
                          f"{frame[:MAX_QUOTED]!r}")
    return name


def ns_to_stamp(stamp_ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds (>= 0)."""
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise ValueError(f"stamp must be >= 0 ns, got {stamp_ns}")
    return Time(sec=stamp_ns // NS_PER_S, nanosec=stamp_ns % NS_PER_S)


def stamp_to_ns(stamp: Time) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def yaw_to_quaternion(yaw_rad: float) -> Quaternion:
    """Unit quaternion of a rotation by ``yaw_rad`` about +z."""
    half = 0.5 * float(yaw_rad)
    return Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))


def quaternion_to_yaw(q: Quaternion) -> float:
    """Yaw (rad, ``(-pi, pi]``) of a quaternion, assumed planar (a rotation about z).

    Exact inverse of :func:`yaw_to_quaternion` up to one rounding; a non-unit quaternion is
    accepted (the angle does not depend on the norm). Roll and pitch, if any, are ignored.
    """
    return quaternion_yaw(q)


def odometry_msg(name: str, stamp_ns: int, pose, twist_map) -> Odometry:
    """nav_msgs/Odometry of agent ``name`` at ``stamp_ns``.

    Parameters
    ----------
    pose : (3,) [x, y, yaw] (m, m, rad), map frame.
    twist_map : (3,) [vx, vy, omega] in the map frame; written rotated into the body frame
        ``<name>/base_link`` as REP 105 requires.
    """
    x, y, yaw = (float(v) for v in pose)
    vx, vy, w = (float(v) for v in twist_map)
    c, s = math.cos(yaw), math.sin(yaw)
    msg = Odometry()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = MAP_FRAME
    msg.child_frame_id = body_frame(name)
    msg.pose.pose.position.x = x
    msg.pose.pose.position.y = y
    msg.pose.pose.orientation = yaw_to_quaternion(yaw)
    msg.twist.twist.linear.x = c * vx + s * vy
    msg.twist.twist.linear.y = -s * vx + c * vy
    msg.twist.twist.angular.z = w
    return msg


def odometry_state(msg: Odometry) -> tuple[int, np.ndarray, np.ndarray]:
    """``(stamp_ns, pose (3,), twist_map (3,))`` of an Odometry (twist rotated body -> map)."""
    p = msg.pose.pose
    yaw = quaternion_to_yaw(p.orientation)
    t = msg.twist.twist
    c, s = math.cos(yaw), math.sin(yaw)
    bx, by = t.linear.x, t.linear.y
    pose = np.array([p.position.x, p.position.y, yaw])
    twist = np.array([c * bx - s * by, s * bx + c * by, t.angular.z])
    return stamp_to_ns(msg.header.stamp), pose, twist


#: Odometry beyond these bounds is absurd for furniture in a building: it is dropped, not obeyed.
MAX_ABS_POSITION_M = 1.0e4
MAX_LINEAR_SPEED_M_S = 50.0
MAX_ANGULAR_SPEED_RAD_S = 50.0
#: A quaternion whose norm is outside these bounds is not a rotation (e.g. all zeros).
QUATERNION_NORM_RANGE = (0.9, 1.1)


def _state(x, y, qx, qy, qz, qw, bx, by, wz):
    yaw = quaternion_to_yaw(Quaternion(x=qx, y=qy, z=qz, w=qw)) if (qx or qy) else _planar_yaw(qz, qw)
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([x, y, yaw]), np.array([c * bx - s * by, s * bx + c * by, wz])


def odometry_state_cdr(data: bytes) -> tuple[int, np.ndarray, np.ndarray]:
    """:func:`odometry_state` straight from a serialized nav_msgs/Odometry (a raw subscription).

    Reads the few fields needed at their CDR offsets (:mod:`furniture_dsm.ros.cdr`) instead of
    building the whole message (a tenth of the cost of ``deserialize_message``, which matters at N
    agents x N odometries x rate). Data in another encapsulation than little-endian CDR is
    deserialized the ordinary way.
    Nothing is checked: see :func:`odometry_checked_cdr`.
    """
    if not is_plain_little_endian(data):
        return odometry_state(deserialize_message(data, Odometry))
    f = odometry_fields(data)
    pose, twist = _state(*f.pose, *f.twist)
    return f.stamp_ns, pose, twist


def odometry_checked_cdr(data: bytes, name: str, source: str = "odom") -> tuple[int, np.ndarray, np.ndarray]:
    """:func:`odometry_state_cdr` of agent ``name``'s odometry, validated.

    Raises
    ------
    ConfigError
        ``source: FIELD: PROBLEM`` when the message cannot be read, ``header.frame_id`` is not
        ``map``, ``child_frame_id`` is not ``<name>/base_link``, a value is NaN or infinite, the
        orientation is not a unit quaternion, or a value is absurd (``|x|, |y| >``
        :data:`MAX_ABS_POSITION_M`, speed > :data:`MAX_LINEAR_SPEED_M_S`, ``|omega| >``
        :data:`MAX_ANGULAR_SPEED_RAD_S`). Such a message must be dropped, never obeyed.
    """
    try:
        if not is_plain_little_endian(data):

            msg = deserialize_message(data, Odometry)
            stamp = stamp_to_ns(msg.header.stamp)
            frame, child = msg.header.frame_id, msg.child_frame_id
            p, q, t = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
            fields = (p.x, p.y, q.x, q.y, q.z, q.w), (t.linear.x, t.linear.y, t.angular.z)
        else:
            f = odometry_fields(data)
            stamp, fields = f.stamp_ns, (f.pose, f.twist)
            frame, child = f.frame_id.decode("utf-8", "replace"), f.child_frame_id.decode("utf-8", "replace")
    except Exception as exc:  # noqa: BLE001 - any malformed payload is the sender's fault
        raise ConfigError(source, "", f"malformed message ({type(exc).__name__})") from None
    (x, y, qx, qy, qz, qw), (bx, by, wz) = fields
    if frame != MAP_FRAME:
        raise ConfigError(source, "header.frame_id", f"must be {MAP_FRAME!r}, got {frame!r}")
    if child != body_frame(name):
        raise ConfigError(source, "child_frame_id", f"must be {body_frame(name)!r}, got {child!r}")
    values = (x, y, qx, qy, qz, qw, bx, by, wz)
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(source, "pose" if not all(math.isfinite(v) for v in values[:6]) else "twist",
                          "must be finite")
    if max(abs(x), abs(y)) > MAX_ABS_POSITION_M:
        raise ConfigError(source, "pose.position", f"absurd: |x|, |y| must be <= {MAX_ABS_POSITION_M:g} m, "
                          f"got ({x:g}, {y:g})")
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not QUATERNION_NORM_RANGE[0] <= norm <= QUATERNION_NORM_RANGE[1]:
        raise ConfigError(source, "pose.orientation", f"must be a unit quaternion, got norm {norm:g}")
    if math.hypot(bx, by) > MAX_LINEAR_SPEED_M_S:
        raise ConfigError(source, "twist.linear", f"absurd: speed must be <= {MAX_LINEAR_SPEED_M_S:g} m/s, "
                          f"got {math.hypot(bx, by):g}")
    if abs(wz) > MAX_ANGULAR_SPEED_RAD_S:
        raise ConfigError(source, "twist.angular.z", f"absurd: must be <= {MAX_ANGULAR_SPEED_RAD_S:g} rad/s, "
                          f"got {wz:g}")
    pose, twist = _state(x, y, qx, qy, qz, qw, bx, by, wz)
    return stamp, pose, twist


def _planar_yaw(qz: float, qw: float) -> float:
    yaw = 2.0 * math.atan2(qz, qw)
    if yaw > math.pi:
        yaw -= 2.0 * math.pi
    elif yaw <= -math.pi:
        yaw += 2.0 * math.pi
    return yaw


def twist_msg(twist_body) -> Twist:
    """geometry_msgs/Twist from ``[vx, vy, omega]`` in the body frame (REP 103)."""
    vx, vy, w = (float(v) for v in twist_body)
    msg = Twist()
    msg.linear.x = vx
    msg.linear.y = vy
    msg.angular.z = w
    return msg


def twist_body(msg: Twist) -> np.ndarray:
    """``[vx, vy, omega]`` (body frame) of a Twist; the other components are ignored (planar)."""
    return np.array([msg.linear.x, msg.linear.y, msg.angular.z])


def goal_from_pose_stamped(msg: PoseStamped, source: str = "goal") -> np.ndarray:
    """Goal ``[x, y, yaw]`` from a PoseStamped in the ``map`` frame.

    An empty ``frame_id`` counts as ``map``; any other frame (there is no tf here to transform
    it), a non-finite or absurd value or a non-unit quaternion raises :class:`ConfigError`.
    """
    frame = msg.header.frame_id
    if frame not in ("", MAP_FRAME):
        raise ConfigError(source, "header.frame_id", f"must be {MAP_FRAME!r}, got {frame!r}")
    p = msg.pose
    q = p.orientation
    values = (p.position.x, p.position.y, q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(source, "pose", "must be finite")
    if max(abs(p.position.x), abs(p.position.y)) > MAX_ABS_POSITION_M:
        raise ConfigError(source, "pose.position", f"absurd: |x|, |y| must be <= {MAX_ABS_POSITION_M:g} m, "
                          f"got ({p.position.x:g}, {p.position.y:g})")
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if not QUATERNION_NORM_RANGE[0] <= norm <= QUATERNION_NORM_RANGE[1]:
        raise ConfigError(source, "pose.orientation", f"must be a unit quaternion, got norm {norm:g}")
    return np.array([p.position.x, p.position.y, quaternion_to_yaw(q)])


def pose_stamped_msg(pose, stamp_ns: int = 0) -> PoseStamped:
    """PoseStamped in ``map`` of ``[x, y, yaw]`` (e.g. a goal)."""
    msg = PoseStamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = MAP_FRAME
    msg.pose.position.x = float(pose[0])
    msg.pose.position.y = float(pose[1])
    msg.pose.orientation = yaw_to_quaternion(float(pose[2]))
    return msg


class Description(NamedTuple):
    """What an agent description says: ``footprint`` (Shape, m), ``priority`` (> 0), ``law``
    (the control law it runs; empty for a body nobody controls) and ``cmd_vel_gid`` (the GID of
    the publisher of its commands, :mod:`furniture_dsm.ros.identity`; empty for a body nobody
    controls)."""

    footprint: Shape
    priority: float
    law: str
    cmd_vel_gid: bytes = b""


#: Serialized sizes (bytes) beyond which a received message is dropped unread, far above any real
#: one (a description of 64 control points is about 2 KB, a footprint outline of a few hundred
#: points under 8 KB, an odometry about 0.8 KB): a huge message costs no parsing and no huge log line.
MAX_MESSAGE_BYTES = {"description": 16 * 1024, "footprint": 64 * 1024, "odom": 4 * 1024, "goal": 4 * 1024,
                     "cmd_vel": 1024, "run": 1024, "ward_state": 2 * 1024 * 1024,
                     "walls": 4 * 1024 * 1024,
                     "diagnostics": 256 * 1024}


def decode(data: bytes, kind: str, msg_type, source: str, convert=None):
    """A received message from its serialized bytes: size-checked before parsing (:func:`check_size`
    with ``kind``), deserialized as ``msg_type`` and passed through ``convert`` (e.g.
    :func:`goal_from_pose_stamped`; None: the message itself).

    Raises
    ------
    ConfigError
        ``source: size: ...``, the converter's own errors, or ``source: malformed: ...`` for bytes that
        are not such a message (or that the converter cannot read at all): every fault is the sender's.
    """
    check_size(data, kind, source)
    try:
        msg = deserialize_message(data, msg_type)
        return msg if convert is None else convert(msg)
    except ConfigError:
        raise
    except Exception as exc:  # noqa: BLE001 - malformed bytes or fields: the sender's fault
        raise ConfigError(source, "malformed", f"not a valid {msg_type.__name__} ({type(exc).__name__})") from None


def check_size(data: bytes, kind: str, source: str) -> None:
    """Raise :class:`ConfigError` ``source: size: ...`` when ``data`` (a serialized message of
    ``kind``, a key of :data:`MAX_MESSAGE_BYTES`) is larger than its bound; checked before parsing."""
    limit = MAX_MESSAGE_BYTES[kind]
    if len(data) > limit:
        raise ConfigError(source, "size", f"{len(data)} bytes, more than {limit}: dropped unread")


#: Bounds on a received description, far above any real footprint: larger ones are dropped.
#: A GID has this many bytes (``RMW_GID_STORAGE_SIZE`` of ROS 2 Jazzy; see furniture_dsm.ros.identity).
GID_BYTES = 16
MAX_DIMENSIONS = 16
MAX_CONTROL_POINTS = 64
MAX_LAW_CHARS = 64


def description_msg(name: str, footprint: Shape, priority: float, law: str = "",
                    stamp_ns: int = 0, cmd_vel_gid: bytes = b"") -> AgentDescription:
    """The ``furniture_msgs/AgentDescription`` of agent ``name``: footprint (kind, dimensions by
    name, margin, control points in ``<name>/base_link``), priority, control law and the GID of
    its cmd_vel publisher, stamped ``stamp_ns``, with this build's :data:`PROTOCOL_VERSION`."""
    msg = AgentDescription()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = body_frame(name)
    msg.protocol_version = PROTOCOL_VERSION
    msg.shape = footprint.kind
    msg.dimension_names = list(footprint.dimension_names())
    msg.dimensions = [float(v) for v in footprint.size]
    msg.margin = float(footprint.margin)
    msg.control_points = [Point(x=float(x), y=float(y), z=0.0) for x, y in footprint.control_points]
    msg.priority = float(priority)
    msg.algorithm = law
    msg.cmd_vel_publisher_gid = bytes(cmd_vel_gid)
    return msg


def description_from_msg(msg, name: str, source: str = "description", inputs=None) -> Description:
    """Validate an AgentDescription of agent ``name`` (an rclpy message, or a rosbags one from a bag);
    with ``inputs`` (:class:`~furniture_dsm.law.params.InputParams`) also against the law's input bounds
    (:func:`furniture_dsm.law.inputs.check_body`: sizes, margin, control points, priority).

    Raises
    ------
    ConfigError
        ``source: FIELD: PROBLEM``: another ``protocol_version``, a ``header.frame_id`` other than
        ``<name>/base_link``, an unknown shape, dimensions unlike the shape's or invalid, a bad
        margin, control point or priority, or more than the MAX_* bounds. Drop such a message.
    """
    version = int(msg.protocol_version)
    if version != PROTOCOL_VERSION:
        raise ConfigError(source, "protocol_version", f"must be {PROTOCOL_VERSION} (this build's), got {version}")
    frame = str(msg.header.frame_id)
    if frame != body_frame(name):
        raise ConfigError(source, "header.frame_id", f"must be {body_frame(name)!r}, got {frame[:MAX_QUOTED]!r}")
    names, values = list(msg.dimension_names), [float(v) for v in msg.dimensions]
    if len(names) != len(values) or len(names) > MAX_DIMENSIONS or len(set(names)) != len(names):
        raise ConfigError(source, "dimensions", f"must pair with dimension_names, distinct and at most "
                          f"{MAX_DIMENSIONS}, got {len(names)} names and {len(values)} values")
    if len(msg.control_points) > MAX_CONTROL_POINTS:
        raise ConfigError(source, "control_points", f"at most {MAX_CONTROL_POINTS}, got {len(msg.control_points)}")
    law = str(msg.algorithm)
    if len(law) > MAX_LAW_CHARS:
        raise ConfigError(source, "algorithm", f"at most {MAX_LAW_CHARS} characters")  # the field keeps its name
    priority = float(msg.priority)
    if not (math.isfinite(priority) and priority > 0):
        raise ConfigError(source, "priority", f"must be a finite number > 0, got {priority:g}")
    gid = bytes(msg.cmd_vel_publisher_gid)
    if len(gid) not in (0, GID_BYTES):
        raise ConfigError(source, "cmd_vel_publisher_gid", f"must be empty or {GID_BYTES} bytes, got {len(gid)}")
    shape = {"shape": str(msg.shape), **dict(zip(names, values)), "margin": float(msg.margin),
             "control_points": [[float(p.x), float(p.y)] for p in msg.control_points] or None}
    footprint = shape_from_dict(shape, source)
    if inputs is not None:
        check_body(footprint, priority, inputs, source)
    return Description(footprint, priority, law, gid)


def footprint_polygon_msg(name: str, footprint: Shape, stamp_ns: int = 0) -> PolygonStamped:
    """The true footprint outline as a PolygonStamped in the body frame ``<name>/base_link``."""
    msg = PolygonStamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = body_frame(name)
    msg.polygon.points = [Point32(x=float(x), y=float(y), z=0.0) for x, y in footprint.outline()]
    return msg


def clock_msg(stamp_ns: int) -> Clock:
    """rosgraph_msgs/Clock at ``stamp_ns``."""
    return Clock(clock=ns_to_stamp(stamp_ns))


def tf_msg(stamp_ns: int, names: Sequence[str], poses) -> TFMessage:
    """tf2_msgs/TFMessage of a scene: ``map -> <name>/base_link`` at each pose ``[x, y, yaw]`` (N, 3)."""
    stamp = ns_to_stamp(stamp_ns)
    msg = TFMessage()
    for name, pose in zip(names, poses):
        t = TransformStamped()
        t.header.stamp = stamp
        t.header.frame_id = MAP_FRAME
        t.child_frame_id = body_frame(name)
        t.transform.translation.x = float(pose[0])
        t.transform.translation.y = float(pose[1])
        t.transform.rotation = yaw_to_quaternion(float(pose[2]))
        msg.transforms.append(t)
    return msg
