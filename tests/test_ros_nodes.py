"""The agent and simulator nodes in one process: rclpy executors, a Context and ROS_DOMAIN_ID per test."""

from __future__ import annotations

import math
from pathlib import Path
import subprocess
import sys

import time

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import PolygonStamped, PoseStamped, Twist
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from furniture_msgs.msg import AgentDescription, WardState
from visualization_msgs.msg import Marker, MarkerArray

from furniture_dsm.ros import convert as rc
from furniture_dsm.ros.agent_node import AgentNode
from furniture_dsm.ros.identity import publisher_gid
from furniture_dsm.ros.qos import COMMAND_QOS, LATCHED_QOS, STATE_QOS
from furniture_dsm.errors import ConfigError
from furniture_dsm.law import Circle, Rectangle
from furniture_sim.bag import read_bag
from furniture_sim.node.sim_node import SimNode

from ros_helpers import Describer, FakeWard, PeerOdometry, start_run

pytestmark = pytest.mark.ros

BED = dict(shape="rectangle", length=2.0, width=1.0, margin=0.9)


def _agent(ros, name, **params):
    params.setdefault("state_source", "/probe")  # the tests' stand-in simulator publishes the odometry
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(AgentNode(name, context=ros.context, parameter_overrides=overrides))


def _write_scenario(path, agents, **top):
    path.write_text(yaml.safe_dump(dict(dt=0.05, **{"max_steps": 400, **top}, agents=agents), sort_keys=False))
    return path


def test_lockstep_run_converges_records_and_stops(ros, repo_root, tmp_path):
    bag = tmp_path / "bag"
    sim, agents = start_run(ros, repo_root / "config/scenarios/three_beds.yaml", bag=bag)
    assert ros.spin_until(lambda: sim.done is not None, 60.0), sim.not_ready()
    assert sim.done == "converged"
    for name, agent in agents.items():
        assert agent.stats["answers"] == sim.run.rows, name  # each state answered exactly once
        assert agent.stats["errors"] == 0
        assert sim.run.stats[name].duplicates == 0
    sim.close()
    it = read_bag(bag)
    counts = {}
    for m in it:
        counts[m.topic] = counts.get(m.topic, 0) + 1
    assert it.report.finalized
    rows = sim.run.rows
    for name in agents:
        assert counts[f"/{name}/odom"] == rows
        assert counts[f"/{name}/cmd_vel"] == rows
        assert counts[f"/{name}/description"] == counts[f"/{name}/footprint"] == 1
    for topic in ("/clock", "/tf", "/ward/state"):
        assert counts[topic] == rows
    assert counts["/markers"] == -(-rows // sim.config.marker_every)  # every marker_every-th state
    assert counts["/scenario"] == counts["/params"] == 1


def test_lockstep_agent_restarted_mid_run_rejoins(ros, repo_root):
    """The simulator sends a state again when an agent has not answered it; the run stays exact."""
    from furniture_dsm.law import load_params
    from furniture_dsm.scenario import load_scenario
    from furniture_sim.simulator import simulate

    from ros_helpers import agent_overrides

    path = repo_root / "config/scenarios/three_beds.yaml"
    scenario = load_scenario(path)
    sim, agents = start_run(ros, path)
    assert ros.spin_until(lambda: sim.run.step_index >= 20, 60.0), sim.not_ready()
    ros.remove(agents["bed2"])
    assert not ros.spin_until(lambda: sim.done is not None, 0.5)
    ros.add(AgentNode("bed2", context=ros.context, parameter_overrides=agent_overrides(scenario, "bed2", True)))
    assert ros.spin_until(lambda: sim.done is not None, 60.0)
    assert sim.done == "converged"
    reference = simulate(scenario, load_params()).trajectory
    assert np.max(np.abs(sim.run.trajectory().pose - reference.pose)) <= 1e-9


def test_description_and_footprint_are_latched(ros):
    agent = _agent(ros, "bed1", **BED, priority=2.5, control_points=[0.5, 0.0, -0.5, 0.0])
    got = {}
    probe = ros.node("probe")  # subscribes after the agent published: transient local delivers
    probe.create_subscription(AgentDescription, "/bed1/description", lambda m: got.__setitem__("d", m), LATCHED_QOS)
    probe.create_subscription(PolygonStamped, "/bed1/footprint", lambda m: got.__setitem__("f", m), LATCHED_QOS)
    assert ros.spin_until(lambda: len(got) == 2, 10.0)
    footprint, priority, law, gid = rc.description_from_msg(got["d"], "bed1")
    assert footprint == agent.config.footprint and priority == 2.5 and law == agent.config.law
    # the publisher the agent drives with, as the graph knows it
    assert gid == agent.cmd_vel_gid and [bytes(i.endpoint_gid) for i in
                                         probe.get_publishers_info_by_topic("/bed1/cmd_vel")] == [gid]
    assert got["d"].protocol_version == AgentDescription.PROTOCOL_VERSION
    assert footprint.control_points == ((0.5, 0.0), (-0.5, 0.0))
    poly = got["f"]
    assert poly.header.frame_id == "bed1/base_link"
    xs = [p.x for p in poly.polygon.points]
    ys = [p.y for p in poly.polygon.points]
    assert (min(xs), max(xs), min(ys), max(ys)) == (-1.0, 1.0, -0.5, 0.5)


def test_agents_discover_each_other_and_notice_one_leaving(ros):
    a = _agent(ros, "alpha", **BED, discovery_period_s=0.1)
    b = _agent(ros, "beta", shape="circle", radius=0.3, margin=0.5, priority=3.0, discovery_period_s=0.1)
    assert ros.spin_until(lambda: "beta" in a.peers and a.peers.get("beta").footprint is not None, 10.0)
    assert ros.spin_until(lambda: "alpha" in b.peers and b.peers.get("alpha").footprint is not None, 10.0)
    assert a.peers.get("beta").priority == 3.0
    assert a.peers.get("beta").footprint.kind == "circle"
    c = _agent(ros, "gamma", **BED, discovery_period_s=0.1)  # appears at run time
    assert ros.spin_until(lambda: "gamma" in a.peers and "gamma" in b.peers, 10.0)
    ros.remove(b)
    assert ros.spin_until(lambda: "beta" not in a.peers and "beta" not in c.peers, 10.0)
    assert "gamma" in a.peers


def test_realtime_neighbours_cost_the_executor_nothing_and_a_new_priority_is_still_taken(ros):
    """Realtime: the neighbours' descriptions and the ward state are read from the inbox (ros/peers.py),
    so the agent's wait set does not grow with its neighbours (each entry costs every wake-up, see
    docs/scale.md), and no neighbour's odometry is subscribed at all (their states come in the ward
    state); a description republished with a new priority is taken within a discovery period."""
    a = _agent(ros, "alpha", **BED, discovery_period_s=0.1)
    before = (len(list(a.subscriptions)), len(list(a.waitables)))
    others = [ros.agent_node(f"n{k}") for k in range(3)]
    pubs = [Describer(n, f"n{k}") for k, n in enumerate(others)]
    odoms = [n.create_publisher(Odometry, f"/n{k}/odom", STATE_QOS) for k, n in enumerate(others)]
    for k, pub in enumerate(pubs):
        pub.publish(rc.description_msg(f"n{k}", Circle(0.3, 0.5), 1.0))
    assert ros.spin_until(lambda: all(a.peers.get(f"n{k}") is not None and a.peers.get(f"n{k}").footprint
                                      is not None for k in range(3)), 10.0)
    assert not ros.spin_until(lambda: any(o.get_subscription_count() > 0 for o in odoms), 1.0)  # not N x N
    assert (len(list(a.subscriptions)), len(list(a.waitables))) == before
    pubs[1].publish(rc.description_msg("n1", Circle(0.3, 0.5), 7.0))
    assert ros.spin_until(lambda: a.peers.get("n1").priority == 7.0, 5.0)


def test_a_body_is_avoided_while_the_ward_state_holds_it(ros):
    """Its agent process died, the ward state still holds it: it stays a neighbour; once the ward state
    no longer holds it either, it is dropped."""
    a = _agent(ros, "alpha", **BED, discovery_period_s=0.1)
    desc_node, ward = ros.agent_node("beta"), FakeWard(ros.node("probe"))
    desc = Describer(desc_node, "beta")
    desc.publish(rc.description_msg("beta", Circle(0.3, 0.5), 1.0))
    assert ros.spin_until(lambda: a.peers.get("beta") is not None and a.peers.get("beta").footprint is not None
                          and ward.get_subscription_count() > 0, 10.0)
    ward.publish(0, {"alpha": ([0.0, 0.0, 0.0], [0.0] * 3), "beta": ([3.0, 0.0, 0.0], [0.0] * 3)})
    assert ros.spin_until(lambda: a.peers.get("beta").pose is not None, 10.0)
    ros.remove(desc_node)
    assert not ros.spin_until(lambda: "beta" not in a.peers, 1.0)
    ward.publish(50_000_000, {"alpha": ([0.0, 0.0, 0.0], [0.0] * 3)})
    assert ros.spin_until(lambda: "beta" not in a.peers, 10.0)


def test_goal_topic_sets_the_goal_and_rejects_other_frames(ros):
    agent = _agent(ros, "bed1", **BED, goal=[1.0, 2.0, 0.0])
    probe = ros.node("probe")
    pub = probe.create_publisher(PoseStamped, "/bed1/goal", STATE_QOS)
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0, 10.0)
    pub.publish(rc.pose_stamped_msg([4.0, -1.0, 0.5]))
    assert ros.spin_until(lambda: np.allclose(agent.goal, [4.0, -1.0, 0.5]), 10.0)
    wrong = rc.pose_stamped_msg([9.0, 9.0, 0.0])
    wrong.header.frame_id = "odom"
    pub.publish(wrong)
    pub.publish(rc.pose_stamped_msg([5.0, 5.0, -1.0]))  # delivered in order, after the ignored one
    assert ros.spin_until(lambda: np.allclose(agent.goal, [5.0, 5.0, -1.0]), 10.0)


def test_cmd_vel_is_body_frame_finite_and_bounded(ros):
    """An agent deep inside a neighbour still commands finite speeds within the limits (REP 103)."""
    agent = _agent(ros, "bed1", **BED, goal=[0.0, 10.0, math.pi / 2], lockstep=True)
    _agent(ros, "bed2", **BED, goal=[50.0, 50.0, 0.0], lockstep=True)
    cmds = []
    probe = ros.node("probe")
    probe.create_subscription(Twist, "/bed1/cmd_vel", cmds.append, COMMAND_QOS)
    odom1 = probe.create_publisher(Odometry, "/bed1/odom", STATE_QOS)
    ward = FakeWard(probe)
    assert ros.spin_until(lambda: agent.peers.get("bed2") is not None and agent.peers.get("bed2").footprint
                          is not None and ward.get_subscription_count() >= 2, 10.0)
    # heading +y (yaw pi/2), goal straight ahead, the neighbour far behind (moving away from it is
    # never modulated): full speed along body +x
    ward.publish(0, {"bed2": ([0.0, -40.0, 0.0], [0.0, 0.0, 0.0])})
    odom1.publish(rc.odometry_msg("bed1", 0, [0.0, 0.0, math.pi / 2], [0.0, 0.0, 0.0]))
    assert ros.spin_until(lambda: len(cmds) == 1, 10.0)
    assert cmds[0].linear.x == pytest.approx(1.0)
    assert cmds[0].linear.y == pytest.approx(0.0, abs=1e-12)
    rng = np.random.default_rng(3)
    for k in range(1, 30):
        p2 = rng.uniform(-1.0, 1.0, 3)
        v2 = rng.uniform(-5.0, 5.0, 3)
        ward.publish(k, {"bed2": (p2, v2)})
        odom1.publish(rc.odometry_msg("bed1", k, rng.uniform(-1.0, 1.0, 3), [0.0, 0.0, 0.0]))
        assert ros.spin_until(lambda: len(cmds) == k + 1, 10.0)
    lim = agent.config.params.limits
    for c in cmds:
        v = np.array([c.linear.x, c.linear.y, c.angular.z])
        assert np.all(np.isfinite(v))
        assert math.hypot(v[0], v[1]) <= lim.max_linear_speed + 1e-12
        assert abs(v[2]) <= lim.max_angular_speed + 1e-12


def test_lockstep_agent_waits_for_every_neighbour_state(ros):
    agent = _agent(ros, "bed1", **BED, goal=[5.0, 0.0, 0.0], lockstep=True)
    _agent(ros, "bed2", **BED, lockstep=True)
    cmds = []
    probe = ros.node("probe")
    probe.create_subscription(Twist, "/bed1/cmd_vel", cmds.append, COMMAND_QOS)
    odom1 = probe.create_publisher(Odometry, "/bed1/odom", STATE_QOS)
    ward = FakeWard(probe)
    assert ros.spin_until(lambda: agent.peers.get("bed2") is not None and agent.peers.get("bed2").footprint
                          is not None and ward.get_subscription_count() >= 2, 10.0)
    odom1.publish(rc.odometry_msg("bed1", 7, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]))
    assert not ros.spin_until(lambda: len(cmds) > 0, 0.5)  # the ward state of stamp 7 (bed2's) is missing
    ward.publish(7, {"bed1": ([0.0, 0.0, 0.0], [0.0] * 3), "bed2": ([0.0, 5.0, 0.0], [0.0, 0.0, 0.0])})
    assert ros.spin_until(lambda: len(cmds) == 1, 10.0)
    odom1.publish(rc.odometry_msg("bed1", 7, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]))  # the same state again
    assert not ros.spin_until(lambda: len(cmds) > 1, 0.3)
    assert agent.stats["answers"] == 1


@pytest.mark.parametrize("params, field", [
    (dict(length=-1.0), "length"),
    (dict(shape="triangle"), "shape"),
    (dict(goal=[1.0, 2.0]), "goal"),
    (dict(control_points=[0.4, 0.0, -0.4]), "control_points"),
    (dict(priority=0.0), "priority"),
    (dict(rate=0.0), "rate"),
    (dict(law="rvo"), "law"),
    (dict(params_file="/no/such/params.yaml"), "params_file"),
])
def test_bad_parameter_is_rejected_with_its_field(ros, params, field):
    with pytest.raises(ConfigError) as err:
        _agent(ros, "bed1", **params)
    assert err.value.source == "parameter" and err.value.field == field


def test_parameter_updates_are_validated(ros):
    agent = _agent(ros, "bed1", **BED, goal=[1.0, 1.0, 0.0])
    bad = agent.set_parameters([Parameter("margin", value=-0.5)])[0]  # outside its ROS range
    assert not bad.successful and bad.reason == "Parameter margin out of range Min: 0.0, Max: inf, value: -0.5"
    bad = agent.set_parameters([Parameter("priority", value=0.0)])[0]  # open bound: the node's own check
    assert not bad.successful and bad.reason == "parameter: priority: must be > 0, got 0.0"
    assert agent.config.footprint.margin == 0.9
    desc = agent.describe_parameter("margin")
    assert desc.floating_point_range[0].from_value == 0.0 and "[m]" in desc.description
    assert agent.describe_parameter("name").read_only and not desc.read_only
    ok = agent.set_parameters([Parameter("goal", value=[3.0, 2.0, 1.0]), Parameter("margin", value=0.5)])
    assert all(r.successful for r in ok)
    assert agent.config.footprint.margin == 0.5
    assert np.allclose(agent.goal, [3.0, 2.0, 1.0])
    for read_only in (Parameter("name", value="other"), Parameter("lockstep", value=True)):
        assert not agent.set_parameters([read_only])[0].successful
    assert agent.set_parameters([Parameter("rate", value=50), Parameter("discovery_period_s", value=0.2)])[0].successful
    assert agent.config.rate_hz == 50.0 and agent.responder.period_s == 0.02
    assert agent.set_parameters([Parameter("max_latency_s", value=0.5)])[0].successful
    assert agent.config.max_latency_s == 0.5 and agent.sent.keep_ns == int((0.5 + 0.02) * 1e9)
    assert not agent.set_parameters([Parameter("max_latency_s", value=0.0)])[0].successful


def test_name_defaults_to_the_node_namespace(ros):
    agent = ros.add(AgentNode(context=ros.context, cli_args=["--ros-args", "-r", "__ns:=/bed7"]))
    assert agent.agent_name == "bed7" and agent.get_fully_qualified_name() == "/bed7/agent"
    got = []
    probe = ros.node("probe")  # what another node sees: the description of bed7, under /bed7
    probe.create_subscription(AgentDescription, "/bed7/description", got.append, LATCHED_QOS)
    assert ros.spin_until(lambda: got and probe.count_publishers("/bed7/cmd_vel") == 1
                          and probe.count_subscribers("/bed7/odom") == 1 and probe.count_subscribers("/bed7/goal") == 1,
                          10.0)
    assert got[0].header.frame_id == "bed7/base_link"
    assert {(i.node_namespace, i.node_name) for i in probe.get_publishers_info_by_topic("/bed7/cmd_vel")} == {
        ("/bed7", "agent")}


def test_agent_node_exits_2_with_one_line_for_a_bad_parameter(ros_domain):
    res = subprocess.run([sys.executable, "-m", "furniture_dsm.ros.agent_node", "--ros-args", "-p", "name:=bed1",
                          "-p", "width:=0"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == ["error: parameter: width: must be > 0, got 0"]


@pytest.mark.parametrize("module, args", [("furniture_dsm.ros.agent_node", ["-p", "name:=bed1", "-p", "lenght:=3"]),
                                          ("furniture_sim.node.sim_node", ["-p", "scenario:=three_beds", "-p",
                                                                           "timout_s:=5"])])
def test_a_misspelt_parameter_is_an_error_not_a_default(ros_domain, module, args):
    """-p lenght:=3 left the default length in silence (issue 22): now one line and exit 2."""
    res = subprocess.run([sys.executable, "-m", module, "--ros-args", *args], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2, res.stderr
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith(f"error: parameter: {args[-1].split(':=')[0]}: unknown parameter (expected one of ")


def test_sim_node_exits_2_with_one_line_for_a_bad_scenario(ros_domain, tmp_path):
    bad = _write_scenario(tmp_path / "bad.yaml", [dict(name="b1", **{**BED, "length": -2.0}, start=[0, 0, 0])])
    res = subprocess.run([sys.executable, "-m", "furniture_sim.node.sim_node", "--ros-args", "-p", f"scenario:={bad}"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [f"error: {bad}: agents[0].length: must be > 0, got -2.0"]


def test_sim_publishes_uncontrolled_bodies_and_markers(ros, tmp_path):
    scenario = _write_scenario(tmp_path / "s.yaml", [
        dict(name="bed1", **BED, start=[0.0, 0.0, 0.0], goal=[0.05, 0.0, 0.0]),
        dict(name="nurse", shape="circle", radius=0.3, margin=0.4, start=[0.0, 4.0, 0.0], controlled=False,
             path=[[0.0, 4.0, 0.0], [2.0, 4.0, 2.0]]),
    ])
    markers = []
    probe = ros.node("probe")
    probe.create_subscription(MarkerArray, "/markers", markers.append, STATE_QOS)
    sim, agents = start_run(ros, scenario, extra=[Parameter("exit_on_done", value=False)])
    assert ros.spin_until(lambda: agents["bed1"].peers.get("nurse") is not None
                          and agents["bed1"].peers.get("nurse").pose is not None, 20.0)
    nurse = agents["bed1"].peers.get("nurse")
    assert nurse.footprint.kind == "circle" and nurse.footprint.margin == 0.4
    assert ros.spin_until(lambda: len(markers) > 0 and sim.done is not None, 20.0)
    m = markers[-1].markers
    assert [x.type for x in m] == [Marker.LINE_STRIP, Marker.LINE_STRIP, Marker.LINE_STRIP, Marker.TEXT_VIEW_FACING,
                                   Marker.LINE_STRIP] * 2
    assert {x.header.frame_id for x in m} == {"map"}
    assert [x.text for x in m if x.type == Marker.TEXT_VIEW_FACING] == ["bed1", "nurse"]
    assert m[7].action == Marker.DELETE  # no goal drawn for an uncontrolled body


def test_realtime_command_older_than_timeout_counts_as_zero(ros, tmp_path):
    scenario = _write_scenario(tmp_path / "s.yaml", [dict(name="bed1", **BED, start=[0.0, 0.0, 0.0],
                                                          goal=[10.0, 0.0, 0.0])])
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[
        Parameter("scenario", value=str(scenario)), Parameter("mode", value="realtime"),
        Parameter("cmd_timeout_s", value=0.2), Parameter("startup_timeout_s", value=20.0),
        Parameter("max_linear_acceleration", value=0.0)]))  # the command applies at once
    probe = ros.node("bed1_fake")  # stands in for the agent: one command, then silence
    desc = Describer(probe, "bed1")
    cmd = probe.create_publisher(Twist, "/bed1/cmd_vel", COMMAND_QOS)
    desc.publish(rc.description_msg("bed1", sim.config.scenario.agent("bed1").footprint, 1.0,
                                    cmd_vel_gid=publisher_gid(cmd)))
    odoms = []
    probe.create_subscription(Odometry, "/bed1/odom", lambda m: odoms.append(rc.odometry_state(m)), STATE_QOS)
    probe.create_subscription(WardState, "/ward/state", lambda m: None, STATE_QOS)
    assert ros.spin_until(lambda: sim.started_s is not None, 20.0), sim.not_ready()
    cmd.publish(rc.twist_msg([0.5, 0.0, 0.0]))
    assert ros.spin_until(lambda: any(o[2][0] == pytest.approx(0.5) for o in odoms), 5.0)
    t_moving = next(o[0] for o in odoms if o[2][0] == pytest.approx(0.5))
    assert ros.spin_until(lambda: odoms[-1][0] > t_moving + 0.6e9, 5.0)
    assert np.all(odoms[-1][2] == 0.0)  # the stale command was dropped
    assert sim.run.stats["bed1"].missed > 0


def test_realtime_steps_apply_the_commands_that_arrived_before_them(ros, tmp_path):
    """A command waiting in the simulator's queue when a step comes is taken before the step, not after
    the executor gets to it (a late simulator stepped several times on old commands: docs/scale.md)."""
    scenario = _write_scenario(tmp_path / "s.yaml", [dict(name="bed1", **BED, start=[0.0, 0.0, 0.0],
                                                          goal=[10.0, 0.0, 0.0])])
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[
        Parameter("scenario", value=str(scenario)), Parameter("mode", value="realtime"),
        Parameter("startup_timeout_s", value=20.0)]))
    probe = ros.node("bed1_fake")
    desc = Describer(probe, "bed1")
    cmd = probe.create_publisher(Twist, "/bed1/cmd_vel", COMMAND_QOS)
    desc.publish(rc.description_msg("bed1", sim.config.scenario.agent("bed1").footprint, 1.0,
                                    cmd_vel_gid=publisher_gid(cmd)))
    probe.create_subscription(Odometry, "/bed1/odom", lambda m: None, STATE_QOS)
    probe.create_subscription(WardState, "/ward/state", lambda m: None, STATE_QOS)
    assert ros.spin_until(lambda: sim.started_s is not None, 20.0), sim.not_ready()
    assert ros.spin_until(lambda: cmd.get_subscription_count() > 0, 10.0)
    commands = sim.run.stats["bed1"].commands
    cmd.publish(rc.twist_msg([0.4, 0.0, 0.1]))
    time.sleep(0.5)  # delivered to the simulator's subscription while nobody spins
    assert sim._take_commands() == 1 and sim.run.stats["bed1"].commands == commands + 1
    np.testing.assert_array_equal(sim.run._cmd["bed1"][0], [0.4, 0.0, 0.1])
    assert sim._take_commands() == 0


def test_sim_node_finds_a_scenario_by_name(ros, repo_root):
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[Parameter("scenario", value="three_beds")]))
    assert Path(sim.config.scenario_path).resolve() == repo_root / "config" / "scenarios" / "three_beds.yaml"
    assert sim.config.scenario.names == ["bed1", "bed2", "bed3"]
    with pytest.raises(ConfigError) as err:
        SimNode(context=ros.context, parameter_overrides=[Parameter("scenario", value="no_such_room")])
    assert (err.value.source, err.value.field) == ("parameter", "scenario")
    assert "'no_such_room': no such file, and no scenario of that name (known: " in err.value.problem
    assert "three_beds" in err.value.problem and "ward" in err.value.problem


# -- a clock that goes back, a lost answer (issue 13) ------------------------------------------------


def _fake_world(ros, agent, peer="bed2"):
    """A probe standing in for a simulator: bed1's odometry, a neighbour's state (its ward state), bed1's
    commands."""
    probe = ros.node("probe")
    desc = Describer(probe, peer)
    desc.publish(rc.description_msg(peer, Circle(0.3, 0.5), 1.0))
    odom1 = probe.create_publisher(Odometry, "/bed1/odom", STATE_QOS)
    odom2 = PeerOdometry(FakeWard(probe))
    cmds = []
    probe.create_subscription(Twist, "/bed1/cmd_vel", cmds.append, COMMAND_QOS)
    assert ros.spin_until(lambda: agent.peers.get(peer) is not None and agent.peers.get(peer).footprint is not None
                          and odom2.get_subscription_count() >= 1 and odom1.get_subscription_count() >= 1, 10.0)
    return odom1, odom2, cmds


def test_a_clock_that_goes_back_starts_the_agent_over(ros):
    """A reset /clock (the same publisher, stamps back to 0): the agent says so, forgets the old run's
    answers and neighbour states, and answers the new run; before, every state stamped at or before its
    last answer was dropped for good."""
    agent = _agent(ros, "bed1", **BED, goal=[5.0, 0.0, 0.0], lockstep=True, discovery_period_s=0.1)
    odom1, odom2, cmds = _fake_world(ros, agent)
    for k in range(10):
        odom2.publish(rc.odometry_msg("bed2", k * 50_000_000, [0.0, 4.0, 0.0], [0.0] * 3))
        odom1.publish(rc.odometry_msg("bed1", k * 50_000_000, [0.05 * k, 0.0, 0.0], [0.0] * 3))
        assert ros.spin_until(lambda k=k: len(cmds) == k + 1, 10.0)
    odom2.publish(rc.odometry_msg("bed2", 0, [0.0, -4.0, 0.0], [0.0] * 3))  # the new run's state 0
    odom1.publish(rc.odometry_msg("bed1", 0, [1.0, 0.0, 0.0], [0.0] * 3))
    assert ros.spin_until(lambda: len(cmds) == 11, 10.0), agent.stats
    assert agent.stats["restarts"] == 1 and agent.stats["answers"] == 11
    assert agent.peers.get("bed2").stamp_ns == 0 and agent.peers.get("bed2").pose[1] == -4.0
    assert agent.last_decision.neighbours == ("bed2",)
    odom2.publish(rc.odometry_msg("bed2", 50_000_000, [0.0, -4.0, 0.0], [0.0] * 3))
    odom1.publish(rc.odometry_msg("bed1", 50_000_000, [1.05, 0.0, 0.0], [0.0] * 3))
    assert ros.spin_until(lambda: len(cmds) == 12, 10.0)  # and goes on with it


def test_lockstep_answer_lost_before_the_simulator_matched_is_sent_again(ros, tmp_path):
    """cmd_vel is volatile: an answer sent before the simulator's subscription matched is lost to it. The
    simulator republishes a state nobody answered; the agent, seeing the state it answered again while a
    new subscriber matched since, sends the same answer again, and the run goes on."""
    scenario = _write_scenario(tmp_path / "s.yaml", [dict(name="bed1", **BED, start=[0.0, 0.0, 0.0],
                                                          goal=[0.5, 0.0, 0.0])])
    agent = _agent(ros, "bed1", **BED, state_source="/furniture_sim", goal=[0.5, 0.0, 0.0], lockstep=True)
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[
        Parameter("scenario", value=str(scenario)), Parameter("mode", value="lockstep")]))
    sim._cmd_subs["bed1"].destroy()  # no reader yet when state 0 goes out and is answered
    sim.gate._cmd_publishers = lambda n: sim.graph.count_publishers("/bed1/cmd_vel")
    assert ros.spin_until(lambda: sim.started_s is not None and agent.stats["answers"] == 1, 20.0), sim.not_ready()
    assert not ros.spin_until(lambda: sim.run.step_index > 0, 0.5)  # the answer was lost
    sim.subscribe_commands("bed1")  # the reader matches late
    assert ros.spin_until(lambda: sim.done is not None, 30.0), (sim.run.step_index, agent.stats)
    assert sim.done == "converged" and agent.stats["resent"] == 1, agent.stats
    assert agent.stats["repeated"] >= 1 and sim.run.stats["bed1"].duplicates == 0



@pytest.mark.long
def test_a_stock_teleop_node_matches_and_drives_only_when_allowed(ros, tmp_path):
    """cmd_vel by ROS convention: a stock Twist publisher with rclpy's default QoS (outside processes)
    matches the simulator. Only the bed's agent and the operators named in allow_teleop drive it: the
    operator's commands replace the agent's while they come; an intruder's 5 m/s at 100 Hz are ignored,
    counted and named."""
    from ros_helpers import OutsideNode

    scenario = _write_scenario(tmp_path / "s.yaml", [dict(name="bed1", **BED, start=[0.0, 0.0, 0.0],
                                                          goal=[8.0, 0.0, 0.0])], max_steps=100000)
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[
        Parameter("scenario", value=str(scenario)), Parameter("mode", value="realtime"),
        Parameter("allow_teleop", value="/teleop"), Parameter("exit_on_done", value=False)]))
    _agent(ros, "bed1", **BED, state_source="/furniture_sim", goal=[8.0, 0.0, 0.0])
    with OutsideNode("twist", "--node", "intruder", "--vx", 5.0, "--hz", 100, "--seconds", 60):
        assert ros.spin_until(lambda: sim.started_s is not None and sim.run.sim.pose[0, 0] > 0.5, 30.0)
        with OutsideNode("twist", "--node", "teleop", "--vx", -0.4, "--hz", 20, "--seconds", 60):
            # the stock publishers match the simulator's subscription: agent, intruder, teleop
            assert ros.spin_until(lambda: sim._cmd_subs["bed1"].get_publisher_count() == 3, 20.0)
            assert ros.spin_until(lambda: sim.run.stats["bed1"].operator > 20, 20.0)
            x_operated = sim.run.sim.pose[0, 0]
            assert ros.spin_until(lambda: sim.run.sim.pose[0, 0] < x_operated - 0.2, 10.0)  # backwards, as told
            # the graph policed with both present: the intruder is foreign, the allowed operator is not (INFO)
            assert ros.spin_until(lambda: "/intruder" in sim.foreign_publishers.get("/bed1/cmd_vel", ())
                                  and "/teleop" in sim._operators_said.get("/bed1/cmd_vel", ()), 10.0)
            assert "/teleop" not in sim.foreign_publishers["/bed1/cmd_vel"]
        assert ros.spin_until(lambda: sim.run.sim.pose[0, 0] > x_operated, 20.0)  # the agent drives again
        # a loaded machine may start the intruder late: wait for its count while it still publishes
        assert ros.spin_until(lambda: sim.ignored_commands["/bed1/cmd_vel"].get("/intruder", 0) > 100, 20.0)
    speeds = np.hypot(*sim.run.trajectory().twist[:, 0, :2].T)
    assert speeds.max() <= sim.config.params.limits.max_linear_speed + 1e-9  # 5 m/s never applied
    st = sim.run.stats["bed1"]
    ignored = sim.ignored_commands["/bed1/cmd_vel"]
    assert st.ignored > 100 and ignored["/intruder"] > 100
    # the operator's first commands, before the graph knew its node's name, were not obeyed either (a
    # publisher is obeyed as an operator only once it is known to be one): at most its first second's
    assert set(ignored) <= {"/intruder", "/teleop"} and ignored.get("/teleop", 0) <= 20
    assert sim.timing()["agents"]["bed1"]["operator"] == st.operator


@pytest.mark.long
def test_shared_control_the_operator_steers_and_the_law_keeps_the_margins(ros, tmp_path):
    """Shared control (agent parameter ``operators``): an outside teleop node publishes 0.5 m/s ahead on
    /bed1/operator/cmd_vel, straight at bed2 resting 2 m ahead (raw, 8 s of it would drive bed1 4 m, through
    bed2). bed1 goes the operator's way (slowed by the modulation, about 0.2 m/s head-on), not its goal's (behind
    it), and the law keeps every control point out of bed2's margin; an intruder on the same topic is ignored
    and counted; once the operator is silent, bed1 heads for its goal again."""
    from ros_helpers import OutsideNode
    from furniture_sim.metrics import compute_metrics

    scenario = _write_scenario(tmp_path / "s.yaml", [
        dict(name="bed1", **BED, start=[0.0, 0.0, 0.0], goal=[-6.0, 0.0, 0.0]),
        dict(name="bed2", **BED, start=[4.0, 0.0, 0.0], goal=[4.0, 0.0, 0.0])], max_steps=100000)
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[
        Parameter("scenario", value=str(scenario)), Parameter("mode", value="realtime"),
        Parameter("exit_on_done", value=False)]))
    bed1 = _agent(ros, "bed1", **BED, state_source="/furniture_sim", goal=[-6.0, 0.0, 0.0], operators="/teleop")
    _agent(ros, "bed2", **BED, state_source="/furniture_sim", goal=[4.0, 0.0, 0.0])
    with OutsideNode("twist", "--node", "teleop", "--topic", "/bed1/operator/cmd_vel", "--vx", 0.5, "--hz", 20,
                     "--seconds", 8), \
            OutsideNode("twist", "--node", "intruder", "--topic", "/bed1/operator/cmd_vel", "--vx", -1.0, "--hz", 20,
                        "--seconds", 8):
        assert ros.spin_until(lambda: sim.started_s is not None and bed1.operator.node == "/teleop", 30.0), \
            sim.not_ready()
        x_start = sim.run.sim.pose[0, 0]
        assert ros.spin_until(lambda: sim.run.sim.pose[0, 0] > x_start + 0.5, 10.0)  # the operator's way
        assert ros.spin_until(lambda: not bed1.operator.steering(bed1._now_s()), 15.0)
        x_far = sim.run.sim.pose[0, 0]
    assert ros.spin_until(lambda: sim.run.sim.pose[0, 0] < x_far - 0.3, 20.0)  # its goal again
    m = compute_metrics(sim.run.trajectory(), sim.config.params)
    assert m.min_clearance > 0.0 and not m.virtual_collision, (m.min_clearance, m.min_gamma)
    assert bed1.stats["operator_commands"] > 50
    assert bed1.stats["foreign"].get("/bed1/operator/cmd_vel", 0) > 20  # the intruder's: ignored
    # the operator never drove the bed itself: the simulator obeyed bed1's agent alone
    assert sim.run.stats["bed1"].operator == 0 and not sim.ignored_commands.get("/bed1/cmd_vel")


def test_an_agent_takes_a_neighbours_description_from_its_agent_not_from_a_stranger(ros):
    """A stranger describes bed2 (a small circle with priority 1000) before bed2's agent is up: bed1 does
    not take it (an unverified publisher: bed2 stays undescribed, and bed1's first answer waits), then
    takes bed2's own (its node /bed2/agent, announcing a cmd_vel publisher of its own) at once; the
    stranger's are then ignored and counted. Before, bed1 took the stranger's for want of another, and
    drove around a spoofed circle until the graph named bed2's node (a CI run: bed1's path 11.6 m, not 8.9)."""
    bed1 = _agent(ros, "bed1", **BED, discovery_period_s=0.1)
    stranger = ros.node("stranger")
    # where the graph shows bed2, and where the agents read descriptions
    shown = stranger.create_publisher(AgentDescription, "/bed2/description", LATCHED_QOS)
    spoof = stranger.create_publisher(AgentDescription, rc.WARD_DESCRIPTIONS_TOPIC, LATCHED_QOS)
    for pub in (shown, spoof):
        pub.publish(rc.description_msg("bed2", Circle(0.1, 0.0), 1000.0))
    assert ros.spin_until(lambda: bed1.stats["unverified"] >= 5, 10.0)  # heard, settled again and again
    assert bed1.peers.get("bed2") is None or bed1.peers.get("bed2").footprint is None
    # bed2 in the ward state, undescribed: bed1's first answer waits for its description
    probe, cmds = ros.node("probe"), []
    ward, odom1 = FakeWard(probe), probe.create_publisher(Odometry, "/bed1/odom", STATE_QOS)
    probe.create_subscription(Twist, "/bed1/cmd_vel", cmds.append, COMMAND_QOS)
    assert ros.spin_until(lambda: ward.get_subscription_count() > 0 and odom1.get_subscription_count() > 0, 10.0)
    ward.publish(0, {"bed1": ([0.0, 0.0, 0.0], [0.0] * 3), "bed2": ([3.0, 0.0, 0.0], [0.0] * 3)})
    odom1.publish(rc.odometry_msg("bed1", 0, [0.0, 0.0, 0.0], [0.0] * 3))
    ros.spin_until(lambda: False, 0.5)
    assert all(c.linear.x == c.linear.y == c.angular.z == 0.0 for c in cmds)  # waited, or a forced stop
    _agent(ros, "bed2", **BED, priority=2.0, discovery_period_s=0.1)
    assert ros.spin_until(lambda: bed1.peers.get("bed2").footprint == Rectangle(2.0, 1.0, 0.9), 10.0)
    assert bed1.peers.get("bed2").priority == 2.0
    for _ in range(3):
        spoof.publish(rc.description_msg("bed2", Circle(0.1, 0.0), 1000.0))
    assert ros.spin_until(lambda: bed1.stats["foreign"].get("/ward/descriptions[bed2]", 0) >= 3, 10.0)
    assert bed1.peers.get("bed2").priority == 2.0 and bed1.peers.get("bed2").footprint.kind == "rectangle"
