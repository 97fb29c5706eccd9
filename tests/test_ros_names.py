"""furniture_dsm/ros/names.py: a ward's names, and wards in namespaces of their own on one ROS domain.

In the default namespace every topic and node is named as before namespaces (the names are written out
here, not computed); pushed into ``/ward2`` (``--ros-args -r __ns:=/ward2``) every one is under it, and two
wards with the same bed names share a domain without seeing each other's bodies.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import rclpy
from rclpy.context import Context

from furniture_dsm.errors import ConfigError
from furniture_dsm.ros.names import (WardNames, agent_namespace, agent_of_topic, agent_topic, join, parent_namespace,
                                     pushed_namespace)

AGENTS = ("bed1", "bed2", "bed3")
PUSH = ["--ros-args", "-r", "__ns:=/ward2"]
#: The graph of a lockstep run of three_beds in the default namespace, as it was before namespaces (and
#: /ward/walls, the agents' walls subscription since issue 26: a scene without walls has no publisher).
DEFAULT_TOPICS = {
    "/bed1/cmd_vel", "/bed1/description", "/bed1/footprint", "/bed1/goal", "/bed1/odom",
    "/bed2/cmd_vel", "/bed2/description", "/bed2/footprint", "/bed2/goal", "/bed2/odom",
    "/bed3/cmd_vel", "/bed3/description", "/bed3/footprint", "/bed3/goal", "/bed3/odom",
    "/ward/state", "/ward/descriptions", "/furniture_sim/run", "/clock", "/tf", "/markers", "/scenario",
    "/params", "/diagnostics", "/ward/walls",
}
#: rclpy's own topics, absolute whatever the namespace.
ROS_TOPICS = {"/rosout", "/parameter_events"}
DEFAULT_NODES = {"/furniture_sim", "/bed1/agent", "/bed2/agent", "/bed3/agent"}


# -- the names -------------------------------------------------------------------------------------

@pytest.mark.parametrize("namespace, parts, expected", [
    ("/", ("ward/state",), "/ward/state"),
    ("/", ("/ward/state",), "/ward/state"),
    ("/ward2", ("bed1", "odom"), "/ward2/bed1/odom"),
    ("/ward2/", ("/diagnostics",), "/ward2/diagnostics"),
    ("/a/b", (), "/a/b"),
    ("/", (), "/"),
])
def test_join(namespace, parts, expected):
    assert join(namespace, *parts) == expected


@pytest.mark.parametrize("namespace, parent", [("/ward2/bed1", "/ward2"), ("/bed1", "/"), ("/", "/"),
                                               ("/a/b/c", "/a/b")])
def test_parent_namespace(namespace, parent):
    assert parent_namespace(namespace) == parent


@pytest.mark.parametrize("args, pushed", [
    (None, None),
    (["agent_node"], None),
    (["agent_node", "--ros-args", "-p", "name:=bed1"], None),
    (["agent_node", "--ros-args", "-p", "name:=bed1", "-r", "__ns:=/ward2"], "/ward2"),
    (["x", "--ros-args", "--remap", "__ns:=/w"], "/w"),
    (["x", "--ros-args", "-r", "agent:__ns:=/w"], "/w"),  # a rule for the agent's node
    (["x", "--ros-args", "-r", "relay:__ns:=/w"], None),  # another node's
    (["x", "--ros-args", "-r", "cmd_vel:=/elsewhere"], None),  # a topic remap
    (["x", "-r", "__ns:=/w"], None),  # not a ROS argument
    (["x", "--ros-args", "-r", "__ns:=/a", "--", "--ros-args", "-r", "__ns:=/b"], "/a"),  # the first, as rcl
])
def test_pushed_namespace_reads_the_ros_arguments(args, pushed):
    assert pushed_namespace(args) == pushed


@pytest.mark.parametrize("name, pushed, namespace", [
    ("bed1", None, "/bed1"),  # as before namespaces
    ("bed1", "/ward2", "/ward2/bed1"),  # the ward's namespace pushed on the process
    ("bed1", "/ward2/bed1", "/ward2/bed1"),  # the agent's own (launch_ros composing namespace='bed1')
    ("bed1", "/bed1", "/bed1"),
    ("bed1", "/", "/bed1"),
])
def test_agent_namespace(name, pushed, namespace):
    assert agent_namespace(name, pushed) == namespace


def test_the_default_ward_is_named_as_before_namespaces():
    w = WardNames()
    assert not w.pushed
    assert (w.ward_state, w.ward_descriptions, w.run, w.diagnostics) == (
        "/ward/state", "/ward/descriptions", "/furniture_sim/run", "/diagnostics")
    assert [w.agent_topic("bed1", t) for t in ("cmd_vel", "odom", "operator/cmd_vel")] == [
        "/bed1/cmd_vel", "/bed1/odom", "/bed1/operator/cmd_vel"]
    assert (w.agent_node("bed1"), w.node("furniture_sim"), w.node("/relay")) == (
        "/bed1/agent", "/furniture_sim", "/relay")
    assert w.recorded("/bed1/odom") == "/bed1/odom"
    assert agent_topic("bed1", "goal") == "/bed1/goal"


def test_a_pushed_ward_has_every_name_under_its_namespace():
    w = WardNames("/ward2")
    assert w.pushed
    assert (w.ward_state, w.ward_descriptions, w.run, w.diagnostics, w.topic("/clock")) == (
        "/ward2/ward/state", "/ward2/ward/descriptions", "/ward2/furniture_sim/run", "/ward2/diagnostics",
        "/ward2/clock")
    assert w.agent_topic("bed1", "cmd_vel") == "/ward2/bed1/cmd_vel"
    assert (w.agent_node("bed1"), w.node("furniture_sim"), w.node("/relay")) == (
        "/ward2/bed1/agent", "/ward2/furniture_sim", "/relay")
    # the bag records the names of the default namespace; another ward's topic keeps its own
    assert (w.recorded("/ward2/bed1/odom"), w.recorded("/ward2/ward/state"), w.recorded("/ward22/x")) == (
        "/bed1/odom", "/ward/state", "/ward22/x")


@pytest.mark.parametrize("topic, namespace, agent", [
    ("/bed1/description", "/", "bed1"),
    ("/ward2/bed1/description", "/", None),  # another ward's agent is none of the default ward's
    ("/ward2/bed1/description", "/ward2", "bed1"),
    ("/bed1/description", "/ward2", None),
    ("/ward22/bed1/description", "/ward2", None),
    ("/ward2/bed1/odom", "/ward2", None),  # another suffix
    ("/ward2/a/bed1/description", "/ward2", None),
])
def test_agent_of_topic_is_of_one_ward(topic, namespace, agent):
    assert agent_of_topic(topic, "description", namespace) == agent
    assert WardNames(namespace).agent_of_topic(topic, "description") == agent


def test_a_relative_state_source_is_in_the_agents_ward():
    from furniture_dsm.agent.config import agent_config

    assert agent_config({"name": "bed1"}).state_source == "/furniture_sim"  # the default, as before
    assert agent_config({"name": "bed1"}, ward_namespace="/ward2").state_source == "/ward2/furniture_sim"
    cfg = agent_config({"name": "bed1", "state_source": "/ward_relay", "odom_source": "driver"},
                       ward_namespace="/ward2")
    assert (cfg.state_source, cfg.odom_source) == ("/ward_relay", "/ward2/driver")
    with pytest.raises(ConfigError, match="state_source: must be a node name"):
        agent_config({"name": "bed1", "state_source": "a//b"})


# -- wards on one domain -------------------------------------------------------------------------------

def _graph(node) -> tuple[set, set]:
    topics = {t for t, _ in node.get_topic_names_and_types()}
    nodes = {f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()}
    return topics, nodes


@pytest.mark.ros
def test_two_wards_share_a_domain_each_in_its_namespace(ros, three_beds):
    """The same three beds in the default namespace and in /ward2, one executor, one domain (lockstep): both
    wards converge exactly as the in-process simulation does (a bed that saw the other ward's bed at its own
    place could not), nobody's message is foreign to anyone, and the graph is the default one's names and
    the same names under /ward2."""
    from furniture_dsm.law import load_params
    from furniture_dsm.scenario import load_scenario
    from furniture_sim.simulator import simulate

    from ros_helpers import start_run

    wards = {"/": start_run(ros, three_beds), "/ward2": start_run(ros, three_beds, cli_args=PUSH)}
    sims = {ns: sim for ns, (sim, _) in wards.items()}
    assert ros.spin_until(lambda: all(s.done is not None for s in sims.values()), 120.0), \
        {ns: s.not_ready() for ns, s in sims.items()}
    topics, nodes = _graph(sims["/"])
    assert {t for t in topics if not t.startswith("/ward2/")} == DEFAULT_TOPICS | ROS_TOPICS
    assert {t for t in topics if t.startswith("/ward2/")} == {"/ward2" + t for t in DEFAULT_TOPICS}
    assert nodes == DEFAULT_NODES | {"/ward2" + n for n in DEFAULT_NODES}
    reference = simulate(load_scenario(three_beds), load_params()).trajectory
    for ns, (sim, agents) in wards.items():
        assert sim.names.namespace == ns and sim.get_fully_qualified_name() == WardNames(ns).topic("furniture_sim")
        assert sim.done == "converged", ns
        assert np.max(np.abs(sim.run.trajectory().pose - reference.pose)) <= 1e-9, ns
        assert sim.graph.foreign_publishers == {} and sim.ghosts == {} and sim.outside_descriptions == {}, ns
        assert sim.ignored_commands == {} and sim.rejected == {}, ns
        for name, agent in agents.items():
            assert agent.get_fully_qualified_name() == WardNames(ns).agent_node(name)
            assert agent.names.namespace == ns and agent.config.state_source == WardNames(ns).node("furniture_sim")
            assert set(agent.peers.names()) == set(AGENTS) - {name}, (ns, name)
            assert agent.stats["foreign"] == {} and agent.stats["rejected"] == {}, (ns, name)
            assert agent.stats["answers"] == sim.run.rows, (ns, name)


@pytest.mark.ros
def test_in_a_namespace_a_description_is_taken_from_that_wards_agent_alone(ros):
    """Trust inside /ward2: a description of gamma from /ward2/gamma/agent (announcing a cmd_vel publisher of
    its own) is taken; one of beta from /beta/agent, the node of the default ward's beta, published on
    /ward2's topics, is not (it is not /ward2/beta/agent): beta stays undescribed, counted unverified."""
    from furniture_msgs.msg import AgentDescription
    from geometry_msgs.msg import Twist
    from rclpy.parameter import Parameter

    from furniture_dsm.law import Circle
    from furniture_dsm.ros import convert as rc
    from furniture_dsm.ros.agent_node import AgentNode
    from furniture_dsm.ros.identity import publisher_gid
    from furniture_dsm.ros.qos import COMMAND_QOS, LATCHED_QOS

    w = WardNames("/ward2")
    alpha = ros.add(AgentNode("alpha", context=ros.context, cli_args=PUSH,
                              parameter_overrides=[Parameter("discovery_period_s", value=0.1)]))
    kept = []

    def describe(node, name: str) -> None:
        cmd = node.create_publisher(Twist, w.agent_topic(name, "cmd_vel"), COMMAND_QOS)
        msg = rc.description_msg(name, Circle(0.3, 0.5), 1.0, cmd_vel_gid=publisher_gid(cmd))
        for topic in (w.agent_topic(name, "description"), w.ward_descriptions):
            pub = node.create_publisher(AgentDescription, topic, LATCHED_QOS)
            pub.publish(msg)
            kept.append(pub)
        kept.append(cmd)

    describe(ros.node("agent", namespace="/beta"), "beta")
    describe(ros.node("agent", namespace="/ward2/gamma"), "gamma")
    assert ros.spin_until(lambda: alpha.peers.get("gamma") is not None
                          and alpha.peers.get("gamma").footprint is not None, 10.0)
    assert "beta" in alpha._followed  # /ward2/beta/description has a publisher: an agent of /ward2 as far as it goes
    # ... but never described: its description's publisher is no agent of /ward2 (a bounded wait for what must not
    # happen, at 15 discovery periods)
    assert not ros.spin_until(lambda: alpha.peers.get("beta") is not None
                              and alpha.peers.get("beta").footprint is not None, 1.5)
    assert alpha.stats["unverified"] > 0


@pytest.mark.ros
def test_an_agent_not_told_of_a_pushed_namespace_says_so(ros_domain):
    """rcl replaces a node's namespace with a pushed one: an agent made in a context whose arguments push one,
    without being given them, would be /ward2/agent (every agent's node): one line, not a shared name."""
    from furniture_dsm.ros.agent_node import AgentNode

    context = Context()
    rclpy.init(context=context, args=["agent_node", *PUSH], domain_id=ros_domain)
    try:
        with pytest.raises(ConfigError, match="bed1: the agent's node must be in the namespace <ward>/bed1, not "
                                              "/ward2"):
            AgentNode("bed1", context=context)
        agent = AgentNode("bed1", context=context, process_args=["agent_node", *PUSH])
        assert agent.get_fully_qualified_name() == "/ward2/bed1/agent" and agent.names.namespace == "/ward2"
        assert agent._inbox is not None and agent._inbox._node.get_fully_qualified_name() == "/ward2/bed1/agent_inbox"
        agent.destroy_node()
    finally:
        context.try_shutdown()


@pytest.mark.ros
@pytest.mark.long
def test_run_scenario_in_a_namespace_beside_a_ward_in_the_default_one(ros, repo_root, three_beds, tmp_path):
    """run_scenario.sh --namespace /ward2 (realtime: agent processes forked by the preload server, their
    neighbours read from the inbox; every process given -r __ns:=/ward2) on the domain of an in-process
    lockstep ward of the same beds in the default namespace: both converge, neither takes the other's
    messages, and the script's bag records the default namespace's names."""
    from furniture_sim.bag import read_bag

    from ros_helpers import start_run

    bag = tmp_path / "ward2"
    script = subprocess.Popen(["bash", str(repo_root / "scripts/run_scenario.sh"), str(three_beds), "--namespace",
                               "/ward2", "--domain-id", os.environ["ROS_DOMAIN_ID"], "--bag", str(bag),
                               "--timeout", "100"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHON": sys.executable})
    try:
        sim, agents = start_run(ros, three_beds)
        seen: set = set()

        def watch() -> bool:
            seen.update(t for t, _ in sim.get_topic_names_and_types() if t.startswith("/ward2/"))
            return sim.done is not None and script.poll() is not None

        assert ros.spin_until(watch, 150.0), sim.not_ready()
        out, err = script.communicate(timeout=30)
    finally:
        if script.poll() is None:
            script.terminate()
            script.wait(timeout=30)
    assert script.returncode == 0, err[-3000:]
    assert "namespace /ward2" in err
    assert any(line.startswith("all: converged 3/3, collisions: overlap no") for line in out.splitlines()), out
    assert {"/ward2/ward/state", "/ward2/bed1/cmd_vel", "/ward2/bed1/odom", "/ward2/diagnostics"} <= seen
    assert sim.done == "converged" and sim.graph.foreign_publishers == {} and sim.ghosts == {}
    for name, agent in agents.items():
        assert agent.stats["foreign"] == {} and set(agent.peers.names()) == set(AGENTS) - {name}
    stats = json.loads((tmp_path / "ward2.logs" / "stats.json").read_text())
    assert stats["namespace"] == "/ward2" and stats["ended_by"] == "converged"
    assert stats["foreign_publishers"] == {} and stats["ghosts"] == {}
    recorded = {m.topic for m in read_bag(bag)}
    assert {"/ward/state", "/bed1/odom", "/bed1/cmd_vel", "/clock", "/diagnostics"} <= recorded
    assert not any(t.startswith("/ward2") for t in recorded)
    for name in AGENTS:
        log = (tmp_path / "ward2.logs" / f"{name}.log").read_text()
        assert "foreign=0" in log and f"[ward2.{name}.agent]" in log, log[-2000:]  # its logger: its node
