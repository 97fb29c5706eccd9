"""The neighbours' states (the ward state) and descriptions of one agent, read when the agent looks,
not one callback per message.

The neighbours' states come in one message per tick, ``/ward/state``
(:mod:`furniture_dsm.ros.ward_state`; before, N - 1 odometries per step, each a wake-up of the
executor). A :class:`PeerInbox` holds that subscription on a node of its own that no executor spins
(``<ward>/<name>/agent_inbox``: no parameter services, no /rosout), so the middleware queues the messages
(the subscription's history, :data:`~furniture_dsm.ros.qos.ODOM_SUBSCRIPTION_QOS`) and nothing runs
until the agent calls :meth:`PeerInbox.drain` from one of its own callbacks: when its own odometry
arrives, and while it waits for the neighbours of that state. Each agent still decides alone from
its own subscriptions. Every message comes with its publisher's GID
(:class:`~furniture_dsm.ros.identity.IdentifiedSubscription`), so that the agent takes the ward state
from its state source alone (:mod:`furniture_dsm.sources`).

The neighbours' descriptions (latched, rarely changing) come on one topic,
``/ward/descriptions`` (:data:`~furniture_dsm.ros.convert.WARD_DESCRIPTIONS_TOPIC`: one subscription
instead of N - 1, which at 100 beds took 15 s of discovery, docs/scale.md), held here too and read
by :meth:`PeerInbox.drain_descriptions` at every answer and every discovery period (taken from the
middleware at most every :data:`DESCRIPTIONS_TAKE_PERIOD_S` for a container's agents).
"""

from __future__ import annotations

import functools
import time
from collections import deque
from typing import Callable, Optional

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.type_description_service import START_TYPE_DESCRIPTION_SERVICE_PARAM

from . import convert as rc
from .convert import WARD_DESCRIPTIONS_TOPIC, Description
from .identity import IdentifiedSubscription
from .names import WardNames
from .ward_state import WARD_STATE_TOPIC
from furniture_msgs.msg import AgentDescription, WardState

from .qos import ODOM_SUBSCRIPTION_QOS, WARD_DESCRIPTIONS_DEPTH, WARD_DESCRIPTIONS_SUBSCRIPTION_QOS

__all__ = ["PeerInbox", "INBOX_NODE", "shared_description", "SHARED_PARSES"]

#: The inbox node's name, in the agent's namespace.
INBOX_NODE = "agent_inbox"
#: How many parsed descriptions :func:`shared_description` remembers (the latest of a ward of a few hundred bodies).
SHARED_PARSES = 512
#: The descriptions are taken from the middleware at most this often (s) for a container's agents: each
#: agent reads them at every answer, the ten of a container within a few milliseconds of each other,
#: and an empty take costs 15-40 us (docs/scale.md); a description waits at most this long more.
DESCRIPTIONS_TAKE_PERIOD_S = 0.005
_monotonic = time.monotonic  # the inbox's clock (a test steps its own)


class _SharedInbox:
    """The inbox node and its two subscriptions of one process and ward, shared by the agents of a
    container: each message is delivered to the process once and kept until every agent has read it
    (each agent keeps its own read position), as each agent's own subscription kept it before. A ward
    state is kept for at most the subscription's history depth (as its queue did), a description for
    :data:`~furniture_dsm.ros.qos.WARD_DESCRIPTIONS_DEPTH` (an agent added later reads the latched ones
    held, as a new subscription would be sent them)."""

    def __init__(self, key, namespace: str, context, names: WardNames):
        self.key = key
        # no services at all (parameters, type descriptions): every endpoint of every agent is discovered
        # by every participant, which is what a ward starting at once waits for
        self.node = Node(INBOX_NODE, namespace=namespace, context=context, enable_rosout=False,
                         start_parameter_services=False, cli_args=["--ros-args", "-r", f"__ns:={namespace}"],
                         parameter_overrides=[Parameter(START_TYPE_DESCRIPTION_SERVICE_PARAM, value=False)])
        self.subs = {
            _WARD: IdentifiedSubscription(self.node, WardState, names.topic(WARD_STATE_TOPIC), ODOM_SUBSCRIPTION_QOS,
                                          _never),
            _DESCRIPTIONS: IdentifiedSubscription(self.node, AgentDescription, names.topic(WARD_DESCRIPTIONS_TOPIC),
                                                  WARD_DESCRIPTIONS_SUBSCRIPTION_QOS, _never)}
        self.kept = {_WARD: ODOM_SUBSCRIPTION_QOS.depth, _DESCRIPTIONS: WARD_DESCRIPTIONS_DEPTH}
        self.log: dict = {_WARD: deque(), _DESCRIPTIONS: deque()}  # (data, gid), the oldest first
        self.first = {_WARD: 0, _DESCRIPTIONS: 0}  # sequence number of log[kind][0]
        self.cursors: dict = {}  # user -> {kind: the sequence number it reads next}
        self.taken_s = -float("inf")  # when the descriptions were last taken from the middleware

    def join(self, user) -> None:
        end = self.first[_WARD] + len(self.log[_WARD])
        self.cursors[user] = {_WARD: end, _DESCRIPTIONS: self.first[_DESCRIPTIONS]}  # volatile; latched

    def read(self, user, kind: str, handle: Callable[[bytes, bytes], object]) -> int:
        """``handle(data, gid)`` for every message of ``kind`` that ``user`` has not read, oldest first."""
        log = self.log[kind]
        if kind == _WARD or self._descriptions_due():
            for data, gid, _ in self.subs[kind].take_all():
                log.append((data, gid))
        end = self.first[kind] + len(log)
        cursor = max(self.cursors[user][kind], self.first[kind])
        waiting = [log[i - self.first[kind]] for i in range(cursor, end)]
        self.cursors[user][kind] = end
        keep_from = end - self.kept[kind]
        if kind == _WARD:  # what every agent has read goes (a description stays for agents added later)
            keep_from = max(keep_from, min(c[kind] for c in self.cursors.values()))
        while self.first[kind] < keep_from and log:
            log.popleft()
            self.first[kind] += 1
        for data, gid in waiting:
            handle(data, gid)
        return len(waiting)

    def _descriptions_due(self) -> bool:
        """The descriptions may be taken from the middleware now (:data:`DESCRIPTIONS_TAKE_PERIOD_S`
        since the last take); if so, this is the take."""
        now = _monotonic()
        if now - self.taken_s < DESCRIPTIONS_TAKE_PERIOD_S:
            return False
        self.taken_s = now
        return True

    def leave(self, user) -> bool:
        """``user`` is gone; True (and the node destroyed) when it was the last."""
        self.cursors.pop(user, None)
        if self.cursors:
            return False
        for sub in self.subs.values():
            sub.destroy()
        self.node.destroy_node()
        return True


_WARD, _DESCRIPTIONS = "ward", "descriptions"
#: The shared inboxes of this process, by (context, ward state topic).
_SHARED: dict = {}


class PeerInbox:
    """One agent's view of the ward-state and descriptions subscriptions, polled (see the module
    docstring); the agents of one process and ward share one inbox node and its subscriptions
    (:class:`_SharedInbox`: a container's ward state reaches the process once, not once per agent).

    Parameters
    ----------
    namespace : the agent's namespace (``<ward>/<name>``; the inbox node is made in the first agent's
        namespace whatever namespace the process pushes). context : the agent node's context. names :
        the agent's ward (default: the default namespace's), whose ward state and descriptions it holds.
    """

    def __init__(self, namespace: str, context=None, names: Optional[WardNames] = None):
        names = names or WardNames()
        key = (context, names.topic(WARD_STATE_TOPIC))  # the context itself: a new one never reuses an id's inbox
        shared = _SHARED.get(key)
        if shared is not None and context is not None and not context.ok():
            shared = None  # a context shut down without its agents destroyed: its inbox is gone with it
        if shared is None:
            shared = _SHARED[key] = _SharedInbox(key, namespace, context, names)
        self._shared = shared
        shared.join(self)

    @property
    def _node(self) -> Node:
        return self._shared.node

    def drain(self, handle: Callable[[bytes, bytes], object]) -> int:
        """Take every ward state that arrived, oldest first: ``handle(data, gid)`` for each; returns how many."""
        return self._shared.read(self, _WARD, handle)

    def drain_descriptions(self, handle: Callable[[bytes, bytes], object]) -> int:
        """Take every description that arrived, oldest first: ``handle(data, gid)`` for each; returns how many."""
        return self._shared.read(self, _DESCRIPTIONS, handle)

    def destroy(self) -> None:
        """This agent's view is gone; the last one destroys the inbox node and its subscriptions."""
        shared, self._shared = self._shared, None
        if shared is not None and shared.leave(self):
            _SHARED.pop(shared.key, None)


def _never(_data, _gid) -> None:  # pragma: no cover - the inbox node is never spun
    raise RuntimeError("the inbox node must not be spun: call PeerInbox.drain")


@functools.lru_cache(maxsize=SHARED_PARSES)
def shared_description(data: bytes, topic: str, inputs=None) -> tuple[str, Description]:
    """``(name, Description)`` of a serialized description heard on the shared topic ``topic``
    (:func:`~furniture_dsm.ros.convert.description_name`, then
    :func:`~furniture_dsm.ros.convert.description_from_msg` with the source
    ``topic[name]``), remembered for the same bytes: the agents of a container hear each
    description once each, and parse it once in all (a container's agents, 100 descriptions each at
    the start of a ward: 6 % of its time, docs/scale.md). Errors are not remembered.

    Raises
    ------
    ConfigError
        As :func:`~furniture_dsm.ros.convert.decode` and ``description_from_msg``; its ``source`` is
        ``topic`` or ``topic[name]``.
    """
    def parse(m):
        name = rc.description_name(m, topic)
        return name, rc.description_from_msg(m, name, f"{topic}[{name}]", inputs)

    return rc.decode(data, "description", AgentDescription, topic, parse)
