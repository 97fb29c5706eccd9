"""Where a ward's topics and nodes are: its namespace, and every name under it.

A ward is one simulator (or relay of real robots' localisation) and the agents of its bodies. In the
default namespace its graph is what it always was: nodes ``/furniture_sim`` and ``/<name>/agent``
(with ``/<name>/agent_inbox``), topics ``/<name>/{description,footprint,odom,goal,cmd_vel,
operator/cmd_vel}``, ``/ward/state``, ``/ward/descriptions``, ``/furniture_sim/run``, ``/clock``,
``/tf``, ``/markers``, ``/scenario``, ``/params`` and ``/diagnostics``. The constants that name them
(``WARD_STATE_TOPIC``, ``DIAGNOSTICS_TOPIC``, ...) and :func:`agent_topic` keep those names: they are
the names a bag records and the tools read.

Pushed into a namespace (``--ros-args -r __ns:=/ward2`` given to every process of the ward, or
``scripts/run_scenario.sh --namespace /ward2``), every name moves under it, as a relative name
resolved in that namespace: ``/ward2/furniture_sim``, ``/ward2/bed1/agent``, ``/ward2/bed1/cmd_vel``,
``/ward2/ward/state``, ``/ward2/diagnostics``, ... Two wards on one ROS domain then never see each
other's bodies, and each one's trust (descriptions from ``<ward>/<name>/agent``, states from
``<ward>/furniture_sim``) holds inside its namespace. :class:`WardNames` gives a ward's names.

A node is in its ward's namespace (the simulator, the relay: ``WardNames(node.get_namespace())``),
except an agent: its node is ``<ward>/<name>/agent``, one namespace below, so that the agents of a ward
never share a node name. rcl *replaces* a node's namespace with a pushed one, so an agent is told the
pushed namespace (:func:`pushed_namespace` of its process arguments) and composes its own
(:func:`agent_namespace`): the push ``/ward2`` gives agent ``bed1`` the namespace ``/ward2/bed1``, and
a push that already ends in the agent's name (``/ward2/bed1``, as ``launch_ros`` composes a node's
``namespace='bed1'`` under ``PushRosNamespace('ward2')``) is the agent's own namespace.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

__all__ = ["WardNames", "DEFAULT_NAMESPACE", "AGENT_TOPICS", "AGENT_NODE", "agent_topic", "agent_of_topic",
           "join", "pushed_namespace", "agent_namespace", "parent_namespace", "WARD_STATE_TOPIC",
           "WARD_DESCRIPTIONS_TOPIC", "RUN_TOPIC", "DIAGNOSTICS_TOPIC"]

#: The namespace of a ward nobody pushed anywhere.
DEFAULT_NAMESPACE = "/"
#: The per-agent topics, relative to ``<ward>/<name>/``.
AGENT_TOPICS = ("description", "footprint", "odom", "goal", "cmd_vel", "operator/cmd_vel")
#: The node name of every agent (in its namespace ``<ward>/<name>``).
AGENT_NODE = "agent"
#: The ward's shared topics, named as in the default namespace (:class:`WardNames` puts them in a ward):
#: every body's state at one tick (:mod:`.ward_state`), every body's description (:mod:`.convert`), the
#: simulator's word on the run (:mod:`.run_status`), every node's health (:mod:`.diagnostics`).
WARD_STATE_TOPIC = "/ward/state"
WARD_DESCRIPTIONS_TOPIC = "/ward/descriptions"
RUN_TOPIC = "/furniture_sim/run"
DIAGNOSTICS_TOPIC = "/diagnostics"
_REMAP = ("-r", "--remap")


def join(namespace: str, *parts: str) -> str:
    """``namespace`` and ``parts`` as one absolute name: ``join("/", "ward/state") == "/ward/state"``,
    ``join("/ward2", "bed1", "odom") == "/ward2/bed1/odom"`` (a part's leading slash is dropped)."""
    rest = "/".join(p.strip("/") for p in parts if p.strip("/"))
    base = namespace.rstrip("/")
    return f"{base}/{rest}" if rest else (base or "/")


def parent_namespace(namespace: str) -> str:
    """The namespace one level up: ``/ward2`` of ``/ward2/bed1``, ``/`` of ``/bed1`` (and of ``/``)."""
    head = namespace.rstrip("/").rsplit("/", 1)[0]
    return head or "/"


def agent_topic(name: str, topic: str, namespace: str = DEFAULT_NAMESPACE) -> str:
    """Topic ``<namespace>/<name>/<topic>`` (``topic`` one of :data:`AGENT_TOPICS`): ``/<name>/<topic>``
    in the default namespace."""
    if topic not in AGENT_TOPICS:
        raise ValueError(f"unknown agent topic {topic!r} (expected one of {', '.join(AGENT_TOPICS)})")
    return join(namespace, name, topic)


def agent_of_topic(topic: str, suffix: str, namespace: str = DEFAULT_NAMESPACE) -> Optional[str]:
    """The agent name of ``<namespace>/<name>/<suffix>``, or None if ``topic`` is not of that form (another
    namespace's agents are not this one's: ``/ward2/bed1/description`` has no agent in ``/``)."""
    prefix = namespace.rstrip("/")
    if prefix and not topic.startswith(prefix + "/"):
        return None
    parts = topic[len(prefix):].split("/")
    if len(parts) == 3 and parts[0] == "" and parts[1] and parts[2] == suffix:
        return parts[1]
    return None


def pushed_namespace(args: Optional[Sequence[str]]) -> Optional[str]:
    """The namespace a ``-r __ns:=NS`` (or ``--remap``, or one for node ``agent``: ``agent:__ns:=NS``) among
    the ROS arguments of ``args`` pushes, as rcl takes it (the first such rule); None if none does."""
    if not args:
        return None
    in_ros = False
    words = list(args)
    for i, word in enumerate(words):
        if word == "--ros-args":
            in_ros = True
        elif word == "--":
            in_ros = False
        elif in_ros and word in _REMAP and i + 1 < len(words):
            rule = words[i + 1]
            target, _, value = rule.partition(":=")
            node, _, key = target.rpartition(":")
            if key == "__ns" and node in ("", AGENT_NODE) and value:
                return value
    return None


def agent_namespace(name: str, pushed: Optional[str]) -> str:
    """The node namespace of agent ``name`` when ``pushed`` (None: nothing) is the namespace pushed on
    its process: ``/<name>`` unpushed; ``pushed`` itself when it ends in ``/<name>`` (the agent's own);
    else ``<pushed>/<name>`` (the ward's)."""
    if pushed is None:
        return join(DEFAULT_NAMESPACE, name)
    if pushed.rstrip("/").rsplit("/", 1)[-1] == name:
        return join(pushed)
    return join(pushed, name)


@dataclass(frozen=True)
class WardNames:
    """The names of one ward's topics and nodes (see the module docstring).

    ``namespace``: the ward's, absolute (``/`` or e.g. ``/ward2``). Every name is absolute; in the default
    namespace each is exactly the ward's name of before namespaces (``topic("/ward/state") ==
    "/ward/state"``).
    """

    namespace: str = DEFAULT_NAMESPACE

    def __post_init__(self):
        if not self.namespace.startswith("/"):
            raise ValueError(f"a ward's namespace is absolute, got {self.namespace!r}")
        object.__setattr__(self, "namespace", join(self.namespace))

    @property
    def pushed(self) -> bool:
        """The ward is in a namespace of its own (not the default)."""
        return self.namespace != DEFAULT_NAMESPACE

    def topic(self, name: str) -> str:
        """A ward topic named as in the default namespace (``/ward/state``, ``/clock``) in this ward."""
        return join(self.namespace, name)

    @property
    def ward_state(self) -> str:
        """:data:`WARD_STATE_TOPIC` in this ward."""
        return self.topic(WARD_STATE_TOPIC)

    @property
    def ward_descriptions(self) -> str:
        """:data:`WARD_DESCRIPTIONS_TOPIC` in this ward."""
        return self.topic(WARD_DESCRIPTIONS_TOPIC)

    @property
    def run(self) -> str:
        """:data:`RUN_TOPIC` in this ward."""
        return self.topic(RUN_TOPIC)

    @property
    def diagnostics(self) -> str:
        """:data:`DIAGNOSTICS_TOPIC` in this ward."""
        return self.topic(DIAGNOSTICS_TOPIC)

    def agent_topic(self, name: str, topic: str) -> str:
        """Agent ``name``'s ``topic`` (one of :data:`AGENT_TOPICS`) in this ward: ``<ward>/<name>/<topic>``."""
        return agent_topic(name, topic, self.namespace)

    def agent_of_topic(self, topic: str, suffix: str) -> Optional[str]:
        """The agent of this ward whose ``<suffix>`` ``topic`` is, else None."""
        return agent_of_topic(topic, suffix, self.namespace)

    def agent_node(self, name: str) -> str:
        """The fully qualified node of agent ``name``: ``<ward>/<name>/agent``."""
        return join(self.namespace, name, AGENT_NODE)

    def node(self, name: str) -> str:
        """A node name as a parameter gives it, fully qualified: an absolute one as it is, a relative one
        (``furniture_sim``) in this ward (``<ward>/furniture_sim``), as ROS resolves relative names."""
        return name if name.startswith("/") else join(self.namespace, name)

    def recorded(self, topic: str) -> str:
        """The name a topic of this ward is recorded under: its name in the default namespace (a bag holds
        one ward, and reads the same wherever the ward ran); a topic outside the ward keeps its name."""
        prefix = self.namespace.rstrip("/")
        if prefix and topic.startswith(prefix + "/"):
            return topic[len(prefix):]
        return topic
