"""``foxglove_live``: a run shown live in Foxglove, over foxglove-sdk's WebSocket server (ROS 2).

Run: ``foxglove_live [--ros-args -p port:=8765]`` on the run's ``ROS_DOMAIN_ID``
(``scripts/run_scenario.sh --foxglove [PORT]`` starts it beside the simulator), then in the
Foxglove app: *Open connection* -> *Foxglove WebSocket* -> ``ws://127.0.0.1:8765``.

- Every topic of the graph with a publisher, whose name matches ``topics`` and whose type has a
  ``ros2msg`` definition (:func:`furniture_sim.bag.types.message_definition`, the one the bags'
  MCAP schemas come from: Jazzy's types and the installed interface packages, furniture_msgs
  included) is offered as a Foxglove channel: message encoding ``cdr``, schema encoding
  ``ros2msg``, schema the full definition with its dependencies. The graph is looked at every
  ``graph_period_s``: bodies that appear later (agents starting) get their channels then, and a
  topic left without publishers is unadvertised.
- A ROS topic is subscribed only while a Foxglove client subscribes to its channel (as the C++
  foxglove_bridge does), and its messages are forwarded as they arrive, raw CDR bytes unchanged
  (never deserialized): nobody watching costs the graph look-up only.
- QoS: best effort, volatile: it matches every publisher, and a viewer that falls behind never
  makes a reliable publisher (the simulator) resend to it. A topic whose publishers all offer
  transient local (descriptions, footprints, ``/scenario``, ``/params``, ``/furniture_sim/run``)
  is subscribed reliable and transient local, afresh for each new Foxglove subscriber, so that
  each one gets the latched samples (a client already subscribed gets them again).
- Log time: when the bridge received the message (wall clock, ns since the Unix epoch), so the
  live timeline always advances; the messages keep their own stamps (simulated time).
- Read-only: clients cannot publish (no goals or commands from a viewer: the agents and the
  simulator take them only from the publishers they trust, docs/security.md).

The bridge is a process of its own that only subscribes, so it never holds up the simulator; each
Foxglove client has a bounded queue in the SDK (its oldest messages are dropped when it is full).
"""

from __future__ import annotations

import functools
import importlib
import queue
import re
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import foxglove
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from furniture_dsm.errors import ConfigError
from furniture_dsm.ros import parameters
from furniture_dsm.ros.graph import TopicList
from furniture_dsm.ros.qos import DEFAULT_DEPTH, WARD_DESCRIPTIONS_DEPTH
from furniture_dsm.ros.runtime import answer_help, run_node
from furniture_dsm.spec import Spec, check

from ..bag.types import message_definition

__all__ = ["BRIDGE_PARAMETERS", "BridgeConfig", "bridge_config", "FoxgloveBridge", "Bridged", "subscription_qos",
           "message_class", "LATCHED_QOS", "VOLATILE_QOS", "NODE_NAME", "DEFAULT_PORT", "MESSAGE_ENCODING",
           "SCHEMA_ENCODING", "main"]

NODE_NAME = "foxglove_live"
SOURCE = "parameter"
#: The Foxglove WebSocket port by convention (the app's default connection).
DEFAULT_PORT = 8765
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"
#: The topic list is asked again at least this often even when no node came or went (s): a topic
#: added by a node already in the graph is offered this late at most (graph.TopicList).
RESCAN_S = 5.0
#: How often the clients' (un)subscriptions are taken up (s): the wait before a new subscriber's first
#: message. A timer, since rclpy's EventsExecutor takes no guard condition to be woken from the
#: server's thread.
EVENTS_PERIOD_S = 0.1
#: Volatile topics: a viewer needs the newest message, a few are kept for a burst (/tf, odometry).
VOLATILE_QOS = QoSProfile(depth=DEFAULT_DEPTH, history=HistoryPolicy.KEEP_LAST,
                          reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
#: Latched topics: room for every writer's last sample (a keyless topic such as /ward/descriptions
#: has one writer per body, each latching its own; qos.WARD_DESCRIPTIONS_DEPTH).
LATCHED_QOS = QoSProfile(depth=WARD_DESCRIPTIONS_DEPTH, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

BRIDGE_PARAMETERS: tuple[Spec, ...] = (
    Spec("host", "str", "127.0.0.1", "-", "address the WebSocket server binds; 127.0.0.1: this machine only "
         "(0.0.0.0 would offer the run to the network, with no authentication)", read_only=True),
    Spec("port", "int", DEFAULT_PORT, "-", "TCP port of the WebSocket server; 0: any free port (logged)", ge=0,
         le=65535, read_only=True),
    Spec("topics", "str", ".*", "-", "regular expression (Python, matching the whole name) of the topics offered",
         read_only=True),
    Spec("graph_period_s", "float", 1.0, "s", "how often the graph is looked at for new topics and for topics left "
         "without publishers", gt=0.0, le=60.0, read_only=True),
)


@dataclass(frozen=True)
class BridgeConfig:
    """The bridge's validated parameters (see :data:`BRIDGE_PARAMETERS`)."""

    host: str
    port: int
    topics: re.Pattern
    graph_period_s: float


def bridge_config(values: dict) -> BridgeConfig:
    """Validate ``{name: value}`` into a :class:`BridgeConfig`; a bad one raises
    :class:`ConfigError` ``parameter: FIELD: PROBLEM``."""
    v = {spec.name: check(spec, values.get(spec.name, spec.default), SOURCE, spec.name) for spec in BRIDGE_PARAMETERS}
    if not v["host"].strip():
        raise ConfigError(SOURCE, "host", "must not be empty")
    try:
        pattern = re.compile(v["topics"])
    except re.error as exc:
        raise ConfigError(SOURCE, "topics", f"not a regular expression: {exc}") from None
    return BridgeConfig(host=v["host"], port=v["port"], topics=pattern, graph_period_s=v["graph_period_s"])


def subscription_qos(durabilities: Sequence[DurabilityPolicy]) -> QoSProfile:
    """The bridge's QoS for a topic whose publishers offer ``durabilities``: latched when they all do."""
    if durabilities and all(d == DurabilityPolicy.TRANSIENT_LOCAL for d in durabilities):
        return LATCHED_QOS
    return VOLATILE_QOS


def message_class(msgtype: str) -> Any:
    """The rclpy message class of ``pkg/msg/Name`` (ImportError or AttributeError if not installed)."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


@dataclass
class Bridged:
    """One ROS topic offered as a Foxglove channel; subscribed while ``clients`` is not empty."""

    topic: str
    msgtype: str
    qos: QoSProfile
    channel: foxglove.Channel
    msg_class: Any
    subscription: Any = None
    clients: set = field(default_factory=set)
    #: Messages forwarded since the start.
    forwarded: int = 0

    @property
    def latched(self) -> bool:
        return self.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL


class _Listener:
    """foxglove-sdk's ServerListener: runs on the server's thread, so it only queues what happened (the
    ROS subscriptions are made and dropped on the executor's thread, :meth:`FoxgloveBridge._on_events`)."""

    def __init__(self, events: queue.SimpleQueue):
        self._events = events

    def on_subscribe(self, client, channel) -> None:
        self._events.put((True, channel.id, client.id))

    def on_unsubscribe(self, client, channel) -> None:
        self._events.put((False, channel.id, client.id))


class FoxgloveBridge(Node):
    """The graph's topics offered live over the Foxglove WebSocket protocol (see the module docstring).

    ``port`` is the port served (the one the OS chose when the parameter is 0), ``url`` the address
    to open, ``bridged`` the offered topics (``topic -> Bridged``). Call :meth:`close` at the end
    (``main`` does): it stops the server.

    Raises
    ------
    ConfigError
        A bad parameter, or the server cannot bind (``parameter: port: ...``, e.g. the port is in
        use); the node is destroyed first.
    """

    def __init__(self, *, context=None, parameter_overrides=None, cli_args=None):
        super().__init__(NODE_NAME, context=context, cli_args=cli_args,
                         parameter_overrides=list(parameter_overrides or []))
        self.server = None
        self.bridged: dict[str, Bridged] = {}
        self._by_channel: dict[int, Bridged] = {}
        self._skipped: set[tuple[str, str]] = set()
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        try:
            parameters.declare(self, BRIDGE_PARAMETERS)
            self.config = bridge_config(parameters.values(self, BRIDGE_PARAMETERS))
            parameters.finish(self, BRIDGE_PARAMETERS)
            self._fox = foxglove.Context()  # channels of this bridge only (not the SDK's global context)
            self.server = self._serve()
        except BaseException:
            self.destroy_node()
            raise
        self.port: int = int(self.server.port)
        self.url = f"ws://{self.config.host}:{self.port}"
        self._topics = TopicList(rescan_s=RESCAN_S)
        self.create_timer(self.config.graph_period_s, self.scan)
        self.create_timer(EVENTS_PERIOD_S, self._on_events)
        self.scan()
        self.get_logger().info(f"serving {self.url} (Foxglove: Open connection -> Foxglove WebSocket); "
                               f"{len(self.bridged)} topics offered, more as they appear")

    def _serve(self):
        cfg = self.config
        try:
            return foxglove.start_server(name=NODE_NAME, host=cfg.host, port=cfg.port, context=self._fox,
                                         server_listener=_Listener(self._events))
        except RuntimeError as exc:  # foxglove-sdk: "FoxgloveError: Failed to bind port: Address already in use ..."
            reason = str(exc).split(": ", 1)[-1]
            where = "port" if "in use" in reason else "host"
            raise ConfigError(SOURCE, where, f"cannot serve on {cfg.host}:{cfg.port}: {reason}") from None

    # -- the graph -------------------------------------------------------------------------------

    def scan(self) -> None:
        """Offer the graph's new topics; unadvertise those left without publishers (or whose type changed)."""
        listed = {topic: types for topic, types in self._topics.get(self) if self.config.topics.fullmatch(topic)}
        for topic, b in list(self.bridged.items()):
            if topic not in listed or list(listed[topic]) != [b.msgtype]:
                self._withdraw(topic, "gone from the graph" if topic not in listed else "its type changed")
            elif self._topics.publisher_count(self, topic) == 0:
                self._withdraw(topic, "no publisher left")
        for topic, types in listed.items():
            if topic not in self.bridged and self._topics.publisher_count(self, topic) > 0:
                self._offer(topic, list(types))

    def _offer(self, topic: str, types: list[str]) -> None:
        msgtype = types[0] if len(types) == 1 else ""
        try:
            if not msgtype:
                raise ValueError(f"more than one type on the graph ({', '.join(types)})")
            definition = _definition(msgtype)
            msg_class = message_class(msgtype)
        except (ValueError, ImportError, AttributeError) as exc:
            if (topic, msgtype) not in self._skipped:  # said once per topic and type
                self._skipped.add((topic, msgtype))
                self.get_logger().info(f"{topic}: not offered: {exc}")
            return
        qos = subscription_qos([info.qos_profile.durability for info in self.get_publishers_info_by_topic(topic)])
        schema = foxglove.Schema(name=msgtype, encoding=SCHEMA_ENCODING, data=definition.encode())
        channel = foxglove.Channel(topic, schema=schema, message_encoding=MESSAGE_ENCODING, context=self._fox)
        b = Bridged(topic, msgtype, qos, channel, msg_class)
        self.bridged[topic] = b
        self._by_channel[channel.id()] = b

    def _withdraw(self, topic: str, why: str) -> None:
        self.get_logger().info(f"{topic}: withdrawn ({why})")
        b = self.bridged.pop(topic)
        self._by_channel.pop(b.channel.id(), None)
        self._unsubscribe(b)
        b.channel.close()  # unadvertised to the clients

    # -- the clients -----------------------------------------------------------------------------

    def _on_events(self) -> None:
        """What the clients subscribed and unsubscribed since the last call (queued by _Listener)."""
        if self._events.empty():
            return
        fresh: dict[str, Bridged] = {}
        while True:
            try:
                subscribe, channel_id, client_id = self._events.get_nowait()
            except queue.Empty:
                break
            b = self._by_channel.get(channel_id)
            if b is None:  # withdrawn meanwhile
                continue
            if subscribe:
                b.clients.add(client_id)
                if b.subscription is None or b.latched:  # latched: subscribed afresh, for its samples
                    fresh[b.topic] = b
            else:
                b.clients.discard(client_id)
                if not b.clients:
                    fresh.pop(b.topic, None)
                    self._unsubscribe(b)
        for b in fresh.values():
            self._subscribe(b)
        watched = [b for b in self.bridged.values() if b.clients]
        clients = set().union(*(b.clients for b in watched))
        self.get_logger().info(f"watched: {len(watched)} of {len(self.bridged)} topics, by {len(clients)} client(s)")

    def _subscribe(self, b: Bridged) -> None:
        self._unsubscribe(b)
        b.subscription = self.create_subscription(b.msg_class, b.topic, lambda data, b=b: self._forward(b, data),
                                                  b.qos, raw=True)

    def _unsubscribe(self, b: Bridged) -> None:
        if b.subscription is not None:
            self.destroy_subscription(b.subscription)
            b.subscription = None

    @staticmethod
    def _forward(b: Bridged, data: bytes) -> None:
        """The CDR bytes as they came, logged at their receive time (ns since the epoch)."""
        b.channel.log(data, log_time=time.time_ns())
        b.forwarded += 1

    # -- the end ---------------------------------------------------------------------------------

    def summary(self) -> str:
        """One line: messages forwarded, on how many of the channels offered."""
        used = [b for b in self.bridged.values() if b.forwarded]
        return (f"forwarded {sum(b.forwarded for b in self.bridged.values())} messages on {len(used)} of "
                f"{len(self.bridged)} channels")

    def close(self) -> None:
        """Stop the server (the clients are disconnected) and drop the subscriptions (idempotent)."""
        if self.server is None:
            return
        server, self.server = self.server, None
        server.stop()
        for b in self.bridged.values():
            self._unsubscribe(b)


#: Definitions are built once per type (a 30-bed ward offers over a hundred topics of a dozen types).
_definition = functools.lru_cache(maxsize=None)(message_definition)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``foxglove_live``: exit 0 on SIGINT/SIGTERM, 2 with one line for a bad parameter
    or a port it cannot serve on (in use)."""
    argv = list(sys.argv if argv is None else argv)
    if answer_help(argv, NODE_NAME, "[--ros-args -p port:=8765 -p host:=127.0.0.1 -p topics:=REGEX ...]",
                   "The run live in Foxglove: every topic of the graph (odometry, /tf, footprints, /markers, "
                   "/diagnostics, the ward state, ...) served with its ROS 2 schema over foxglove-sdk's WebSocket "
                   "server; in Foxglove: Open connection -> Foxglove WebSocket -> ws://127.0.0.1:8765 (docs/ros.md).",
                   BRIDGE_PARAMETERS):
        return 0

    def stopped(node: FoxgloveBridge, why: str) -> None:
        node.get_logger().info(f"{why}: stopping; {node.summary()}")

    status, _node = run_node(argv, FoxgloveBridge, on_stop=stopped, cleanup=FoxgloveBridge.close)
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
