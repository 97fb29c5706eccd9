"""Helpers of the ROS tests: an isolated rclpy Context per test, polling with deadlines, lockstep runs.

Every wait polls ``spin_once`` until a condition holds or a deadline passes; nothing sleeps a
fixed time and hopes.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Callable, Optional, Sequence

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from furniture_dsm.ros.agent_node import AgentNode
from furniture_dsm.scenario import load_scenario
from furniture_sim.node.sim_node import SimNode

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

    def node(self, name: str, namespace: str = "") -> Node:
        """A plain probe node in this context."""
        return self.add(Node(name, namespace=namespace, context=self.context))

    def agent_node(self, name: str) -> Node:
        """A plain node named as ``name``'s agent (``/<name>/agent``): descriptions it publishes
        through a :class:`Describer` are verified."""
        return self.node("agent", namespace=f"/{name}")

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
              trajectory_file: Optional[Path] = None, extra: Sequence[Parameter] = (),
              cli_args: Optional[Sequence[str]] = None):
    """A SimNode and one AgentNode per controlled agent of the scenario, all in ``harness``; ``cli_args``
    given to each (e.g. ``["--ros-args", "-r", "__ns:=/ward2"]``: the ward in that namespace)."""
    scenario = load_scenario(scenario_path)
    params = [Parameter("scenario", value=str(scenario_path)), Parameter("mode", value=mode),
              Parameter("exit_on_done", value=True), *extra]
    if bag is not None:
        params.append(Parameter("bag", value=str(bag)))
    if trajectory_file is not None:
        params.append(Parameter("trajectory_file", value=str(trajectory_file)))
    cli = None if cli_args is None else list(cli_args)
    sim = harness.add(SimNode(context=harness.context, parameter_overrides=params, cli_args=cli))
    agents = {a.name: harness.add(AgentNode(a.name, context=harness.context, cli_args=cli,
                                            parameter_overrides=agent_overrides(scenario, a.name, mode == "lockstep")))
              for a in scenario.agents if a.controlled}
    return sim, agents


class NodeProcess:
    """A node in an OS process of its own (``python -m MODULE --ros-args ...``), stderr collected.

    ``params``: ``-p name:=value`` pairs (values as ROS writes them); ``extra``: more ROS arguments
    (e.g. ``--params-file F``). The environment (ROS_DOMAIN_ID, localhost discovery) is inherited:
    use it under the ``ros_domain`` fixture. A context manager; leaving it kills what is left.
    """

    def __init__(self, module: str, params: Optional[dict] = None, extra: Sequence[str] = ()):
        import subprocess
        import sys
        import threading

        args = [sys.executable, "-m", module, "--ros-args"]
        for k, v in (params or {}).items():
            args += ["-p", f"{k}:={v}"]
        args += list(extra)
        self.proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    @property
    def pid(self) -> int:
        return self.proc.pid

    def has_line(self, text: str) -> bool:
        return any(text in line for line in list(self.lines))

    def log(self, n: int = 30) -> str:
        return "\n".join(self.lines[-n:])

    def wait(self, timeout_s: float = DEFAULT_TIMEOUT_S) -> int:
        rc = self.proc.wait(timeout=timeout_s)
        self._reader.join(5.0)
        return rc

    def stop(self) -> None:
        import signal
        import subprocess

        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10.0)
        self._reader.join(5.0)

    def __enter__(self) -> "NodeProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def agent_process(name: str, params_file: Path) -> NodeProcess:
    """An agent_node process with the parameters file of ``run_support plan``."""
    return NodeProcess("furniture_dsm.ros.agent_node", {"name": name}, ["--params-file", str(params_file)])


def plan_agents(scenario_path, params_out: Path, mode: str = "realtime") -> list[str]:
    """``run_support plan``: write the agents' parameters file, return the controlled names."""
    from furniture_sim.run_support import plan

    return plan(str(scenario_path), str(params_out), mode)


def processes_mentioning(text: str) -> dict[int, str]:
    """{pid: command line} of running processes (this one excepted) whose command line contains
    ``text``, e.g. a run's bag path: what a run left behind.

    Not filtered on "pytest": every pytest tmp path contains "pytest-of-<user>", and such a filter
    once made this check always come back empty.
    """
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmd:
            out[int(d.name)] = cmd
    return out


class OutsideNode:
    """A process running ``tests/outside_node.py`` (a plain rclpy node: stock QoS, no furniture_dsm code);
    a context manager, killed on exit. ``args``: its command line after the script."""

    def __init__(self, *args):
        import subprocess
        import sys

        script = Path(__file__).with_name("outside_node.py")
        self.proc = subprocess.Popen([sys.executable, str(script), *map(str, args)], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)

    def __enter__(self) -> "OutsideNode":
        return self

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10.0)

    def __exit__(self, *exc) -> None:
        self.stop()


class FakeWard:
    """A stand-in state source's ward state (``/ward/state``, furniture_msgs/WardState) on ``node``:
    ``publish(stamp_ns, {name: (pose, twist_map)})`` sends one tick of those bodies."""

    def __init__(self, node: Node):
        from furniture_dsm.ros.qos import STATE_QOS
        from furniture_dsm.ros.ward_state import WARD_STATE_TOPIC
        from furniture_msgs.msg import WardState

        self.pub = node.create_publisher(WardState, WARD_STATE_TOPIC, STATE_QOS)
        self.tick = 0

    def publish(self, stamp_ns: int, bodies: dict) -> None:
        import numpy as np

        from furniture_dsm.ros.ward_state import ward_state_msg

        names = sorted(bodies)
        pose = np.array([bodies[n][0] for n in names], float).reshape(-1, 3)
        twist = np.array([bodies[n][1] for n in names], float).reshape(-1, 3)
        self.pub.publish(ward_state_msg(stamp_ns, self.tick, names, np.full(len(names), stamp_ns), pose, twist))
        self.tick += 1

    def get_subscription_count(self) -> int:
        return self.pub.get_subscription_count()


class PeerOdometry:
    """``publish(odometry_msg(peer, ...))`` sent as a stand-in state source's ward state of that one body
    (the agents take their neighbours' states from the ward state alone)."""

    def __init__(self, ward: FakeWard):
        self.ward = ward

    def publish(self, msg) -> None:
        from furniture_dsm.ros import convert as rc

        stamp, pose, twist = rc.odometry_state(msg)
        self.ward.publish(stamp, {msg.child_frame_id.split("/")[0]: (pose, twist)})

    def get_subscription_count(self) -> int:
        return self.ward.get_subscription_count()


class Describer:
    """A hand-made description of body ``name``, published as an agent publishes its own: on
    ``/<name>/description`` (where the graph shows the agent) and on ``/ward/descriptions`` (where the
    agents read it), both latched.

    The agents take a description only from a verified publisher: ``node`` must be ``name``'s agent
    (:meth:`RosHarness.agent_node`; a description without a cmd_vel publisher GID then announces this
    node's own ``/<name>/cmd_vel`` publisher) or the agents' state source."""

    def __init__(self, node: Node, name: str):
        from furniture_dsm.ros.convert import WARD_DESCRIPTIONS_TOPIC, agent_topic
        from furniture_dsm.ros.qos import COMMAND_QOS, LATCHED_QOS
        from furniture_msgs.msg import AgentDescription
        from geometry_msgs.msg import Twist

        self.publishers = [node.create_publisher(AgentDescription, topic, LATCHED_QOS)
                           for topic in (agent_topic(name, "description"), WARD_DESCRIPTIONS_TOPIC)]
        self.cmd_vel = None
        if node.get_fully_qualified_name() == f"/{name}/agent":
            self.cmd_vel = node.create_publisher(Twist, agent_topic(name, "cmd_vel"), COMMAND_QOS)

    def publish(self, msg) -> None:
        from furniture_dsm.ros.identity import publisher_gid

        if self.cmd_vel is not None and not bytes(msg.cmd_vel_publisher_gid):
            msg.cmd_vel_publisher_gid = publisher_gid(self.cmd_vel)
        for pub in self.publishers:
            pub.publish(msg)

    def get_subscription_count(self) -> int:
        """The readers of /ward/descriptions matched."""
        return self.publishers[1].get_subscription_count()
