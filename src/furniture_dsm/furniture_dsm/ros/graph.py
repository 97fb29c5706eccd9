"""What the ROS graph says about the agents: who is there, and who publishes on whose topics.

Shared by the agent node and the simulator node. :class:`GraphWatcher` asks a node's graph API;
it holds no subscription and no timer (the node decides when to look).

- Agents appear with a ``/<x>/description`` topic (``<ward>/<x>/description`` in a ward pushed into a
  namespace: :mod:`furniture_dsm.ros.names`) of the description type that has a publisher,
  and leave once neither their description nor their odometry has one: a body whose agent process
  died but whose odometry is still reported is still there (:meth:`GraphWatcher.agents`). The
  caller may say for the agents it already follows whether they still publish (from its own
  subscriptions' matched publishers, a local count instead of a graph query), and the topic list
  may be shared by the nodes of one process (:class:`TopicList`): at 100 agents the scan is the
  costliest thing an idle agent does.
- Publisher policing (:meth:`GraphWatcher.police`): a topic with more publishers than expected,
  e.g. a second node on a ``cmd_vel`` (someone else drives the body) or on an odometry (spoofed
  states). The largest count per topic and the foreign node names are kept for the reports.
"""

from __future__ import annotations

import time
from typing import Callable, Iterable, Optional

from .names import WardNames

__all__ = ["GraphWatcher", "TopicList", "node_name", "UNKNOWN_NODE", "GRAPH_SETTLE_S", "RESCAN_PERIODS"]

DESCRIPTION_SUFFIX = "/description"
#: What the graph calls the node of an endpoint whose node it has not learnt yet (rmw_dds_common).
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"
#: After the graph's nodes last changed, :class:`TopicList` rescans at every ask for this long (s):
#: Fast DDS discovers a new node's endpoints up to a few seconds after the node itself.
GRAPH_SETTLE_S = 5.0
#: :meth:`GraphWatcher.node_of` remembers at most this many publishers (then starts over).
NODE_CACHE_MAX = 100_000
#: A topic's publishers are asked of the graph at most this often (s) by :meth:`GraphWatcher.node_of`: on
#: /ward/descriptions (one publisher per body) a ward joining at once would otherwise ask once per
#: description heard, each answer a hundred endpoints long at 100 beds.
NODE_QUERY_PERIOD_S = 0.05
#: A :class:`TopicList` of an agent rescans at least every this many of its discovery periods (2 s
#: at the default 0.5 s: a body announced by a node already in the graph is avoided that late at most).
RESCAN_PERIODS = 4


def node_name(namespace: str, name: str) -> str:
    """Fully qualified node name ``/<namespace>/<name>`` (``/<name>`` in the root namespace)."""
    return f"{namespace.rstrip('/')}/{name}"


class TopicList:
    """``node.get_topic_names_and_types()``, asked only when the graph may have changed.

    The scan walks every endpoint of the graph (about 4 N^2 at N agents: 4.2 ms per scan at 30
    agents, docs/scale.md), so it is not repeated while nothing changed:

    - at most once per ``max_age_s`` (s; nodes of one process see one graph, one DDS participant:
      K agents in a container sharing a TopicList scan it once per discovery period, not K times);
    - when the graph's nodes are the same (the list of ``(name, namespace)`` with repeats, which
      a restarted node with its old self not yet expired changes too) as at the last scan, and the
      last change is older than :data:`GRAPH_SETTLE_S` (a new node's endpoints are discovered a
      little after the node), the last list is kept, up to ``rescan_s`` (s) after the last scan
      (a topic added by a node already there is seen within ``rescan_s``). 0: always ask.

    ``generation`` counts the scans: users that police the graph do so once per new scan.
    """

    def __init__(self, max_age_s: float = 0.0, rescan_s: float = 0.0):
        self.max_age_s = float(max_age_s)
        self.rescan_s = float(rescan_s)
        self.generation = 0
        self._at: Optional[float] = None
        self._changed_at: Optional[float] = None
        self._nodes: Optional[list] = None
        self._topics: list = []
        #: (topic, publisher GID) -> its node, once the graph named it; topic -> when last asked
        #: (GraphWatcher.node_of): shared by the agents of a container, as the graph is
        self.node_of: dict[tuple, str] = {}
        self.asked: dict[str, float] = {}
        self._counts: dict[str, int] = {}
        self._counted_generation = -1
        self._named: dict[str, list] = {}
        self._named_generation = -1
        self._described: dict[tuple, list] = {}
        self._described_generation = -1

    def publisher_count(self, node, topic: str) -> int:
        """``node.count_publishers(topic)``, asked once per scan of the topic list (a departed agent is
        seen at the next scan: within ``rescan_s``)."""
        if self._counted_generation != self.generation:
            self._counts.clear()
            self._counted_generation = self.generation
        count = self._counts.get(topic)
        if count is None:
            count = self._counts[topic] = node.count_publishers(topic)
        return count

    def publisher_nodes(self, node, topic: str) -> list[str]:
        """The nodes publishing on ``topic`` (:meth:`GraphWatcher.publisher_nodes`), asked once per scan of the
        topic list: the agents of a container police the shared topics (the ward state) and look for the
        walls with one graph query per scan, not one each (at 100 beds a query is about 0.5 ms)."""
        if self._named_generation != self.generation:
            self._named.clear()
            self._named_generation = self.generation
        nodes = self._named.get(topic)
        if nodes is None:
            nodes = self._named[topic] = [node_name(i.node_namespace, i.node_name)
                                          for i in node.get_publishers_info_by_topic(topic)]
        return list(nodes)

    def described_agents(self, node, names: WardNames, description_type: str) -> list[tuple[str, str]]:
        """``(agent, its description topic)`` of every ``<ward>/<x>/description`` of ``description_type`` in
        the topic list, found once per scan for the agents of a container (a walk of every topic: at 100
        beds about 400), not once each."""
        self.get(node)
        key = (names, description_type)
        if self._described_generation != self.generation:
            self._described.clear()
            self._described_generation = self.generation
        found = self._described.get(key)
        if found is None:
            found = []
            for topic, types in self._topics:
                if topic.endswith(DESCRIPTION_SUFFIX) and description_type in types:
                    other = names.agent_of_topic(topic, "description")
                    if other is not None:
                        found.append((other, topic))
            self._described[key] = found
        return found

    def get(self, node) -> list:
        now = time.monotonic()
        if self._at is not None and now - self._at < self.max_age_s:
            return self._topics
        nodes = sorted(node.get_node_names_and_namespaces())
        if nodes != self._nodes:
            self._nodes, self._changed_at = nodes, now
        elif (self._at is not None and now - self._at < self.rescan_s
              and now - self._changed_at >= GRAPH_SETTLE_S):
            return self._topics
        self._topics = node.get_topic_names_and_types()
        self._at = now
        self.generation += 1
        return self._topics


class GraphWatcher:
    """A node's view of the graph: agents present, publisher counts, foreign publishers.

    Parameters
    ----------
    node : rclpy.node.Node
        The node whose graph API is asked.
    description_type : str
        The type an agent's ``/<x>/description`` must have, e.g. ``furniture_msgs/msg/AgentDescription``.
    topics : TopicList, optional
        The graph's topic list, shared by the nodes of a process (default: its own).
    names : WardNames, optional
        The ward whose agents it looks for (``<ward>/<x>/description``; default: the default namespace's).

    Attributes
    ----------
    publishers_max : dict
        ``topic -> largest publisher count seen`` of every policed topic.
    foreign_publishers : dict
        ``topic -> set of fully qualified node names`` that published on a topic they do not own.
    """

    def __init__(self, node, description_type: str, topics: Optional[TopicList] = None,
                 names: Optional[WardNames] = None):
        self._node = node
        self.description_type = description_type
        self.topics = topics or TopicList()
        self.names = names or WardNames()
        self.publishers_max: dict[str, int] = {}
        self.foreign_publishers: dict[str, set] = {}
        self._seen_generation = -1  # the topic list's generation when new_scan() last said True

    @property
    def own_name(self) -> str:
        """This node's fully qualified name."""
        return node_name(self._node.get_namespace(), self._node.get_name())

    def count_publishers(self, topic: str) -> int:
        return self._node.count_publishers(topic)

    def publisher_nodes(self, topic: str, per_scan: bool = False) -> list[str]:
        """Fully qualified names of the nodes publishing on ``topic`` (one per publisher); ``per_scan``: as
        the graph was at the last scan of the topic list (:meth:`TopicList.publisher_nodes`, shared by a
        container's agents), else asked now."""
        if per_scan:
            return self.topics.publisher_nodes(self._node, topic)
        return [node_name(i.node_namespace, i.node_name) for i in self._node.get_publishers_info_by_topic(topic)]

    def publishers(self, topic: str) -> dict[bytes, str]:
        """``GID -> fully qualified node name`` of every publisher on ``topic`` (GIDs as
        :mod:`furniture_dsm.ros.identity` reads them from each message)."""
        return {bytes(i.endpoint_gid): node_name(i.node_namespace, i.node_name)
                for i in self._node.get_publishers_info_by_topic(topic)}

    def publisher_gids(self, topic: str) -> set[bytes]:
        """The GIDs of the publishers on ``topic``."""
        return set(self.publishers(topic))

    def new_scan(self) -> bool:
        """True once per new scan of the topic list (:attr:`TopicList.generation`): police the graph
        then, not while nothing changed."""
        if self.topics.generation == self._seen_generation:
            return False
        self._seen_generation = self.topics.generation
        return True

    def node_of(self, topic: str, gid: bytes) -> Optional[str]:
        """The node of the publisher ``gid`` on ``topic``; None while the graph does not know it (the
        middleware learns an endpoint's node a little after the endpoint itself: until then it names
        it :data:`UNKNOWN_NODE`). Once named, the answer is remembered, also after the publisher left."""
        key = (topic, bytes(gid))
        known = self.topics.node_of
        node = known.get(key)
        if node is not None:
            return node
        now = time.monotonic()
        if now - self.topics.asked.get(topic, -NODE_QUERY_PERIOD_S) < NODE_QUERY_PERIOD_S:
            return None  # asked a moment ago (by this agent or another of its container): not named yet
        self.topics.asked[topic] = now
        # an endpoint belongs to one node for life: every one the graph names is remembered, as the
        # query walks the whole graph (1.7 ms per description at 100 agents, docs/scale.md)
        if len(known) >= NODE_CACHE_MAX:
            known.clear()
        for g, name in self.publishers(topic).items():
            if UNKNOWN_NODE not in name:
                known[(topic, g)] = name
        return known.get(key)

    def agents(self, known: Iterable[str] = (), exclude: Optional[str] = None,
               publishing: Optional[Callable[[str], Optional[bool]]] = None) -> set[str]:
        """The agents present: every ``/<x>/description`` of the description type with a publisher,
        and those of ``known`` whose description or odometry still has one (``exclude``: oneself).

        ``publishing(name)``: whether a known agent's description or odometry still has a
        publisher, as the caller's own subscriptions see it, or None to ask the graph.
        """
        present = set()
        for other, topic in self.topics.described_agents(self._node, self.names, self.description_type):
            if other == exclude:
                continue
            answer = publishing(other) if publishing is not None else None
            if answer if answer is not None else self.topics.publisher_count(self._node, topic) > 0:
                present.add(other)
        for other in set(known) - present - {exclude}:
            answer = publishing(other) if publishing is not None else None
            if (answer if answer is not None
                    else self.topics.publisher_count(self._node, self.names.agent_topic(other, "odom")) > 0):
                present.add(other)
        return present

    def police(self, topic: str, owner: Optional[str] = None, expected: int = 1,
               allowed: Iterable[str] = (), per_scan: bool = False) -> Optional[str]:
        """Count ``topic``'s publishers; return a warning when there are more than ``expected``.

        ``owner``: the fully qualified node that may publish on it; the others are recorded as
        foreign. None: the owner is unknown (every node is named in the warning, none recorded).
        ``allowed``: nodes that may publish on it too (operators): neither counted against ``expected``
        nor foreign. ``per_scan``: the publishers as at the last scan (:meth:`publisher_nodes`).
        """
        every = self.publisher_nodes(topic, per_scan)
        self.publishers_max[topic] = max(self.publishers_max.get(topic, 0), len(every))
        allowed = set(allowed)
        nodes = [x for x in every if x not in allowed]
        n = len(nodes)
        if n <= expected:
            return None
        if owner is not None:
            self.foreign_publishers.setdefault(topic, set()).update(set(nodes) - {owner})
        return (f"{topic} has {n} publishers ({', '.join(sorted(nodes))}): another node publishes on it (an "
                "intruder, or a restarted process whose old instance the middleware has not timed out yet)")

    def foreign_count(self) -> int:
        """Foreign publisher names seen, over every topic."""
        return sum(len(v) for v in self.foreign_publishers.values())
