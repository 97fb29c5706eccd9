"""A bag read back: its topics with their message counts, and each body's path.

    python scripts/examples/read_a_bag.py           # records a small bag first (temporary), reads it
    python scripts/examples/read_a_bag.py out/ward  # a bag of yours, e.g. from run_scenario.sh --bag

The small bag: three_beds simulated in-process, recorded as the simulator node records it (no ROS graph).
"""

import argparse
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message  # writing sim_node's messages; reading needs no rclpy

from furniture_dsm.law import load_params, map_to_body_twist
from furniture_dsm.ros.convert import agent_topic, odometry_msg, twist_msg
from furniture_dsm.scenario import load_scenario, resolve_scenario
from furniture_sim.bag import read_bag
from furniture_sim.node.recorder import Recorder
from furniture_sim.replay import trajectory_from_bag
from furniture_sim.simulator import simulate


def record_small_bag(directory: Path) -> Path:
    """three_beds run in-process, recorded as sim_node records it (/scenario, /params, odom, cmd_vel)."""
    params, scenario = load_params(), load_scenario(resolve_scenario("three_beds"))
    traj = simulate(scenario, params).trajectory
    recorder = Recorder(directory, scenario, params)  # writes /scenario and /params
    for k, stamp_ns in enumerate(round(t * 1e9) for t in traj.t):  # simulated time, ns
        for j, name in enumerate(scenario.names):
            applied = traj.twist[k - 1, j] if k else np.zeros(3)  # odometry carries the twist of the step before
            odom = odometry_msg(name, stamp_ns, traj.pose[k, j], applied)
            command = twist_msg(map_to_body_twist(traj.twist[k, j], traj.pose[k, j, 2]))  # cmd_vel: body frame
            recorder.record(agent_topic(name, "odom"), serialize_message(odom), stamp_ns)
            recorder.record(agent_topic(name, "cmd_vel"), serialize_message(command), stamp_ns)
    recorder.close()
    print(f"recorded three_beds in-process: {len(traj.t)} steps")
    return directory


def summarise(bag: Path) -> None:
    messages = read_bag(bag)
    counts = Counter((m.topic, m.msgtype) for m in messages)
    print(f"{sum(counts.values())} messages on {len(counts)} topics (finalized: {messages.report.finalized})")
    for (topic, msgtype), n in sorted(counts.items()):
        print(f"  {topic:<24} {msgtype:<38} {n:6d}")
    traj = trajectory_from_bag(bag)  # every body's odometry, one row per stamp
    path = np.linalg.norm(np.diff(traj.pose[:, :, :2], axis=0), axis=-1).sum(axis=0)  # (N,) m
    print(f"paths over {traj.t[-1] - traj.t[0]:.2f} s of odometry ({len(traj.t)} stamps):")
    for name, p, start, goal in zip(traj.names, path, traj.pose[0], traj.goal):
        print(f"  {name}: {p:.2f} m (start to goal {np.hypot(*(goal[:2] - start[:2])):.2f} m)")


parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("bag", nargs="?", help="a rosbag2 directory or .mcap file (default: record a small one)")
args = parser.parse_args()
with tempfile.TemporaryDirectory() as tmp:  # the small bag is removed at the end
    summarise(Path(args.bag) if args.bag else record_small_bag(Path(tmp) / "bag"))
