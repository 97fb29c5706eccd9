"""The neighbours' states (the ward state) and descriptions of one agent, read when the agent looks,
not one callback per message.

The neighbours' states come in one message per tick, ``/ward/state``
(:mod:`furniture_dsm.ros.ward_state`; before, N - 1 odometries per step, each a wake-up of the
executor). A :class:`PeerInbox` holds that subscription on a node of its own that no executor spins
(``/<name>/agent_inbox``: no parameter services, no /rosout), so the middleware queues the messages
(the subscription's history, :data:`~furniture_dsm.ros.qos.ODOM_SUBSCRIPTION_QOS`) and nothing runs
until the agent calls :meth:`PeerInbox.drain` from one of its own callbacks: when its own odometry
arrives, and while it waits for the neighbours of that state. Each agent still decides alone from
its own subscriptions. Every message comes with its publisher's GID
(:class:`~furniture_dsm.ros.identity.IdentifiedSubscription`), so that the agent takes the ward state
from its state source alone (:mod:`furniture_dsm.sources`).

The neighbours' descriptions (latched, rarely changing) are held here too and read by
:meth:`PeerInbox.drain_descriptions` at every answer and every discovery period: a subscription
in the executor's wait set costs every wake-up of the executor about 7 us whether or not it has
a message (measured in docs/scale.md), and an agent among N has N - 1 of them; a container of K
agents K (N - 1).
"""

from __future__ import annotations

from typing import Callable

from rclpy.node import Node

from .convert import agent_topic
from .identity import IdentifiedSubscription
from .ward_state import WARD_STATE_TOPIC
from furniture_msgs.msg import AgentDescription, WardState

from .qos import LATCHED_SUBSCRIPTION_QOS, ODOM_SUBSCRIPTION_QOS

__all__ = ["PeerInbox", "INBOX_NODE"]

#: The inbox node's name, in the agent's namespace.
INBOX_NODE = "agent_inbox"


class PeerInbox:
    """The raw ward-state and description subscriptions of an agent, polled (see the module docstring).

    Parameters
    ----------
    namespace : the agent's namespace (``/<name>``). context : the agent node's context.
    """

    def __init__(self, namespace: str, context=None):
        self._node = Node(INBOX_NODE, namespace=namespace, context=context, enable_rosout=False,
                          start_parameter_services=False)
        self._descriptions: dict = {}
        self._ward = IdentifiedSubscription(self._node, WardState, WARD_STATE_TOPIC, ODOM_SUBSCRIPTION_QOS, _never)

    def add_description(self, name: str) -> IdentifiedSubscription:
        """Subscribe to ``/<name>/description`` (latched; raw bytes and publisher GIDs); returns the
        subscription (for its publisher count)."""
        if name not in self._descriptions:
            self._descriptions[name] = IdentifiedSubscription(
                self._node, AgentDescription, agent_topic(name, "description"), LATCHED_SUBSCRIPTION_QOS, _never)
        return self._descriptions[name]

    def remove(self, name: str) -> None:
        """Drop the description subscription of a neighbour that left."""
        sub = self._descriptions.pop(name, None)
        if sub is not None:
            sub.destroy()

    def drain(self, handle: Callable[[bytes, bytes], object]) -> int:
        """Take every ward state that arrived, oldest first: ``handle(data, gid)`` for each; returns how many."""
        return _take([(None, self._ward)], lambda _name, data, gid: handle(data, gid))

    def drain_descriptions(self, handle: Callable[[str, bytes, bytes], object]) -> int:
        """Take every description that arrived: ``handle(name, data, gid)`` for each; returns how many."""
        return _take(list(self._descriptions.items()), handle)

    def destroy(self) -> None:
        """Destroy the inbox node and its subscriptions."""
        for sub in (self._ward, *self._descriptions.values()):
            sub.destroy()
        self._descriptions.clear()
        self._node.destroy_node()


def _take(subs, handle: Callable[[str, bytes, bytes], object]) -> int:
    """``handle(name, data, gid)`` for every message waiting on ``subs`` (``(name, subscription)``
    pairs, each subscription's messages oldest first); returns how many."""
    count = 0
    for name, sub in subs:
        for data, gid, _ in sub.take_data():
            handle(name, data, gid)
            count += 1
    return count


def _never(_data, _gid) -> None:  # pragma: no cover - the inbox node is never spun
    raise RuntimeError("the inbox node must not be spun: call PeerInbox.drain")
