"""The realtime start hold: the clock stands at state 0 until every agent has answered it.

At 200 beds on two cores every agent's first answers came 1.3-3.4 s late while the beds drove on the
commands they had, and one run overlapped there (docs/scale.md). Held, nothing moves until every agent
answered once. Real nodes: the simulator and a real agent in one executor, and a hand-made agent (a
plain node with the topics an agent has) whose answer the test decides.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import yaml
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from furniture_msgs.msg import WardState

from furniture_dsm.ros import convert as rc
from furniture_dsm.ros.agent_node import AgentNode
from furniture_dsm.ros.qos import STATE_QOS
from furniture_sim.bag import read_bag
from furniture_sim.node.sim_node import SimNode

from ros_helpers import Describer, agent_overrides

pytestmark = pytest.mark.ros

BED = dict(shape="rectangle", length=2.0, width=1.0, margin=0.9)


def _ward(ros, tmp_path, bag=None, **sim_params):
    """bed1 (a real agent) and bed2 (hand-made: ``(fake cmd_vel publisher, its odometries)``), far apart."""
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(dict(dt=0.05, max_steps=400, agents=[
        dict(name="bed1", **BED, start=[0.0, 0.0, 0.0], goal=[3.0, 0.0, 0.0]),
        dict(name="bed2", **BED, start=[0.0, 8.0, 0.0], goal=[3.0, 8.0, 0.0])]), sort_keys=False))
    params = [Parameter("scenario", value=str(scenario)), Parameter("mode", value="realtime"),
              Parameter("startup_timeout_s", value=30.0),
              *(Parameter(k, value=v) for k, v in sim_params.items())]
    if bag is not None:
        params.append(Parameter("bag", value=str(bag)))
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=params))
    agent = ros.add(AgentNode("bed1", context=ros.context,
                              parameter_overrides=agent_overrides(sim.config.scenario, "bed1", False)))
    fake = ros.agent_node("bed2")
    desc = Describer(fake, "bed2")  # (as /bed2/agent: it announces its own /bed2/cmd_vel publisher)
    desc.publish(rc.description_msg("bed2", sim.config.scenario.agent("bed2").footprint, 1.0))
    cmd = desc.cmd_vel
    odoms = []
    fake.create_subscription(Odometry, "/bed2/odom", lambda m: odoms.append(rc.odometry_state(m)[0]), STATE_QOS)
    fake.create_subscription(WardState, "/ward/state", lambda m: None, STATE_QOS)
    assert ros.spin_until(lambda: sim.started_s is not None, 30.0), sim.not_ready()
    return sim, agent, cmd, odoms


def test_the_clock_waits_for_every_agents_first_answer(ros, tmp_path):
    bag = tmp_path / "bag"
    sim, agent, cmd, odoms = _ward(ros, tmp_path, bag=bag)
    # bed1 answers state 0; bed2 does not yet: the clock stands (longer than the agents' odometry timeout)
    assert ros.spin_until(lambda: sim.run.waiting_for() == ["bed2"], 10.0)
    t_end = time.monotonic() + 1.5
    ros.spin_until(lambda: time.monotonic() > t_end or sim.run.step_index > 0, 5.0)
    assert sim.run.step_index == 0 and sim.holding()
    assert sim._waiting_for() == ["bed2 (no answer to state 0 yet)"]  # what /diagnostics says
    assert len(odoms) >= 10 and set(odoms) == {0}  # state 0, sent again every tick
    assert agent.stats["watchdog_stops"] == 0  # fed by the copies: bed1 did not stop
    assert agent.stats["answers"] == 1 and agent.latency.rate == 1.0  # answered once; the wait is no rate
    # bed2 answers: the clock runs
    cmd.publish(rc.twist_msg([0.0, 0.0, 0.0]))
    assert ros.spin_until(lambda: sim.run.step_index >= 20, 10.0)
    assert not sim.holding() and sim.start_hold_s >= 1.5
    assert agent.stats["watchdog_stops"] == 0 and agent.stats["too_late"] == 0
    ros.spin_until(lambda: np.any(np.abs(sim.run.sim.pose[0, :2] - [0.0, 0.0]) > 0.05), 10.0)
    assert sim.run.sim.pose[0, 0] > 0.05  # bed1 drives towards its goal
    sim.close()
    stamps = [m.log_time_ns for m in read_bag(bag) if m.topic == "/bed1/odom"]
    assert stamps.count(min(stamps)) == 1  # state 0 is recorded once, not once per copy
    assert sim.timing()["start_hold_s"] == sim.start_hold_s


@pytest.mark.parametrize("hold_s", [1.0, 0.0])
def test_an_agent_that_never_answers_holds_the_clock_at_most_start_hold_s(ros, tmp_path, hold_s):
    sim, agent, _, _ = _ward(ros, tmp_path, start_hold_s=hold_s)
    t0 = sim.started_s
    assert ros.spin_until(lambda: sim.run.step_index > 0, 10.0)
    first_step = sim._tick_times[0] - t0
    if hold_s:
        assert hold_s <= first_step < hold_s + 0.5 and sim.start_hold_s == pytest.approx(first_step)
    else:  # no hold: the first step one tick after the start, answered or not
        assert first_step < 0.5 and sim.start_hold_s == 0.0
    assert ros.spin_until(lambda: sim.run.stats["bed2"].missed >= 5, 10.0)  # the clock runs without it
    assert not sim.holding()
