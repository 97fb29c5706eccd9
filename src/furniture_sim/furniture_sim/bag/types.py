"""Message types without rclpy: the rosbags typestore, CDR (de)serialization and definitions.

The writer, the reader and the TF encoder share one typestore (ROS 2 Jazzy, built once, ~0.1 s).
"""

from __future__ import annotations

import functools
from typing import Any

from rosbags.typesys import Stores, get_typestore

__all__ = ["typestore", "check_msgtype", "serialize", "deserialize", "message_definition"]


@functools.cache
def typestore() -> Any:
    """The rosbags Jazzy typestore, built once on first use."""
    return get_typestore(Stores.ROS2_JAZZY)


def check_msgtype(msgtype: str) -> None:
    """Raise ``ValueError`` unless ``msgtype`` (``pkg/msg/Name``) is known to the typestore."""
    if msgtype not in typestore().fielddefs:
        raise ValueError(
            f"unknown message type {msgtype!r}: expected 'pkg/msg/Name' known to the rosbags "
            f"ROS2_JAZZY typestore"
        )


def serialize(msgtype: str, msg: object) -> bytes:
    """Serialize a rosbags message object to little-endian CDR.

    Parameters
    ----------
    msgtype : str
        ROS 2 type name, e.g. ``"tf2_msgs/msg/TFMessage"``.
    msg : object
        Instance of the rosbags typestore class for ``msgtype``.

    Returns
    -------
    bytes
        CDR with its 4-byte encapsulation header, as rclpy and rosbag2 produce.
    """
    check_msgtype(msgtype)
    return bytes(typestore().serialize_cdr(msg, msgtype))


def deserialize(msgtype: str, cdr: bytes) -> object:
    """Deserialize CDR bytes into a rosbags message object (no rclpy needed).

    Parameters
    ----------
    msgtype : str
        ROS 2 type name, e.g. ``"nav_msgs/msg/Odometry"``.
    cdr : bytes
        Serialized message including the encapsulation header.

    Returns
    -------
    object
        A rosbags dataclass whose fields mirror the ROS message (``msg.pose.pose.position.x``).
    """
    check_msgtype(msgtype)
    return typestore().deserialize_cdr(cdr, msgtype)


def message_definition(msgtype: str) -> str:
    """The full ``ros2msg`` definition of ``msgtype`` with its dependencies (an MCAP schema)."""
    check_msgtype(msgtype)
    msgdef, _md5 = typestore().generate_msgdef(msgtype, ros_version=2)
    return msgdef
