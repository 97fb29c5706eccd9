"""Composition: agents in containers (agent_container, run_scenario.sh --agents-per-process K), real processes."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from furniture_dsm.law import load_params
from furniture_dsm.ros.agent_container import names_from_args
from furniture_dsm.errors import ConfigError
from furniture_sim.bag import read_bag
from furniture_sim.metrics import compute_metrics
from furniture_sim.processes import RunProcesses
from furniture_sim.simulator import Trajectory, converged_mask
from furniture_sim.ward import ward_scenario_dict
from ros_helpers import plan_agents, processes_mentioning

pytestmark = [pytest.mark.ros, pytest.mark.slow]

STATS_LINE = re.compile(r"\[(\w+)\.agent\]: SIGTERM: stopping; stats: published=(\d+) ")


def test_names_are_the_arguments_that_are_not_ros_arguments():
    assert names_from_args(["prog", "bed1", "bed2", "--ros-args", "-p", "rate:=10.0"]) == ["bed1", "bed2"]
    with pytest.raises(ConfigError, match="give the agents' names"):
        names_from_args(["prog", "--ros-args", "-p", "rate:=10.0"])
    with pytest.raises(ConfigError, match="'bed1' given twice"):
        names_from_args(["prog", "bed1", "bed1"])


@pytest.mark.parametrize("args, message", [
    ([], "error: arguments: names: give the agents' names"),
    (["bed1", "bed2", "--ros-args", "-p", "rate:=-1.0"], "error: parameter: rate: must be > 0"),
])
def test_container_exits_2_with_one_line(ros_domain, args, message):
    res = subprocess.run([sys.executable, "-m", "furniture_dsm.ros.agent_container", *args], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(message), res.stderr


@pytest.mark.long
def test_ward_in_containers_of_four_converges_and_each_node_commands_its_own_bed(repo_root, ros_domain, tmp_path):
    """The ward (10 beds, realtime) in three containers (4, 4, 2 agents): every bed converges, no
    overlap, and every /<name>/cmd_vel was published by that agent's own node alone (the
    simulator polices publishers by node name) with the count that node reported at its exit;
    SIGTERM at the end stops every container cleanly."""
    bag = tmp_path / "ward"
    res = subprocess.run(["bash", str(repo_root / "scripts" / "run_scenario.sh"), "ward", "--agents-per-process", "4",
                          "--bag", str(bag), "--domain-id", str(ros_domain), "--timeout", "150"],
                         capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "4 per process" in res.stderr
    assert "all: converged 10/10, collisions: overlap no" in res.stdout, res.stdout
    logs = bag.with_name("ward.logs")
    containers = sorted(p.name for p in logs.glob("bed*.log"))
    assert containers == ["bed1..bed4.log", "bed5..bed8.log", "bed9..bed10.log"]
    stats = json.loads((logs / "stats.json").read_text())
    assert stats["ended_by"] == "converged"
    names = [f"bed{i}" for i in range(1, 11)]
    assert all(stats["publishers_max"][f"/{n}/cmd_vel"] == 1 for n in names), stats["publishers_max"]
    assert stats["foreign_publishers"] == {}
    recorded = {n: 0 for n in names}
    for m in read_bag(bag):
        if m.topic.endswith("/cmd_vel"):
            recorded[m.topic.split("/")[1]] += 1
    published = {}
    for log in containers:
        text = (logs / log).read_text()
        assert "Traceback" not in text
        published.update({name: int(count) for name, count in STATS_LINE.findall(text)})
    # each node's own count: all recorded but the zero command of its shutdown, sent after the
    # simulator closed its bag. Exact by design: the simulator said the run ended, every agent stopped
    # (one zero) and said how many commands it sent, and the bag stayed open until they were all in.
    assert published == {n: c + 1 for n, c in recorded.items()}
    texts = [(logs / log).read_text() for log in containers]
    assert sum(t.count("the run ended (converged): stopped after") for t in texts) == 10
    # the end is the run's (the simulator said so), not the watchdog's: no agent's watchdog fires after it.
    # (A watchdog stop during the run is not asserted against: on a loaded machine, a tick later than
    # odom_timeout_s is exactly when an agent must stop; a fresh-clone CI run sharing the machine saw one.)
    for text in texts:
        lines = text.splitlines()
        for name in names:
            tag = f"[{name}.agent]: "
            ended = [i for i, ln in enumerate(lines) if tag in ln and "the run ended (" in ln]
            if ended:
                after = [ln for ln in lines[ended[0]:] if tag in ln and "no odometry for" in ln]
                assert not after, (name, after)
    assert all(v > 100 for v in recorded.values())
    assert not processes_mentioning(str(bag))


def _two_groups(tmp_path) -> tuple:
    """Six beds: bed1..bed3 cross their half of the room, bed4..bed6 theirs, 5 m further in y."""
    data = ward_scenario_dict(10)
    agents = []
    for i in range(3):
        agents.append(dict(name=f"bed{i + 1}", shape="rectangle", length=2.0, width=1.0, margin=0.9,
                           start=[2.5 * i, 0.0, math.pi / 2], goal=[2.5 * i + 4.0, 0.0, math.pi / 2]))
    for i in range(3):
        agents.append(dict(name=f"bed{i + 4}", shape="rectangle", length=2.0, width=1.0, margin=0.9,
                           start=[2.5 * i + 4.0, 5.0, math.pi / 2], goal=[2.5 * i, 5.0, math.pi / 2]))
    data["agents"] = agents
    path = tmp_path / "two_groups.yaml"
    path.write_text(yaml.safe_dump(data))
    return path, agents


@pytest.mark.long
def test_sigkill_of_a_container_kills_its_agents_the_others_arrive(ros_domain, tmp_path):
    """SIGKILL of one container (bed4..bed6): its three bodies are held still by the simulator at
    once, the other container's agents keep avoiding them and arrive; SIGTERM then stops the live
    container cleanly (exit 0, every agent commands zero and reports its counters)."""
    scenario, agents = _two_groups(tmp_path)
    names = plan_agents(scenario, tmp_path / "agents.yaml")
    env = dict(os.environ)
    run = RunProcesses(scenario, tmp_path / "agents.yaml", names, tmp_path / "logs", env, per_process=3,
                       sim_params={"timeout_s": 30.0, "trajectory_file": tmp_path / "traj.npz",
                                   "stats_file": tmp_path / "stats.json", "startup_timeout_s": 120.0})
    with run:
        started = run.wait_started(150.0)
        assert started is not None, run.sim_log()[-2000:]
        time.sleep(1.5)
        killed_at = time.monotonic() - started
        run.procs["bed4..bed6"].send_signal(signal.SIGKILL)
        assert run.procs["bed4..bed6"].wait(10) == -signal.SIGKILL
        assert run.sim.wait(90.0) == 0, run.sim_log()[-2000:]  # ends by its timeout: bed4..6 never arrive
        assert run.procs["bed1..bed3"].poll() is None  # the live container is still up
        status = run.stop(["bed1..bed3"])
    assert status == {"bed1..bed3": 0}
    text = (tmp_path / "logs" / "bed1..bed3.log").read_text()
    assert sorted(n for n, _ in STATS_LINE.findall(text)) == ["bed1", "bed2", "bed3"]
    assert "Traceback" not in text
    traj = Trajectory.load(tmp_path / "traj.npz")
    params = load_params()
    ok = converged_mask(traj.pose[-1], np.array([a["goal"] for a in agents]), np.ones(6, bool), params)
    assert ok[:3].all() and not ok[3:].any(), traj.pose[-1]
    held = traj.t >= killed_at + 1.0  # the command timeout (0.25 s) and the kill's jitter past
    assert held.sum() > 100
    assert np.all(traj.pose[held][:, 3:] == traj.pose[held][0, 3:])  # exactly still
    assert not compute_metrics(traj, params).overlap
    timing = json.loads((tmp_path / "stats.json").read_text())
    assert all(timing["agents"][n]["timed_out"] > 100 for n in ("bed4", "bed5", "bed6"))
