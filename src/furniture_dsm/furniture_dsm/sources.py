"""Which publisher a topic is taken from: one at a time, the others' messages are foreign.

Without DDS security (docs/security.md) anyone on the machine may publish on any topic, so every
node takes each topic it depends on from one publisher, identified by its GID
(:mod:`furniture_dsm.ros.identity`), and ignores and counts the messages of every other:

- the simulator takes ``/<name>/cmd_vel`` from the publisher the agent announced in its
  description, and ``/<name>/description`` from the first agent that described ``<name>``;
- an agent takes its own odometry and the ward state from the state source's publisher, and every
  neighbour's description from a *verified* publisher only.

Descriptions say who a body is, and anyone may publish one first: for them :func:`choose` prefers a
*verified* publisher (the node the naming convention gives the body's agent, announcing a cmd_vel
publisher the graph shows for that node; or the node that speaks for bodies nobody controls) over an
unverified one, at once. The agents never take an unverified one (``unverified=False``): a
stranger's description heard before the agent's own would shape the neighbour until the graph named
the agent's node (a spoofed circle for a bed, issue 23's CI failure); the neighbour waits instead.

A different publisher replaces the bound one (a *rebind*: the bound process was restarted) only
once the bound one has been silent for ``timeout_s`` or has left the ROS graph, and then only
after ``graph_grace_s`` since it was bound (the graph learns of a new publisher a little after
its first messages arrive). Until then the new one's messages are foreign: a second simulator or
a bag replayed over a live run does not take over the agents. Pure: no rclpy; the graph is asked
through a callable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable, Optional, Sequence

__all__ = ["SourceTable", "Verdict", "FIRST", "ACCEPT", "REBOUND", "FOREIGN", "GRAPH_GRACE_S", "choose", "Claimants"]

#: :meth:`SourceTable.check` results.
FIRST = "first"
ACCEPT = "accept"
REBOUND = "rebound"
FOREIGN = "foreign"
Verdict = str
#: A bound publisher absent from the graph counts as gone only this long after it was bound (s).
GRAPH_GRACE_S = 2.0


@dataclass
class _Bound:
    gid: bytes
    since_s: float
    last_s: float


class SourceTable:
    """The publisher each topic is taken from.

    Parameters
    ----------
    timeout_s : a bound publisher silent this long (s of wall time) may be replaced; ``inf``:
        only once it left the graph (topics that are rarely published, e.g. latched ones).
    graph_grace_s : see the module docstring.

    Attributes
    ----------
    foreign : dict
        ``topic -> {gid: messages ignored}``.
    rebinds : dict
        ``topic -> number of rebinds``.
    """

    def __init__(self, timeout_s: float = math.inf, graph_grace_s: float = GRAPH_GRACE_S):
        self.timeout_s = float(timeout_s)
        self.graph_grace_s = float(graph_grace_s)
        self._bound: dict[str, _Bound] = {}
        self.foreign: dict[str, dict[bytes, int]] = {}
        self.rebinds: dict[str, int] = {}

    def bound(self, topic: str) -> Optional[bytes]:
        """The GID ``topic`` is taken from, None before the first."""
        b = self._bound.get(topic)
        return None if b is None else b.gid

    def bind(self, topic: str, gid: bytes, now_s: float) -> None:
        """Take ``topic`` from ``gid`` from now on (e.g. the publisher an agent announced)."""
        self._bound[topic] = _Bound(bytes(gid), now_s, now_s)

    def heard(self, topic: str, now_s: float) -> None:
        """The bound publisher was heard from (by another way than :meth:`check`)."""
        b = self._bound.get(topic)
        if b is not None:
            b.last_s = now_s

    def forget(self, topic: str) -> None:
        """Bind ``topic`` afresh with its next message."""
        self._bound.pop(topic, None)

    def silent_s(self, topic: str, now_s: float) -> float:
        """How long the bound publisher of ``topic`` has been silent (s; inf when none is bound)."""
        b = self._bound.get(topic)
        return math.inf if b is None else now_s - b.last_s

    def replaceable(self, topic: str, now_s: float, present: Optional[Callable[[], Iterable[bytes]]] = None,
                    timeout_s: Optional[float] = None) -> bool:
        """The bound publisher may be replaced now: none is bound, it has been silent for the
        timeout (``timeout_s``: this call's, default the table's), or it left the graph
        (``present()``: the GIDs publishing on the topic, asked only when needed)."""
        b = self._bound.get(topic)
        if b is None:
            return True
        timeout = self.timeout_s if timeout_s is None else float(timeout_s)
        if now_s - b.last_s > timeout:
            return True
        return (present is not None and now_s - b.since_s > self.graph_grace_s
                and b.gid not in set(bytes(g) for g in present()))

    def check(self, topic: str, gid: bytes, now_s: float, present: Optional[Callable[[], Iterable[bytes]]] = None,
              timeout_s: Optional[float] = None) -> Verdict:
        """A message of ``topic`` from ``gid`` arrived: :data:`FIRST` (now bound), :data:`ACCEPT`
        (the bound publisher), :data:`REBOUND` (it replaces the bound one, see :meth:`replaceable`)
        or :data:`FOREIGN` (ignore it; counted in :attr:`foreign`)."""
        gid = bytes(gid)
        b = self._bound.get(topic)
        if b is None:
            self.bind(topic, gid, now_s)
            return FIRST
        if gid == b.gid:
            b.last_s = now_s
            return ACCEPT
        if self.replaceable(topic, now_s, present, timeout_s):
            self.bind(topic, gid, now_s)
            self.rebinds[topic] = self.rebinds.get(topic, 0) + 1
            return REBOUND
        per = self.foreign.setdefault(topic, {})
        per[gid] = per.get(gid, 0) + 1
        return FOREIGN

    def foreign_total(self) -> int:
        """Foreign messages ignored, over every topic."""
        return sum(sum(v.values()) for v in self.foreign.values())


def choose(bound: Optional[bytes], candidates: Sequence[bytes], verified: Callable[[bytes], bool],
           replaceable: Callable[[], bool], unverified: bool = True) -> Optional[bytes]:
    """The publisher a description is taken from, among ``candidates`` (the GIDs heard, first heard
    first), given the one taken so far (``bound``, None: none yet).

    A verified candidate (``verified(gid)``) is preferred: it replaces an unverified bound one at once.
    The bound one is kept against others of its own standing until ``replaceable()`` (it has gone
    silent or left the graph, see :meth:`SourceTable.replaceable`); then the newest other takes over.
    Without a bound one: the first verified, else the first heard. ``unverified=False``: an
    unverified candidate is never taken (without a verified one: ``bound``, None before any).
    """
    candidates = list(dict.fromkeys(bytes(g) for g in candidates))
    if not unverified:
        candidates = [g for g in candidates if verified(g)]
    if not candidates:
        return bound
    good = [g for g in candidates if verified(g)]
    if bound is None or bound not in candidates:
        return (good or candidates)[0] if bound is None else (good[-1] if good else candidates[-1])
    if bound not in good and good:
        return good[0]
    pool = [g for g in (good if bound in good else candidates) if g != bound]
    if not pool or not replaceable():  # replaceable() may ask the graph: only when there is another
        return bound
    return pool[-1]


class Claimants:
    """Who describes each name: the last message of every publisher heard (first heard first) and
    the one taken (:func:`choose`), e.g. the descriptions of ``/<name>/description``.

    Attributes
    ----------
    table : SourceTable
        The publisher taken per topic (latched topics: replaced only as :func:`choose` says).
    """

    def __init__(self):
        self.table = SourceTable()
        self._claims: dict[str, dict[bytes, object]] = {}
        self._settled: set[str] = set()

    def add(self, name: str, gid: bytes, value) -> None:
        """Publisher ``gid`` described ``name`` as ``value`` (its previous one is replaced)."""
        self._claims.setdefault(name, {})[bytes(gid)] = value

    def get(self, name: str, gid: bytes):
        return self._claims[name][bytes(gid)]

    def names(self) -> list[str]:
        return list(self._claims)

    def gids(self, name: str) -> list[bytes]:
        """The publishers that described ``name``, first heard first."""
        return list(self._claims.get(name, {}))

    def unsettled(self) -> list[str]:
        """Names described by several publishers, or by one not verified: to be settled again later
        (the graph learns node names after the first messages)."""
        return [n for n in self._claims if n not in self._settled]

    def forget(self, name: str, topic: str) -> None:
        self._claims.pop(name, None)
        self._settled.discard(name)
        self.table.forget(topic)

    def settle(self, name: str, topic: str, now_s: float, verified: Callable[[bytes], bool],
               replaceable: Callable[[], bool],
               unverified: bool = True) -> tuple[Optional[bytes], Optional[bytes], bool]:
        """Choose who describes ``name`` (published on ``topic``): ``(chosen, previous, verified)``;
        chosen is None before anyone (``unverified=False``: anyone verified) described it, previous
        the one taken before (equal to chosen when nothing changed)."""
        claims = self._claims.get(name, {})
        previous = self.table.bound(topic)
        good = {g for g in claims if verified(g)}
        chosen = choose(previous, list(claims), good.__contains__, replaceable, unverified)
        if chosen is None:
            return None, previous, False
        if len(claims) == 1 and chosen in good:
            self._settled.add(name)
        else:
            self._settled.discard(name)
        if chosen != previous:
            self.table.bind(topic, chosen, now_s)
        return chosen, previous, chosen in good
