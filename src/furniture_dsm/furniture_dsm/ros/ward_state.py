"""The ward state: every body's pose and twist at one tick, one message (furniture_msgs/WardState).

Shared perception, as Crazyswarm2's server broadcasts every robot's pose on one topic: the state
source (the simulator, or :mod:`furniture_dsm.ros.ward_relay` on real robots) publishes one
``/ward/state`` per tick, and every agent takes its neighbours from it, still deciding alone. An
agent among N then receives one message per tick instead of N - 1 odometries (docs/scale.md).

The message is a struct of arrays: :func:`ward_state_arrays` reads it without a Python object per
body (a ``float64[]`` arrives as one buffer), and checks each body against the law's input bounds
(``params.inputs``), dropping the bodies that fail, not the message.
"""

from __future__ import annotations

import array
import functools
import struct
from dataclasses import dataclass

import numpy as np
from furniture_msgs.msg import WardState

from ..errors import ConfigError
from ..law.inputs import check_state
from ..law.params import InputParams
from ..scenario import NAME_PATTERN
from .cdr import is_plain_little_endian, ward_state_fields
from .convert import MAP_FRAME, check_size, decode, ns_to_stamp, stamp_to_ns

from .names import WARD_STATE_TOPIC  # (named with the ward's other names: see __all__)

__all__ = ["WARD_STATE_TOPIC", "WARD_STATE_TYPE", "WardSnapshot", "ward_state_msg", "ward_state_arrays",
           "ward_state_from_cdr", "shared_ward_state",
           "MAX_WARD_BODIES"]

#: Where the state source publishes the ward state.
WARD_STATE_TYPE = "furniture_msgs/msg/WardState"
#: How many parsed ward states :func:`shared_ward_state` remembers (an agent reads the newest few).
SHARED_WARD_STATES = 4
#: A ward state with more bodies is refused unread (a bound on the message, as every message has).
MAX_WARD_BODIES = 10_000


@dataclass(frozen=True)
class WardSnapshot:
    """A ward state as arrays: ``tick``; ``stamp_ns`` (header); per body (N): ``names``, ``stamps_ns``
    (N,) int64 ns, ``pose`` (N, 3) [x, y, yaw] m, m, rad in map, ``twist`` (N, 3) [vx, vy, omega] m/s,
    m/s, rad/s in map. ``dropped``: ``(name, ConfigError)`` of the bodies left out (outside the law's
    input bounds)."""

    tick: int
    stamp_ns: int
    names: tuple
    stamps_ns: np.ndarray
    pose: np.ndarray
    twist: np.ndarray
    dropped: tuple = ()


def ward_state_msg(stamp_ns: int, tick: int, names, stamps_ns, pose, twist_map) -> WardState:
    """furniture_msgs/WardState of N bodies: ``names`` (N,), ``stamps_ns`` (N,) ns, ``pose`` (N, 3) map,
    ``twist_map`` (N, 3) map frame (m/s, m/s, rad/s). Exact: float64 values go out unchanged."""
    pose = np.ascontiguousarray(pose, dtype=np.float64).reshape(-1, 3)
    twist = np.ascontiguousarray(twist_map, dtype=np.float64).reshape(-1, 3)
    msg = WardState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = MAP_FRAME
    msg.tick = int(tick)
    msg.names = list(names)
    msg.stamps_ns = array.array("q", np.ascontiguousarray(stamps_ns, dtype=np.int64).tobytes())
    for field, column in (("x", pose[:, 0]), ("y", pose[:, 1]), ("yaw", pose[:, 2]), ("vx", twist[:, 0]),
                          ("vy", twist[:, 1]), ("omega", twist[:, 2])):
        setattr(msg, field, array.array("d", np.ascontiguousarray(column).tobytes()))
    return msg


@functools.lru_cache(maxsize=16)
def _check_names(names: tuple, source: str) -> None:
    """Raise :class:`ConfigError` for too many, repeated or invalid names; a ward's names are the same
    tick after tick, so the answer is remembered (exceptions are not)."""
    n = len(names)
    if n > MAX_WARD_BODIES:
        raise ConfigError(source, "names", f"{n} bodies (at most {MAX_WARD_BODIES})")
    if len(set(names)) != n:
        raise ConfigError(source, "names", "a name is repeated")
    for name in names:
        if not NAME_PATTERN.match(name):
            raise ConfigError(source, "names", f"{name[:40]!r} is not an agent name")


def _column(values, n: int, field: str, source: str, dtype) -> np.ndarray:
    out = np.frombuffer(values, dtype=dtype) if isinstance(values, array.array) else np.asarray(values, dtype)
    out = out.copy() if out.base is not None and not out.flags.writeable else out  # not a view of the bytes
    if out.shape != (n,):
        raise ConfigError(source, field, f"has {out.size} entries for {n} names")
    return out


def ward_state_arrays(msg: WardState, inputs: InputParams, source: str = WARD_STATE_TOPIC) -> WardSnapshot:
    """The arrays of a ward state, checked.

    Raises
    ------
    ConfigError
        ``source: FIELD: PROBLEM`` for a message that is wrong as a whole (a frame other than
        ``map``, arrays of unequal length, a bad or repeated name, more than :data:`MAX_WARD_BODIES`
        bodies); a body outside the law's input bounds is only left out (``WardSnapshot.dropped``).
    """
    return _snapshot(msg.header.frame_id, tuple(msg.names), msg.stamps_ns,
                     [getattr(msg, f) for f in _COLUMNS], int(msg.tick), stamp_to_ns(msg.header.stamp), inputs, source)


def ward_state_from_cdr(data: bytes, inputs: InputParams, source: str = WARD_STATE_TOPIC) -> WardSnapshot:
    """:func:`ward_state_arrays` of a serialized ward state, read from its bytes (:func:`~furniture_dsm.ros.cdr.
    ward_state_fields`) when they are plain little-endian CDR (what rmw_fastrtps sends), else through rclpy's
    deserialization. The same checks, the same snapshot, to the bit (tested).

    Raises
    ------
    ConfigError
        As :func:`ward_state_arrays`, and ``source: size: ...`` / ``source: malformed: ...`` (as
        :func:`~furniture_dsm.ros.convert.decode`) for bytes too large or not a WardState.
    """
    if not is_plain_little_endian(data):
        return ward_state_arrays(decode(data, "ward_state", WardState, source), inputs, source)
    check_size(data, "ward_state", source)
    try:
        f = ward_state_fields(data, MAX_WARD_BODIES)
        frame = f.frame_id.decode("utf-8")
    except (ValueError, struct.error, IndexError) as exc:
        if "names (at most" in str(exc):
            raise ConfigError(source, "names", f"{exc}") from None
        raise ConfigError(source, "malformed", f"not a valid WardState ({type(exc).__name__})") from None
    return _snapshot(frame, f.names, f.stamps_ns, f.columns, f.tick, f.stamp_ns, inputs, source)


@functools.lru_cache(maxsize=SHARED_WARD_STATES)
def shared_ward_state(data: bytes, inputs: InputParams, source: str = WARD_STATE_TOPIC) -> WardSnapshot:
    """:func:`ward_state_from_cdr`, remembered for the same bytes and bounds: the agents of a container
    read each ward state from one shared subscription (:mod:`furniture_dsm.ros.peers`) and parse it once
    in all. The snapshot's arrays are read-only (shared). Errors are not remembered.

    Raises
    ------
    ConfigError
        As :func:`ward_state_from_cdr`.
    """
    ward = ward_state_from_cdr(data, inputs, source)
    for column in (ward.stamps_ns, ward.pose, ward.twist):
        column.flags.writeable = False
    return ward


_COLUMNS = ("x", "y", "yaw", "vx", "vy", "omega")


def _snapshot(frame: str, names: tuple, stamps_ns, columns, tick: int, stamp_ns: int, inputs: InputParams,
              source: str) -> WardSnapshot:
    """The checked snapshot of a ward state's fields (``columns``: the six arrays x .. omega as sent)."""
    if frame not in ("", MAP_FRAME):
        raise ConfigError(source, "header.frame_id", f"must be {MAP_FRAME!r}, got {frame!r}")
    n = len(names)
    _check_names(names, source)
    stamps = _column(stamps_ns, n, "stamps_ns", source, np.int64)
    if isinstance(columns, np.ndarray) and columns.shape == (6, n):  # read from the bytes in one piece
        state = np.array(columns, dtype=np.float64)
    else:
        state = np.empty((6, n))
        for row, (f, values) in enumerate(zip(_COLUMNS, columns)):
            state[row] = _column(values, n, f, source, np.float64)
    pose, twist = state[:3].T, state[3:].T
    # the law's input bounds, vectorised (NaN fails every comparison); the message of a failing body
    # comes from check_state itself
    bound = np.abs(state)
    with np.errstate(invalid="ignore", over="ignore"):  # NaN and inf fail the bounds, silently
        ok = ((np.maximum(bound[0], bound[1]) <= inputs.max_abs_position) & (bound[2] <= inputs.max_abs_yaw)
              & (state[3] ** 2 + state[4] ** 2 <= inputs.max_linear_speed ** 2)
              & (bound[5] <= inputs.max_angular_speed))
    dropped = []
    if not ok.all():
        for i in np.flatnonzero(~ok):
            try:
                check_state(pose[i], twist[i], inputs, source, f"{names[i]}.")
            except ConfigError as exc:
                dropped.append((names[i], exc))
        names = tuple(nm for nm, keep in zip(names, ok) if keep)
        stamps, pose, twist = stamps[ok], pose[ok], twist[ok]
    return WardSnapshot(int(tick), int(stamp_ns), names, stamps, pose, twist, tuple(dropped))
