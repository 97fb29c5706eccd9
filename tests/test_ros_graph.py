"""furniture_dsm.ros.graph: agents appearing and leaving in a real ROS graph, publisher policing."""

from __future__ import annotations

import pytest
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from std_msgs.msg import Int32, String

from furniture_dsm.ros.graph import GraphWatcher, node_name
from furniture_dsm.ros.qos import COMMAND_QOS, LATCHED_QOS, STATE_QOS


pytestmark = pytest.mark.ros


def test_node_name():
    assert node_name("/", "sim") == "/sim" and node_name("/bed1", "agent") == "/bed1/agent"


def test_agents_appear_with_a_typed_description_and_leave_without_description_and_odometry(ros):
    watcher = GraphWatcher(ros.node("me"), "std_msgs/msg/String")
    alpha, beta, other = ros.node("alpha"), ros.node("beta"), ros.node("other")
    alpha.create_publisher(String, "/alpha/description", LATCHED_QOS)
    beta_desc = beta.create_publisher(String, "/beta/description", LATCHED_QOS)
    other.create_publisher(Int32, "/gamma/description", LATCHED_QOS)  # another type: not an agent
    beta_odom = ros.node("beta_driver").create_publisher(Odometry, "/beta/odom", STATE_QOS)
    assert ros.spin_until(lambda: watcher.agents() == {"alpha", "beta"}, 10.0), watcher.agents()
    assert watcher.agents(exclude="alpha") == {"beta"}
    beta.destroy_publisher(beta_desc)
    assert ros.spin_until(lambda: watcher.agents() == {"alpha"}, 10.0)
    assert watcher.agents(known={"beta"}) == {"alpha", "beta"}  # its odometry is still published
    beta_odom.destroy()
    assert ros.spin_until(lambda: watcher.agents(known={"beta"}) == {"alpha"}, 10.0)


def test_police_counts_publishers_and_names_foreign_ones(ros):
    watcher = GraphWatcher(ros.node("sim"), "std_msgs/msg/String")
    ros.node("agent").create_publisher(Twist, "/bed1/cmd_vel", COMMAND_QOS)
    assert ros.spin_until(lambda: watcher.count_publishers("/bed1/cmd_vel") == 1, 10.0)
    assert watcher.police("/bed1/cmd_vel", "/agent") is None
    ros.node("intruder").create_publisher(Twist, "/bed1/cmd_vel", COMMAND_QOS)
    assert ros.spin_until(lambda: watcher.count_publishers("/bed1/cmd_vel") == 2, 10.0)
    warning = watcher.police("/bed1/cmd_vel", "/agent")
    assert warning.startswith("/bed1/cmd_vel has 2 publishers (/agent, /intruder)")
    assert watcher.foreign_publishers == {"/bed1/cmd_vel": {"/intruder"}}
    assert watcher.publishers_max == {"/bed1/cmd_vel": 2} and watcher.foreign_count() == 1
    assert watcher.police("/bed1/cmd_vel") is not None and watcher.foreign_count() == 1  # owner unknown


class _CountingNode:
    """A real node whose topic-list scans are counted."""

    def __init__(self, node):
        self.node, self.scans = node, 0

    def get_node_names_and_namespaces(self):
        return self.node.get_node_names_and_namespaces()

    def get_topic_names_and_types(self):
        self.scans += 1
        return self.node.get_topic_names_and_types()


def test_topic_list_rescans_only_when_the_graph_may_have_changed(ros, monkeypatch):
    import furniture_dsm.ros.graph as graph

    clock = [1000.0]
    monkeypatch.setattr(graph.time, "monotonic", lambda: clock[0])
    me = _CountingNode(ros.node("me"))
    topics = graph.TopicList(max_age_s=0.1, rescan_s=5.0)
    alpha = ros.node("alpha")
    alpha.create_publisher(String, "/alpha/description", LATCHED_QOS)
    assert ros.spin_until(lambda: any(t == "/alpha/description" for t, _ in me.node.get_topic_names_and_types()),
                          10.0)
    names = lambda: {t for t, _ in topics.get(me)}  # noqa: E731
    assert "/alpha/description" in names() and me.scans == 1 and topics.generation == 1
    clock[0] += 0.05
    names()
    assert me.scans == 1  # younger than max_age_s
    clock[0] += 1.0
    names()
    assert me.scans == 2  # the nodes changed less than GRAPH_SETTLE_S ago: asked again
    clock[0] += graph.GRAPH_SETTLE_S
    names()
    scans = me.scans
    clock[0] += 1.0
    names()
    assert me.scans == scans  # same nodes, settled: the last list is kept
    # a topic added by a node already there: seen by rescan_s at the latest
    alpha.create_publisher(String, "/beta/description", LATCHED_QOS)
    assert ros.spin_until(lambda: any(t == "/beta/description" for t, _ in me.node.get_topic_names_and_types()),
                          10.0)
    scans = me.scans
    clock[0] += 1.0
    assert "/beta/description" not in names() and me.scans == scans
    clock[0] += topics.rescan_s
    assert "/beta/description" in names() and me.scans == scans + 1
    # a new node: asked at once
    ros.node("gamma").create_publisher(String, "/gamma/description", LATCHED_QOS)
    assert ros.spin_until(lambda: any(n == "gamma" for n, _ in me.node.get_node_names_and_namespaces()), 10.0)
    assert ros.spin_until(lambda: any(t == "/gamma/description" for t, _ in me.node.get_topic_names_and_types()),
                          10.0)
    clock[0] += 1.0
    assert "/gamma/description" in names()


def test_topic_list_without_rescan_period_always_asks(ros):
    from furniture_dsm.ros.graph import TopicList

    me = _CountingNode(ros.node("me"))
    topics = TopicList()
    for _ in range(3):
        topics.get(me)
    assert me.scans == 3 and topics.generation == 3


def test_node_of_is_remembered_once_the_graph_named_it(ros):
    """The node of a publisher never changes: once the graph named it, node_of answers without
    asking the graph again, also after the publisher left (a departed description stays attributable)."""
    watcher = GraphWatcher(ros.node("me"), "std_msgs/msg/String")
    pub = ros.node("alpha").create_publisher(String, "/alpha/description", LATCHED_QOS)
    assert ros.spin_until(lambda: watcher.publisher_gids("/alpha/description"), 10.0)
    gid = next(iter(watcher.publisher_gids("/alpha/description")))
    assert ros.spin_until(lambda: watcher.node_of("/alpha/description", gid) == "/alpha", 10.0)
    assert watcher.node_of("/alpha/description", b"\x00" * len(gid)) is None  # unknown: not remembered
    pub.destroy()
    assert ros.spin_until(lambda: not watcher.publisher_gids("/alpha/description"), 10.0)
    assert watcher.node_of("/alpha/description", gid) == "/alpha"
    assert watcher.node_of("/other/description", gid) is None  # per topic


def test_new_scan_is_true_once_per_scan_of_the_topic_list(ros):
    """Policing follows the topic list: once per new scan, per watcher (watchers may share the list)."""
    from furniture_dsm.ros.graph import TopicList

    node = ros.node("me")
    topics = TopicList()
    first, second = GraphWatcher(node, "std_msgs/msg/String", topics), GraphWatcher(node, "std_msgs/msg/String", topics)
    first.agents()
    assert first.new_scan() and not first.new_scan()
    assert second.new_scan() and not second.new_scan()
    second.agents()  # a new scan (this list always asks)
    assert first.new_scan() and second.new_scan()
