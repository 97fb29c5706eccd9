"""``agent_container``: several agent nodes in one process on one executor, as a component container.

Run: ``ros2 run furniture_dsm agent_container bed1 bed2 bed3 --ros-args --params-file agents.yaml``
(``scripts/run_scenario.sh --agents-per-process K`` does this for groups of K agents).

Each name gets an :class:`~furniture_dsm.ros.agent_node.AgentNode` of its own (node ``agent`` in
namespace ``/<name>``, parameters from its section ``/<name>/agent`` of the parameters file; with
``-r __ns:=/ward2`` every one of them in ``/ward2/<name>``, :mod:`.names`),
with its own subscriptions, publishers, timers and decision: nothing is shared between them but
the process, the DDS participant (one per process: the simulator's odometry reaches the process
once, not once per agent), the executor and the cached list of the graph's topics. One process
per agent stays the default (``agent_node``); a container trades isolation for CPU: a crash or
SIGKILL of the container takes all its agents down at once (to the others, as many dead agents:
the simulator holds their bodies still, the others avoid them).

Ends cleanly on SIGINT/SIGTERM (exit 0): every agent commands zero, then the container waits
(at most :data:`STOP_ACK_TIMEOUT_S` in all) for the simulator to acknowledge those commands. A
bad parameter of any agent: one line ``error: parameter: FIELD: PROBLEM`` and exit 2.
"""

from __future__ import annotations

import sys
import time
from typing import Optional, Sequence

from rclpy.utilities import remove_ros_args

from ..agent.config import AGENT_PARAMETERS, NAME_PATTERN_TEXT
from ..errors import ConfigError
from .agent_node import AgentNode
from .graph import RESCAN_PERIODS, TopicList
from .runtime import EXIT_CONFIG_ERROR, answer_help, run_nodes

__all__ = ["main", "names_from_args", "STOP_ACK_TIMEOUT_S"]

#: At shutdown, wait at most this long in all for the simulator to acknowledge the zero commands (s).
STOP_ACK_TIMEOUT_S = 1.0
#: The shared topic list is asked again after this fraction of the agents' discovery period.
TOPIC_LIST_AGE_FRACTION = 0.5


def names_from_args(argv: Sequence[str]) -> list[str]:
    """The agent names: the arguments after the program name that are not ROS arguments.

    Raises
    ------
    ConfigError
        ``arguments: names: ...`` when there is none or a name appears twice.
    """
    names = remove_ros_args(list(argv))[1:]
    if not names:
        raise ConfigError("arguments", "names", f"give the agents' names ({NAME_PATTERN_TEXT}), e.g. "
                          "agent_container bed1 bed2 --ros-args --params-file agents.yaml")
    seen = set()
    for name in names:
        if name in seen:
            raise ConfigError("arguments", "names", f"{name!r} given twice")
        seen.add(name)
    return names


def _make_nodes(names: Sequence[str], argv: Sequence[str] = ()) -> list[AgentNode]:
    topics = TopicList()
    nodes: list[AgentNode] = []
    try:
        for name in names:
            nodes.append(AgentNode(name, topics=topics, process_args=argv))
    except BaseException:
        for node in nodes:
            node.destroy_node()
        raise
    topics.max_age_s = TOPIC_LIST_AGE_FRACTION * min(n.config.discovery_period_s for n in nodes)
    topics.rescan_s = RESCAN_PERIODS * max(n.config.discovery_period_s for n in nodes)
    return nodes


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``agent_container``; exit 2 with one line ``error: ...`` for a bad argument
    or parameter, 0 after SIGINT/SIGTERM."""
    argv = list(sys.argv if argv is None else argv)
    if answer_help(argv, "agent_container", "NAME [NAME ...] [--ros-args --params-file FILE ...]",
                   "Several agents in one process: one agent node per NAME on one executor, each deciding from "
                   "its own subscriptions (docs/scale.md, composition). Each node takes the agent_node "
                   "parameters below, under its own namespace /<NAME>/agent.", AGENT_PARAMETERS):
        return 0
    try:
        names = names_from_args(argv)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_CONFIG_ERROR

    def stopped(nodes: Sequence[AgentNode], why: str) -> None:
        for node in nodes:  # every body gets its zero command first, then the acknowledgements
            node.stop_command(timeout_s=0.0)
        deadline = time.monotonic() + STOP_ACK_TIMEOUT_S
        for node in nodes:
            node.wait_stop_acknowledged(max(0.0, deadline - time.monotonic()))
            node.drain_peers()
            node.get_logger().info(f"{why}: stopping; {node.stats_line()}")

    status, _nodes = run_nodes(argv, lambda: _make_nodes(names, argv), on_stop=stopped)
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
