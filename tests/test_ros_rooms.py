"""Rooms over ROS (issue 26): the simulator publishes the walls once, latched (/ward/walls), the agents
take them from it (never from their parameters) and avoid them exactly as the in-process simulator
does; a stranger's walls are ignored and counted."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter

from furniture_dsm.law import load_params
from furniture_dsm.law.walls import Wall
from furniture_dsm.ros.qos import LATCHED_QOS
from furniture_dsm.ros.walls import WALLS_TOPIC, walls_msg
from furniture_dsm.scenario import load_scenario
from furniture_msgs.msg import Walls
from furniture_sim.metrics import compute_metrics
from furniture_sim.replay import trajectory_from_bag
from furniture_sim.simulator import simulate

from ros_helpers import RosHarness, start_run

pytestmark = pytest.mark.ros

TOLERANCE_M = 1e-9


def _run(ros, path, bag, steps: int):
    sim, agents = start_run(ros, path, bag=bag, extra=[Parameter("max_steps", value=steps)])
    assert ros.spin_until(lambda: sim.done is not None, 120.0), sim.not_ready()
    sim.close()
    return sim, agents


@pytest.mark.parametrize("name, steps", [("corridor", 260), ("doorway", 170)])
def test_a_corridor_swap_and_a_doorway_over_ros_are_the_in_process_runs(repo_root, ros_domain, tmp_path, name,
                                                                       steps):
    """Lockstep: the agents, given only their bodies as parameters, take the walls from /ward/walls; the
    run read back from the bag (walls included) is the in-process run to 1e-9 m, converged, no
    footprint touching a wall."""
    path = repo_root / "config" / "scenarios" / f"{name}.yaml"
    scenario = load_scenario(path)
    assert scenario.walls
    params = load_params()
    reference = simulate(scenario, params, max_steps=steps)
    bag = tmp_path / "bag"
    with RosHarness(ros_domain) as ros:
        _sim, agents = _run(ros, path, bag, steps)
        for agent in agents.values():
            assert agent.stats["walls"] == len(scenario.walls) and not agent.stats["foreign"], agent.stats
    traj = trajectory_from_bag(bag)
    assert traj.walls == scenario.walls  # recorded, and read back by the replay
    assert traj.pose.shape == reference.trajectory.pose.shape
    assert float(np.max(np.abs(traj.pose - reference.trajectory.pose))) <= TOLERANCE_M
    m = compute_metrics(traj, params)
    assert reference.converged and m.converged and m.wall_clearance > 0.0 and not m.overlap
    from furniture_sim.run_support import summary  # run_scenario.sh's table: the walls' column of its own

    lines = summary(str(bag)).splitlines()
    assert lines[1].split()[-1] == "wall_clear_m"
    rows = {line.split()[0]: line.split() for line in lines[2:2 + len(scenario.agents)]}
    for i, a in enumerate(scenario.agents):
        if a.controlled:
            assert float(rows[a.name][5]) == pytest.approx(m.agent_wall_clearance[i], abs=1e-3)
    assert f"min wall clearance {m.wall_clearance:.3f} m" in lines[2 + len(scenario.agents)]


def test_walls_from_a_stranger_are_ignored_and_counted(repo_root, ros_domain, tmp_path):
    """A node that is not the state source publishes a wall across the corridor, latched, before the run:
    every agent ignores it (counted as foreign), and the run is still the in-process one."""
    path = repo_root / "config" / "scenarios" / "corridor.yaml"
    scenario = load_scenario(path)
    steps = 60
    reference = simulate(scenario, load_params(), max_steps=steps).trajectory
    with RosHarness(ros_domain) as ros:
        stranger = ros.node("stranger")
        pub = stranger.create_publisher(Walls, WALLS_TOPIC, LATCHED_QOS)
        pub.publish(walls_msg([Wall([(0.0, -5.0), (0.0, 5.0)], 0.2, 0.5)]))
        _sim, agents = _run(ros, path, tmp_path / "bag", steps)
        for agent in agents.values():
            assert agent.stats["foreign"].get(WALLS_TOPIC, 0) >= 1, agent.stats["foreign"]
            assert agent.stats["walls"] == len(scenario.walls)
    traj = trajectory_from_bag(tmp_path / "bag")
    assert float(np.max(np.abs(traj.pose - reference.pose))) <= TOLERANCE_M
