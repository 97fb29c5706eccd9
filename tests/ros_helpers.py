"""Helpers of the ROS tests: an isolated rclpy Context per test, polling with deadlines, lockstep runs.

Every wait polls ``spin_once`` until a condition holds or a deadline passes; nothing sleeps a
fixed time and hopes.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable, Optional, Sequence

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from furniture_dsm.agent_node import AgentNode
from furniture_sim.scenario import load_scenario
from furniture_sim.sim_node import SimNode

DEFAULT_TIMEOUT_S = 30.0


class RosHarness:
    """One rclpy Context (own ROS_DOMAIN_ID) and one executor for several nodes (context manager)."""

    def __init__(self, domain_id: int):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes: list[Node] = []

    def add(self, node: Node) -> Node:
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def remove(self, node: Node) -> None:
        self.executor.remove_node(node)
        self.nodes.remove(node)
        node.destroy_node()

    def node(self, name: str) -> Node:
        """A plain probe node in this context."""
        return self.add(Node(name, context=self.context))

    def spin_until(self, condition: Callable[[], bool], timeout_s: float = DEFAULT_TIMEOUT_S) -> bool:
        """Spin until ``condition()`` is true (True) or ``timeout_s`` passes (False)."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.02)
        return True

    def close(self) -> None:
        for node in list(self.nodes):
            close = getattr(node, "close", None)
            if close is not None:
                close()
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        self.nodes.clear()
        self.context.try_shutdown()

    def __enter__(self) -> "RosHarness":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def agent_overrides(scenario, name: str, lockstep: bool, params_file: str = "") -> list[Parameter]:
    """The parameters run_scenario.sh gives agent ``name`` of ``scenario``."""
    from furniture_sim.run_support import agent_parameters

    values = agent_parameters(scenario, lockstep=lockstep, params_file=params_file)[f"/{name}/agent"]
    return [Parameter(k, value=v) for k, v in values["ros__parameters"].items()]


def start_run(harness: RosHarness, scenario_path, *, mode: str = "lockstep", bag: Optional[Path] = None,
              trajectory_file: Optional[Path] = None, extra: Sequence[Parameter] = ()):
    """A SimNode and one AgentNode per controlled agent of the scenario, all in ``harness``."""
    scenario = load_scenario(scenario_path)
    params = [Parameter("scenario", value=str(scenario_path)), Parameter("mode", value=mode),
              Parameter("exit_on_done", value=True), *extra]
    if bag is not None:
        params.append(Parameter("bag", value=str(bag)))
    if trajectory_file is not None:
        params.append(Parameter("trajectory_file", value=str(trajectory_file)))
    sim = harness.add(SimNode(context=harness.context, parameter_overrides=params))
    agents = {a.name: harness.add(AgentNode(a.name, context=harness.context,
                                            parameter_overrides=agent_overrides(scenario, a.name, mode == "lockstep")))
              for a in scenario.agents if a.controlled}
    return sim, agents
