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
by :meth:`PeerInbox.drain_descriptions` at every answer and every discovery period.
"""

from __future__ import annotations

from typing import Callable, Optional

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.type_description_service import START_TYPE_DESCRIPTION_SERVICE_PARAM

from .convert import WARD_DESCRIPTIONS_TOPIC
from .identity import IdentifiedSubscription
from .names import WardNames
from .ward_state import WARD_STATE_TOPIC
from furniture_msgs.msg import AgentDescription, WardState

from .qos import ODOM_SUBSCRIPTION_QOS, WARD_DESCRIPTIONS_SUBSCRIPTION_QOS

__all__ = ["PeerInbox", "INBOX_NODE"]

#: The inbox node's name, in the agent's namespace.
INBOX_NODE = "agent_inbox"


class PeerInbox:
    """The raw ward-state and descriptions subscriptions of an agent, polled (see the module docstring).

    Parameters
    ----------
    namespace : the agent's namespace (``<ward>/<name>``; the inbox node is made in it whatever namespace
        the process pushes). context : the agent node's context. names : the agent's ward (default: the
        default namespace's), whose ward state and descriptions it holds.
    """

    def __init__(self, namespace: str, context=None, names: Optional[WardNames] = None):
        names = names or WardNames()
        # no services at all (parameters, type descriptions): every endpoint of every agent is discovered
        # by every participant, which is what a ward starting at once waits for
        self._node = Node(INBOX_NODE, namespace=namespace, context=context, enable_rosout=False,
                          start_parameter_services=False, cli_args=["--ros-args", "-r", f"__ns:={namespace}"],
                          parameter_overrides=[Parameter(START_TYPE_DESCRIPTION_SERVICE_PARAM, value=False)])
        self._ward = IdentifiedSubscription(self._node, WardState, names.topic(WARD_STATE_TOPIC),
                                            ODOM_SUBSCRIPTION_QOS, _never)
        self._descriptions = IdentifiedSubscription(self._node, AgentDescription, names.topic(WARD_DESCRIPTIONS_TOPIC),
                                                    WARD_DESCRIPTIONS_SUBSCRIPTION_QOS, _never)

    def drain(self, handle: Callable[[bytes, bytes], object]) -> int:
        """Take every ward state that arrived, oldest first: ``handle(data, gid)`` for each; returns how many."""
        return _take(self._ward, handle)

    def drain_descriptions(self, handle: Callable[[bytes, bytes], object]) -> int:
        """Take every description that arrived, oldest first: ``handle(data, gid)`` for each; returns how many."""
        return _take(self._descriptions, handle)

    def destroy(self) -> None:
        """Destroy the inbox node and its subscriptions."""
        for sub in (self._ward, self._descriptions):
            sub.destroy()
        self._node.destroy_node()


def _take(sub, handle: Callable[[bytes, bytes], object]) -> int:
    """``handle(data, gid)`` for every message waiting on ``sub``, oldest first; returns how many."""
    count = 0
    for data, gid, _ in sub.take_data():
        handle(data, gid)
        count += 1
    return count


def _never(_data, _gid) -> None:  # pragma: no cover - the inbox node is never spun
    raise RuntimeError("the inbox node must not be spun: call PeerInbox.drain")
