"""Raw CDR: a reader for ``nav_msgs/Odometry`` (the few fields an agent needs, at their offsets) and a
writer for ``geometry_msgs/Twist`` (the agent's command).

Every agent receives N odometries per step; reading them from the serialized bytes of a raw
subscription costs a tenth of ``deserialize_message`` plus conversion. Only plain little-endian
CDR (what rmw_fastrtps writes, encapsulation ``00 01``) is read here; anything else goes the
ordinary way (:func:`is_plain_little_endian`). Nothing is validated: see
:func:`furniture_dsm.ros.convert.odometry_checked_cdr`. Pure: no rclpy.

Layout (alignment counted from after the 4-byte encapsulation header): Header (stamp sec int32,
nanosec uint32, frame_id string), child_frame_id string, pose (Point, Quaternion: 7 float64,
8-aligned) and its 36-float64 covariance, twist (linear, angular: 6 float64).
"""

from __future__ import annotations

import struct
from typing import NamedTuple

__all__ = ["LITTLE_ENDIAN_CDR", "OdometryFields", "is_plain_little_endian", "odometry_fields", "twist_cdr"]

#: Encapsulation of little-endian plain CDR.
LITTLE_ENDIAN_CDR = b"\x00\x01"
ENCAPSULATION_BYTES = 4
NS_PER_S = 1_000_000_000
_STAMP_AND_LEN = struct.Struct("<iII")
_U32 = struct.Struct("<I")
_POSE = struct.Struct("<7d")
_TWIST = struct.Struct("<6d")
#: A geometry_msgs/Twist as plain little-endian CDR: the encapsulation header, then linear and angular (6 float64).
_TWIST_MESSAGE = struct.Struct("<2s2x6d")
_COVARIANCE_BYTES = 36 * 8


class OdometryFields(NamedTuple):
    """The fields of a serialized Odometry an agent uses.

    ``stamp_ns`` (int ns); ``frame_id``, ``child_frame_id`` (bytes, undecoded); ``pose`` (x, y,
    qx, qy, qz, qw) in m and quaternion components; ``twist`` (vx, vy, wz) in the child frame,
    m/s and rad/s.
    """

    stamp_ns: int
    frame_id: bytes
    child_frame_id: bytes
    pose: tuple
    twist: tuple


def is_plain_little_endian(data: bytes) -> bool:
    """The bytes carry little-endian plain CDR (readable by :func:`odometry_fields`)."""
    return data[:2] == LITTLE_ENDIAN_CDR


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) & ~(size - 1)


def odometry_fields(data: bytes) -> OdometryFields:
    """Read :class:`OdometryFields` from a little-endian CDR ``nav_msgs/Odometry``.

    Raises ``struct.error`` (or ``IndexError``) on bytes too short for an Odometry.
    """
    body = memoryview(data)[ENCAPSULATION_BYTES:]
    sec, nanosec, frame_len = _STAMP_AND_LEN.unpack_from(body, 0)
    frame = bytes(body[12:12 + max(frame_len - 1, 0)])  # the string's length counts its NUL
    p = _align(12 + frame_len, 4)
    (child_len,) = _U32.unpack_from(body, p)
    child = bytes(body[p + 4:p + 4 + max(child_len - 1, 0)])
    p = _align(p + 4 + child_len, 8)
    x, y, _z, qx, qy, qz, qw = _POSE.unpack_from(body, p)
    p += _POSE.size + _COVARIANCE_BYTES
    bx, by, _bz, _wx, _wy, wz = _TWIST.unpack_from(body, p)
    return OdometryFields(sec * NS_PER_S + nanosec, frame, child, (x, y, qx, qy, qz, qw), (bx, by, wz))


def twist_cdr(twist_body) -> bytes:
    """A serialized ``geometry_msgs/Twist`` (little-endian plain CDR) of ``[vx, vy, omega]`` (body frame,
    m/s and rad/s; linear z and angular x, y zero): what an agent publishes every control period,
    written without building a message object (``Publisher.publish`` takes the bytes as they are)."""
    vx, vy, w = (float(v) for v in twist_body)
    return _TWIST_MESSAGE.pack(LITTLE_ENDIAN_CDR, vx, vy, 0.0, 0.0, 0.0, w)
