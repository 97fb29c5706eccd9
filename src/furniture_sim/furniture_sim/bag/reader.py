"""Reading a bag back, also one whose recorder was killed (no rclpy needed).

A finalized MCAP file (footer present) is read through its index in log-time order. A file
without a footer (a crashed or still-running recording) is read sequentially up to the last
complete record: every flushed chunk is recovered, and :class:`BagReadReport` says so.
"""

from __future__ import annotations

import dataclasses
import os
import struct
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO

import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from .metadata import read_bag_info

__all__ = ["BagIterator", "BagMessage", "BagReadReport", "read_bag", "is_finalized"]

# MCAP framing (https://mcap.dev/spec): magic, then records of opcode (u8) + length (u64) + body.
MCAP_MAGIC = b"\x89MCAP0\r\n"
RECORD_PREFIX_BYTES = 1 + 8
FOOTER_BODY_BYTES = 8 + 8 + 4
FOOTER_AND_MAGIC_BYTES = RECORD_PREFIX_BYTES + FOOTER_BODY_BYTES + len(MCAP_MAGIC)
# Errors a corrupt (not merely truncated) record can raise while being decoded.
CORRUPT_RECORD_ERRORS = (McapError, ValueError, struct.error, zstandard.ZstdError, RuntimeError)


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
        Serialized message; decode with :func:`furniture_sim.bag.deserialize` or rclpy.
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
            files=tuple(files), finalized=all(is_finalized(path) for path in files)
        )
        self._messages = self._generate()

    def __next__(self) -> BagMessage:
        return next(self._messages)

    def close(self) -> None:
        """Stop early and close the open file."""
        self._messages.close()

    def _generate(self) -> Iterator[BagMessage]:
        for path in self.report.files:
            reader = _read_finalized if is_finalized(path) else self._read_recovering
            for message in reader(path):
                self.report.message_count += 1
                yield message
        self.report.exhausted = True

    def _read_recovering(self, path: Path) -> Iterator[BagMessage]:
        with path.open("rb") as stream:
            size = os.fstat(stream.fileno()).st_size
            if size < len(MCAP_MAGIC):  # killed before the header reached the disk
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
            except CORRUPT_RECORD_ERRORS as exc:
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
    files = [path / Path(name).name for name in read_bag_info(path).get("relative_file_paths", [])]
    if not files:
        files = sorted(path.glob("*.mcap"))
    if not files:
        raise FileNotFoundError(f"no .mcap file in bag directory {str(path)!r}")
    return BagIterator(files)


def is_finalized(path: Path) -> bool:
    """True if the MCAP file ends with a Footer record followed by the closing magic."""
    with Path(path).open("rb") as stream:
        size = os.fstat(stream.fileno()).st_size
        if size < len(MCAP_MAGIC) + FOOTER_AND_MAGIC_BYTES:
            return False
        stream.seek(size - FOOTER_AND_MAGIC_BYTES)
        tail = stream.read(FOOTER_AND_MAGIC_BYTES)
    opcode, length = struct.unpack_from("<BQ", tail)
    return tail.endswith(MCAP_MAGIC) and opcode == Opcode.FOOTER and length == FOOTER_BODY_BYTES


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
    if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        raise ValueError(f"{getattr(stream, 'name', 'stream')!r} is not an MCAP file (bad magic)")
    end = len(MCAP_MAGIC)
    while end + RECORD_PREFIX_BYTES <= size:
        stream.seek(end + 1)  # skip the opcode, read the body length
        (length,) = struct.unpack("<Q", stream.read(8))
        record_end = end + RECORD_PREFIX_BYTES + length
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
