"""Lockstep over ROS gives the in-process simulator's trajectories (within 1e-9 m).

The ROS run is the full path: sim_node publishes each agent's odometry (pose, twist in the body frame)
and the ward state (every body, map frame), every agent_node decides from its own odometry and its
neighbours' ward-state entries with ``compute_twists``, sends a body-frame Twist, sim_node integrates;
the trajectory is read back from the recorded bag and from sim_node's own ``.npz``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from furniture_dsm.law import load_params
from furniture_sim.replay import trajectory_from_bag
from furniture_dsm.scenario import load_scenario
from furniture_sim.simulator import Trajectory, simulate

from ros_helpers import RosHarness, start_run

pytestmark = pytest.mark.ros

TOLERANCE_M = 1e-9

MIXED = dict(dt=0.05, max_steps=400, law="safe-hdsm", agents=[
    dict(name="bed1", shape="rectangle", length=2.0, width=1.0, margin=0.9, start=[0.0, 0.0, 0.0],
         goal=[6.0, 0.0, math.pi / 2]),
    dict(name="walker", shape="circle", radius=0.3, margin=0.5, priority=2.0, start=[6.0, 0.5, 0.0],
         goal=[0.0, -0.5, 0.0]),
    dict(name="nurse", shape="circle", radius=0.3, margin=0.4, controlled=False, start=[3.0, -4.0, 0.0],
         path=[[3.0, -4.0, 0.0], [3.0, 4.0, 8.0]]),
    dict(name="cart", shape="rectangle", length=1.0, width=0.6, margin=0.3, controlled=False,
         start=[0.5, 3.0, 0.3]),
])


@pytest.fixture(params=["three_beds", "mixed"])
def scenario_path(request, repo_root, tmp_path):
    if request.param == "three_beds":
        return repo_root / "config" / "scenarios" / "three_beds.yaml"
    path = tmp_path / "mixed.yaml"
    path.write_text(yaml.safe_dump(MIXED, sort_keys=False))
    return path


def _max_diff(a: Trajectory, b: Trajectory) -> dict:
    return {f: float(np.max(np.abs(getattr(a, f) - getattr(b, f)))) for f in ("t", "pose", "twist", "goal")}


def test_lockstep_ros_equals_in_process(ros_domain, scenario_path, tmp_path):
    scenario = load_scenario(scenario_path)
    reference = simulate(scenario, load_params()).trajectory
    bag, npz = tmp_path / "bag", tmp_path / "run.npz"
    with RosHarness(ros_domain) as ros:
        sim, _ = start_run(ros, scenario_path, bag=bag, trajectory_file=npz)
        assert ros.spin_until(lambda: sim.done is not None, 90.0), sim.not_ready()
        sim.close()
    for traj in (Trajectory.load(npz), trajectory_from_bag(bag)):
        assert traj.pose.shape == reference.pose.shape
        assert list(traj.names) == list(reference.names)
        diff = _max_diff(traj, reference)
        assert diff["pose"] <= TOLERANCE_M, diff
        assert diff["twist"] <= TOLERANCE_M, diff
        assert diff["t"] <= 1e-9 and diff["goal"] == 0.0, diff


@pytest.mark.long
def test_lockstep_ros_equals_in_process_at_100_beds_in_containers(repo_root, ros_domain, tmp_path):
    """The ward of 100 beds, lockstep, in ten containers of 10 agents (run_scenario.sh), for 15 steps: every
    agent takes its 99 neighbours from the ward state, and the run is the in-process run to 1e-9 m."""
    import subprocess

    from furniture_sim.ward import ward_scenario_dict

    path = tmp_path / "ward100.yaml"
    path.write_text(yaml.safe_dump(ward_scenario_dict(100, max_steps=15), sort_keys=False))
    bag = tmp_path / "bag"
    res = subprocess.run(["bash", str(repo_root / "scripts" / "run_scenario.sh"), str(path), "--mode", "lockstep",
                          "--agents-per-process", "10", "--bag", str(bag), "--domain-id", str(ros_domain),
                          "--timeout", "400"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    reference = simulate(load_scenario(path), load_params()).trajectory
    traj = trajectory_from_bag(bag)
    assert traj.pose.shape == reference.pose.shape == (16, 100, 3)
    diff = _max_diff(traj, reference)
    assert diff["pose"] <= TOLERANCE_M and diff["twist"] <= TOLERANCE_M, diff
