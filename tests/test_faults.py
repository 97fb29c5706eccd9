"""Fault injection: bad input, stale data, dead processes, crash-safe logs, misuse (docs/reliability.md).

Each test injects one fault into a running system and checks what the table in
docs/reliability.md promises. Nodes run in this process (one rclpy Context per test) or as OS
processes (``NodeProcess``) when the fault is the death of a process; every test has a
ROS_DOMAIN_ID of its own and localhost-only discovery (the ``ros_domain`` fixture). Nothing here
is skipped: a missing dependency is an error, not a skip.
"""

from __future__ import annotations

import math
import os
import re
import signal
import struct
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import PoseStamped, Twist
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import NonSeekingReader, make_reader
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from furniture_msgs.msg import AgentDescription
from diagnostic_msgs.msg import DiagnosticArray

from furniture_dsm.ros import convert as rc
from furniture_dsm.ros.agent_node import AgentNode
from furniture_dsm.health import ERROR
from furniture_dsm.ros.diagnostics import health_from_status
from furniture_dsm.ros.qos import COMMAND_QOS, DIAGNOSTICS_QOS, LATCHED_QOS, STATE_QOS
from furniture_dsm.errors import ConfigError
from furniture_dsm.law import Rectangle
from furniture_dsm.law import load_params
from furniture_sim.bag import read_bag, recorded_topics
from furniture_sim.metrics import compute_metrics
from furniture_sim.replay import main as replay_main
from furniture_sim.replay import trajectory_and_report
from furniture_dsm.scenario import load_scenario
from furniture_sim.node.sim_node import SimNode

from ros_helpers import (NodeProcess, RosHarness, agent_overrides, agent_process, plan_agents, processes_mentioning,
                         start_run)

pytestmark = [pytest.mark.ros]

BED = dict(shape="rectangle", length=2.0, width=1.0, margin=0.9)
NS = 1_000_000_000
#: The bag loses at most this much of a run when its recorder is killed (the issue's bound).
MAX_LOSS_S = 1.0


def _agent(ros, name, **params):
    params.setdefault("state_source", "/probe")  # the tests' stand-in simulator publishes the odometry
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(AgentNode(name, context=ros.context, parameter_overrides=overrides))


def _bounded(twist, limits) -> bool:
    v = np.array([twist.linear.x, twist.linear.y, twist.angular.z])
    return bool(np.all(np.isfinite(v)) and math.hypot(v[0], v[1]) <= limits.max_linear_speed + 1e-12
                and abs(v[2]) <= limits.max_angular_speed + 1e-12)


def _zero(twist) -> bool:
    return twist.linear.x == twist.linear.y == twist.angular.z == 0.0


class Probe:
    """A probe node: the latest odometry of given agents, every cmd_vel of given agents, /clock."""

    def __init__(self, ros: RosHarness, odom=(), cmd=(), clock=False):
        self.node = ros.node("probe")
        self.odom: dict[str, tuple] = {}
        self.odom_log: dict[str, list] = {n: [] for n in odom}
        self.cmds: dict[str, list] = {n: [] for n in cmd}
        self.clock_ns = -1
        for n in odom:
            self.node.create_subscription(Odometry, f"/{n}/odom", lambda m, n=n: self._on_odom(n, m), STATE_QOS)
        for n in cmd:
            self.node.create_subscription(Twist, f"/{n}/cmd_vel",
                                          lambda m, n=n: self.cmds[n].append((time.monotonic(), m)), COMMAND_QOS)
        if clock:
            self.node.create_subscription(Clock, "/clock", self._on_clock, STATE_QOS)

    def heard(self) -> bool:
        """Every followed agent was heard from at least once: the probe's subscriptions are matched.

        Discovery between processes takes seconds and is per endpoint; a fault injected before the
        probe matched an agent's publisher goes unseen (a depth-1 or volatile reader cannot catch
        up on what an exited process published). Wait for this before injecting a fault.
        """
        return all(self.odom_log[n] for n in self.odom_log) and all(self.cmds[n] for n in self.cmds)

    def _on_odom(self, name, msg):
        state = rc.odometry_state(msg)
        self.odom[name] = state
        self.odom_log[name].append(state)

    def _on_clock(self, msg):
        self.clock_ns = max(self.clock_ns, rc.stamp_to_ns(msg.clock))


def _converged(pose, goal, params) -> bool:
    from furniture_dsm.law import heading_error

    c = params.convergence
    return (math.hypot(pose[0] - goal[0], pose[1] - goal[1]) <= c.position_tolerance
            and abs(heading_error(pose[2], goal[2], True)) <= c.yaw_tolerance)


def _mcap_prefix(mcap_path: Path) -> list:
    """``(topic, log_time_ns)`` of every message the mcap library reads from a possibly killed file."""
    out = []
    with mcap_path.open("rb") as stream:
        reader = NonSeekingReader(stream)
        try:
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                out.append((channel.topic, message.log_time))
        except (EndOfFile, McapError, struct.error):
            pass  # the unfinished chunk cut by the kill
    return out


# -- 1. configuration ----------------------------------------------------------------------------------


@pytest.mark.parametrize("params, field", [
    (dict(max_linear_acceleration=-3.0), "max_linear_acceleration"),
    (dict(cmd_timeout_s=0.0), "cmd_timeout_s"),
    (dict(mode="fast"), "mode"),
    (dict(timeout_s=float("nan")), "timeout_s"),
    (dict(params_file="/no/such/params.yaml"), "params_file"),
])
def test_bad_sim_parameter_is_rejected_and_nothing_is_written(ros, three_beds, tmp_path, params, field):
    bag = tmp_path / "bag"
    overrides = [Parameter("scenario", value=str(three_beds)), Parameter("bag", value=str(bag)),
                 Parameter("trajectory_file", value=str(tmp_path / "t.npz"))]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    with pytest.raises(ConfigError) as err:
        SimNode(context=ros.context, parameter_overrides=overrides)
    assert (err.value.source, err.value.field) == ("parameter", field)
    if field == "params_file":  # the file's own problem follows the parameter's name
        assert err.value.problem == "/no/such/params.yaml: cannot read file (No such file or directory)"
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no bag, no trajectory


def test_sim_node_process_exits_2_with_one_line_and_writes_nothing(ros_domain, three_beds, tmp_path):
    bag = tmp_path / "bag"
    res = subprocess.run([os.sys.executable, "-m", "furniture_sim.node.sim_node", "--ros-args", "-p",
                          f"scenario:={three_beds}", "-p", f"bag:={bag}", "-p", "max_angular_acceleration:=-2.0"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        "error: parameter: max_angular_acceleration: must be >= 0 (0: no limit) or -1 (the mode's default), "
        "got -2.0"]
    assert not bag.exists()


def test_run_scenario_bad_params_file_exits_2_and_writes_nothing(repo_root, three_beds, tmp_path):
    bad = tmp_path / "params.yaml"
    bad.write_text("limits:\n  max_linear_speed: -1.0\n")
    res = subprocess.run(["bash", str(repo_root / "scripts/run_scenario.sh"), str(three_beds), "--params", str(bad),
                          "--bag", str(tmp_path / "run")], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {bad}: limits.max_linear_speed: must be > 0"), lines
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.yaml"]


# -- 2. bad messages --------------------------------------------------------------------------------------


def _bed1_and_bed2(probe):
    """The probe's publishers of /bed1/odom, bed2's state (in the ward state) and bed2's description (on
    /bed2/description, where the graph shows bed2, and on /ward/descriptions, where the agents read it: the
    one returned), bed2 described as a 2 m x 1 m bed of priority 1."""
    from ros_helpers import FakeWard, PeerOdometry

    odom1 = probe.node.create_publisher(Odometry, "/bed1/odom", STATE_QOS)
    odom2 = PeerOdometry(FakeWard(probe.node))
    own = probe.node.create_publisher(AgentDescription, "/bed2/description", LATCHED_QOS)
    desc2 = probe.node.create_publisher(AgentDescription, rc.WARD_DESCRIPTIONS_TOPIC, LATCHED_QOS)
    for pub in (own, desc2):
        pub.publish(rc.description_msg("bed2", Rectangle(2.0, 1.0, 0.9), 1.0))
    probe.keep = getattr(probe, "keep", []) + [own]
    return odom1, odom2, desc2


def test_bad_messages_are_dropped_and_commands_stay_finite_and_bounded(ros):
    agent = _agent(ros, "bed1", **BED, goal=[6.0, 0.0, 0.0], discovery_period_s=0.1)
    limits = agent.config.params.limits
    probe = Probe(ros, cmd=["bed1"])
    odom1, odom2, desc2 = _bed1_and_bed2(probe)
    assert ros.spin_until(lambda: agent.peers.get("bed2") is not None and agent.peers.get("bed2").footprint
                          is not None and odom2.get_subscription_count() > 0 and odom1.get_subscription_count() > 0)
    stamp = [0]

    def step(own=None, peer=None) -> int:
        """Publish bed2's then bed1's state of the next stamp (0.1 s apart: never decimated)."""
        stamp[0] += 100_000_000
        odom2.publish(peer if peer is not None else rc.odometry_msg("bed2", stamp[0], [3.0, 3.0, 0.0], [0.0] * 3))
        n = len(probe.cmds["bed1"])
        odom1.publish(own if own is not None else rc.odometry_msg("bed1", stamp[0], [0.0, 0.0, 0.0], [0.0] * 3))
        return n

    n = step()
    assert ros.spin_until(lambda: len(probe.cmds["bed1"]) > n, 10.0)

    def bad_own(**change):
        msg = rc.odometry_msg("bed1", stamp[0] + 100_000_000, [0.0, 0.0, 0.0], [0.0] * 3)
        for path, value in change.items():
            obj = msg
            *parents, leaf = path.split("__")
            for p in parents:
                obj = getattr(obj, p)
            setattr(obj, leaf, value)
        return msg

    bad_odometry = {
        "pose": [dict(pose__pose__position__x=float("nan")), dict(pose__pose__orientation__z=float("inf"))],
        "twist": [dict(twist__twist__linear__x=float("inf"))],
        "pose.position": [dict(pose__pose__position__y=-1e12)],
        "twist.linear": [dict(twist__twist__linear__x=1e6)],
        "pose.orientation": [dict(pose__pose__orientation__w=0.0)],
        "header.frame_id": [dict(header__frame_id="odom")],
        "child_frame_id": [dict(child_frame_id="bed9/base_link")],
    }
    answers = agent.stats["answers"]
    for field, changes in bad_odometry.items():
        for change in changes:
            n = step(own=bad_own(**change))
            key = f"/bed1/odom: {field}"
            assert ros.spin_until(lambda key=key: agent.stats["rejected"].get(key, 0) >= 1, 10.0), (key, agent.stats)
    assert agent.stats["answers"] == answers  # none of them was answered
    for _ in range(3):  # the same fault again: counted, warned once per WARNING_PERIOD_S
        step(own=bad_own(pose__pose__position__x=float("nan")))
    assert ros.spin_until(lambda: agent.stats["rejected"]["/bed1/odom: pose"] == 5, 10.0)

    # a neighbour's bad odometry: dropped, its last good state kept
    before = agent.peers.get("bed2").pose.copy()
    bad_peer = rc.odometry_msg("bed2", stamp[0] + 100_000_000, [float("nan"), 0.0, 0.0], [0.0] * 3)
    n = step(peer=bad_peer)
    assert ros.spin_until(lambda: agent.stats["rejected"].get("/ward/state: bed2.position", 0) == 1, 10.0)
    np.testing.assert_array_equal(agent.peers.get("bed2").pose, before)

    # descriptions of another protocol version, frame or shape, bad dimensions, another footprint: dropped;
    # another priority: accepted
    def bad_description(**change):
        msg = rc.description_msg("bed2", Rectangle(2.0, 1.0, 0.9), 1.0)
        for key, value in change.items():
            setattr(msg, key, value)
        return msg

    nameless = bad_description()
    nameless.header.frame_id = "base_link"  # whose? (the shared topic names the body by its frame)
    for msg, key in ((bad_description(protocol_version=rc.PROTOCOL_VERSION + 1),
                      "/ward/descriptions[bed2]: protocol_version"),
                     (bad_description(dimensions=[-2.0, 1.0]), "/ward/descriptions[bed2]: length"),
                     (nameless, "/ward/descriptions: header.frame_id"),
                     (bad_description(shape="hexagon"), "/ward/descriptions[bed2]: shape"),
                     (rc.description_msg("bed2", Rectangle(3.0, 1.0, 0.9), 1.0),
                      "/ward/descriptions[bed2]: footprint")):
        count = agent.stats["rejected"].get(key, 0)
        desc2.publish(msg)
        assert ros.spin_until(lambda key=key, count=count: agent.stats["rejected"].get(key, 0) > count, 10.0), key
    assert agent.peers.get("bed2").footprint == Rectangle(2.0, 1.0, 0.9)
    desc2.publish(rc.description_msg("bed2", Rectangle(2.0, 1.0, 0.9), 7.5))
    assert ros.spin_until(lambda: agent.peers.get("bed2").priority == 7.5, 10.0)

    # a goal in another frame or absurd: ignored; the node keeps answering
    goal_pub = probe.node.create_publisher(PoseStamped, "/bed1/goal", STATE_QOS)
    assert ros.spin_until(lambda: goal_pub.get_subscription_count() > 0, 10.0)
    far = rc.pose_stamped_msg([1e9, 0.0, 0.0])
    goal_pub.publish(far)
    assert ros.spin_until(lambda: agent.stats["rejected"].get("/bed1/goal: pose.position", 0) == 1, 10.0)
    np.testing.assert_array_equal(agent.goal, [6.0, 0.0, 0.0])
    for _ in range(3):
        n = step()
        assert ros.spin_until(lambda n=n: len(probe.cmds["bed1"]) > n, 10.0)
    assert agent.stats["errors"] == 0
    assert all(_bounded(m, limits) for _, m in probe.cmds["bed1"])
    assert not _zero(probe.cmds["bed1"][-1][1])  # still driving to its goal


# -- 3. stale data ------------------------------------------------------------------------------------------


def test_stale_neighbour_is_avoided_with_a_grown_margin_and_the_watchdog_stops_and_resumes(ros):
    agent = _agent(ros, "bed1", **BED, goal=[6.0, 0.0, 0.0], discovery_period_s=0.1, odom_timeout_s=0.3,
                   stale_after_s=0.2, stale_margin_max_m=1.0)
    probe = Probe(ros, cmd=["bed1"])
    odom1, odom2, _ = _bed1_and_bed2(probe)
    assert ros.spin_until(lambda: agent.peers.get("bed2") is not None and agent.peers.get("bed2").footprint
                          is not None and odom2.get_subscription_count() > 0)
    odom2.publish(rc.odometry_msg("bed2", 0, [4.0, 0.0, 0.0], [0.0] * 3))  # then it falls silent
    assert ros.spin_until(lambda: agent.peers.get("bed2").pose is not None, 10.0)
    growth = []
    for k in range(12):  # own states 0.1 s apart in stamp time
        n = len(probe.cmds["bed1"])
        odom1.publish(rc.odometry_msg("bed1", k * 100_000_000, [0.0, 0.0, 0.0], [0.0] * 3))
        assert ros.spin_until(lambda n=n: len(probe.cmds["bed1"]) > n, 10.0)
        growth.append(agent.peers.stale.get("bed2", 0.0))
        assert agent.last_decision.neighbours == ("bed2",)  # still avoided
    assert growth[:3] == [0.0, 0.0, 0.0]  # 0, 0.1, 0.2 s old: current
    assert growth[3] == pytest.approx(0.3) and growth[5] == pytest.approx(0.5)
    assert growth[-1] == pytest.approx(1.0)  # 1.1 s old, bounded by stale_margin_max_m
    assert agent.stats["stale_answers"] == 9

    # the agent's own odometry stops: it commands zero within odom_timeout_s (plus one period)
    assert ros.spin_until(lambda: _zero(probe.cmds["bed1"][-1][1]), 5.0)
    stopped_after = probe.cmds["bed1"][-1][0] - agent.responder.last_own_s  # from its last odometry
    assert 0.3 <= stopped_after <= 0.3 + 2 * agent.config.period_s + 0.1, stopped_after
    assert agent.stats["watchdog_stops"] == 1
    n = len(probe.cmds["bed1"])
    odom1.publish(rc.odometry_msg("bed1", 20 * 100_000_000, [0.0, 0.0, 0.0], [0.0] * 3))
    assert ros.spin_until(lambda: len(probe.cmds["bed1"]) > n, 10.0)  # odometry back: it resumes
    assert not _zero(probe.cmds["bed1"][-1][1])


def test_the_watchdog_takes_the_odometry_waiting_in_its_queue_before_it_stops(ros):
    """An executor busy for longer than odom_timeout_s runs its timers before the messages queued
    meanwhile: the watchdog must count the odometry that waits, not stop the bed on it (188 of 200
    agents did at a 200-bed start whose odometry came every tick, docs/scale.md)."""
    agent = _agent(ros, "bed1", **BED, goal=[6.0, 0.0, 0.0], discovery_period_s=0.1, odom_timeout_s=0.3)
    probe = Probe(ros, cmd=["bed1"])
    odom1, odom2, _ = _bed1_and_bed2(probe)
    assert ros.spin_until(lambda: agent.peers.get("bed2") is not None and agent.peers.get("bed2").footprint
                          is not None and odom2.get_subscription_count() > 0 and odom1.get_subscription_count() > 0)
    odom2.publish(rc.odometry_msg("bed2", 0, [4.0, 0.0, 0.0], [0.0] * 3))
    odom1.publish(rc.odometry_msg("bed1", 0, [0.0, 0.0, 0.0], [0.0] * 3))
    assert ros.spin_until(lambda: agent.stats["answers"] == 1, 10.0)
    # the executor is busy (nobody spins) for 0.5 s while the states keep coming
    for k in range(1, 6):
        time.sleep(0.1)
        odom2.publish(rc.odometry_msg("bed2", k * 100_000_000, [4.0, 0.0, 0.0], [0.0] * 3))
        odom1.publish(rc.odometry_msg("bed1", k * 100_000_000, [0.0, 0.0, 0.0], [0.0] * 3))
    time.sleep(0.05)  # delivered to the subscription while nobody spins
    agent._on_watchdog()  # the timer, first when the executor gets back
    assert agent.stats["watchdog_stops"] == 0
    assert agent.stats["last_stamp_ns"] == 5 * 100_000_000  # the waiting states were taken
    # and with no odometry at all, it still stops
    assert ros.spin_until(lambda: agent.stats["watchdog_stops"] == 1, 5.0)


def test_a_body_of_the_ward_state_not_described_yet_keeps_the_agent_still(ros):
    """The ward state holds a body whose description has not come (discovery of its latched publisher
    is late): its shape is unknown, so the law cannot avoid it, and a realtime answer is forced after a
    period anyway. The agent commands zero until it is described, then drives (a 30-bed start in
    containers overlapped by 0.57 m when an agent drove before knowing 22 of its neighbours)."""
    from ros_helpers import FakeWard

    agent = _agent(ros, "bed1", **BED, goal=[6.0, 0.0, 0.0], discovery_period_s=0.1)
    probe = Probe(ros, cmd=["bed1"])
    odom1 = probe.node.create_publisher(Odometry, "/bed1/odom", STATE_QOS)
    ward = FakeWard(probe.node)
    assert ros.spin_until(lambda: ward.get_subscription_count() > 0 and odom1.get_subscription_count() > 0)
    for k in range(6):  # bed2 is 3 m ahead, in the ward state, undescribed
        n = len(probe.cmds["bed1"])
        ward.publish(k * 50_000_000, {"bed1": ([0.0, 0.0, 0.0], [0.0] * 3), "bed2": ([3.0, 0.0, 0.0], [0.0] * 3)})
        odom1.publish(rc.odometry_msg("bed1", k * 50_000_000, [0.0, 0.0, 0.0], [0.0] * 3))
        assert ros.spin_until(lambda n=n: len(probe.cmds["bed1"]) > n, 10.0)
        assert _zero(probe.cmds["bed1"][-1][1]), k
    assert agent.peers.undescribed() == ("bed2",) and agent.stats["undescribed_stops"] >= 6
    desc = probe.node.create_publisher(AgentDescription, rc.WARD_DESCRIPTIONS_TOPIC, LATCHED_QOS)
    own = probe.node.create_publisher(AgentDescription, "/bed2/description", LATCHED_QOS)
    for pub in (own, desc):
        pub.publish(rc.description_msg("bed2", Rectangle(2.0, 1.0, 0.9), 1.0))
    assert ros.spin_until(lambda: agent.peers.undescribed() == (), 10.0)
    n = len(probe.cmds["bed1"])
    ward.publish(6 * 50_000_000, {"bed1": ([0.0, 0.0, 0.0], [0.0] * 3), "bed2": ([3.0, 0.0, 0.0], [0.0] * 3)})
    odom1.publish(rc.odometry_msg("bed1", 6 * 50_000_000, [0.0, 0.0, 0.0], [0.0] * 3))
    assert ros.spin_until(lambda: len(probe.cmds["bed1"]) > n and not _zero(probe.cmds["bed1"][-1][1]), 10.0)
    assert agent.last_decision.neighbours == ("bed2",)  # described: avoided, and it moves


def test_an_agent_that_reads_its_odometry_late_compensates_then_stops(ros):
    """An overloaded machine (docs/latency.md): the executor reaches the own odometry late. Within
    max_latency_s the agent predicts and still drives; beyond it, it commands zero and says so."""
    # wide bands (0.2 s, 0.6 s) so that a loaded CI machine's own delays cannot change the regime
    agent = _agent(ros, "bed1", **BED, goal=[6.0, 0.0, 0.0], odom_timeout_s=2.0, discovery_period_s=0.1,
                   latency_threshold_s=0.2, max_latency_s=0.6)
    probe = Probe(ros, cmd=["bed1"])
    odom1, odom2, _ = _bed1_and_bed2(probe)
    assert ros.spin_until(lambda: odom1.get_subscription_count() > 0 and odom2.get_subscription_count() > 0)
    cfg = agent.config
    assert cfg.latency_threshold_s < 0.35 < cfg.max_latency_s < 1.0

    def answer(k: int, stall_s: float, neighbour: bool = True):
        n = len(probe.cmds["bed1"])
        if neighbour:  # a neighbour 8 m away, current at every state but the too-late one
            odom2.publish(rc.odometry_msg("bed2", k * 50_000_000, [-8.0, 0.0, 0.0], [0.0] * 3))
        odom1.publish(rc.odometry_msg("bed1", k * 50_000_000, [0.0, 0.0, 0.0], [0.0] * 3))
        time.sleep(stall_s)  # the executor is busy elsewhere: nothing is taken meanwhile
        assert ros.spin_until(lambda: len(probe.cmds["bed1"]) > n, 10.0)
        return probe.cmds["bed1"][-1][1]

    assert ros.spin_until(lambda: agent.peers.get("bed2") is not None and agent.peers.get("bed2").footprint
                          is not None)
    assert not _zero(answer(0, 0.0))
    assert agent.stats["compensated"] == 0 and agent.stats["too_late"] == 0
    assert not _zero(answer(1, 0.35))  # 0.35 s old: compensated, still driving
    assert agent.stats["compensated"] == 1 and agent.stats["too_late"] == 0
    assert agent.last_decision.neighbours == ("bed2",)
    forced = agent.stats["forced"]
    # 1 s old: too late to act on. Answered at once, without waiting for bed2 (current at the
    # previous answer, silent now), which the watchdog would have forced a period later
    assert _zero(answer(2, 1.0, neighbour=False))
    assert agent.stats["too_late"] == 1 and agent.health.too_late_total == 1  # reported (test_health.py)
    assert agent.stats["forced"] == forced
    assert not _zero(answer(3, 0.0))  # on time again: it drives again


# -- 4. dead processes ----------------------------------------------------------------------------------------


@pytest.mark.long
def test_kill_9_of_an_agent_body_held_others_arrive_restarted_agent_rejoins(ros, three_beds, tmp_path):
    # three_beds with bed2 moved to the room's far side: wherever it dies it must not stand across
    # bed1's or bed3's path or beside a goal, where a frozen bed blocks the others for good under
    # safe-hdsm (the paper's Sec VIII failure; seen in CI), which is not the fault under test here.
    # It still passes within a few metres of bed1's start, so the others do avoid a held body.
    data = yaml.safe_load(three_beds.read_text())
    for agent in data["agents"]:
        if agent["name"] == "bed2":
            agent["start"], agent["goal"] = [-3.5, -2.5, 1.5707963267948966], [-3.5, 3.5, 1.5707963267948966]
    three_beds = tmp_path / "three_beds_far.yaml"
    three_beds.write_text(yaml.safe_dump(data))
    scenario = load_scenario(three_beds)
    params = load_params()
    goals = {a.name: np.asarray(a.goal) for a in scenario.agents}
    agents_file = tmp_path / "agents.yaml"
    names = plan_agents(three_beds, agents_file)
    bag, stats = tmp_path / "bag", tmp_path / "stats.json"
    probe = Probe(ros, odom=names)
    with NodeProcess("furniture_sim.node.sim_node", {"scenario": three_beds, "mode": "realtime", "bag": bag,
                                                "stats_file": stats, "timeout_s": 120.0}) as sim:
        agents = {n: agent_process(n, agents_file) for n in names}
        try:
            assert ros.spin_until(lambda: sim.has_line("run starts"), 90.0), sim.log()
            # every agent's odometry heard (per-topic discovery may lag), bed2 a second into the run
            assert ros.spin_until(lambda: probe.heard() and probe.odom["bed2"][0] >= 1.0 * NS, 30.0), probe.odom
            agents["bed2"].proc.kill()  # SIGKILL: no zero command, no goodbye
            killed_ns = probe.odom["bed2"][0]
            others = [n for n in names if n != "bed2"]
            # in-process the detour around the held bed takes 14-27 s of simulated time; realtime on two
            # shared cores can run slower than 20 Hz, so allow 100 s of wall time (the run's timeout is 120 s)
            assert ros.spin_until(lambda: all(_converged(probe.odom[n][1], goals[n], params) for n in others),
                                  100.0), {n: probe.odom[n][1] for n in others}
            held = [s for s in probe.odom_log["bed2"] if s[0] >= killed_ns + 0.5 * NS]
            assert len(held) > 20
            assert all(np.array_equal(s[1], held[0][1]) and not np.any(s[2]) for s in held)  # exactly still
            agents["bed2"] = agent_process("bed2", agents_file)  # a restarted agent rejoins
            assert sim.wait(90.0) == 0, sim.log()
        finally:
            for p in agents.values():
                p.stop()
    assert sim.has_line("ended_by=converged"), sim.log()
    timing = yaml.safe_load(stats.read_text())
    # bed2's body was held (its commands timed out for seconds); the live agents' commands kept coming, but
    # for at most 1.5 s in all (30 ticks of 0.05 s): once in 20 runs both paused 1.05 s at the very moment of
    # the kill (the shared-memory transport's dead-peer timeout, docs/reliability.md), held still meanwhile
    assert timing["agents"]["bed2"]["timed_out"] > 100  # held from the kill until it rejoined (> 5 s)
    assert all(timing["agents"][n]["timed_out"] <= 30 for n in others), timing["agents"]
    traj, report = trajectory_and_report(bag)
    assert report.finalized
    m = compute_metrics(traj, params)
    assert not m.overlap and m.agent_converged.all()


@pytest.mark.parametrize("sig", [signal.SIGKILL, pytest.param(signal.SIGTERM, marks=pytest.mark.long),
                                 pytest.param(signal.SIGINT, marks=pytest.mark.long)], ids=lambda s: s.name)
def test_simulator_dies_agents_command_zero_and_the_bag_survives(ros, three_beds, tmp_path, sig):
    scenario = load_scenario(three_beds)
    names = [a.name for a in scenario.agents if a.controlled]
    agents = {n: ros.add(AgentNode(n, context=ros.context, parameter_overrides=agent_overrides(scenario, n, False)))
              for n in names}
    probe = Probe(ros, cmd=names, clock=True)
    bag = tmp_path / "bag"
    with NodeProcess("furniture_sim.node.sim_node", {"scenario": three_beds, "mode": "realtime", "bag": bag,
                                                "timeout_s": 60.0}) as sim:
        assert ros.spin_until(lambda: probe.clock_ns >= int(1.5 * NS) and probe.heard(), 90.0), sim.log()
        assert all(not _zero(probe.cmds[n][-1][1]) for n in names)  # every bed is moving
        # (an agent may already have stopped and resumed once on a hiccup of its odometry: 0.5 s without a
        # state at the start of a run, seen in 1 of 6 runs with three agents and the probe in this process)
        stops = {n: agents[n].stats["watchdog_stops"] for n in names}
        os.kill(sim.pid, sig)
        last_clock_ns = probe.clock_ns
        assert ros.spin_until(lambda: all(_zero(probe.cmds[n][-1][1]) for n in names), 5.0)
        for n in names:  # the last command is that zero, sent after the last odometry (how soon: the benchmark's
            # and README's "within odom_timeout_s + 2 periods"; a wall-clock bound here failed on a loaded CI run)
            assert probe.cmds[n][-1][0] > agents[n].responder.last_own_s, n
            if sig == signal.SIGKILL:  # a killed simulator says nothing: the watchdog stops the bed, once
                assert agents[n].stats["watchdog_stops"] == stops[n] + 1 and agents[n]._run_ended is None
            else:  # a simulator that shuts down says the run ended: the agent stops on that, no watchdog
                assert agents[n].stats["watchdog_stops"] == stops[n] and agents[n]._run_ended == "shutdown"
        rc_ = sim.wait(30.0)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    listed = {t["topic_metadata"]["name"] for t in info["topics_with_message_count"]}
    assert {"/clock", "/bed1/odom", "/bed1/cmd_vel", "/scenario"} <= listed
    mcap_file = bag / "bag_0.mcap"
    messages = _mcap_prefix(mcap_file)  # the mcap library alone
    clock = [t for topic, t in messages if topic == "/clock"]
    assert clock and clock[-1] >= last_clock_ns - MAX_LOSS_S * NS, (clock[-1], last_clock_ns)
    it = read_bag(bag)
    recovered = sum(1 for _ in it)
    if sig == signal.SIGKILL:
        assert rc_ == -signal.SIGKILL
        assert not it.report.finalized and it.report.stop_reason is None and recovered >= len(messages)
    else:
        assert rc_ == 0, sim.log()
        assert it.report.finalized and recovered == len(messages) == info["message_count"]
        with mcap_file.open("rb") as f:
            assert make_reader(f).get_summary() is not None
        assert sum(t["message_count"] for t in info["topics_with_message_count"]) == recovered
    npz = tmp_path / "replayed.npz"
    assert replay_main([str(bag), "--npz", str(npz)]) == 0
    from furniture_sim.simulator import Trajectory

    traj = Trajectory.load(npz)
    assert traj.t[-1] * NS >= last_clock_ns - MAX_LOSS_S * NS - 0.1 * NS


def _environ(pid: int) -> dict:
    raw = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    return dict(x.decode(errors="replace").split("=", 1) for x in raw if b"=" in x)


@pytest.mark.long  # a whole run_scenario.sh run, its simulator killed (15 s)
def test_run_scenario_notices_a_killed_simulator_and_leaves_nothing_behind(ros, ros_domain, repo_root,
                                                                          three_beds, tmp_path):
    bag = tmp_path / "run"
    probe = Probe(ros, cmd=["bed1", "bed2", "bed3"], clock=True)
    proc = subprocess.Popen(["bash", str(repo_root / "scripts/run_scenario.sh"), str(three_beds), "--bag", str(bag),
                             "--domain-id", str(ros_domain)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    err: list[str] = []
    reader = threading.Thread(target=lambda: err.extend(proc.stderr), daemon=True)
    reader.start()
    try:
        # the probe must have matched every agent's cmd_vel before any process dies: a zero command
        # published by an agent before the probe discovered it is never seen (issue 15)
        assert ros.spin_until(lambda: probe.clock_ns >= 2 * NS and probe.heard(), 90.0), "".join(err[-20:])
        running = processes_mentioning(str(bag))
        (sim_pid,) = [p for p, cmd in running.items() if "furniture_sim.node.sim_node" in cmd]
        pids = list(running)
        assert len(pids) >= 4  # the simulator and three agents
        for pid in pids:  # localhost discovery and the run's own domain, for every process
            env = _environ(pid)
            assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and env["ROS_DOMAIN_ID"] == str(ros_domain)
        (bed3_pid,) = [p for p in pids if "name:=bed3" in Path(f"/proc/{p}/cmdline").read_bytes().decode()]
        os.kill(bed3_pid, signal.SIGKILL)  # an agent dies: reported at once, the run goes on
        deadline = time.monotonic() + 10.0
        while not any(f"agent bed3 (pid {bed3_pid}) exited with status 137" in line for line in err):
            assert time.monotonic() < deadline and proc.poll() is None, "".join(err[-20:])
            ros.spin_until(lambda: False, 0.05)
        os.kill(sim_pid, signal.SIGKILL)
        last_clock_ns = probe.clock_ns
        proc.wait(timeout=60)  # (not communicate(): the reader thread owns stderr)
        out = proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    reader.join(5)
    assert proc.returncode == 1, "".join(err[-20:])
    assert any("sim_node was killed by signal 9" in line for line in err)
    assert processes_mentioning(str(bag)) == {}
    # the live agents commanded zero when stopped (bed3 died with its last command: the simulator's
    # command timeout held its body)
    assert ros.spin_until(lambda: all(_zero(probe.cmds[n][-1][1]) for n in ("bed1", "bed2")), 5.0)
    logs = bag.parent / "run.logs"
    for n in ("bed1", "bed2"):  # each stopped on the SIGTERM of run_scenario.sh, cleanly
        log = (logs / f"{n}.log").read_text()
        assert "SIGTERM: stopping" in log and "Traceback" not in log, log
    clock = [t for topic, t in _mcap_prefix(bag / "run_0.mcap") if topic == "/clock"]
    assert clock[-1] >= last_clock_ns - MAX_LOSS_S * NS
    assert "all: converged" in out  # the summary of what the bag recovered
    res = subprocess.run([os.sys.executable, "-m", "furniture_sim.replay", str(bag), "--npz", str(tmp_path / "r.npz")],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and "not finalized (the recorder was killed)" in res.stderr, res.stderr


@pytest.mark.long
def test_a_restarted_simulator_process_is_followed_and_the_new_run_is_exact(ros, three_beds, tmp_path):
    """Item 3 of issue 13: a simulator killed mid-run and started again (its clock back at 0, another
    publisher): the agents say so, start over, and the new run is the in-process one to 1e-9. Before,
    every state stamped at or before an agent's last answer was dropped for good: the new run never
    took a step."""
    from furniture_sim.simulator import Trajectory, simulate

    scenario = load_scenario(three_beds)
    names = [a.name for a in scenario.agents if a.controlled]
    agents = {n: ros.add(AgentNode(n, context=ros.context, parameter_overrides=agent_overrides(scenario, n, True)))
              for n in names}
    probe = Probe(ros, clock=True)
    first = {"scenario": three_beds, "mode": "lockstep", "timeout_s": 60.0}
    with NodeProcess("furniture_sim.node.sim_node", first) as sim:
        assert ros.spin_until(lambda: probe.clock_ns >= 1 * NS, 60.0), sim.log()
        sim.proc.kill()
        sim.wait(10.0)
    # states of the killed run still in flight are answered as they come (once in 20 runs one was, after
    # the count had been taken): take them first, so that the count below is the new run's alone
    ros.spin_until(lambda: False, 0.5)
    answered = {n: a.stats["answers"] for n, a in agents.items()}
    npz = tmp_path / "second.npz"
    with NodeProcess("furniture_sim.node.sim_node", {**first, "trajectory_file": npz}) as sim:
        assert ros.spin_until(lambda: sim.proc.poll() is not None, 90.0), (sim.log(), {n: a.stats for n, a in
                                                                                     agents.items()})
    assert sim.proc.returncode == 0 and sim.has_line("ended_by=converged"), sim.log()
    reference = simulate(scenario, load_params()).trajectory
    second = Trajectory.load(npz)
    assert second.pose.shape == reference.pose.shape
    assert np.max(np.abs(second.pose - reference.pose)) <= 1e-9
    for n, a in agents.items():
        assert a.stats["restarts"] == 1 and a.stats["answers"] == answered[n] + len(second.t), (n, a.stats)
        assert a.stats["errors"] == 0


# -- 6. intrusion and misuse ---------------------------------------------------------------------------------


@pytest.mark.long
def test_intruders_are_ignored_flagged_recorded_and_reported(ros, ros_domain, repo_root, three_beds, tmp_path):
    """Items 7-9 of issue 13, with real outside processes around a realtime run_scenario.sh run:

    - an intruder drives /bed1/cmd_vel at 5 m/s, 100 Hz: ignored (not the publisher bed1's agent
      announced), counted, named in the summary and on /diagnostics; bed1 keeps its own path;
    - a made-up body announces itself (/ghost description, footprint, odometry, far away): it is not in
      the state source's ward state (issues 22, 23), so no agent acts on it; the simulator flags it,
      records it and names it in the summary;
    - a stranger re-describes bed2 with priority 1000: flagged as an outside description and ignored;
    - a 600 KB description of bed3, again and again: dropped unread by every node (no huge log line, no
      stall: the simulator keeps its rate and no agent's watchdog fires); the summary counts the drops of
      every agent.
    """
    from ros_helpers import OutsideNode

    bag = tmp_path / "run"
    outside = [OutsideNode("twist", "--node", "intruder", "--topic", "/bed1/cmd_vel", "--vx", 5.0, "--hz", 100,
                           "--seconds", 120),
               OutsideNode("ghost", "--node", "ghost_maker", "--name", "ghost", "--x", 20.0, "--y", 20.0,
                           "--seconds", 120),
               OutsideNode("description", "--node", "spoofer", "--name", "bed2", "--priority", 1000.0, "--hz", 5,
                           "--seconds", 120),
               OutsideNode("description", "--node", "bloater", "--name", "bed3", "--pad-bytes", 600_000, "--hz", 2,
                           "--seconds", 120)]
    diagnostics = {}
    watcher = ros.node("watcher")
    watcher.create_subscription(DiagnosticArray, "/diagnostics", lambda m: [
        diagnostics.setdefault(st.name, []).append(health_from_status(st)) for st in m.status], DIAGNOSTICS_QOS)
    try:
        proc = subprocess.Popen(["bash", str(repo_root / "scripts/run_scenario.sh"), str(three_beds), "--bag", str(bag),
                                 "--domain-id", str(ros_domain), "--timeout", "100"], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        out: list[str] = []
        readers = [threading.Thread(target=lambda: out.extend(proc.stdout), daemon=True)]
        err: list[str] = []
        readers.append(threading.Thread(target=lambda: err.extend(proc.stderr), daemon=True))
        for r in readers:
            r.start()
        assert ros.spin_until(lambda: proc.poll() is not None, 150.0), "".join(err[-20:])
        for r in readers:
            r.join(5)
    finally:
        for o in outside:
            o.stop()
    summary = "".join(out)
    assert proc.returncode == 0, "".join(err[-30:])
    assert "all: converged 3/3" in summary, summary
    # bed1 drove its own path (the intruder once made it 29.8 m for 6.0 m straight)
    row = next(line.split() for line in summary.splitlines() if line.startswith("bed1 "))
    assert row[1] == "yes" and float(row[2]) < 1.15 * 8.85, summary  # in-process: 8.85 m
    assert re.search(r"commands ignored \(neither the bed's agent nor an allowed operator\): \d+ "
                     r"\(/bed1/cmd_vel: /intruder x\d+\)", summary), summary
    ignored = int(re.search(r"/bed1/cmd_vel: /intruder x(\d+)", summary).group(1))
    assert ignored > 500  # 100 Hz for the whole run
    assert "outside descriptions of running agents (flagged, ignored): /bed2/description: /spoofer" in summary
    ghost = re.search(r"body not in the scenario: ghost, announced by /ghost_maker; recorded (\d+) descriptions, "
                      r"(\d+) footprints, (\d+) odometries; avoided by no agent", summary)
    assert ghost and int(ghost.group(1)) >= 1 and int(ghost.group(2)) >= 1 and int(ghost.group(3)) > 50, summary
    assert "bodies avoided by the agents: bed1, bed2, bed3; every one is in the bag" in summary, summary
    # (the ghost's odometry is not even read: the agents take their neighbours from the ward state alone)
    assert re.search(r"foreign messages ignored by the agents: \d+ \(bed1 \d+, bed2 \d+, bed3 \d+\)", summary), summary
    drops = re.search(r"bad input dropped: (\d+) in all: simulator (\d+), agents (\d+) \(bed1 (\d+), bed2 (\d+), "
                      r"bed3 (\d+)\)", summary)
    assert drops, summary
    total, by_sim, by_agents, *per_agent = map(int, drops.groups())
    assert total == by_sim + by_agents and by_agents == sum(per_agent) and by_sim >= 1
    assert per_agent[0] >= 1 and per_agent[1] >= 1  # bed1 and bed2 dropped bed3's huge description
    # the bag holds the ghost; /diagnostics said it all, live
    topics = {t.name: t for t in recorded_topics(bag)}
    assert {"/ghost/description", "/ghost/footprint", "/ghost/odom"} <= set(topics)
    counts = {}
    for m in read_bag(bag):
        counts[m.topic] = counts.get(m.topic, 0) + 1
    assert counts["/ghost/odom"] > 50 and counts["/ghost/description"] >= 1
    sim_status = diagnostics["/furniture_sim: simulator"]
    assert any(s.level == ERROR and "commands ignored: /intruder on /bed1/cmd_vel" in s.message for s in sim_status)
    assert any(s.value("bodies_not_in_scenario") == "ghost" for s in sim_status)
    assert any("/spoofer on /bed2/description" in s.value("outside_descriptions") for s in sim_status)
    # the huge description: dropped unread by size (counted above), so no huge log line. (That it costs no
    # stall is a timing property, measured in docs/reliability.md row 13-9b, not asserted here: issue 21.)
    logs = bag.parent / "run.logs"
    longest = max(len(line) for f in logs.glob("*.log") for line in f.read_text().splitlines())
    assert longest < 1000, longest
    timing = yaml.safe_load((logs / "stats.json").read_text())
    assert any(k.startswith("/bed3/description: size") for k in timing["rejected"]), timing["rejected"]
    assert timing["agents"]["bed1"]["ignored"] > 500 and timing["agents"]["bed1"]["clipped_speed"] == 0


# -- A. yield-hdsm over ROS -----------------------------------------------------------------------------------


def _with_law(src: Path, dst: Path, law: str) -> Path:
    data = yaml.safe_load(src.read_text())
    data["law"] = law
    dst.write_text(yaml.safe_dump(data, sort_keys=False))
    return dst


def test_yield_hdsm_converges_on_three_beds_without_collision(ros, three_beds, tmp_path):
    path = _with_law(three_beds, tmp_path / "three_beds_yield.yaml", "yield-hdsm")
    sim, agents = start_run(ros, path)
    assert all(a.config.urgency for a in agents.values())
    assert ros.spin_until(lambda: sim.done is not None, 90.0), sim.not_ready()
    assert sim.done == "converged"
    m = compute_metrics(sim.run.trajectory(), load_params())
    assert not m.overlap and m.virtual_collision_steps == 0 and m.agent_converged.all()
    assert all(a.stats["errors"] == 0 for a in agents.values())


def test_yield_hdsm_stalled_agent_publishes_its_urgency_and_neighbours_accept_it(ros):
    stalled = _agent(ros, "bed1", **BED, goal=[20.0, 0.0, 0.0], law="yield-hdsm", lockstep=True,
                     priority=2.0, discovery_period_s=0.1)
    other = _agent(ros, "bed2", **BED, goal=[0.0, 30.0, 0.0], lockstep=True, discovery_period_s=0.1)
    up = stalled.config.params.urgency
    probe = Probe(ros, cmd=["bed1"])
    from ros_helpers import FakeWard

    odom1 = probe.node.create_publisher(Odometry, "/bed1/odom", STATE_QOS)
    odom2 = probe.node.create_publisher(Odometry, "/bed2/odom", STATE_QOS)
    ward = FakeWard(probe.node)
    assert ros.spin_until(lambda: all(a.peers.get(b) is not None and a.peers.get(b).footprint is not None
                                      for a, b in ((stalled, "bed2"), (other, "bed1")))
                          and odom1.get_subscription_count() >= 1 and odom2.get_subscription_count() >= 1
                          and ward.get_subscription_count() >= 2)
    steps = int((up.stall_delay_s + up.ramp_s) / 0.05) + 10
    for k in range(steps):  # bed1 never moves: it is blocked
        n = len(probe.cmds["bed1"])
        ward.publish(k * 50_000_000, {"bed1": ([0.0, 0.0, 0.0], [0.0] * 3), "bed2": ([0.0, 30.0, 0.0], [0.0] * 3)})
        odom2.publish(rc.odometry_msg("bed2", k * 50_000_000, [0.0, 30.0, 0.0], [0.0] * 3))
        odom1.publish(rc.odometry_msg("bed1", k * 50_000_000, [0.0, 0.0, 0.0], [0.0] * 3))
        assert ros.spin_until(lambda n=n: len(probe.cmds["bed1"]) > n, 10.0)
    top = 2.0 * up.max_priority_factor
    assert stalled.urgency.priority == pytest.approx(top)
    assert ros.spin_until(lambda: other.peers.get("bed1").priority == pytest.approx(top), 10.0)
    # rate-limited: at most one description per DESCRIPTION_MIN_PERIOD_S of the ramp (plus the first)
    assert 2 <= stalled.stats["descriptions"] <= 2 + up.ramp_s / 0.2 + 1
    assert other.peers.get("bed1").footprint == stalled.config.footprint  # same footprint: accepted
    goal = probe.node.create_publisher(PoseStamped, "/bed1/goal", STATE_QOS)
    assert ros.spin_until(lambda: goal.get_subscription_count() > 0, 10.0)
    goal.publish(rc.pose_stamped_msg([1.0, 0.0, 0.0]))  # a new goal: urgency reset
    assert ros.spin_until(lambda: stalled.urgency.priority == 2.0, 10.0)
    ward.publish(steps * 50_000_000, {"bed1": ([0.0, 0.0, 0.0], [0.0] * 3), "bed2": ([0.0, 30.0, 0.0], [0.0] * 3)})
    odom2.publish(rc.odometry_msg("bed2", steps * 50_000_000, [0.0, 30.0, 0.0], [0.0] * 3))
    odom1.publish(rc.odometry_msg("bed1", steps * 50_000_000, [0.0, 0.0, 0.0], [0.0] * 3))
    assert ros.spin_until(lambda: other.peers.get("bed1").priority == 2.0, 10.0)  # back to base at once
