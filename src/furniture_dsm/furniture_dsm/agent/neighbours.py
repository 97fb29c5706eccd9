"""The agent's neighbour table: what it knows of every other agent, as one :class:`Bodies` snapshot.

- :class:`Peer`: one neighbour: footprint and priority from its description, pose and map-frame
  twist from its odometry.
- :class:`PeerTable`: every neighbour by name; which lag behind a stamp (the agent waits for
  them), which are stale (avoided at their last pose with a grown margin), and the snapshot of the
  complete ones in name order. The states are rows of arrays (one slot per peer), so that one ward
  state is recorded for every neighbour in a few array operations (:meth:`PeerTable.observe_ward`),
  not one Python call per neighbour (at 100 beds that loop was 9 % of a container's time,
  docs/scale.md).

The ROS side that feeds it (the ward state and descriptions, read when the agent looks) is
:mod:`furniture_dsm.ros.peers`.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np

from ..errors import ConfigError
from ..law import Bodies, Shape
from ..law.jit import njit
from .config import NS_PER_S

__all__ = ["Peer", "PeerTable"]


class Peer:
    """What one agent knows of another: description (footprint, priority) and latest state (pose
    [x, y, yaw] and map-frame twist [vx, vy, omega], stamp in ns; None before any state), the state
    and the flags read from its table's arrays."""

    __slots__ = ("footprint", "priority", "slot", "_table")

    def __init__(self, table: "PeerTable", slot: int):
        self.footprint: Optional[Shape] = None
        self.priority = 1.0
        self.slot = slot
        self._table = table

    @property
    def stamp_ns(self) -> Optional[int]:
        t = self._table
        return int(t._stamp[self.slot]) if t._has[self.slot] else None

    @property
    def pose(self) -> Optional[np.ndarray]:
        t = self._table
        return t._pose[self.slot].copy() if t._has[self.slot] else None

    @property
    def twist(self) -> Optional[np.ndarray]:
        t = self._table
        return t._twist[self.slot].copy() if t._has[self.slot] else None

    @property
    def sends_states(self) -> bool:
        """The ward state holds it (as the agent last looked), or it sent a state once (in this run or an
        earlier one: after a restarted simulator it will again): a peer without a state is waited for only
        then (a stranger's description alone stalls nobody)."""
        return bool(self._table._sends[self.slot])

    @property
    def seen_state(self) -> bool:
        return bool(self._table._seen[self.slot])

    @property
    def complete(self) -> bool:
        """Both a description and a state: usable as an obstacle."""
        return self.footprint is not None and bool(self._table._has[self.slot])


@njit
def _observe_rows(rows, slots, stamps_in, pose_in, twist_in, has, seen, stamp, pose, twist, rewind_after_s, rewound):
    """:meth:`PeerTable.observe_ward`'s update, in one compiled call: for each ``rows[i]`` of the ward
    state (``stamps_in`` (M,) ns, ``pose_in``, ``twist_in`` (M, 3)), :meth:`PeerTable.observe`'s rule
    on table slot ``slots[i]`` (arrays written in place). Returns ``(taken, older, n_rewound, fresh)``:
    states recorded, older ones kept out, rewound ones (their rows in ``rewound[:n_rewound]``) and
    whether a slot got its first state."""
    taken = older = n_rewound = 0
    fresh = False
    for i in range(rows.shape[0]):
        r, s = rows[i], slots[i]
        t = stamps_in[r]
        if has[s] and t < stamp[s]:
            if (stamp[s] - t) / NS_PER_S <= rewind_after_s:
                older += 1
                continue
            rewound[n_rewound] = r
            n_rewound += 1
        if not has[s]:
            fresh = True
        has[s] = seen[s] = True
        stamp[s] = t
        for k in range(3):
            pose[s, k] = pose_in[r, k]
            twist[s, k] = twist_in[r, k]
        taken += 1
    return taken, older, n_rewound, fresh


@njit
def _lagging_slots(has, stamp, described, sends, seen, used, stamp_ns, has_since, since_ns, wait_for_descriptions, out):
    """:meth:`PeerTable.lagging`'s rule on every slot: writes the lagging slots to ``out``, returns how many.

    A used slot lags behind ``stamp_ns`` if it is not current (no state of that stamp or later) while
    waited for (it has a state, sends states or was seen): a described peer always, an undescribed one
    that sends states only with ``wait_for_descriptions``; with ``since_ns`` (``has_since``), only a
    described peer with a state that was current at ``since_ns``."""
    n = 0
    for s in range(has.shape[0]):
        if not used[s]:
            continue
        current = has[s] and stamp[s] >= stamp_ns
        waited = has[s] or sends[s] or seen[s]
        if has_since:
            lag = described[s] and waited and not current and has[s] and stamp[s] >= since_ns
        elif described[s]:
            lag = waited and not current
        else:
            lag = wait_for_descriptions and sends[s]
        if lag:
            out[n] = s
            n += 1
    return n


class PeerTable:
    """The other agents, keyed by name; a snapshot lists them in name order (deterministic).

    An agent counts as an obstacle once both its description and its odometry arrived.

    Parameters
    ----------
    symmetric_rectangles : rectangles are pi-symmetric (see ConvergenceParams).
    stale_after_s : a peer whose state is older than this (stamp time) is *stale* in a snapshot:
        it is placed at its last pose, at rest, and its margin grows by ``age * speed``, bounded
        by ``stale_margin_max_m``, where ``speed`` is the larger of ``stale_speed_m_s`` and the
        peer's last observed speed: the region it can have reached since, to first order.
    """

    def __init__(self, symmetric_rectangles: bool = True, *, stale_after_s: float = math.inf,
                 stale_speed_m_s: float = 1.0, stale_margin_max_m: float = 1.0, rewind_after_s: float = math.inf,
                 wait_for_descriptions: bool = False):
        self._peers: dict[str, Peer] = {}
        #: A body known to send states (in the ward state) but not described yet lags too, so that no
        #: first state is answered (every state, in lockstep) before every neighbour is known: the
        #: in-process run knows them all, and a realtime start must not drive into an unknown shape.
        self.wait_for_descriptions = bool(wait_for_descriptions)
        #: A peer state older than the known one by more than this (s) means its clock went back
        #: (a restarted simulator, a reset /clock): it replaces the known one.
        self.rewind_after_s = float(rewind_after_s)
        #: Peers whose clock went back, with how often.
        self.rewinds: dict[str, int] = {}
        self._symmetric = symmetric_rectangles
        #: (names, slots, footprints snapshot) of the complete peers, in name order; None: to rebuild
        self._static: Optional[tuple[tuple, np.ndarray, Bodies]] = None
        self._priorities_changed = False
        self.stale_after_s = float(stale_after_s)
        self.stale_speed_m_s = float(stale_speed_m_s)
        self.stale_margin_max_m = float(stale_margin_max_m)
        #: Peers that were stale in the last snapshot, with their margin growth (m).
        self.stale: dict[str, float] = {}
        # the states and flags, one row (slot) per peer; a forgotten peer's slot is reused
        self._stamp = np.zeros(0, np.int64)
        self._pose = np.zeros((0, 3))
        self._twist = np.zeros((0, 3))
        self._has = np.zeros(0, bool)  # a state is known
        self._used = np.zeros(0, bool)  # the slot holds a peer
        self._described = np.zeros(0, bool)
        self._sends = np.zeros(0, bool)  # Peer.sends_states
        self._seen = np.zeros(0, bool)  # Peer.seen_state
        self._slot_names: list[Optional[str]] = []
        self._free: list[int] = []
        # the last lagging() question (stamp_ns, since_ns) and its answer, recomputed (in array
        # operations) when a state, description or peer changed since
        self._lag_key: Optional[tuple] = None
        self._lag: set = set()
        self._lag_dirty = True
        # observe_ward's last ward: (its names, the table's membership version) -> (ward rows, slots)
        self._version = 0
        self._ward_map: Optional[tuple] = None
        self._undescribed: tuple = (-1, ())  # (version, names): undescribed()

    def __contains__(self, name: str) -> bool:
        return name in self._peers

    def __len__(self) -> int:
        return len(self._peers)

    def names(self) -> list[str]:
        """Every known peer (described or not), sorted."""
        return sorted(self._peers)

    def get(self, name: str) -> Optional[Peer]:
        return self._peers.get(name)

    def _peer(self, name: str) -> Peer:
        """``name``'s peer, added (undescribed, stateless) if new."""
        peer = self._peers.get(name)
        if peer is not None:
            return peer
        if not self._free:
            n = len(self._has)
            grow = max(8, n)
            self._stamp = np.concatenate([self._stamp, np.zeros(grow, np.int64)])
            self._pose = np.concatenate([self._pose, np.zeros((grow, 3))])
            self._twist = np.concatenate([self._twist, np.zeros((grow, 3))])
            for flag in ("_has", "_used", "_described", "_sends", "_seen"):
                setattr(self, flag, np.concatenate([getattr(self, flag), np.zeros(grow, bool)]))
            self._slot_names.extend([None] * grow)
            self._free = list(range(n + grow - 1, n - 1, -1))
        slot = self._free.pop()
        self._has[slot] = self._described[slot] = self._seen[slot] = False
        self._used[slot] = self._sends[slot] = True
        self._slot_names[slot] = name
        peer = self._peers[name] = Peer(self, slot)
        self._changed()
        return peer

    def _changed(self) -> None:
        """The membership, a description or a flag changed: the ward map and the lag answer are old."""
        self._version += 1
        self._lag_dirty = True

    def describe(self, name: str, footprint: Shape, priority: float, source: str = "description",
                 replace: bool = False) -> bool:
        """Set a peer's description; True if it changed.

        The priority may change at any time (yield-hdsm raises it while an agent is stalled). The
        footprint may not: a body does not change shape, so a description with another footprint
        than the one known is bad input, unless ``replace`` (the description now comes from another
        publisher, e.g. the body's agent after a stranger's: its footprint replaces the old one).

        Raises
        ------
        ConfigError
            ``source: footprint: changed ...``; the known description is kept.
        """
        peer = self._peer(name)
        if peer.footprint is not None and peer.footprint != footprint and not replace:
            raise ConfigError(source, "footprint", f"changed from {peer.footprint.describe()} to "
                              f"{footprint.describe()}: dropped (a body keeps its shape)")
        reshaped = peer.footprint != footprint
        changed = reshaped or peer.priority != priority
        if peer.footprint is None:
            self._described[peer.slot] = True
            self._changed()
        peer.footprint, peer.priority = footprint, float(priority)
        if reshaped:
            self._static = None
        elif changed:  # yield-hdsm's priorities change often: the footprints' snapshot stays, its priorities change
            self._priorities_changed = True
        return changed

    def undescribed(self) -> tuple[str, ...]:
        """Bodies known to send states (the ward state holds them) that are not described yet, sorted:
        their shape is unknown, so the law cannot avoid them (remembered while no peer, description or
        flag changes: asked at every answer)."""
        if self._undescribed[0] != self._version:
            names = sorted(self._slot_names[i]
                           for i in np.flatnonzero(self._used & self._sends & ~self._described).tolist())
            self._undescribed = (self._version, tuple(names))
        return self._undescribed[1]

    def stateless(self) -> list[str]:
        """Described peers that have not sent a state yet (sorted)."""
        return sorted(self._slot_names[i] for i in np.flatnonzero(self._used & self._described & ~self._has).tolist())

    def expect_states(self, name: str, sends: bool) -> None:
        """Whether ``name`` sends states (the ward state holds it; see :attr:`Peer.sends_states`); a peer
        not known yet is added (undescribed: not an obstacle, but waited for under
        ``wait_for_descriptions``)."""
        peer = self._peer(name)
        if self._sends[peer.slot] != bool(sends):
            self._sends[peer.slot] = bool(sends)
            self._changed()

    def observe(self, name: str, stamp_ns: int, pose, twist_map) -> bool:
        """Record a peer's odometry: pose [x, y, yaw] and map-frame twist [vx, vy, omega].

        Returns False (and keeps the newer state) for a state older than the one known, unless it
        is older by more than ``rewind_after_s``: then the peer's clock went back, and it is taken.
        """
        peer = self._peer(name)
        slot = peer.slot
        if self._has[slot] and stamp_ns < self._stamp[slot]:
            if (int(self._stamp[slot]) - stamp_ns) / NS_PER_S <= self.rewind_after_s:
                return False
            self.rewinds[name] = self.rewinds.get(name, 0) + 1
        if not self._has[slot]:
            self._static = None
            self._has[slot] = True
        self._stamp[slot] = int(stamp_ns)
        self._pose[slot] = pose
        self._twist[slot] = twist_map
        self._seen[slot] = True
        self._lag_dirty = True
        return True

    def observe_ward(self, names: Sequence[str], stamps_ns, pose, twist_map, exclude: str = "") -> tuple[int, int]:
        """Record one ward state for every described peer it holds (``exclude``, the agent itself, and
        undescribed bodies are left out): :meth:`observe` for each, in array operations.

        ``names`` (M,), ``stamps_ns`` (M,) int64 ns, ``pose`` (M, 3) [x, y, yaw] and ``twist_map`` (M, 3)
        [vx, vy, omega] in map. Returns ``(taken, older)``: the states recorded, and those older than the
        known one (kept, see :meth:`observe`).
        """
        rows, slots = self._ward_rows(names, exclude)
        if len(slots) == 0:
            return 0, 0
        rewound = np.empty(len(rows), np.intp)
        taken, older, n_rewound, fresh = _observe_rows(
            rows, slots, np.asarray(stamps_ns, np.int64), np.asarray(pose, float), np.asarray(twist_map, float),
            self._has, self._seen, self._stamp, self._pose, self._twist, self.rewind_after_s, rewound)
        for i in rewound[:n_rewound].tolist():
            name = names[i]
            self.rewinds[name] = self.rewinds.get(name, 0) + 1
        if fresh:
            self._static = None
        self._lag_dirty = True
        return taken, older

    def _ward_rows(self, names: Sequence[str], exclude: str) -> tuple[np.ndarray, np.ndarray]:
        """The rows of ``names`` that are described peers (not ``exclude``), and their slots; remembered
        for the same names while no peer or description came or went."""
        cached = self._ward_map
        if (cached is not None and cached[1] == self._version and cached[2] == exclude
                and (cached[0] is names or cached[0] == names)):
            return cached[3], cached[4]
        rows, slots = [], []
        for i, name in enumerate(names):
            peer = self._peers.get(name)
            if name != exclude and peer is not None and peer.footprint is not None:
                rows.append(i)
                slots.append(peer.slot)
        out = np.array(rows, np.intp), np.array(slots, np.intp)
        self._ward_map = (tuple(names), self._version, exclude, *out)
        return out

    def clear_state(self, name: str) -> None:
        """Forget a peer's odometry (its description stays): e.g. it now comes from another publisher."""
        peer = self._peers.get(name)
        if peer is not None and self._has[peer.slot]:
            self._has[peer.slot] = False
            self._static = None
            self._lag_dirty = True

    def rewind(self, stamp_ns: int) -> list[str]:
        """The agent's own clock went back to ``stamp_ns``: forget every peer state stamped later
        (of the old clock; descriptions stay). Returns the peers concerned."""
        out = [n for n, p in self._peers.items() if self._has[p.slot] and self._stamp[p.slot] > stamp_ns]
        for n in out:
            self.clear_state(n)
        return out

    def forget(self, name: str) -> bool:
        """Drop a peer that left; True if it was known."""
        self._static = None
        self.stale.pop(name, None)
        peer = self._peers.pop(name, None)
        if peer is None:
            return False
        self._has[peer.slot] = self._used[peer.slot] = False
        self._slot_names[peer.slot] = None
        self._free.append(peer.slot)
        self._changed()
        return True

    def _lag_mask(self, stamp_ns: int, since_ns: Optional[int]) -> set:
        """The peers lagging behind ``stamp_ns`` (see :meth:`lagging`), from the arrays (:func:`_lagging_slots`)."""
        out = np.empty(len(self._has), np.intp)
        n = _lagging_slots(self._has, self._stamp, self._described, self._sends, self._seen, self._used,
                           int(stamp_ns), since_ns is not None, 0 if since_ns is None else int(since_ns),
                           self.wait_for_descriptions, out)
        return {self._slot_names[i] for i in out[:n].tolist()}

    def any_lagging(self, stamp_ns: int, since_ns: Optional[int] = None) -> bool:
        """``bool(lagging(stamp_ns, since_ns))``; the answer is kept until a state, description or
        peer changes, or another question is asked."""
        key = (stamp_ns, since_ns)
        if key != self._lag_key or self._lag_dirty:
            self._lag_key = key
            self._lag = self._lag_mask(stamp_ns, since_ns)
            self._lag_dirty = False
        return bool(self._lag)

    def last_lagging(self, stamp_ns: int) -> Optional[list[str]]:
        """The peers lagging behind ``stamp_ns`` as the last :meth:`any_lagging` question asked, with
        what arrived since (sorted); None if that question was not about ``stamp_ns``."""
        if self._lag_key is None or self._lag_key[0] != stamp_ns:
            return None
        self.any_lagging(*self._lag_key)
        return sorted(self._lag)

    def lagging(self, stamp_ns: int, since_ns: Optional[int] = None) -> list[str]:
        """Described peers whose state is older than ``stamp_ns``.

        With ``since_ns`` (realtime), only those that were current at ``since_ns``
        (stamp >= since_ns): a peer that already lags or never sent a state is not waited for.
        """
        self.any_lagging(stamp_ns, since_ns)
        return [n for n in self._peers if n in self._lag]

    def stamps_ns(self, names) -> np.ndarray:
        """(len(names),) int64: the stamp of each named peer's latest state (ns)."""
        return self._stamp[np.fromiter((self._peers[n].slot for n in names), np.intp, len(names))].copy()

    def complete(self) -> tuple[tuple[str, ...], np.ndarray, Bodies]:
        """``(names, slots, footprints)`` of the complete peers, in name order: their rows (slots) in
        :meth:`states` and their footprints and priorities as a snapshot at the origin, at rest
        (rebuilt only when the set of complete peers or a footprint changed, the priorities replaced
        when one changed). Read-only: shared by every snapshot until then."""
        if self._static is None:  # the set of complete peers or a footprint/priority changed since
            names = tuple(sorted(n for n, p in self._peers.items() if p.complete))
            peers = [self._peers[n] for n in names]
            static = Bodies.from_shapes([p.footprint for p in peers], np.zeros((len(peers), 3)),
                                        priority=[p.priority for p in peers], symmetric_rectangles=self._symmetric)
            static.packed  # noqa: B018 - packed once: each snapshot copies it and writes the states
            self._static = (names, np.array([p.slot for p in peers], np.intp), static)
            self._priorities_changed = False
        elif self._priorities_changed:
            names, slots, static = self._static
            static = static.replace(priority=[self._peers[n].priority for n in names])
            self._static = (names, slots, static)
            self._priorities_changed = False
        return self._static

    def states(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(stamp_ns, pose, twist)``: every slot's latest state, (S,) int64 ns, (S, 3) and (S, 3) map
        frame; rows of :meth:`complete`'s slots. The table's own arrays: read them, never write."""
        return self._stamp, self._pose, self._twist

    def bodies(self, stamp_ns: Optional[int] = None) -> tuple[list[str], Bodies]:
        """``(names, Bodies)`` of the complete peers, in name order.

        ``stamp_ns``: the time of the snapshot (the agent's own state); peers older than
        ``stale_after_s`` at that time are stale (see the class docstring). None: no staleness.
        """
        names, slots, static = self.complete()
        names = list(names)
        self.stale = {}
        if not names:
            return names, static
        pose = self._pose[slots]
        twist = self._twist[slots]
        if stamp_ns is None:
            return names, static.replace_state(pose=pose, twist=twist)
        age_s = (stamp_ns - self._stamp[slots]) / NS_PER_S
        old = np.flatnonzero(age_s > self.stale_after_s)
        if len(old) == 0:
            return names, static.replace_state(pose=pose, twist=twist)
        margin = static.margin.copy()
        for i in old.tolist():
            speed = max(self.stale_speed_m_s, math.hypot(twist[i, 0], twist[i, 1]))
            growth = min(float(age_s[i]) * speed, self.stale_margin_max_m)
            margin[i] += growth
            twist[i] = 0.0
            self.stale[names[i]] = growth
        return names, static.replace(pose=pose, twist=twist, margin=margin)
