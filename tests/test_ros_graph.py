"""furniture_dsm.ros.graph: agents appearing and leaving in a real ROS graph, publisher policing."""

from __future__ import annotations

import pytest
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from std_msgs.msg import Int32, String

from furniture_dsm.ros.graph import GraphWatcher, node_name
from furniture_dsm.ros.qos import COMMAND_QOS, LATCHED_QOS, STATE_QOS

from ros_helpers import RosHarness

pytestmark = pytest.mark.ros


@pytest.fixture
def ros(ros_domain):
    with RosHarness(ros_domain) as harness:
        yield harness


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
