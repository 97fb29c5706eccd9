"""``sim_node``: the kinematic simulator of a scenario over ROS 2, recording a rosbag2/MCAP bag.

Run: ``ros2 run furniture_sim sim_node --ros-args -p scenario:=config/scenarios/three_beds.yaml
-p mode:=lockstep -p bag:=out/run1`` (parameters in :data:`furniture_sim.node.config.SIM_PARAMETERS`).
Its node's namespace is its ward's: every name below is in it (``-r __ns:=/ward2``: ``/ward2/bed1/odom``,
``/ward2/ward/state``, ...; :mod:`furniture_dsm.ros.names`); the bag records the default namespace's names.

- Publishes ``/<name>/odom`` of every body (frame ``map``, child ``<name>/base_link``, twist in the
  child frame), ``/tf`` (``map -> <name>/base_link`` per step), ``/clock`` (rosgraph_msgs/Clock,
  simulated time), ``/markers`` (visualization_msgs/MarkerArray in ``map``: footprint, margin,
  goal, label per agent), ``/diagnostics`` (its health, 1 Hz: :mod:`.health`) and, latched,
  ``/scenario`` and ``/params`` (std_msgs/String, YAML). Uncontrolled bodies of the scenario get
  their ``/<name>/description`` and ``/<name>/footprint`` from here, so agents see them like any
  other.
- Subscribes ``/<name>/cmd_vel`` (body frame), ``/<name>/goal`` and ``/<name>/description`` of
  every controlled agent, and ``/diagnostics`` (to record every node's).
- Obeys ``/<name>/cmd_vel`` only from the publisher the agent announced in its description
  (``cmd_vel_publisher_gid``; :mod:`furniture_dsm.ros.identity` tells the publisher of each
  message) and from operators it was told to accept (``allow_teleop``); every other command is
  ignored, counted and reported. The first agent that describes ``<name>`` is its agent; another
  description is flagged as an outside one unless the agent it would replace has been silent for
  ``source_timeout_s`` or left the graph (a restarted agent). A body not in the scenario that
  announces itself (a ``/<x>/description``: the agents avoid it) is flagged and recorded.
- Starts once every controlled agent is up (:mod:`.start_gate`), then steps in ``realtime``
  (every dt of wall time) or ``lockstep`` (once every agent answered the state). Simulated time
  starts at 0 and advances dt per step.
- Records what :mod:`.recorder` lists. The bag is closed, complete, on every normal end: the run
  ending, SIGINT, SIGTERM.

The node wires; :mod:`.core` decides, :mod:`.start_gate` opens the run, :mod:`.recorder` records,
:mod:`furniture_dsm.ros.graph` watches the graph, :mod:`furniture_dsm.ros.convert` converts. Its
callbacks are grouped by concept in the modules beside it: :mod:`.stepping` (states out, commands in),
:mod:`.claims` (who each body's agent is, the descriptions recorded, ghosts, publisher policing),
:mod:`.lifecycle` (the run's start, watch and end) and :mod:`.reports` (warnings, counts,
``/diagnostics``, summary, statistics, recording).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Optional, Sequence

from geometry_msgs.msg import PolygonStamped, PoseStamped, Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from diagnostic_msgs.msg import DiagnosticArray
from furniture_msgs.msg import AgentDescription, Walls, WardState
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from furniture_dsm.agent.throttle import WarningThrottle
from furniture_dsm.errors import ConfigError
from furniture_dsm.ros import convert as rc
from furniture_dsm.ros import parameters
from furniture_dsm.ros.diagnostics import DIAGNOSTICS_PERIOD_S
from furniture_dsm.ros.graph import GraphWatcher, TopicList
from furniture_dsm.ros.identity import IdentifiedSubscription
from furniture_dsm.ros.names import WardNames
from furniture_dsm.ros.markers import SceneMarkers
from furniture_dsm.ros.qos import (ward_descriptions_qos, CLOCK_QOS, CMD_SUBSCRIPTION_QOS, DIAGNOSTICS_QOS, LATCHED_QOS,
                                   LATCHED_SUBSCRIPTION_QOS, STATE_QOS, TF_QOS)
from furniture_dsm.ros.runtime import answer_help, run_node
from furniture_sim.simulator import warm_up as warm_up_simulation
from furniture_dsm.ros.walls import WALL_MARKERS_TOPIC, WALLS_TOPIC, wall_markers, walls_msg
from furniture_dsm.sources import Claimants, SourceTable

from .claims import SimClaims
from .config import SIM_PARAMETERS, SimConfig, sim_config
from .core import SimRun, warm_up as warm_up_commands
from .health import SimHealth
from .lifecycle import READY_POLL_S, SimLifecycle
from .recorder import (CLOCK_TOPIC, MARKERS_TOPIC, PARAMS_TOPIC, SCENARIO_TOPIC, TF_TOPIC, Recorder, params_string,
                       scenario_string)
from .reports import WARNING_PERIOD_S, SimReports
from .start_gate import STARTUP_TIMEOUT, StartGate
from .stepping import SimStepping

__all__ = ["SimNode", "main"]
#: How often the graph is policed and the run's wall-time limits are checked (s).
WATCH_PERIOD_S = 1.0
#: The graph's topic list is scanned again at least this often (s), and at once when its nodes change
#: (graph.TopicList): a ghost announced by a node already in the graph is found this late at most.
GRAPH_RESCAN_S = 2.0


class SimNode(SimLifecycle, SimStepping, SimClaims, SimReports, Node):
    """The simulator: parameters, publishers, subscriptions and timers around :class:`SimRun`; its
    callbacks in the mixins :class:`.lifecycle.SimLifecycle`, :class:`.stepping.SimStepping`,
    :class:`.claims.SimClaims` and :class:`.reports.SimReports`.

    ``done`` is None while running, then why the run ended (``converged``, ``max_steps``,
    ``standstill``, ``timeout``, ``startup_timeout``). Call :meth:`close` at the end (``main`` does)
    to close the bag and write the trajectory and statistics files.

    Raises
    ------
    ConfigError
        A parameter, the scenario or the params file is invalid; the node is destroyed first.
    """

    def __init__(self, *, context=None, parameter_overrides: Optional[Sequence[Parameter]] = None,
                 cli_args=None, node_name: str = "furniture_sim"):
        super().__init__(node_name, context=context, cli_args=cli_args,
                         parameter_overrides=list(parameter_overrides or []))
        self.recorder: Optional[Recorder] = None
        self.done: Optional[str] = None
        #: Why the run was refused before its start (one line), if it was.
        self.refusal: Optional[str] = None
        self._closed = False
        try:
            self._setup()
        except BaseException:
            self.close()
            self.destroy_node()
            raise

    # -- wiring ------------------------------------------------------------------------------

    def _setup(self) -> None:
        #: The ward's names: this node's namespace is the ward's (``/``; ``/ward2`` with ``-r __ns:=/ward2``).
        self.names = WardNames(self.get_namespace())
        parameters.declare(self, SIM_PARAMETERS)
        self.config: SimConfig = sim_config(parameters.values(self, SIM_PARAMETERS))
        parameters.finish(self, SIM_PARAMETERS)
        cfg = self.config
        sc = cfg.scenario
        self.run = SimRun(sc, cfg.params, lockstep=cfg.lockstep, cmd_timeout_s=cfg.cmd_timeout_s,
                          max_steps=cfg.max_steps, stop_when_still=cfg.stop_when_still, limits=cfg.limits)
        created_s = time.monotonic()
        self._init_state(created_s)
        self._wire()
        self.gate = StartGate(self.run.controlled,
                              cmd_publishers=lambda n: self._cmd_subs[n].get_publisher_count(),
                              described=lambda n: (self.cmd_sources.bound(self.names.agent_topic(n, "cmd_vel"))
                                                   is not None),
                              odom_subscribers=lambda n: self._odom_pub[n].get_subscription_count(),
                              ward_readers=self._ward_readers,
                              startup_timeout_s=cfg.startup_timeout_s, created_s=created_s, names=self.names)
        self._ready_timer = self.create_timer(READY_POLL_S, self._check_ready)
        self.create_timer(WATCH_PERIOD_S, self._watch)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.get_logger().info(
            f"{Path(cfg.scenario_path).name}: {len(sc.agents)} bodies ({len(self.run.controlled)} controlled), "
            f"dt {sc.dt:g} s, {cfg.mode}; waiting for {', '.join(self.run.controlled)}"
            + (f"; recording {cfg.bag}" if cfg.bag else ""))
        # the kernels of a step loaded now, while the agents come up, not on the run's first tick
        warm_up_simulation(cfg.params)
        warm_up_commands()

    def _init_state(self, created_s: float) -> None:
        """What the run knows and counts before anything is heard (``created_s``: when the node was made)."""
        cfg, sc = self.config, self.config.scenario
        self.started_s: Optional[float] = None
        self.ended_s: Optional[float] = None
        self._markers = SceneMarkers(sc.names, [a.footprint for a in sc.agents], [a.controlled for a in sc.agents])
        #: topic -> {publisher GID: the last description recorded from it}
        self._recorded_descriptions: dict[str, dict[bytes, bytes]] = {}
        #: Who each controlled agent is: its description's publisher (among those heard) and the cmd_vel
        #: publisher it announced.
        self.descriptions = Claimants()
        self.cmd_sources = SourceTable()
        self._held: dict[str, dict[bytes, bytes]] = {}  # name -> {cmd GID of a claimant not taken: last command}
        self._identified: list[IdentifiedSubscription] = []
        self._cmd_subs: dict[str, IdentifiedSubscription] = {}
        self._operators: dict[bytes, Optional[str]] = {}  # cmd_vel GID -> node name, as the graph tells
        self._operators_said: dict[str, set] = {}  # cmd_vel topic -> allowed operator nodes logged
        # commands ignored (neither the agent nor an allowed operator) and descriptions of a controlled
        # agent from another publisher than its agent: topic -> {GID: count} (named by ignored_commands
        # and outside_descriptions, once the graph knows the nodes)
        self._ignored: dict[str, dict[bytes, int]] = {}
        self._outside: dict[str, dict[bytes, int]] = {}
        self._names: dict[bytes, str] = {}
        #: Bodies not in the scenario that announced themselves: ``name -> {publishers, counts}``.
        self.ghosts: dict[str, dict] = {}
        self._last_progress_s = created_s
        self._last_warning_s = created_s
        self._state_odoms: list = []
        self._state_ward: bytes = b""
        self._tick_timer = None
        self._tick_times: list[float] = []
        #: Realtime: the clock is held at state 0 until this (monotonic s) or every answer (lifecycle._hold);
        #: how long it was held (s of wall time).
        self._hold_until_s: Optional[float] = None
        self.start_hold_s = 0.0
        self._throttle = WarningThrottle(WARNING_PERIOD_S)
        # the topic list is scanned again only when the graph may have changed (graph.TopicList)
        self.graph = GraphWatcher(self, rc.DESCRIPTION_TYPE, TopicList(rescan_s=GRAPH_RESCAN_S), self.names)
        #: Bad input dropped, by ``topic: field``.
        self.rejected: dict[str, int] = {}
        self.published = {"odom": 0, "ward_state": 0, "clock": 0, "markers": 0, "tf": 0, "diagnostics": 0}
        self.recorder = Recorder(Path(cfg.bag) if cfg.bag else None, sc, cfg.params)
        #: The end of the run: commands received per (agent, publisher GID); each agent's count of the
        #: commands it sent in the run, from its /diagnostics once the run ended (run_status).
        self._cmd_received: dict[tuple[str, bytes], int] = {}
        self._run_commands: dict[str, int] = {}
        self._drained = False

    def _wire(self) -> None:
        """Publishers and subscriptions: the states out, every controlled agent's topics in, the bodies
        nobody controls described."""
        cfg, sc = self.config, self.config.scenario
        self._odom_pub = {a.name: self.create_publisher(Odometry, self.names.agent_topic(a.name, "odom"),
                                                        STATE_QOS) for a in sc.agents}
        #: Shared perception: every body's state in one message per tick (furniture_dsm.ros.ward_state).
        self._ward_pub = self.create_publisher(WardState, self.names.ward_state, STATE_QOS)
        self._clock_pub = self.create_publisher(Clock, self.names.topic(CLOCK_TOPIC), CLOCK_QOS)
        self._markers_pub = self.create_publisher(MarkerArray, self.names.topic(MARKERS_TOPIC), STATE_QOS)
        self._tf_pub = self.create_publisher(TFMessage, self.names.topic(TF_TOPIC), TF_QOS)
        self._latched_pubs = []
        self._run_pub = self.create_publisher(String, self.names.run, LATCHED_QOS)
        latched = [(String, SCENARIO_TOPIC, scenario_string(sc)), (String, PARAMS_TOPIC, params_string(cfg.params))]
        if sc.walls:  # without walls no publisher: the agents then wait for none (and the graph is as before)
            latched += [(Walls, WALLS_TOPIC, walls_msg(sc.walls)),
                        (MarkerArray, WALL_MARKERS_TOPIC, wall_markers(sc.walls))]
        for msg_type, topic, msg in latched:
            pub = self.create_publisher(msg_type, self.names.topic(topic), LATCHED_QOS)  # (recorded at the bag's start)
            pub.publish(msg)
            self._latched_pubs.append(pub)
        self.health = SimHealth(f"{self.graph.own_name}: simulator", sc.dt, not cfg.lockstep)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, self.names.diagnostics, DIAGNOSTICS_QOS)
        self.create_subscription(DiagnosticArray, self.names.diagnostics, self._on_diagnostics, DIAGNOSTICS_QOS,
                                 raw=True)
        uncontrolled = [a for a in sc.agents if not a.controlled]
        # the bodies nobody controls, described on /ward/descriptions too (where the agents read them):
        # one writer, latched with a depth of one per body, so that a late agent gets every one
        self._ward_desc_pub = (self.create_publisher(AgentDescription, self.names.ward_descriptions,
                                                     ward_descriptions_qos(len(uncontrolled)))
                               if uncontrolled else None)
        for a in sc.agents:
            if a.controlled:
                self._subscribe_agent(a.name)
            else:
                self._speak_for(a)

    def _identify(self, msg_type, topic: str, callback, qos) -> IdentifiedSubscription:
        """A subscription whose callback gets ``(data, publisher GID)``."""
        sub = IdentifiedSubscription(self, msg_type, topic, qos, callback)
        self._identified.append(sub)
        return sub

    def destroy_node(self) -> None:
        for sub in getattr(self, "_identified", ()):
            sub.destroy()
        super().destroy_node()

    def _subscribe_agent(self, name: str) -> None:
        """The topics a controlled agent publishes: commands, goals, its description and footprint."""
        fp_topic = self.names.agent_topic(name, "footprint")
        self.subscribe_commands(name)
        self.create_subscription(PoseStamped, self.names.agent_topic(name, "goal"), lambda d: self._on_goal(name, d),
                                 STATE_QOS, raw=True)
        self._identify(AgentDescription, self.names.agent_topic(name, "description"),
                       lambda d, g: self._on_description(name, d, g), LATCHED_SUBSCRIPTION_QOS)
        self.create_subscription(PolygonStamped, fp_topic, lambda d: self._on_footprint(fp_topic, d),
                                 LATCHED_SUBSCRIPTION_QOS, raw=True)

    def subscribe_commands(self, name: str) -> None:
        """(Re)create the subscription of ``/<name>/cmd_vel`` (a new one matches the agent's publisher
        afresh: what it published before is not delivered, the QoS being volatile)."""
        old = self._cmd_subs.pop(name, None)
        if old is not None:
            self._identified.remove(old)
            old.destroy()
        self._cmd_subs[name] = self._identify(Twist, self.names.agent_topic(name, "cmd_vel"),
                                              lambda d, g: self._on_cmd(name, d, g), CMD_SUBSCRIPTION_QOS)

    def _speak_for(self, agent) -> None:
        """A body nobody controls: the simulator publishes (and records) its description and footprint."""
        desc = serialize_message(rc.description_msg(agent.name, agent.footprint, agent.priority))
        fp = serialize_message(rc.footprint_polygon_msg(agent.name, agent.footprint))
        for topic, msgtype, data in ((self.names.agent_topic(agent.name, "description"), AgentDescription, desc),
                                     (self.names.agent_topic(agent.name, "footprint"), PolygonStamped, fp)):
            pub = self.create_publisher(msgtype, topic, LATCHED_QOS)
            pub.publish(data)
            self._latched_pubs.append(pub)
            self._record(topic, data, 0)
        self._ward_desc_pub.publish(desc)

    def _validate_parameters(self, changed: list[Parameter]) -> SetParametersResult:
        values = parameters.values(self, SIM_PARAMETERS)
        for p in changed:
            values[p.name] = parameters.plain(p)
        values["bag"] = ""  # the bag directory exists by now; it is read-only anyway
        values["trajectory_file"] = values["stats_file"] = ""
        try:
            new = sim_config(values)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.config = SimConfig(**{**self.config.__dict__, "timeout_s": new.timeout_s,
                                   "exit_on_done": new.exit_on_done, "cmd_timeout_s": new.cmd_timeout_s,
                                   "startup_timeout_s": new.startup_timeout_s, "marker_every": new.marker_every,
                                   "allow_teleop": new.allow_teleop, "source_timeout_s": new.source_timeout_s})
        self._operators.clear()
        self.run.cmd_timeout_s = new.cmd_timeout_s
        return SetParametersResult(successful=True)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``sim_node``.

    Exit status: 0 when the run ended (converged or not, or stopped by SIGINT/SIGTERM), 1 when the
    agents never came up, 2 with one line ``error: ...`` for a bad parameter or scenario, or when another node
    publishes a body's odometry at the start (refused).
    """

    argv = list(sys.argv if argv is None else argv)
    if answer_help(argv, "sim_node", "--ros-args -p scenario:=FILE|NAME [-p mode:=realtime|lockstep] [-p bag:=DIR] ...",
                   "The kinematic simulator of a scenario over ROS 2: integrates every holonomic body from its "
                   "agent's /<name>/cmd_vel, publishes /ward/state, /<name>/odom, /tf, /clock, /markers and "
                   "/diagnostics, and records an MCAP bag (docs/ros.md).", SIM_PARAMETERS):
        return 0

    def stopped(node: SimNode, why: str) -> None:
        if why != "done":
            node.get_logger().info(f"{why}: stopping")

    status, node = run_node(argv, SimNode,
                            done=lambda node: node.done is not None and node.config.exit_on_done and node.drained(),
                            on_stop=stopped, cleanup=SimNode.close)
    if node is None:
        return status
    if node.refusal is not None:
        print(f"error: {node.refusal}", file=sys.stderr)
        return 2
    print(f"sim_node: {node.summary()}", file=sys.stderr)
    return 1 if node.done == STARTUP_TIMEOUT else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
