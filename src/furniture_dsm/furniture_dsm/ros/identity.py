"""Who published a message: the publisher GID of every message taken, and a publisher's own GID.

The simulator obeys a bed's ``cmd_vel`` only from that bed's agent, and every node takes a topic
from one publisher at a time (:mod:`furniture_dsm.sources`); both need to know which publisher
sent each message. rcl says so (``rmw_message_info_t.publisher_gid``), but rclpy of ROS 2 Jazzy
does not pass it on: its message info holds timestamps and sequence numbers only (ros2/rclpy#1465),
and its EventsExecutor cannot call message-info callbacks at all. So this module takes the
messages itself, through rcl's C API (ctypes, on the libraries rclpy has loaded):

- :class:`IdentifiedSubscription` is an rclpy :class:`~rclpy.waitable.Waitable` holding an rcl
  subscription that the node's executor waits on (both the SingleThreadedExecutor and the
  EventsExecutor run waitables); when it is ready, every waiting message is taken with
  ``rcl_take_serialized_message`` and handed to ``callback(data: bytes, gid: bytes)``. The
  subscription is an ordinary one in the graph (type, QoS, matching).
- :func:`publisher_gid` is a publisher's own GID (``rmw_get_gid_for_publisher``), which an agent
  announces in its description.

A GID is the 16 bytes of ``rmw_gid_t.data`` (Jazzy's ``RMW_GID_STORAGE_SIZE``), the same bytes
the graph reports as a publisher's ``endpoint_gid`` (``Node.get_publishers_info_by_topic``);
``tests/test_ros_identity.py`` checks both against the graph, so a changed layout fails there.
"""

from __future__ import annotations

import ctypes
import threading
from collections import deque
from typing import Callable, Optional

import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import QoSProfile
from rclpy.type_support import check_for_type_support
from rclpy.waitable import NumberOfEntities, Waitable

from .convert import GID_BYTES

__all__ = ["GID_BYTES", "IdentifiedSubscription", "publisher_gid", "gid_text", "PARTICIPANT_PREFIX"]

#: A GID's first bytes that name its DDS participant (the RTPS GUID prefix, 12 bytes; the rest is the
#: endpoint's entity id): the endpoints of one process's context share them (tests/test_ros_identity.py).
PARTICIPANT_PREFIX = 12

_RCL_RET_OK = 0


class _Allocator(ctypes.Structure):
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p), ("reallocate", ctypes.c_void_p),
                ("zero_allocate", ctypes.c_void_p), ("state", ctypes.c_void_p)]


class _SerializedMessage(ctypes.Structure):  # rcutils_uint8_array_t
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


class _Gid(ctypes.Structure):  # rmw_gid_t
    _fields_ = [("implementation_identifier", ctypes.c_char_p), ("data", ctypes.c_uint8 * GID_BYTES)]


class _MessageInfo(ctypes.Structure):  # rmw_message_info_t
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64), ("reception_sequence_number", ctypes.c_uint64),
                ("publisher_gid", _Gid), ("from_intra_process", ctypes.c_bool)]


class _Rcl:
    """The C functions used, from the libraries this process loaded with rclpy."""

    def __init__(self):
        rcl = ctypes.CDLL(self._loaded("librcl.so"))
        rcutils = ctypes.CDLL(self._loaded("librcutils.so"))
        rmw = ctypes.CDLL(self._loaded(f"lib{rclpy.get_rmw_implementation_identifier()}.so"))
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        rcutils.rcutils_uint8_array_init.argtypes = [ctypes.POINTER(_SerializedMessage), ctypes.c_size_t,
                                                     ctypes.POINTER(_Allocator)]
        rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_SerializedMessage)]
        rcl.rcl_take_serialized_message.argtypes = [ctypes.c_void_p, ctypes.POINTER(_SerializedMessage),
                                                    ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
        rcl.rcl_publisher_get_rmw_handle.argtypes = [ctypes.c_void_p]
        rcl.rcl_publisher_get_rmw_handle.restype = ctypes.c_void_p
        rmw.rmw_get_gid_for_publisher.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Gid)]
        self.rcl, self.rcutils, self.rmw = rcl, rcutils, rmw

    @staticmethod
    def _loaded(name: str) -> str:
        """The path of an already loaded shared library (rclpy loads them from its wheels' lib/)."""
        with open("/proc/self/maps") as maps:
            for line in maps:
                path = line.rstrip().rsplit(" ", 1)[-1]
                if path.endswith("/" + name):
                    return path
        return name  # not mapped yet: let the dynamic loader find it


_lib: Optional[_Rcl] = None
_lib_lock = threading.Lock()


def _rcl() -> _Rcl:
    global _lib
    with _lib_lock:
        if _lib is None:
            _lib = _Rcl()
        return _lib


def gid_text(gid: bytes) -> str:
    """A GID for logs: its hex digits (32)."""
    return bytes(gid).hex()


def publisher_gid(publisher) -> bytes:
    """The GID of an rclpy publisher (:data:`GID_BYTES` bytes), as every subscriber sees it.

    Raises
    ------
    RuntimeError
        rmw cannot tell it.
    """
    lib = _rcl()
    gid = _Gid()
    with publisher.handle:
        rmw_handle = lib.rcl.rcl_publisher_get_rmw_handle(publisher.handle.pointer)
        if not rmw_handle or lib.rmw.rmw_get_gid_for_publisher(rmw_handle, ctypes.byref(gid)) != _RCL_RET_OK:
            raise RuntimeError(f"no GID for the publisher of {publisher.topic_name}")
    return bytes(gid.data)


class IdentifiedSubscription(Waitable):
    """A subscription whose callback gets each message's serialized bytes and publisher GID.

    Parameters
    ----------
    node : rclpy.node.Node
        The node it belongs to (its executor runs it). Call :meth:`destroy` before the node is
        destroyed (``Node.destroy_node`` does not destroy waitables).
    msg_type : the message class (the topic's type in the graph).
    topic : str. qos : QoSProfile.
    callback : ``callback(data: bytes, gid: bytes)`` per message, in arrival order; with
        ``source_time``, ``callback(data, gid, source_ns)``: when the publisher wrote it (ns of
        the publisher's system clock, as DDS stamps it), for the agent's latency (docs/latency.md).
    """

    def __init__(self, node, msg_type, topic: str, qos: QoSProfile, callback: Callable[..., None], *,
                 source_time: bool = False):
        super().__init__(node.default_callback_group)
        self.source_time = bool(source_time)
        check_for_type_support(msg_type)
        self._lib = _rcl()
        self._node = node
        self.callback = callback
        self.msg_type = msg_type
        with node.handle:
            self.handle = _rclpy.Subscription(
                node.handle, msg_type, topic, qos.get_c_qos_profile())
        self.topic_name = self.handle.get_topic_name()
        self._buffer = _SerializedMessage()
        allocator = self._lib.rcutils.rcutils_get_default_allocator()
        if self._lib.rcutils.rcutils_uint8_array_init(ctypes.byref(self._buffer), 0, ctypes.byref(allocator)):
            raise RuntimeError("cannot allocate a serialized message buffer")
        # reused by every take (N - 1 subscriptions taken per control period, docs/scale.md)
        self._info = _MessageInfo()
        self._buffer_ref, self._info_ref = ctypes.byref(self._buffer), ctypes.byref(self._info)
        self._take = self._lib.rcl.rcl_take_serialized_message
        self._index = None
        self._destroyed = False
        #: Taken and not delivered yet, oldest first (:meth:`take_data`).
        self._pending: deque = deque()
        node.add_waitable(self)

    # -- Waitable ----------------------------------------------------------------------------

    def __enter__(self):
        self.handle.__enter__()  # the executor holds it: not destroyed meanwhile

    def __exit__(self, t, v, tb):
        self.handle.__exit__(t, v, tb)

    def get_num_entities(self) -> NumberOfEntities:
        return NumberOfEntities(num_subs=1)

    def add_to_wait_set(self, wait_set) -> None:
        self._index = wait_set.add_subscription(self.handle)

    def is_ready(self, wait_set) -> bool:
        return self._index is not None and wait_set.is_ready("subscription", self._index)

    def take_all(self) -> list:
        """Every waiting message, taken from the middleware now: ``[(data, gid, source_ns), ...]`` (for a
        subscription no executor runs, e.g. :class:`~furniture_dsm.ros.peers.PeerInbox`'s)."""
        out = []
        if self._destroyed:
            return out
        take, buffer, info = self._take, self._buffer, self._info
        with self.handle:
            pointer = self.handle.pointer
            # the buffer and the info are overwritten by every take; their contents are copied out
            while take(pointer, self._buffer_ref, self._info_ref, None) == _RCL_RET_OK:
                out.append((ctypes.string_at(buffer.buffer, buffer.buffer_length), bytes(info.publisher_gid.data),
                            info.source_timestamp))
        # anything else: RCL_RET_SUBSCRIPTION_TAKE_FAILED, nothing (more) to take
        return out

    def take_data(self) -> int:
        """The executor's take: every waiting message joins the queue that :meth:`execute` delivers.

        The EventsExecutor takes when the message arrives and runs ``execute`` later, as a task behind
        the events already queued (a timer among them): a :meth:`deliver_waiting` from that timer took
        the newer messages and delivered them first, and the older ones came after (at 200 beds, agents
        saw their clock go back and started over, docs/scale.md). One queue, delivered oldest first by
        whoever comes first, keeps the arrival order."""
        self._pending.extend(self.take_all())
        return len(self._pending)

    async def execute(self, taken_data) -> None:  # noqa: ARG002 - the queue holds what was taken
        self._deliver_pending()

    def _deliver_pending(self) -> int:
        pending, n = self._pending, 0
        while pending:  # (a callback that delivers again takes the next one: the order holds)
            item = pending.popleft()
            n += 1
            if self.source_time:
                self.callback(*item)
            else:
                self.callback(item[0], item[1])
        return n

    def deliver_waiting(self) -> int:
        """Take every waiting message and call the callback with each now, after any the executor took
        and has not delivered yet, as the executor would; returns how many (for a node that must act on
        what arrived before it goes on, not after)."""
        self._pending.extend(self.take_all())
        return self._deliver_pending()

    # -- the rest ------------------------------------------------------------------------------

    def get_publisher_count(self) -> int:
        """Publishers matched with this subscription."""
        with self.handle:
            return self.handle.get_publisher_count()

    def destroy(self) -> None:
        """Leave the node and the graph (idempotent)."""
        if self._destroyed:
            return
        self._destroyed = True
        try:
            self._node.remove_waitable(self)
        except ValueError:  # already removed
            pass
        self.handle.destroy_when_not_in_use()
        self._lib.rcutils.rcutils_uint8_array_fini(ctypes.byref(self._buffer))
