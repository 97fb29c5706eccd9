"""Message types without rclpy: the rosbags typestore, CDR (de)serialization, definitions, hashes.

The writer, the reader and the TF encoder share one typestore: ROS 2 Jazzy's (built once, ~0.1 s),
extended on demand with the interface packages it lacks (``furniture_msgs``) from their ``.msg``
files in the ament index (``share/<pkg>/msg``, found through ``AMENT_PREFIX_PATH``).
"""

from __future__ import annotations

import functools
import threading
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

__all__ = ["typestore", "check_msgtype", "register_package", "serialize", "deserialize", "message_definition",
           "type_hash"]

_register_lock = threading.Lock()


@functools.cache
def typestore() -> Any:
    """The rosbags Jazzy typestore, built once on first use."""
    return get_typestore(Stores.ROS2_JAZZY)


def _package_msg_dir(package: str) -> Path | None:
    try:
        from ament_index_python.packages import get_package_share_directory
    except ImportError:  # no ament index at all
        return None
    try:
        return Path(get_package_share_directory(package)) / "msg"
    except (LookupError, ValueError, OSError):  # not installed, or no AMENT_PREFIX_PATH
        return None


@functools.cache
def register_package(package: str) -> bool:
    """Add the messages of an installed interface package to the typestore; True if any were found."""
    msg_dir = _package_msg_dir(package)
    if msg_dir is None or not msg_dir.is_dir():
        return False
    types: dict = {}
    for path in sorted(msg_dir.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{package}/msg/{path.stem}"))
    with _register_lock:
        typestore().register(types)
    return bool(types)


def check_msgtype(msgtype: str) -> None:
    """Raise ``ValueError`` unless ``msgtype`` (``pkg/msg/Name``) is known to the typestore
    (Jazzy's, or an installed interface package's)."""
    if msgtype in typestore().fielddefs:
        return
    package = msgtype.split("/", 1)[0]
    if not (msgtype.count("/") == 2 and register_package(package) and msgtype in typestore().fielddefs):
        raise ValueError(
            f"unknown message type {msgtype!r}: expected 'pkg/msg/Name' known to the rosbags "
            f"ROS2_JAZZY typestore or to an installed interface package"
        )


def type_hash(msgtype: str) -> str:
    """The type description hash ``RIHS01_<64 hex>`` of ``msgtype``, as rosbags computes it (the
    hash a ROS 2 Jazzy graph reports for the type)."""
    check_msgtype(msgtype)
    return typestore().hash_rihs01(msgtype)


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
