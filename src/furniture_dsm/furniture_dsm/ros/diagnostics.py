"""``/diagnostics``: :class:`~furniture_dsm.health.HealthStatus` as diagnostic_msgs/DiagnosticArray.

Every node publishes its own status once per :data:`DIAGNOSTICS_PERIOD_S` on :data:`DIAGNOSTICS_TOPIC`
(reliable, volatile, depth 10: :data:`~furniture_dsm.ros.qos.DIAGNOSTICS_QOS`), as diagnostic_updater
does; ``rqt_runtime_monitor``, Foxglove's diagnostics panels or any subscriber read it.
"""

from __future__ import annotations

from typing import Iterable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from ..health import HealthStatus
from .convert import ns_to_stamp

from .names import DIAGNOSTICS_TOPIC  # (named with the ward's other names: see __all__)

__all__ = ["DIAGNOSTICS_TOPIC", "DIAGNOSTICS_PERIOD_S", "diagnostic_array", "health_from_status"]

DIAGNOSTICS_PERIOD_S = 1.0


def diagnostic_array(statuses: Iterable[HealthStatus], stamp_ns: int) -> DiagnosticArray:
    """A DiagnosticArray stamped ``stamp_ns`` holding ``statuses``."""
    msg = DiagnosticArray()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    for s in statuses:
        msg.status.append(DiagnosticStatus(level=bytes([s.level]), name=s.name, message=s.message,
                                           hardware_id=s.hardware_id,
                                           values=[KeyValue(key=k, value=v) for k, v in s.values]))
    return msg


def health_from_status(status) -> HealthStatus:
    """A DiagnosticStatus (rclpy's, or rosbags' from a bag) back as a HealthStatus."""
    level = status.level
    level = level[0] if isinstance(level, (bytes, bytearray)) else int(level)
    return HealthStatus(str(status.name), str(status.hardware_id), level, str(status.message),
                        tuple((str(kv.key), str(kv.value)) for kv in status.values))
