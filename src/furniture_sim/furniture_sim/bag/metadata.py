"""The rosbag2 side of a bag: ``metadata.yaml`` (version 9, as rosbag2 in Jazzy writes it) and QoS.

``metadata.yaml`` lists the storage files and, per topic, its type, its type description hash,
the QoS its publishers offered and its message count; ``ros2 bag play`` republishes a topic with
that QoS, and rosbags compares it with the QoS recorded in the MCAP channel.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "METADATA_FILE_NAME",
    "TopicQos",
    "VOLATILE",
    "LATCHED",
    "TopicInfo",
    "bag_info",
    "read_bag_info",
    "recorded_topics",
    "write_metadata",
]

ROSBAG2_METADATA_VERSION = 9  # rosbag2 in Jazzy writes version 9
STORAGE_IDENTIFIER = "mcap"
METADATA_FILE_NAME = "metadata.yaml"
ROS_DISTRO = "jazzy"
SERIALIZATION_FORMAT = "cdr"
# rmw treats {0, 0} as "unspecified": the DDS default, i.e. infinite deadline/lifespan/lease.
_DURATION_UNSPECIFIED = {"sec": 0, "nsec": 0}


@dataclasses.dataclass(frozen=True)
class TopicQos:
    """The QoS a topic's publishers offer, as rosbag2 records it (one ``offered_qos_profiles`` entry).

    Attributes
    ----------
    depth : int
        History depth (messages), >= 1.
    reliability : str
        ``reliable`` or ``best_effort``.
    durability : str
        ``volatile`` or ``transient_local`` (latched: ``ros2 bag play`` republishes it so).
    history : str
        ``keep_last`` or ``keep_all``.

    Deadline, lifespan and liveliness lease are unspecified (infinite), liveliness automatic:
    every furniture_dsm topic uses those defaults.
    """

    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    history: str = "keep_last"

    def __post_init__(self) -> None:
        if self.reliability not in ("reliable", "best_effort"):
            raise ValueError(f"reliability must be reliable or best_effort, got {self.reliability!r}")
        if self.durability not in ("volatile", "transient_local"):
            raise ValueError(f"durability must be volatile or transient_local, got {self.durability!r}")
        if self.history not in ("keep_last", "keep_all"):
            raise ValueError(f"history must be keep_last or keep_all, got {self.history!r}")
        if not isinstance(self.depth, int) or self.depth < 1:
            raise ValueError(f"depth must be an int >= 1, got {self.depth!r}")

    @property
    def latched(self) -> bool:
        """Transient local: a late subscriber gets the last message(s)."""
        return self.durability == "transient_local"

    def to_dict(self) -> dict[str, Any]:
        """The rosbag2 v9 ``offered_qos_profiles`` entry."""
        return {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": dict(_DURATION_UNSPECIFIED),
            "lifespan": dict(_DURATION_UNSPECIFIED),
            "liveliness": "automatic",
            "liveliness_lease_duration": dict(_DURATION_UNSPECIFIED),
            "avoid_ros_namespace_conventions": False,
        }

    @classmethod
    def from_dict(cls, entry: Mapping[str, Any]) -> TopicQos:
        """Read an ``offered_qos_profiles`` entry (unknown keys ignored, missing ones defaulted)."""
        default = cls()
        return cls(
            depth=int(entry.get("depth", default.depth)) or default.depth,
            reliability=str(entry.get("reliability", default.reliability)),
            durability=str(entry.get("durability", default.durability)),
            history=str(entry.get("history", default.history)),
        )


#: Reliable, volatile, depth 10: states, commands' record default.
VOLATILE = TopicQos()
#: Reliable, transient local, depth 1: a latched topic only needs its last message for late joiners.
LATCHED = TopicQos(depth=1, durability="transient_local")


@dataclasses.dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag as ``metadata.yaml`` lists it.

    Attributes
    ----------
    name : str
    msgtype : str
        ``pkg/msg/Name``.
    qos : tuple of TopicQos
        The offered QoS profiles recorded (one per publisher kind; ours record one).
    type_hash : str
        ``RIHS01_<64 hex>`` of the type description, or ``""`` if unknown.
    message_count : int
    """

    name: str
    msgtype: str
    qos: tuple[TopicQos, ...]
    type_hash: str = ""
    message_count: int = 0

    def topic_metadata(self) -> dict[str, Any]:
        """The ``topic_metadata`` entry of ``metadata.yaml``."""
        return {
            "name": self.name,
            "type": self.msgtype,
            "serialization_format": SERIALIZATION_FORMAT,
            "offered_qos_profiles": [q.to_dict() for q in self.qos],
            "type_description_hash": self.type_hash,
        }


def bag_info(
    topics: Sequence[TopicInfo], file_name: str, start_ns: int | None, end_ns: int | None
) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` of a one-file bag.

    Parameters
    ----------
    topics : the recorded topics with their message counts.
    file_name : the storage file's name, relative to the bag directory.
    start_ns, end_ns : first and last log time (ns), None for an empty bag.
    """
    count = sum(t.message_count for t in topics)
    start = start_ns if start_ns is not None else 0
    duration = end_ns - start if end_ns is not None else 0
    return {
        "version": ROSBAG2_METADATA_VERSION,
        "storage_identifier": STORAGE_IDENTIFIER,
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": t.topic_metadata(), "message_count": t.message_count} for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": count,
            }
        ],
        "custom_data": {},
        "ros_distro": ROS_DISTRO,
    }


def write_metadata(directory: Path, info: Mapping[str, Any], *, fsync: bool = False) -> None:
    """Write ``directory/metadata.yaml`` atomically (tmp + ``os.replace``): a kill mid-write
    leaves the previous complete file."""
    path = Path(directory) / METADATA_FILE_NAME
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as stream:
        yaml.safe_dump({"rosbag2_bagfile_information": dict(info)}, stream, sort_keys=False,
                       default_flow_style=False)
        if fsync:
            stream.flush()
            os.fsync(stream.fileno())
    os.replace(tmp, path)


def read_bag_info(directory: Path) -> dict[str, Any]:
    """``rosbag2_bagfile_information`` of a bag directory; ``{}`` without a ``metadata.yaml``."""
    path = Path(directory) / METADATA_FILE_NAME
    if not path.is_file():
        return {}
    return (yaml.safe_load(path.read_text(encoding="utf-8")) or {}).get("rosbag2_bagfile_information", {}) or {}


def recorded_topics(directory: Path) -> list[TopicInfo]:
    """The topics ``metadata.yaml`` lists, in its order (empty without one)."""
    out = []
    for entry in read_bag_info(directory).get("topics_with_message_count", []):
        meta = entry.get("topic_metadata", {})
        profiles = meta.get("offered_qos_profiles") or []
        if isinstance(profiles, str):  # rosbag2 before version 9 stored a YAML string
            profiles = yaml.safe_load(profiles) or []
        out.append(TopicInfo(
            name=str(meta.get("name", "")),
            msgtype=str(meta.get("type", "")),
            qos=tuple(TopicQos.from_dict(p) for p in profiles if isinstance(p, Mapping)),
            type_hash=str(meta.get("type_description_hash", "") or ""),
            message_count=int(entry.get("message_count", 0)),
        ))
    return out
