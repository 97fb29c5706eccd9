"""Crash-safe rosbag2 recording with MCAP storage, and reading it back.

A bag is a rosbag2 directory ``<dir>/metadata.yaml`` + ``<dir>/<dirname>_0.mcap`` that
``ros2 bag``, rosbags and the mcap library all read. The writer takes messages that are already
CDR-serialized (e.g. by ``rclpy.serialization.serialize_message``), so this module never imports
rclpy; types without an rclpy wheel (``tf2_msgs/msg/TFMessage``) are serialized with the rosbags
typestore via :func:`serialize` / :func:`tf_message_cdr`.

Crash safety
------------
MCAP messages live in chunks that become readable only once the whole chunk record is on disk.
:class:`BagWriter` ends the open chunk and flushes the file at least every ``flush_period_s`` of
wall time (checked on every write and by a background thread while idle), so after ``kill -9``
at most about ``flush_period_s`` of messages are lost. A killed file has no summary or footer;
standard readers (rosbags, ``mcap.reader.make_reader``) reject it, :func:`read_bag` recovers
every complete chunk and says that the file was not finalized.

Times are integer nanoseconds: ``log_time_ns`` is the MCAP/rosbag2 receive timestamp, on
whatever clock the caller uses (wall clock or simulation time).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import struct
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import yaml
import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer
from rosbags.typesys import Stores, get_typestore

__all__ = [
    "BagIterator",
    "BagMessage",
    "BagReadReport",
    "BagWriter",
    "DEFAULT_FLUSH_PERIOD_S",
    "deserialize",
    "read_bag",
    "serialize",
    "tf_message_cdr",
]

DEFAULT_FLUSH_PERIOD_S = 0.5
"""Default upper bound (s of wall time) on how long a written message stays unreadable."""

CHUNK_SIZE_BYTES = 1024 * 1024
"""A chunk is also closed once its uncompressed size exceeds this, whatever the time."""

ROSBAG2_METADATA_VERSION = 9  # rosbag2 in Jazzy writes version 9
STORAGE_IDENTIFIER = "mcap"
METADATA_FILE_NAME = "metadata.yaml"
ROS_DISTRO = "jazzy"
DEFAULT_QOS_DEPTH = 10
LATCHED_QOS_DEPTH = 1  # a latched topic only needs its last message for late joiners
NS_PER_S = 1_000_000_000
INT32_MAX = 2**31 - 1  # builtin_interfaces/Time.sec is int32

# MCAP framing (https://mcap.dev/spec): magic, then records of opcode (u8) + length (u64) + body.
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_RECORD_PREFIX_BYTES = 1 + 8
_FOOTER_BODY_BYTES = 8 + 8 + 4
_FOOTER_AND_MAGIC_BYTES = _RECORD_PREFIX_BYTES + _FOOTER_BODY_BYTES + len(_MCAP_MAGIC)
# rmw treats {0, 0} as "unspecified": the DDS default, i.e. infinite deadline/lifespan/lease.
_QOS_DURATION_UNSPECIFIED = {"sec": 0, "nsec": 0}
# Errors a corrupt (not merely truncated) record can raise while being decoded.
_CORRUPT_RECORD_ERRORS = (McapError, ValueError, struct.error, zstandard.ZstdError, RuntimeError)


@functools.cache
def _typestore() -> Any:
    """Return the rosbags Jazzy typestore, built once on first use (it takes ~0.1 s)."""
    return get_typestore(Stores.ROS2_JAZZY)


def _check_msgtype(msgtype: str) -> None:
    if msgtype not in _typestore().fielddefs:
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
    _check_msgtype(msgtype)
    return bytes(_typestore().serialize_cdr(msg, msgtype))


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
    _check_msgtype(msgtype)
    return _typestore().deserialize_cdr(cdr, msgtype)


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
    types = _typestore().types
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
    msgtype = "tf2_msgs/msg/TFMessage"
    return serialize(msgtype, types[msgtype](transforms=stamped))


def _qos_profile(latched: bool) -> dict[str, Any]:
    """rosbag2 v9 offered-QoS entry for a reliable keep-last publisher."""
    return {
        "history": "keep_last",
        "depth": LATCHED_QOS_DEPTH if latched else DEFAULT_QOS_DEPTH,
        "reliability": "reliable",
        # ros2 bag play republishes transient_local topics latched, so late joiners get them.
        "durability": "transient_local" if latched else "volatile",
        "deadline": dict(_QOS_DURATION_UNSPECIFIED),
        "lifespan": dict(_QOS_DURATION_UNSPECIFIED),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(_QOS_DURATION_UNSPECIFIED),
        "avoid_ros_namespace_conventions": False,
    }


@dataclasses.dataclass
class _Topic:
    channel_id: int
    msgtype: str
    qos_profiles: list[dict[str, Any]]
    message_count: int = 0


class BagWriter:
    """Record already-serialized ROS 2 messages into a crash-safe rosbag2/MCAP bag.

    Thread-safe: ``add_topic``/``write``/``close`` may be called from several executor threads.

    Parameters
    ----------
    directory : Path
        Bag directory to create (parents too). Must not exist or be empty; the bag is
        ``directory / "metadata.yaml"`` and ``directory / f"{directory.name}_0.mcap"``.
    flush_period_s : float, default DEFAULT_FLUSH_PERIOD_S
        Wall-time bound (s, > 0; typically 0.1-1) on how long a written message can stay in
        memory: after a ``kill -9`` at most about this much is lost. Lowering it costs one
        chunk per period (~100 B of index, a worse compression ratio, one ``write`` syscall).
    fsync : bool, default False
        Also ``os.fsync`` on every flush. Not needed against a killed process (the kernel keeps
        written pages); buys durability against power loss at the cost of disk latency.

    Raises
    ------
    ValueError
        If ``directory`` exists and is non-empty, or ``flush_period_s`` is not positive.
    """

    def __init__(
        self,
        directory: Path,
        *,
        flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
        fsync: bool = False,
    ) -> None:
        directory = Path(directory)
        if not (math.isfinite(flush_period_s) and flush_period_s > 0.0):
            raise ValueError(f"flush_period_s must be finite and > 0, got {flush_period_s!r}")
        if directory.exists() and (not directory.is_dir() or any(directory.iterdir())):
            raise ValueError(f"refusing to record into non-empty path {str(directory)!r}")
        directory.mkdir(parents=True, exist_ok=True)
        self._directory = directory
        self._mcap_path = directory / f"{directory.name}_0.mcap"
        self._flush_period_s = float(flush_period_s)
        self._fsync = fsync
        self._topics: dict[str, _Topic] = {}
        self._schema_ids: dict[str, int] = {}
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        self._unflushed = 0
        self._last_flush_s = time.monotonic()
        self._closed = False
        self._flush_error: OSError | None = None
        self._metadata_dirty = False
        self._lock = threading.Lock()

        self._file: IO[bytes] = self._mcap_path.open("xb")
        self._writer = Writer(
            self._file,
            chunk_size=CHUNK_SIZE_BYTES,
            compression=CompressionType.ZSTD,
        )
        # rosbags rejects MCAP files whose header profile is not "ros2".
        self._writer.start(
            profile=Profile.ROS2, library=f"furniture_sim.bag; {LIBRARY_IDENTIFIER}"
        )
        self._flush_locked()  # the header is on disk, so even an instant kill leaves an MCAP
        self._write_metadata()

        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="bag-flush", daemon=True)
        self._flusher.start()

    @property
    def directory(self) -> Path:
        """The bag directory."""
        return self._directory

    @property
    def mcap_path(self) -> Path:
        """The single MCAP storage file of the bag."""
        return self._mcap_path

    def add_topic(self, name: str, msgtype: str, *, latched: bool = False) -> int:
        """Register a topic; its schema is the full ``ros2msg`` definition from rosbags.

        Parameters
        ----------
        name : str
            Absolute topic name, e.g. ``"/robot_1/odom"``; each name at most once.
        msgtype : str
            ROS 2 type, e.g. ``"nav_msgs/msg/Odometry"``, known to the rosbags Jazzy typestore.
        latched : bool, default False
            Record the offered QoS as transient-local (depth 1) instead of volatile (depth 10),
            so that ``ros2 bag play`` republishes it latched (maps, ``/tf_static``).

        Returns
        -------
        int
            The MCAP channel id.

        Notes
        -----
        ``metadata.yaml`` is rewritten lazily: at the next flush (the first :meth:`write` after
        ``flush_period_s``, the background flusher, at the latest ``flush_period_s`` later) and at
        :meth:`close`, so that registering many topics costs one file write, not one each. A
        recording killed after that flush still has a ``metadata.yaml`` listing its topics.
        """
        return self.add_topics([(name, msgtype, latched)])[0]

    def add_topics(self, topics: Sequence[tuple]) -> list[int]:
        """Register several topics at once: ``(name, msgtype)`` or ``(name, msgtype, latched)`` each.

        Validates every entry before registering any (a bad one registers none); returns the
        channel ids in order. ``metadata.yaml`` is written once, at once (see :meth:`add_topic`).
        """
        entries = []
        seen = set()
        for entry in topics:
            name, msgtype, *rest = entry
            latched = bool(rest[0]) if rest else False
            if not name.startswith("/"):
                raise ValueError(f"topic name must be absolute (start with '/'), got {name!r}")
            _check_msgtype(msgtype)
            if name in seen:
                raise ValueError(f"topic {name!r} is already registered")
            seen.add(name)
            entries.append((name, msgtype, latched))
        with self._lock:
            self._check_open()
            for name, _, _ in entries:
                if name in self._topics:
                    raise ValueError(f"topic {name!r} is already registered")
            ids = []
            for name, msgtype, latched in entries:
                msgdef, _md5 = _typestore().generate_msgdef(msgtype, ros_version=2)
                schema_id = self._schema_id(msgtype, msgdef)
                qos_profiles = [_qos_profile(latched)]
                channel_id = self._writer.register_channel(
                    topic=name,
                    message_encoding=MessageEncoding.CDR,
                    schema_id=schema_id,
                    # The keys rosbag2's MCAP plugin writes; rosbags compares this QoS with the one
                    # in metadata.yaml and silently skips the topic if they differ.
                    metadata={
                        "offered_qos_profiles": yaml.safe_dump(qos_profiles, sort_keys=False),
                        "topic_type_hash": "",
                    },
                )
                self._topics[name] = _Topic(channel_id, msgtype, qos_profiles)
                ids.append(channel_id)
            # written by the next flush (and close), so that a killed recording's metadata.yaml
            # still lists its topics
            self._metadata_dirty = True
            return ids

    def write(self, topic: str, log_time_ns: int, cdr: bytes) -> None:
        """Append one serialized message.

        Parameters
        ----------
        topic : str
            A name registered with :meth:`add_topic`.
        log_time_ns : int
            Receive time, nanoseconds (>= 0); also used as the MCAP publish time.
        cdr : bytes
            CDR bytes with encapsulation header (``rclpy.serialization.serialize_message``,
            :func:`serialize`). Not checked against the type beyond the header.
        """
        if not isinstance(log_time_ns, int) or log_time_ns < 0:
            raise ValueError(f"log_time_ns must be a non-negative int, got {log_time_ns!r}")
        data = bytes(cdr)
        if len(data) < 4 or data[:2] not in (b"\x00\x00", b"\x00\x01"):
            raise ValueError(f"cdr for {topic!r} lacks a CDR encapsulation header")
        with self._lock:
            self._check_open()
            entry = self._topics.get(topic)
            if entry is None:
                raise ValueError(f"topic {topic!r} was not registered with add_topic()")
            self._writer.add_message(
                channel_id=entry.channel_id,
                log_time=log_time_ns,
                data=data,
                publish_time=log_time_ns,
            )
            entry.message_count += 1
            self._unflushed += 1
            if self._start_ns is None or self._end_ns is None:
                self._start_ns = self._end_ns = log_time_ns
            else:
                self._start_ns = min(self._start_ns, log_time_ns)
                self._end_ns = max(self._end_ns, log_time_ns)
            if self._metadata_dirty or time.monotonic() - self._last_flush_s >= self._flush_period_s:
                self._flush_locked()

    def message_counts(self) -> dict[str, int]:
        """Messages written so far per topic (registered topics without messages map to 0)."""
        with self._lock:
            return {name: entry.message_count for name, entry in self._topics.items()}

    def close(self) -> None:
        """Finalize the MCAP (summary, indexes, footer) and rewrite ``metadata.yaml``.

        Idempotent; after it, ``add_topic`` and ``write`` raise ``ValueError``.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        self._flusher.join()  # outside the lock: the flusher takes it
        with self._lock:
            # The same record rosbag2's MCAP plugin writes, for tools that open the .mcap alone.
            info = self._metadata()["rosbag2_bagfile_information"]
            self._writer.add_metadata(
                "rosbag2", {"serialized_metadata": yaml.safe_dump(info, sort_keys=False)}
            )
            self._writer.finish()
            self._file.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
            self._file.close()
            self._write_metadata()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        # Finalize even on error: everything written so far is valid.
        self.close()

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"bag {str(self._directory)!r} is closed")
        if self._flush_error is not None:
            error = self._flush_error
            raise RuntimeError(f"background flush failed: {error}") from error

    def _schema_id(self, msgtype: str, msgdef: str) -> int:
        # One schema per type, shared by all its topics.
        if msgtype not in self._schema_ids:
            self._schema_ids[msgtype] = self._writer.register_schema(
                name=msgtype, encoding=SchemaEncoding.ROS2, data=msgdef.encode()
            )
        return self._schema_ids[msgtype]

    def _flush_locked(self) -> None:
        # Writer.flush() ends the open chunk, writes it with its message indexes and flushes the
        # Python buffer; only then is the chunk visible to a reader of the file.
        self._writer.flush()
        if self._fsync:
            os.fsync(self._file.fileno())
        self._last_flush_s = time.monotonic()
        self._unflushed = 0
        if self._metadata_dirty:
            self._metadata_dirty = False
            self._write_metadata()

    def _flush_loop(self) -> None:
        # Covers idle periods: write() only flushes when another message arrives.
        while not self._stop.wait(self._flush_period_s):
            with self._lock:
                if self._closed:
                    return
                if self._unflushed == 0 and not self._metadata_dirty:
                    continue
                try:
                    self._flush_locked()
                except OSError as exc:  # e.g. disk full: surfaced by the next write()
                    self._flush_error = exc
                    return

    def _metadata(self) -> dict[str, Any]:
        count = sum(entry.message_count for entry in self._topics.values())
        start_ns = self._start_ns if self._start_ns is not None else 0
        duration_ns = self._end_ns - start_ns if self._end_ns is not None else 0
        file_name = self._mcap_path.name
        return {
            "rosbag2_bagfile_information": {
                "version": ROSBAG2_METADATA_VERSION,
                "storage_identifier": STORAGE_IDENTIFIER,
                "duration": {"nanoseconds": duration_ns},
                "starting_time": {"nanoseconds_since_epoch": start_ns},
                "message_count": count,
                "topics_with_message_count": [
                    {
                        "topic_metadata": {
                            "name": name,
                            "type": entry.msgtype,
                            "serialization_format": MessageEncoding.CDR,
                            "offered_qos_profiles": entry.qos_profiles,
                            "type_description_hash": "",
                        },
                        "message_count": entry.message_count,
                    }
                    for name, entry in self._topics.items()
                ],
                "compression_format": "",
                "compression_mode": "",
                "relative_file_paths": [file_name],
                "files": [
                    {
                        "path": file_name,
                        "starting_time": {"nanoseconds_since_epoch": start_ns},
                        "duration": {"nanoseconds": duration_ns},
                        "message_count": count,
                    }
                ],
                "custom_data": {},
                "ros_distro": ROS_DISTRO,
            }
        }

    def _write_metadata(self) -> None:
        # tmp + os.replace: a kill mid-write leaves the previous complete metadata.yaml.
        path = self._directory / METADATA_FILE_NAME
        tmp = path.with_name(path.name + ".tmp")
        with tmp.open("w", encoding="utf-8") as stream:
            yaml.safe_dump(self._metadata(), stream, sort_keys=False, default_flow_style=False)
            if self._fsync:
                stream.flush()
                os.fsync(stream.fileno())
        os.replace(tmp, path)


@dataclasses.dataclass(frozen=True)
class BagMessage:
    """One recorded message.

    Attributes
    ----------
    topic : str
    msgtype : str
        ROS 2 type name from the channel's schema, e.g. ``"nav_msgs/msg/Odometry"``.
    log_time_ns : int
        Receive timestamp, nanoseconds.
    cdr : bytes
        Serialized message; decode with :func:`deserialize` or rclpy.
    """

    topic: str
    msgtype: str
    log_time_ns: int
    cdr: bytes


@dataclasses.dataclass
class BagReadReport:
    """What :func:`read_bag` found; counts are final once the iterator is exhausted.

    Attributes
    ----------
    files : tuple of Path
        MCAP files read, in order.
    finalized : bool
        Every file has its footer (it was closed); known before iterating. ``False`` means a
        crashed or still-running recording, read in recovery mode.
    message_count : int
        Messages yielded so far.
    truncated_bytes : int
        Bytes after the last complete record (a partly written chunk), over all files.
    stop_reason : str or None
        Why recovery stopped before the last complete record (corrupt data), else None.
    exhausted : bool
        The iterator reached the end.
    """

    files: tuple[Path, ...]
    finalized: bool
    message_count: int = 0
    truncated_bytes: int = 0
    stop_reason: str | None = None
    exhausted: bool = False


class BagIterator(Iterator[BagMessage]):
    """Iterator over a bag's messages that carries a :class:`BagReadReport` as ``.report``.

    Finalized files are read through their index in log-time order; unfinalized ones are read
    sequentially, in file (write) order, up to the last complete record.
    """

    def __init__(self, files: Sequence[Path]) -> None:
        self.report = BagReadReport(
            files=tuple(files), finalized=all(_is_finalized(path) for path in files)
        )
        self._messages = self._generate()

    def __next__(self) -> BagMessage:
        return next(self._messages)

    def close(self) -> None:
        """Stop early and close the open file."""
        self._messages.close()

    def _generate(self) -> Iterator[BagMessage]:
        for path in self.report.files:
            reader = _read_finalized if _is_finalized(path) else self._read_recovering
            for message in reader(path):
                self.report.message_count += 1
                yield message
        self.report.exhausted = True

    def _read_recovering(self, path: Path) -> Iterator[BagMessage]:
        with path.open("rb") as stream:
            size = os.fstat(stream.fileno()).st_size
            if size < len(_MCAP_MAGIC):  # killed before the header reached the disk
                self.report.truncated_bytes += size
                return
            end = _complete_records_end(stream, size)
            self.report.truncated_bytes += size - end
            stream.seek(0)
            schemas: dict[int, Schema] = {}
            channels: dict[int, Channel] = {}
            try:
                # The bound hides the partial tail record, so mcap's reader ends with EndOfFile
                # exactly after the last complete record instead of misparsing the fragment.
                records = StreamReader(_BoundedStream(stream, end), validate_crcs=True).records
                for record in records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        channels[record.id] = record
                    elif isinstance(record, Message):
                        channel = channels.get(record.channel_id)
                        if channel is None:
                            raise McapError(f"message on undeclared channel {record.channel_id}")
                        schema = schemas.get(channel.schema_id)
                        yield BagMessage(
                            topic=channel.topic,
                            msgtype=schema.name if schema is not None else "",
                            log_time_ns=record.log_time,
                            cdr=bytes(record.data),
                        )
            except EndOfFile:
                pass  # reached the end of the complete records
            except _CORRUPT_RECORD_ERRORS as exc:
                self.report.stop_reason = f"{path.name}: {type(exc).__name__}: {exc}"


def read_bag(path: Path | str) -> BagIterator:
    """Iterate the messages of a bag directory or a single ``.mcap`` file.

    Parameters
    ----------
    path : Path or str
        A rosbag2 directory (files from ``metadata.yaml``'s ``relative_file_paths``, else all
        ``*.mcap`` in name order) or an ``.mcap`` file.

    Returns
    -------
    BagIterator
        Yields :class:`BagMessage`; ``.report.finalized`` tells at once whether the bag was
        closed, and after exhaustion ``.report.message_count`` is the number recovered.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist or the directory holds no MCAP file.
    ValueError
        While iterating, if a file does not start with the MCAP magic. An empty or shorter file
        (a recording killed at once) yields nothing instead.
    """
    path = Path(path)
    if path.is_file():
        return BagIterator([path])
    if not path.is_dir():
        raise FileNotFoundError(f"no bag at {str(path)!r}")
    files: list[Path] = []
    metadata_path = path / METADATA_FILE_NAME
    if metadata_path.is_file():
        info = (yaml.safe_load(metadata_path.read_text(encoding="utf-8")) or {}).get(
            "rosbag2_bagfile_information", {}
        )
        files = [path / Path(name).name for name in info.get("relative_file_paths", [])]
    if not files:
        files = sorted(path.glob("*.mcap"))
    if not files:
        raise FileNotFoundError(f"no .mcap file in bag directory {str(path)!r}")
    return BagIterator(files)


def _is_finalized(path: Path) -> bool:
    """True if the file ends with a Footer record followed by the closing magic."""
    with path.open("rb") as stream:
        size = os.fstat(stream.fileno()).st_size
        if size < len(_MCAP_MAGIC) + _FOOTER_AND_MAGIC_BYTES:
            return False
        stream.seek(size - _FOOTER_AND_MAGIC_BYTES)
        tail = stream.read(_FOOTER_AND_MAGIC_BYTES)
    opcode, length = struct.unpack_from("<BQ", tail)
    return (
        tail.endswith(_MCAP_MAGIC) and opcode == Opcode.FOOTER and length == _FOOTER_BODY_BYTES
    )


def _read_finalized(path: Path) -> Iterator[BagMessage]:
    with path.open("rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            yield BagMessage(
                topic=channel.topic,
                msgtype=schema.name if schema is not None else "",
                log_time_ns=message.log_time,
                cdr=bytes(message.data),
            )


def _complete_records_end(stream: IO[bytes], size: int) -> int:
    """Byte offset just after the last top-level record that lies entirely in the file."""
    stream.seek(0)
    if stream.read(len(_MCAP_MAGIC)) != _MCAP_MAGIC:
        raise ValueError(f"{getattr(stream, 'name', 'stream')!r} is not an MCAP file (bad magic)")
    end = len(_MCAP_MAGIC)
    while end + _RECORD_PREFIX_BYTES <= size:
        stream.seek(end + 1)  # skip the opcode, read the body length
        (length,) = struct.unpack("<Q", stream.read(8))
        record_end = end + _RECORD_PREFIX_BYTES + length
        if record_end > size:
            break
        end = record_end
    return end


class _BoundedStream:
    """Read-only view of a binary file that ends at ``end`` bytes."""

    def __init__(self, stream: IO[bytes], end: int) -> None:
        self._stream = stream
        self._end = end

    def read(self, size: int = -1) -> bytes:
        remaining = max(0, self._end - self._stream.tell())
        return self._stream.read(remaining if size < 0 else min(size, remaining))
