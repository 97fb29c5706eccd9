"""The agent's neighbour table: what it knows of every other agent, as one :class:`Bodies` snapshot.

- :class:`Peer`: one neighbour: footprint and priority from its description, pose and map-frame
  twist from its odometry.
- :class:`PeerTable`: every neighbour by name; which lag behind a stamp (the agent waits for
  them), which are stale (avoided at their last pose with a grown margin), and the snapshot of the
  complete ones in name order.

The ROS side that feeds it (the ward state and descriptions, read when the agent looks) is
:mod:`furniture_dsm.ros.peers`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..errors import ConfigError
from ..law import Bodies, Shape
from .config import NS_PER_S

__all__ = ["Peer", "PeerTable"]


@dataclass
class Peer:
    """What one agent knows of another: description (footprint, priority) and latest odometry."""

    footprint: Optional[Shape] = None
    priority: float = 1.0
    stamp_ns: Optional[int] = None
    pose: Optional[np.ndarray] = None
    twist: Optional[np.ndarray] = None
    #: The ward state holds it (as the agent last looked), or it sent
    #: a state once (in this run or an earlier one: after a restarted simulator it will again): a peer
    #: without a state is waited for only then (a stranger's description alone stalls nobody).
    sends_states: bool = True
    seen_state: bool = False

    @property
    def complete(self) -> bool:
        """Both a description and a state: usable as an obstacle."""
        return self.footprint is not None and self.pose is not None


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
        #: (names, peers, footprints snapshot) of the complete peers, in name order; None: to rebuild
        self._static: Optional[tuple[list, list, Bodies]] = None
        self.stale_after_s = float(stale_after_s)
        self.stale_speed_m_s = float(stale_speed_m_s)
        self.stale_margin_max_m = float(stale_margin_max_m)
        #: Peers that were stale in the last snapshot, with their margin growth (m).
        self.stale: dict[str, float] = {}
        # the last lagging() question (stamp_ns, since_ns) and its answer, kept up to date by
        # observe/describe/forget: asked after every neighbour message, answered in O(1)
        self._lag_key: Optional[tuple] = None
        self._lag: set = set()

    def __contains__(self, name: str) -> bool:
        return name in self._peers

    def __len__(self) -> int:
        return len(self._peers)

    def names(self) -> list[str]:
        """Every known peer (described or not), sorted."""
        return sorted(self._peers)

    def get(self, name: str) -> Optional[Peer]:
        return self._peers.get(name)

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
        peer = self._peers.setdefault(name, Peer())
        if peer.footprint is not None and peer.footprint != footprint and not replace:
            raise ConfigError(source, "footprint", f"changed from {peer.footprint.describe()} to "
                              f"{footprint.describe()}: dropped (a body keeps its shape)")
        changed = peer.footprint != footprint or peer.priority != priority
        peer.footprint, peer.priority = footprint, float(priority)
        if changed:
            self._static = None
        self._update_lag(name, peer)
        return changed

    def stateless(self) -> list[str]:
        """Described peers that have not sent a state yet (sorted)."""
        return sorted(n for n, p in self._peers.items() if p.footprint is not None and p.stamp_ns is None)

    def expect_states(self, name: str, sends: bool) -> None:
        """Whether ``name`` sends states (the ward state holds it; see :attr:`Peer.sends_states`); a peer
        not known yet is added (undescribed: not an obstacle, but waited for under
        ``wait_for_descriptions``)."""
        peer = self._peers.setdefault(name, Peer())
        if peer.sends_states != bool(sends):
            peer.sends_states = bool(sends)
            self._update_lag(name, peer)

    def observe(self, name: str, stamp_ns: int, pose, twist_map) -> bool:
        """Record a peer's odometry: pose [x, y, yaw] and map-frame twist [vx, vy, omega].

        Returns False (and keeps the newer state) for a state older than the one known, unless it
        is older by more than ``rewind_after_s``: then the peer's clock went back, and it is taken.
        """
        peer = self._peers.setdefault(name, Peer())
        if peer.stamp_ns is not None and stamp_ns < peer.stamp_ns:
            if (peer.stamp_ns - stamp_ns) / NS_PER_S <= self.rewind_after_s:
                return False
            self.rewinds[name] = self.rewinds.get(name, 0) + 1
        if peer.pose is None:
            self._static = None
        peer.stamp_ns, peer.pose, peer.twist = int(stamp_ns), np.asarray(pose, float), np.asarray(twist_map, float)
        peer.seen_state = True
        self._update_lag(name, peer)
        return True

    def clear_state(self, name: str) -> None:
        """Forget a peer's odometry (its description stays): e.g. it now comes from another publisher."""
        peer = self._peers.get(name)
        if peer is not None and peer.pose is not None:
            peer.stamp_ns = peer.pose = peer.twist = None
            self._static = None
            self._update_lag(name, peer)

    def rewind(self, stamp_ns: int) -> list[str]:
        """The agent's own clock went back to ``stamp_ns``: forget every peer state stamped later
        (of the old clock; descriptions stay). Returns the peers concerned."""
        out = [n for n, p in self._peers.items() if p.stamp_ns is not None and p.stamp_ns > stamp_ns]
        for n in out:
            self.clear_state(n)
        return out

    def forget(self, name: str) -> bool:
        """Drop a peer that left; True if it was known."""
        self._static = None
        self.stale.pop(name, None)
        self._lag.discard(name)
        return self._peers.pop(name, None) is not None

    def _lags(self, p: Peer, stamp_ns: int, since_ns: Optional[int]) -> bool:
        if p.footprint is None:
            return self.wait_for_descriptions and p.sends_states and since_ns is None
        if p.stamp_ns is None and not (p.sends_states or p.seen_state):
            return False
        if p.stamp_ns is not None and p.stamp_ns >= stamp_ns:
            return False
        return since_ns is None or (p.stamp_ns is not None and p.stamp_ns >= since_ns)

    def _update_lag(self, name: str, peer: Peer) -> None:
        if self._lag_key is None:
            return
        if self._lags(peer, *self._lag_key):
            self._lag.add(name)
        else:
            self._lag.discard(name)

    def any_lagging(self, stamp_ns: int, since_ns: Optional[int] = None) -> bool:
        """``bool(lagging(stamp_ns, since_ns))``, in O(1) when asked the same question again (the
        answer is kept up to date as states arrive)."""
        key = (stamp_ns, since_ns)
        if key != self._lag_key:
            self._lag_key = key
            self._lag = {n for n, p in self._peers.items() if self._lags(p, stamp_ns, since_ns)}
        return bool(self._lag)

    def last_lagging(self, stamp_ns: int) -> Optional[list[str]]:
        """The peers found lagging behind ``stamp_ns`` by the last :meth:`any_lagging` question, as
        kept up to date since (sorted); None if that question was not about ``stamp_ns``."""
        if self._lag_key is None or self._lag_key[0] != stamp_ns:
            return None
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
        return np.array([self._peers[n].stamp_ns for n in names], np.int64)

    def bodies(self, stamp_ns: Optional[int] = None) -> tuple[list[str], Bodies]:
        """``(names, Bodies)`` of the complete peers, in name order.

        ``stamp_ns``: the time of the snapshot (the agent's own state); peers older than
        ``stale_after_s`` at that time are stale (see the class docstring). None: no staleness.
        """
        if self._static is None:  # the set of complete peers or a footprint/priority changed since
            names = sorted(n for n, p in self._peers.items() if p.complete)
            peers = [self._peers[n] for n in names]
            static = Bodies.from_shapes([p.footprint for p in peers], np.zeros((len(peers), 3)),
                                        priority=[p.priority for p in peers], symmetric_rectangles=self._symmetric)
            static.packed  # noqa: B018 - packed once: each snapshot copies it and writes the states
            self._static = (names, peers, static)
        names, peers, static = self._static
        names = list(names)
        self.stale = {}
        if not names:
            return names, static
        pose = np.array([p.pose for p in peers])
        twist = np.array([p.twist for p in peers])
        if stamp_ns is None:
            return names, static.replace_state(pose=pose, twist=twist)
        age_s = (stamp_ns - np.fromiter((p.stamp_ns for p in peers), np.int64, len(peers))) / NS_PER_S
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
