"""furniture_sim.node.start_gate: when a run starts (pure: the graph's answers are passed in)."""

from __future__ import annotations

from furniture_sim.node.start_gate import START, STARTUP_TIMEOUT, StartGate


class Graph:
    """The answers a node's graph would give, settable by the test."""

    def __init__(self):
        self.cmd = {}
        self.described = set()
        self.odom_subs = {}
        self.ward_subs = 0


def _gate(graph, timeout_s=10.0, created_s=100.0):
    return StartGate(["bed1", "bed2"],
                     cmd_publishers=lambda n: graph.cmd.get(n, 0), described=lambda n: n in graph.described,
                     odom_subscribers=lambda n: graph.odom_subs.get(n, 0),
                     ward_readers=lambda names: min(graph.ward_subs, len(names)),
                     startup_timeout_s=timeout_s, created_s=created_s)


def test_waits_for_every_agent_then_its_odometry_and_the_ward_state_subscriptions():
    """Each agent takes its own state from its odometry and its neighbours' (the nurse's too) from the
    ward state: the start waits for both subscriptions of every agent, not for N x N odometries."""
    g = Graph()
    gate = _gate(g)
    assert gate.missing() == ["bed1 (no /bed1/cmd_vel publisher)", "bed2 (no /bed2/cmd_vel publisher)"]
    g.cmd = {"bed1": 1, "bed2": 1}
    assert gate.missing() == ["bed1 (no description)", "bed2 (no description)"]
    g.described = {"bed1", "bed2"}
    g.odom_subs = {"bed1": 1}
    g.ward_subs = 1
    assert gate.missing() == ["/bed2/odom (not subscribed by bed2)", "/ward/state (1/2 agents)"]
    assert gate.poll(101.0) is None
    g.odom_subs = {"bed1": 1, "bed2": 2}  # a second subscriber (a probe) is fine
    g.ward_subs = 3
    assert gate.missing() == []
    assert gate.poll(101.0) == START
    assert gate.poll(200.0) is None  # opened once


def test_startup_timeout_and_a_changed_timeout():
    g = Graph()
    gate = _gate(g, timeout_s=10.0, created_s=100.0)
    assert gate.poll(110.0) is None
    assert gate.poll(110.5) == STARTUP_TIMEOUT
    assert gate.poll(110.5, timeout_s=0.0) is None  # 0: wait forever
    assert gate.poll(1e6) is None


def test_the_simulator_loads_its_step_kernels_before_the_start(ros_domain):
    """The kernels of a step (the convergence test's heading error among them) are loaded when the
    simulator node is made, not on the run's first tick: loaded there they took 0.75 s, longer than the
    agents' 0.5 s odometry timeout, and every agent's watchdog stopped it right after the start. In a
    fresh process (this one has loaded them long ago): none before the node, loaded after it."""
    import subprocess
    import sys

    code = ("import rclpy\nfrom rclpy.parameter import Parameter\nfrom furniture_dsm.law import frames\n"
            "from furniture_sim.node.sim_node import SimNode\n"
            "before = len(frames._heading_error_ufunc.types)\nrclpy.init()\n"
            "node = SimNode(parameter_overrides=[Parameter('scenario', value='three_beds'), "
            "Parameter('mode', value='realtime')])\n"
            "print(before, len(frames._heading_error_ufunc.types))\nnode.destroy_node()\nrclpy.shutdown()\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    before, after = map(int, out.stdout.split())
    assert before == 0 and after >= 1
