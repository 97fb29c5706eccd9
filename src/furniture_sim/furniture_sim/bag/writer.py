"""Crash-safe rosbag2 recording with MCAP storage.

A bag is a rosbag2 directory ``<dir>/metadata.yaml`` + ``<dir>/<dirname>_0.mcap`` that
``ros2 bag``, rosbags and the mcap library all read. The writer takes messages that are already
CDR-serialized (e.g. by ``rclpy.serialization.serialize_message``), so this module never imports
rclpy; types without an rclpy package can be serialized with :func:`furniture_sim.bag.serialize`.

Crash safety
------------
MCAP messages live in chunks that become readable only once the whole chunk record is on disk.
:class:`BagWriter` ends the open chunk and flushes the file at least every ``flush_period_s`` of
wall time (checked on every write and by a background thread while idle), so after ``kill -9``
at most about ``flush_period_s`` of messages are lost. A killed file has no summary or footer;
standard readers (rosbags, ``mcap.reader.make_reader``) reject it,
:func:`furniture_sim.bag.read_bag` recovers every complete chunk and says that the file was not
finalized.

Times are integer nanoseconds: ``log_time_ns`` is the MCAP/rosbag2 receive timestamp, on
whatever clock the caller uses (wall clock or simulation time).
"""

from __future__ import annotations

import dataclasses
import math
import os
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import IO

import yaml
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from .metadata import LATCHED, VOLATILE, TopicInfo, TopicQos, bag_info, write_metadata
from .types import check_msgtype, message_definition, type_hash

__all__ = ["BagWriter", "DEFAULT_FLUSH_PERIOD_S", "CHUNK_SIZE_BYTES"]

DEFAULT_FLUSH_PERIOD_S = 0.5
"""Default upper bound (s of wall time) on how long a written message stays unreadable."""

CHUNK_SIZE_BYTES = 1024 * 1024
"""A chunk is also closed once its uncompressed size exceeds this, whatever the time."""


@dataclasses.dataclass
class _Topic:
    channel_id: int
    info: TopicInfo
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
    chunk_size_bytes : int, default CHUNK_SIZE_BYTES
        A chunk is closed once its uncompressed size exceeds this.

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
        chunk_size_bytes: int = CHUNK_SIZE_BYTES,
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
            chunk_size=chunk_size_bytes,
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

    def add_topic(self, name: str, msgtype: str, *, latched: bool = False,
                  qos: TopicQos | None = None) -> int:
        """Register a topic; its schema is the full ``ros2msg`` definition from rosbags, its type
        description hash (``RIHS01_...``, in ``metadata.yaml`` and the MCAP channel) rosbags' too.

        Parameters
        ----------
        name : str
            Absolute topic name, e.g. ``"/robot_1/odom"``; each name at most once.
        msgtype : str
            ROS 2 type, e.g. ``"nav_msgs/msg/Odometry"``, known to the rosbags Jazzy typestore.
        latched : bool, default False
            Without ``qos``: record the offered QoS as transient-local (depth 1) instead of
            volatile (depth 10), so that ``ros2 bag play`` republishes it latched.
        qos : TopicQos, optional
            The QoS the topic's publishers offer (recorded as its ``offered_qos_profiles``).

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
        return self.add_topics([(name, msgtype, qos if qos is not None else latched)])[0]

    def add_topics(self, topics: Sequence[tuple]) -> list[int]:
        """Register several topics at once: ``(name, msgtype)`` or ``(name, msgtype, latched | TopicQos)``.

        Validates every entry before registering any (a bad one registers none); returns the
        channel ids in order. ``metadata.yaml`` is written once, at once (see :meth:`add_topic`).
        """
        entries = []
        seen = set()
        for entry in topics:
            name, msgtype, *rest = entry
            qos = rest[0] if rest else VOLATILE
            if not isinstance(qos, TopicQos):
                qos = LATCHED if qos else VOLATILE
            if not name.startswith("/"):
                raise ValueError(f"topic name must be absolute (start with '/'), got {name!r}")
            check_msgtype(msgtype)
            if name in seen:
                raise ValueError(f"topic {name!r} is already registered")
            seen.add(name)
            entries.append(TopicInfo(name, msgtype, (qos,), type_hash(msgtype)))
        with self._lock:
            self._check_open()
            for info in entries:
                if info.name in self._topics:
                    raise ValueError(f"topic {info.name!r} is already registered")
            ids = []
            for info in entries:
                channel_id = self._writer.register_channel(
                    topic=info.name,
                    message_encoding=MessageEncoding.CDR,
                    schema_id=self._schema_id(info.msgtype),
                    # The keys rosbag2's MCAP plugin writes; rosbags compares this QoS with the one
                    # in metadata.yaml and silently skips the topic if they differ.
                    metadata={
                        "offered_qos_profiles": yaml.safe_dump(
                            [q.to_dict() for q in info.qos], sort_keys=False
                        ),
                        "topic_type_hash": info.type_hash,
                    },
                )
                self._topics[info.name] = _Topic(channel_id, info)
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
            :func:`furniture_sim.bag.serialize`). Not checked against the type beyond the header.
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
            self._writer.add_metadata(
                "rosbag2", {"serialized_metadata": yaml.safe_dump(self._info(), sort_keys=False)}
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

    def _schema_id(self, msgtype: str) -> int:
        # One schema per type, shared by all its topics.
        if msgtype not in self._schema_ids:
            self._schema_ids[msgtype] = self._writer.register_schema(
                name=msgtype, encoding=SchemaEncoding.ROS2, data=message_definition(msgtype).encode()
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

    def _info(self) -> dict:
        topics = [dataclasses.replace(t.info, message_count=t.message_count) for t in self._topics.values()]
        return bag_info(topics, self._mcap_path.name, self._start_ns, self._end_ns)

    def _write_metadata(self) -> None:
        write_metadata(self._directory, self._info(), fsync=self._fsync)
