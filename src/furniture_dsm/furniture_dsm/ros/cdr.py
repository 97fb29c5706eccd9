"""Raw CDR: readers for ``nav_msgs/Odometry`` (the few fields an agent needs, at their offsets) and
``furniture_msgs/WardState`` (its arrays straight from the buffer), and writers for
``geometry_msgs/Twist`` (the agent's command), ``nav_msgs/Odometry`` and ``tf2_msgs/TFMessage`` (the
simulator's every step: N of each, which as message objects and ``serialize_message`` were 40 % of the
simulator's time at 100 beds, docs/scale.md). Every writer is byte-equal to rclpy's serialization of
the message built by :mod:`furniture_dsm.ros.convert` (tested).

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

import math
import struct
from typing import NamedTuple

import numpy as np

__all__ = ["LITTLE_ENDIAN_CDR", "OdometryFields", "WardStateFields", "is_plain_little_endian", "odometry_fields",
           "twist_cdr", "twist_from_cdr", "ward_state_fields", "OdometryWriter", "tf_cdr", "CdrPiece",
           "ENCAPSULATION", "U32", "stamp_cdr"]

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


def _string(text: str, offset: int) -> tuple[bytes, int]:
    """A CDR string at ``offset`` (its padding to 4 first): ``(bytes, offset after it)``."""
    raw = text.encode("utf-8") + b"\x00"
    pad = _align(offset, 4) - offset
    return b"\x00" * pad + _U32.pack(len(raw)) + raw, _align(offset, 4) + 4 + len(raw)


#: The 4-byte header of little-endian plain CDR (the encapsulation, then two unused bytes).
ENCAPSULATION = LITTLE_ENDIAN_CDR + b"\x00\x00"
#: A CDR uint32 (a sequence's or string's length).
U32 = _U32
_STAMP = struct.Struct("<iI")
#: An Odometry's numbers from the pose on: position, orientation, the pose covariance (zero), the twist
#: (linear, angular) and its covariance (zero).
_ODOM_NUMBERS = struct.Struct(f"<7d{_COVARIANCE_BYTES}x6d{_COVARIANCE_BYTES}x")


def stamp_cdr(stamp_ns: int) -> bytes:
    """A ``builtin_interfaces/Time`` (sec int32, nanosec uint32) of integer nanoseconds, as CDR."""
    return _STAMP.pack(stamp_ns // NS_PER_S, stamp_ns % NS_PER_S)


_PAD = bytes(8)


class CdrPiece:
    """Little-endian plain CDR of fixed fields, written from an ``offset`` (from after the encapsulation
    header, as CDR aligns) that is known modulo 8 where it is placed: ``put`` packs numbers at their
    alignment, ``string`` a string; ``bytes()`` the piece."""

    def __init__(self, offset: int = 0):
        self.parts: list = []
        self.n = offset

    def pad(self, size: int) -> None:
        pad = -self.n % size
        self.parts.append(_PAD[:pad])
        self.n += pad

    def put(self, fmt: str, *values, align: int = 4) -> None:
        self.pad(align)
        data = struct.pack("<" + fmt, *values)
        self.parts.append(data)
        self.n += len(data)

    def string(self, text: str) -> None:
        data, self.n = _string(text, self.n)
        self.parts.append(data)

    def bytes(self) -> bytes:
        return b"".join(self.parts)


class OdometryWriter:
    """Serialized ``nav_msgs/Odometry`` of bodies in ``frame_id`` (``map``), each with its
    ``child_frame_id`` (``<name>/base_link``): what :func:`furniture_dsm.ros.convert.odometry_msg` builds,
    as bytes. The strings and their padding are laid out once per body."""

    def __init__(self, frame_id: str, child_frame_ids):
        self.child_frame_ids = tuple(child_frame_ids)
        frame, p = _string(frame_id, _STAMP.size)
        self._tails = []
        for child in child_frame_ids:
            raw, end = _string(child, p)
            self._tails.append(frame + raw + b"\x00" * (_align(end, 8) - end))

    def __call__(self, stamp_ns: int, pose, twist_map) -> list:
        """One message per body: ``pose`` (N, 3) [x, y, yaw] in the frame, ``twist_map`` (N, 3) [vx, vy,
        omega] in the frame, written rotated into the body frame (REP 105), as ``odometry_msg`` does."""
        head = ENCAPSULATION + stamp_cdr(int(stamp_ns))
        pack, cos, sin = _ODOM_NUMBERS.pack, math.cos, math.sin
        out = []
        for tail, (x, y, yaw), (vx, vy, w) in zip(self._tails, np.asarray(pose, float).tolist(),
                                                  np.asarray(twist_map, float).tolist()):
            c, s = cos(yaw), sin(yaw)
            half = 0.5 * yaw
            out.append(head + tail + pack(x, y, 0.0, 0.0, 0.0, sin(half), cos(half),
                                          c * vx + s * vy, -s * vx + c * vy, 0.0, 0.0, 0.0, w))
        return out


#: A transform's numbers: translation (x, y, z) and rotation (x, y, z, w).
_TRANSFORM = struct.Struct("<7d")


def tf_cdr(stamp_ns: int, frame_id: str, child_frame_ids, pose) -> bytes:
    """A serialized ``tf2_msgs/TFMessage`` of ``frame_id -> child_frame_ids[i]`` at ``pose`` (N, 3) [x, y,
    yaw]: what :func:`furniture_dsm.ros.convert.tf_msg` builds, as bytes."""
    stamp = stamp_cdr(int(stamp_ns))
    parts = [ENCAPSULATION, _U32.pack(len(child_frame_ids))]
    p = 4
    sin, cos = math.sin, math.cos
    for child, (x, y, yaw) in zip(child_frame_ids, np.asarray(pose, float).tolist()):
        pad = _align(p, 4) - p
        parts.append(b"\x00" * pad + stamp)
        frame, p = _string(frame_id, _align(p, 4) + _STAMP.size)
        raw, p = _string(child, p)
        pad = _align(p, 8) - p
        half = 0.5 * yaw
        parts += [frame, raw, b"\x00" * pad, _TRANSFORM.pack(x, y, 0.0, 0.0, 0.0, sin(half), cos(half))]
        p = _align(p, 8) + _TRANSFORM.size
    return b"".join(parts)


def twist_from_cdr(data: bytes):
    """``[vx, vy, omega]`` (floats) of a serialized ``geometry_msgs/Twist`` when it is plain little-endian
    CDR of exactly a Twist's size (what :func:`twist_cdr` and rmw_fastrtps write), else None (read it
    the ordinary way): the simulator reads N commands per step."""
    if len(data) != _TWIST_MESSAGE.size or data[:2] != LITTLE_ENDIAN_CDR:
        return None
    _, vx, vy, _vz, _wx, _wy, w = _TWIST_MESSAGE.unpack(data)
    return vx, vy, w


class WardStateFields(NamedTuple):
    """The fields of a serialized ``furniture_msgs/WardState``: ``stamp_ns`` (header, int ns),
    ``frame_id`` (bytes, undecoded), ``tick``, ``names`` (tuple of str), ``stamps_ns`` (N,) int64 and
    ``columns``: the six float64 arrays x, y, yaw, vx, vy, omega as sent: a (6, N) array when all six
    have N values (one view), else a tuple of six (their lengths unchecked). Read-only views of the buffer."""

    stamp_ns: int
    frame_id: bytes
    tick: int
    names: tuple
    stamps_ns: np.ndarray
    columns: tuple


_U64 = struct.Struct("<Q")
#: The bytes of the last names sequence read and its names (one ward, one process: read once).
_LAST_NAMES: list = [b"", ()]
_WARD_COLUMNS = 6


def _sequence(body, p: int, itemsize: int, dtype) -> tuple:
    """A CDR sequence of fixed-size numbers at offset ``p``: ``(array, next offset)``."""
    (n,) = _U32.unpack_from(body, _align(p, 4))
    p = _align(_align(p, 4) + 4, itemsize) if n else _align(p, 4) + 4
    end = p + n * itemsize
    if end > len(body):
        raise ValueError(f"a sequence of {n} items runs past the end of the message")
    return np.frombuffer(body, dtype=dtype, count=n, offset=p), end


def ward_state_fields(data: bytes, max_bodies: int) -> WardStateFields:
    """Read :class:`WardStateFields` from a little-endian CDR ``furniture_msgs/WardState``: the
    arrays without a message object (rclpy's deserialization builds one, a list of N strings and six
    array objects: half of an agent's cost of reading it at 10 bodies).

    Raises ``ValueError`` (or ``struct.error``) on bytes that are not such a message: too short, a
    string without its NUL or not UTF-8, more than ``max_bodies`` names.
    """
    body = memoryview(data)[ENCAPSULATION_BYTES:]
    sec, nanosec, frame_len = _STAMP_AND_LEN.unpack_from(body, 0)
    if frame_len == 0 or 12 + frame_len > len(body) or body[12 + frame_len - 1] != 0:
        raise ValueError("header.frame_id is not a string")
    frame = bytes(body[12:12 + frame_len - 1])
    p = _align(12 + frame_len, 8)
    (tick,) = _U64.unpack_from(body, p)
    p = _align(p + 8, 4)
    start = p
    blob, known = _LAST_NAMES
    if blob and body[p:p + len(blob)] == blob:
        # the names of a ward are the same tick after tick: the same bytes (their count first) read the same
        names, p = known, p + len(blob)
    else:
        (count,) = _U32.unpack_from(body, p)
        if count > max_bodies:
            raise ValueError(f"{count} names (at most {max_bodies})")
        p += 4
        parsed = []
        for _ in range(count):
            p = _align(p, 4)
            (length,) = _U32.unpack_from(body, p)
            end = p + 4 + length
            if length == 0 or end > len(body) or body[end - 1] != 0:
                raise ValueError("a name is not a string")
            parsed.append(bytes(body[p + 4:end - 1]).decode("utf-8"))
            p = end
        names = tuple(parsed)
        _LAST_NAMES[:] = [bytes(body[start:p]), names]
    stamps, p = _sequence(body, p, 8, "<i8")
    n = len(stamps)
    stride = 8 * (n + 1)  # a column of n float64: its count, 4 bytes of padding, its values
    if n and p % 8 == 0 and p + _WARD_COLUMNS * stride <= len(body):
        counts = np.frombuffer(body, "<u4", count=_WARD_COLUMNS * stride // 4, offset=p)[::stride // 4]
        if (counts == n).all():  # six columns of n values: one (6, n) view of the buffer
            block = np.frombuffer(body, "<f8", count=_WARD_COLUMNS * (n + 1), offset=p)
            return WardStateFields(sec * NS_PER_S + nanosec, frame, tick, names, stamps,
                                   block.reshape(_WARD_COLUMNS, n + 1)[:, 1:])
    columns = []
    for _ in range(_WARD_COLUMNS):
        column, p = _sequence(body, p, 8, "<f8")
        columns.append(column)
    return WardStateFields(sec * NS_PER_S + nanosec, frame, tick, names, stamps, tuple(columns))
