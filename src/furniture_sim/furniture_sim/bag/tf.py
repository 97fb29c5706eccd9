"""Planar ``tf2_msgs/msg/TFMessage`` as CDR, built with the rosbags typestore (no rclpy needed)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from .types import serialize, typestore

__all__ = ["tf_message_cdr", "TF_MSGTYPE"]

TF_MSGTYPE = "tf2_msgs/msg/TFMessage"
NS_PER_S = 1_000_000_000
INT32_MAX = 2**31 - 1  # builtin_interfaces/Time.sec is int32


def tf_message_cdr(
    stamp_ns: int, transforms: Sequence[tuple[str, str, float, float, float]]
) -> bytes:
    """Build and serialize a planar ``tf2_msgs/msg/TFMessage``.

    Parameters
    ----------
    stamp_ns : int
        Header stamp of every transform, nanoseconds, ``0 <= stamp_ns < 2**31 s``.
    transforms : sequence of (parent_frame, child_frame, x, y, yaw)
        ``x``, ``y`` in metres in the parent frame, ``yaw`` in rad (any value; it is encoded
        as a unit quaternion about +z). An empty sequence gives an empty, valid TFMessage.

    Returns
    -------
    bytes
        CDR bytes for ``write(topic, ..., cdr)`` on a ``tf2_msgs/msg/TFMessage`` topic.
    """
    if not isinstance(stamp_ns, int) or not 0 <= stamp_ns // NS_PER_S <= INT32_MAX:
        raise ValueError(f"stamp_ns must be an int in [0, 2**31 s), got {stamp_ns!r}")
    types = typestore().types
    stamp = types["builtin_interfaces/msg/Time"](
        sec=stamp_ns // NS_PER_S, nanosec=stamp_ns % NS_PER_S
    )
    stamped = []
    for parent_frame, child_frame, x_m, y_m, yaw_rad in transforms:
        if not (parent_frame and child_frame):
            raise ValueError(
                f"frame names must be non-empty, got {parent_frame!r} -> {child_frame!r}"
            )
        if not all(math.isfinite(v) for v in (x_m, y_m, yaw_rad)):
            raise ValueError(f"x, y, yaw must be finite, got {(x_m, y_m, yaw_rad)!r}")
        transform = types["geometry_msgs/msg/Transform"](
            translation=types["geometry_msgs/msg/Vector3"](x=float(x_m), y=float(y_m), z=0.0),
            rotation=types["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(0.5 * yaw_rad), w=math.cos(0.5 * yaw_rad)
            ),
        )
        stamped.append(
            types["geometry_msgs/msg/TransformStamped"](
                header=types["std_msgs/msg/Header"](stamp=stamp, frame_id=parent_frame),
                child_frame_id=child_frame,
                transform=transform,
            )
        )
    return serialize(TF_MSGTYPE, types[TF_MSGTYPE](transforms=stamped))
