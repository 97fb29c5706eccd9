"""Issue 22: no input is trusted by default. Outside processes are plain rclpy nodes (tests/outside_node.py)
on the same machine and domain, started before the run or in the middle of it."""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from furniture_dsm.law import load_params
from furniture_sim.replay import trajectory_from_bag
from furniture_dsm.scenario import load_scenario
from furniture_sim.simulator import simulate
from ros_helpers import NodeProcess, OutsideNode, agent_overrides, processes_mentioning

pytestmark = [pytest.mark.ros]


def _run(repo_root: Path, scenario: Path, bag: Path, domain: int, *extra: str, during=None,
         timeout_s: float = 150.0) -> tuple:
    """run_scenario.sh to its end: ``(status, stdout, stderr lines)``. ``during(proc, err)`` runs while it
    does (``err`` fills line by line); the script is killed if it outlives ``timeout_s``."""
    proc = subprocess.Popen(["bash", str(repo_root / "scripts/run_scenario.sh"), str(scenario), "--bag", str(bag),
                             "--domain-id", str(domain), *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    out: list[str] = []
    err: list[str] = []
    readers = [threading.Thread(target=lambda: out.extend(proc.stdout), daemon=True),
               threading.Thread(target=lambda: err.extend(proc.stderr), daemon=True)]
    for r in readers:
        r.start()
    try:
        if during is not None:
            during(proc, err)
        proc.wait(timeout=timeout_s)
    finally:
        if proc.poll() is None:  # the script and every process it started (none may outlive the test)
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    for r in readers:
        r.join(5)
    return proc.returncode, "".join(out), err


def _wait_for(err: list, text: str, proc, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not any(text in line for line in err):
        assert proc.poll() is None and time.monotonic() < deadline, "".join(err[-20:])
        time.sleep(0.05)


@pytest.mark.long  # a whole run_scenario.sh run with an outside process (18 s)
def test_odometry_spoofed_before_the_start_refuses_the_run(repo_root, ros_domain, three_beds, tmp_path):
    """A node publishing /bed2/odom at (50, 50) before the run: the simulator refuses to start (exit 2,
    one error line naming the topic and the node), every process stops, no bag is summarised. Where the
    middleware discovers the spoofer only after the start (once in 5 fresh-clone runs: 0.9 s after it),
    the run goes on as with a spoofer started mid-run: every bed arrives, the agents ignore and name it."""
    bag = tmp_path / "run"
    with OutsideNode("odom", "--node", "odom_spoofer", "--name", "bed2", "--x", 50.0, "--y", 50.0, "--hz", 20,
                     "--seconds", 120) as spoofer:
        assert spoofer.proc.stdout.readline().strip() == "ready"
        status, out, err = _run(repo_root, three_beds, bag, ros_domain, "--timeout", "60")
    assert not any("Traceback" in line for line in err)
    if status == 0:  # discovered after the start: ignored by every agent instead
        assert "all: converged 3/3, collisions: overlap no" in out, out
        assert "/odom_spoofer" in out and re.search(r"foreign messages ignored by the agents: [1-9]", out), out
        return
    assert status == 2, "".join(err[-20:])
    errors = [line for line in err if line.startswith("error:")]
    assert len(errors) == 1, err
    assert "/bed2/odom: /odom_spoofer" in errors[0] and "refusing to start" in errors[0], errors
    assert "all: converged" not in out
    assert processes_mentioning(str(bag)) == {}


@pytest.mark.long
def test_odometry_spoofed_mid_run_is_ignored_and_every_bed_arrives(repo_root, ros_domain, three_beds, tmp_path):
    """The same spoofer started once the run is under way: every agent ignores it (only the simulator's
    odometry is acted on), names it and counts it; bed2 drives its own path (it drove 25.6 m for 6.0 m when
    agents took the first publisher heard), every bed arrives, no overlap."""
    bag = tmp_path / "run"
    spoofers = []

    def spoof_once_started(proc, err):
        _wait_for(err, "run starts", proc, 90.0)
        spoofers.append(OutsideNode("odom", "--node", "odom_spoofer", "--name", "bed2", "--x", 50.0, "--y", 50.0,
                                    "--hz", 20, "--seconds", 120))

    try:
        status, summary, err = _run(repo_root, three_beds, bag, ros_domain, "--timeout", "100",
                                    during=spoof_once_started)
    finally:
        for spoofer in spoofers:
            spoofer.stop()
    assert status == 0, "".join(err[-30:])
    assert "all: converged 3/3, collisions: overlap no" in summary, summary
    traj = trajectory_from_bag(bag)
    j = list(traj.names).index("bed2")
    xy = traj.pose[:, j, :2]
    path = float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))
    # the undisturbed path (in-process, the scenario's law) is 8.34 m for 6.02 m straight: three beds pass
    # each other; a bed steered by the spoofer drove 25.6 m. Realtime runs differ from in-process ones (the
    # acceleration limits, answer timing): 8.2-9.1 m seen, so 15 % as in the intruders test
    alone = simulate(load_scenario(three_beds), load_params(), None).trajectory
    undisturbed = float(np.sum(np.linalg.norm(np.diff(alone.pose[:, j, :2], axis=0), axis=1)))
    assert path <= 1.15 * undisturbed, (path, undisturbed, math.dist(xy[0], traj.goal[j, :2]))
    logs = bag.parent / "run.logs"
    named = [line for f in logs.glob("bed*.log") for line in f.read_text().splitlines()
             if re.search(r"ignoring odometry on /bed2/odom from /odom_spoofer .*state_source", line)]
    assert named, "no agent named the spoofer"
    assert re.search(r"foreign messages ignored by the agents: [1-9]\d*", summary), summary
    assert "/odom_spoofer" in summary, summary


@pytest.mark.long
def test_an_absurd_description_is_dropped_named_and_every_bed_arrives(repo_root, ros_domain, three_beds, tmp_path):
    """A ghost 1 km away whose description claims priority 1e10 (beyond params.inputs.priority_range): it
    froze the swarm (the law's own check stopped every agent, 0/3 converged, "bad input dropped: 0"). Now
    every agent drops the description at the door and names the field; every bed arrives."""
    bag = tmp_path / "run"
    with OutsideNode("ghost", "--node", "ghost_maker", "--name", "ghost", "--x", 1000.0, "--y", 0.0,
                     "--priority", 1e10, "--seconds", 150) as ghost:
        assert ghost.proc.stdout.readline().strip() == "ready"
        status, summary, err = _run(repo_root, three_beds, bag, ros_domain, "--timeout", "100")
    assert status == 0, "".join(err[-30:])
    assert "all: converged 3/3, collisions: overlap no" in summary, summary
    drops = re.search(r"bad input dropped: (\d+) in all: simulator \d+, agents (\d+) \(bed1 (\d+), bed2 (\d+), "
                      r"bed3 (\d+)\)", summary)
    assert drops and all(int(g) >= 1 for g in drops.groups()[2:]), summary
    logs = bag.parent / "run.logs"
    for n in ("bed1", "bed2", "bed3"):
        text = (logs / f"{n}.log").read_text()
        assert re.search(r"ignoring description: /ward/descriptions\[ghost\]: priority: 1e\+10 is outside", text), n
        assert "input check" not in text  # the law never had to stop on it


def test_a_description_without_odometry_does_not_stall_a_lockstep_run(ros, three_beds, tmp_path):
    """A stranger's description and no odometry of it, known to every agent before a lockstep run starts:
    the agents wait only for bodies whose odometry has a publisher (it stalled step 0 for as long as the
    stranger was there: "still waiting for bed1, bed2, bed3"; 0 steps in 100 s). The stranger is node
    /stranger/agent announcing a cmd_vel publisher of its own, so the agents do take its description
    (an unverified one they would not take at all)."""
    from rclpy.parameter import Parameter

    from furniture_dsm.ros.agent_node import AgentNode
    from furniture_sim.node.sim_node import SimNode

    scenario = load_scenario(three_beds)
    agents = [ros.add(AgentNode(a.name, context=ros.context,
                                parameter_overrides=agent_overrides(scenario, a.name, True)))
              for a in scenario.agents if a.controlled]
    with OutsideNode("description", "--as-agent", "--name", "stranger", "--hz", 2, "--seconds", 120) as stranger:
        assert stranger.proc.stdout.readline().strip() == "ready"
        assert ros.spin_until(lambda: all(a.peers.get("stranger") is not None
                                          and a.peers.get("stranger").footprint is not None for a in agents), 30.0)
        sim = ros.add(SimNode(context=ros.context, parameter_overrides=[
            Parameter("scenario", value=str(three_beds)), Parameter("mode", value="lockstep")]))
        assert ros.spin_until(lambda: sim.done is not None, 60.0), (sim.run.step_index, sim.run.waiting_for())
    assert sim.done == "converged" and all(a.peers.get("stranger").pose is None for a in agents)

@pytest.mark.long
def test_an_agent_dead_before_the_start_stops_the_script_at_once(repo_root, ros_domain, three_beds, tmp_path):
    """An agent killed before the run starts: run_scenario.sh stops every process at once and exits 1 with one
    line (it waited 60 s for the start-up timeout and ended "no /<name>/odom messages in the bag")."""
    bag = tmp_path / "run"

    def kill_bed3_at_once(proc, err):
        deadline = time.monotonic() + 30.0
        victim = None
        while victim is None:
            assert time.monotonic() < deadline and proc.poll() is None, "".join(err[-20:])
            victim = next((p for p, cmd in processes_mentioning(str(bag)).items()  # this run's, no other's
                           if "agent_node" in cmd and "name:=bed3" in cmd), None)
            time.sleep(0.02)
        os.kill(victim, signal.SIGKILL)

    status, _, err = _run(repo_root, three_beds, bag, ros_domain, "--timeout", "60", during=kill_bed3_at_once,
                          timeout_s=60.0)
    assert status == 1, "".join(err[-20:])
    assert not any("run starts" in line for line in err), "the run started before the kill: no test"
    said = [line for line in err if "before the run started" in line]
    assert len(said) == 1 and "agent bed3" in said[0] and "status 137" in said[0], err
    assert processes_mentioning(str(bag)) == {}


@pytest.mark.long
def test_agents_started_by_hand_with_scenario_take_their_body_from_it_and_the_run_converges(ros, three_beds):
    """One body, one geometry without copying it: agents started by hand with only ``name`` and ``scenario``
    (``agent_node --ros-args -p name:=bed1 -p scenario:=three_beds``) take their footprint, margin, control
    points, priority, goal, law and rate from the scenario; the simulator of that scenario starts (no
    refusal) and every bed arrives."""
    from rclpy.parameter import Parameter

    from furniture_dsm.ros.agent_node import AgentNode

    scenario = load_scenario(three_beds)
    agents = {a.name: ros.add(AgentNode(a.name, context=ros.context,
                                        parameter_overrides=[Parameter("scenario", value="three_beds")]))
              for a in scenario.agents if a.controlled}
    for a in scenario.agents:
        if a.controlled:
            cfg = agents[a.name].config
            assert (cfg.footprint, cfg.priority, cfg.goal) == (a.footprint, a.priority, tuple(a.goal)), a.name
            assert cfg.law == scenario.law and cfg.rate_hz == pytest.approx(1.0 / scenario.dt)
    with NodeProcess("furniture_sim.node.sim_node", {"scenario": three_beds, "mode": "realtime",
                                                     "startup_timeout_s": 60.0}) as sim:
        assert ros.spin_until(lambda: sim.proc.poll() is not None, 120.0), sim.log()
        status = sim.wait(10.0)
    assert status == 0 and "converged" in sim.log() and "REFUSED" not in sim.log(), sim.log()


def test_a_scenario_given_to_an_agent_is_overridden_by_its_own_parameters_and_checked(ros, three_beds):
    """``scenario`` gives defaults: a parameter given too wins (and the simulator then judges the body); a
    name the scenario does not have, or a scenario that does not exist, is one line."""
    from rclpy.parameter import Parameter

    from furniture_dsm.errors import ConfigError
    from furniture_dsm.ros.agent_node import AgentNode

    bed1 = ros.add(AgentNode("bed1", context=ros.context, parameter_overrides=[
        Parameter("scenario", value=str(three_beds)), Parameter("margin", value=0.3)]))
    assert bed1.config.footprint.margin == 0.3 and bed1.config.goal == (6.0, 0.5, 0.0)
    with pytest.raises(ConfigError, match=r"^parameter: scenario: .*three_beds.yaml: name: 'chair9' is not a "
                                          r"controlled agent of the scenario \(its agents: bed1, bed2, bed3\)$"):
        AgentNode("chair9", context=ros.context, parameter_overrides=[Parameter("scenario", value="three_beds")])
    with pytest.raises(ConfigError, match=r"^parameter: scenario: 'no_such_ward': no such file"):
        AgentNode("bed1", context=ros.context, parameter_overrides=[Parameter("scenario", value="no_such_ward")])


def test_an_agent_describing_another_body_than_the_scenario_stops_the_start(ros, three_beds):
    """One body, one geometry: bed1's agent started by hand as a 0.4 m circle against three_beds' 2 x 1 m bed
    (the neighbours avoided the circle, the simulator moved the rectangle: 0.059 m of clearance). The
    simulator refuses to start: exit 2 and one line naming the topic and the field."""
    from rclpy.parameter import Parameter

    from furniture_dsm.ros.agent_node import AgentNode

    scenario = load_scenario(three_beds)
    for a in scenario.agents:
        overrides = agent_overrides(scenario, a.name, False)
        if a.name == "bed1":
            overrides = [p for p in overrides if p.name not in ("shape", "length", "width", "control_points")]
            overrides += [Parameter("shape", value="circle"), Parameter("radius", value=0.4)]
        ros.add(AgentNode(a.name, context=ros.context, parameter_overrides=overrides))
    with NodeProcess("furniture_sim.node.sim_node", {"scenario": three_beds, "mode": "realtime",
                                                     "startup_timeout_s": 60.0}) as sim:
        assert ros.spin_until(lambda: sim.proc.poll() is not None, 60.0), sim.log()
        status = sim.wait(10.0)
    assert status == 2, sim.log()
    errors = [line for line in sim.lines if line.startswith("error:")]
    assert len(errors) == 1 and errors[0].startswith("error: /bed1/description: footprint: agent bed1 describes "
                                                     "circle"), sim.log()
    assert "refusing to start" in errors[0] and not any("Traceback" in line for line in sim.lines)


def test_a_bed_description_pushed_out_by_a_strangers_flood_comes_again(ros, three_beds):
    """A latched description is sent once, and a reader's history (depth 10) is shared by every writer of
    the topic: a stranger re-describing bed1 more than 10 times before the simulator read its topic pushed
    bed1's own description out, and the run waited for it until the start-up timeout (a CI run, on a loaded
    machine). Each agent now sends its description again every DESCRIPTION_REPEAT_S until its first ward
    state; the simulator records it once."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from furniture_dsm.ros import convert as rc
    from furniture_dsm.ros.agent_node import DESCRIPTION_REPEAT_S, AgentNode
    from furniture_dsm.ros.qos import LATCHED_QOS
    from furniture_msgs.msg import AgentDescription
    from furniture_sim.node.sim_node import SimNode

    scenario = load_scenario(three_beds)
    sim = SimNode(context=ros.context, parameter_overrides=[Parameter("scenario", value=str(three_beds)),
                                                             Parameter("mode", value="lockstep")])
    held = SingleThreadedExecutor(context=ros.context)  # the simulator's: not spun while the flood comes
    held.add_node(sim)
    try:
        agent = ros.add(AgentNode("bed1", context=ros.context,
                                  parameter_overrides=agent_overrides(scenario, "bed1", True)))
        stranger = ros.node("stranger").create_publisher(AgentDescription, "/bed1/description", LATCHED_QOS)
        assert ros.spin_until(lambda: stranger.get_subscription_count() >= 1, 10.0)
        bogus = rc.description_msg("bed1", scenario.agent("bed1").footprint, 1.0)  # no cmd_vel publisher: refused
        repeats = agent.stats["description_repeats"]
        for _ in range(15):  # more than the reader's history holds
            stranger.publish(bogus)
        assert ros.spin_until(lambda: agent.stats["description_repeats"] > repeats, 3 * DESCRIPTION_REPEAT_S)
        deadline = time.monotonic() + 10.0
        while sim.cmd_sources.bound("/bed1/cmd_vel") is None and time.monotonic() < deadline:
            held.spin_once(timeout_sec=0.05)
            ros.executor.spin_once(timeout_sec=0.0)
        assert sim.cmd_sources.bound("/bed1/cmd_vel") == agent.cmd_vel_gid, sim.not_ready()
    finally:
        held.remove_node(sim)
        sim.close()
        sim.destroy_node()
        held.shutdown()
