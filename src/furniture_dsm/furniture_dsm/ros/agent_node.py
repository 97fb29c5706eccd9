"""``agent_node``: one piece of furniture, deciding its own motion from what it hears (ROS 2).

Run: ``ros2 run furniture_dsm agent_node --ros-args -p name:=bed1 -p goal:="[4.0, 2.0, 0.0]"``
(parameters in :data:`furniture_dsm.agent.config.AGENT_PARAMETERS`; ``-p name:=X`` also puts the
node in namespace ``/X``, so several agents never share a node name; with ``-r __ns:=/ward2`` in
``/ward2/X``, its ward ``/ward2``: :mod:`.names`).

Topics of agent ``<name>`` (in the default namespace; in a ward pushed into ``/ward2``, each under
``/ward2``, as every name below):

- publishes ``/<name>/description`` (furniture_msgs/AgentDescription: footprint, margin, control
  points, priority, control law, protocol version) and ``/<name>/footprint`` (geometry_msgs/PolygonStamped,
  body frame), both latched (reliable, transient local), and ``/<name>/cmd_vel`` (geometry_msgs/Twist,
  body frame, REP 103; the ROS default QoS: reliable, volatile, depth 10); the description carries the GID of the
  cmd_vel publisher, the only one the simulator obeys;
- subscribes ``/<name>/odom`` (nav_msgs/Odometry), ``/<name>/goal`` (geometry_msgs/PoseStamped in
  ``map``), with ``operators`` set ``/<name>/operator/cmd_vel`` (geometry_msgs/Twist, body frame: shared
  control, :mod:`furniture_dsm.agent.operator`), ``/ward/state`` (furniture_msgs/WardState: every body's
  state at one tick, :mod:`.ward_state`; the neighbours' states come from it alone) and, for every
  other agent found in the ROS graph (a ``/<other>/description`` with a publisher), its description.
  No central list: agents that appear are subscribed; an agent is dropped once its description has no
  publisher and the ward state no longer holds it.
  Realtime, the ward state and the descriptions are read when the agent answers (and the
  descriptions every discovery period; :mod:`.peers`: one wake-up per control period, not one per
  message, and a wait set that does not grow with the neighbours); lockstep, one callback per message.
  Realtime, an own state answered late is compensated, and one too old is answered with zero
  (docs/latency.md).
  The own odometry and the ward state are taken from the state source's publisher alone, each
  description from one publisher (:mod:`furniture_dsm.sources`): the messages of any other are
  ignored, counted and reported; a new publisher replaces a silent or departed one (a restarted
  simulator: the agent then starts over, as it does when its clock goes back).

The node only wires; the logic is in :mod:`furniture_dsm.agent` and the message conversion in
:mod:`furniture_dsm.ros.convert`. Its callbacks are grouped by concept in the modules beside it:
:mod:`.agent_trust` (the graph, the publishers each topic is taken from, the descriptions believed),
:mod:`.agent_inputs` (odometry, ward state, goal, operator, the run's end), :mod:`.agent_answer`
(decisions and commands) and :mod:`.agent_reports` (counters, warnings, ``/diagnostics``). It never
spins itself: ``main()`` does.
"""

from __future__ import annotations

import sys
import time
from typing import Optional, Sequence

import numpy as np
from geometry_msgs.msg import PolygonStamped, PoseStamped, Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import String
from furniture_msgs.msg import AgentDescription, WardState

from ..agent.config import AGENT_PARAMETERS, SOURCE, AgentConfig, agent_config, scenario_defaults
from ..agent.decision import own_bodies
from ..agent.health import AgentHealth
from ..agent.latency import CommandHistory, LatencyClock
from ..agent.neighbours import PeerTable
from ..agent.operator import OperatorInput
from ..agent.progress import UrgencyTracker
from ..agent.responder import Responder
from ..agent.throttle import WarningThrottle
from ..errors import ConfigError
from ..scenario import NAME_PATTERN
from ..agent.decision import warm_up
from ..sources import Claimants, SourceTable
from . import convert as rc
from . import parameters
from .agent_answer import AgentAnswering
from .agent_inputs import OPERATOR_TOPIC, AgentInputs
from .agent_reports import WARNING_PERIOD_S, AgentReports, new_stats
from .agent_trust import NEIGHBOUR_LOG_PERIOD_S, AgentTrust
from .agent_walls import AgentWalls
from .diagnostics import DIAGNOSTICS_PERIOD_S
from .graph import RESCAN_PERIODS, GraphWatcher, TopicList
from .identity import IdentifiedSubscription, gid_text, publisher_gid
from .names import AGENT_NODE, WardNames, agent_namespace, parent_namespace, pushed_namespace
from .odometry import OdometryReader
from .peers import PeerInbox
from .qos import (COMMAND_QOS, DIAGNOSTICS_QOS, LATCHED_QOS, LATCHED_SUBSCRIPTION_QOS, ODOM_SUBSCRIPTION_QOS,
                  OPERATOR_SUBSCRIPTION_QOS, STATE_QOS, WARD_DESCRIPTIONS_SUBSCRIPTION_QOS, ward_descriptions_qos)
from .runtime import answer_help, run_node

__all__ = ["AgentNode", "main", "name_from_args"]
#: Until its first ward state (the simulator took every agent and started), the description is sent
#: again this often (s). Sent once, a latched sample can be lost: a reader's history is shared by every
#: writer of the topic, so a stranger re-describing the bed 10 times before the simulator read it
#: pushed the bed's own out, and the simulator waited for it until its start-up timeout (a CI run).
DESCRIPTION_REPEAT_S = 1.0
#: Realtime: while a state waits for its neighbours' states, look for them every this fraction of
#: the control period (5 ms at 20 Hz; the simulator publishes a step's odometries within a few ms).
PEER_WAIT_FRACTION = 0.1


def name_from_args(argv: Sequence[str]) -> Optional[str]:
    """The value of ``-p name:=X`` / ``--param name:=X`` among ROS arguments, else None."""
    args = list(argv)
    for i, a in enumerate(args[:-1]):
        if a in ("-p", "--param") and args[i + 1].startswith("name:="):
            return args[i + 1].split(":=", 1)[1]
    return None


class AgentNode(AgentTrust, AgentInputs, AgentWalls, AgentAnswering, AgentReports, Node):
    """One agent: parameters, publishers, subscriptions and timers around :mod:`furniture_dsm.agent`.

    Its concerns are split by concept into mixins: whom it believes (:class:`.agent_trust.AgentTrust`),
    what it hears (:class:`.agent_inputs.AgentInputs`), how it answers (:class:`.agent_answer.AgentAnswering`)
    and what it reports (:class:`.agent_reports.AgentReports`); this class sets up their state and wires them.

    Parameters
    ----------
    name : the agent's name (also the node's namespace, ``<ward>/<name>``); None: from the ``name``
        parameter (and else the last component of the node's namespace).
    context, parameter_overrides, cli_args : passed to :class:`rclpy.node.Node`.
    topics : the graph's topic list shared with the other agents of this process (a container),
        or None (its own).
    process_args : the arguments the context was initialised with (``rclpy.init(args=...)``, as ``main``
        does with the command line), read for a namespace they push (``--ros-args -r __ns:=/ward2``): the
        agent's node is then ``/ward2/<name>/agent`` and its ward ``/ward2`` (:mod:`.names`). A push in
        ``cli_args`` is read too. A push the node is not told of is an error (its node would be
        ``/ward2/agent``, every agent's).

    Raises
    ------
    ConfigError
        A parameter is invalid (``parameter: FIELD: PROBLEM``); the node is destroyed first.
    """

    def __init__(self, name: Optional[str] = None, *, context=None,
                 parameter_overrides: Optional[Sequence[Parameter]] = None, cli_args=None,
                 topics: Optional[TopicList] = None, process_args: Optional[Sequence[str]] = None):
        # an invalid name is not made a namespace (rclpy would raise its own traceback): _setup's check
        # of the name parameter gives the one-line error
        pushed = pushed_namespace(cli_args) or pushed_namespace(process_args)
        namespace = agent_namespace(name, pushed) if name and NAME_PATTERN.match(name) else None
        if pushed is not None and namespace is not None:
            # rcl replaces a node's namespace with a pushed one: this node's own rule, first, wins
            cli_args = ["--ros-args", "-r", f"__ns:={namespace}", "--", *(cli_args or [])]
        super().__init__(AGENT_NODE, namespace=namespace, context=context, cli_args=cli_args,
                         parameter_overrides=list(parameter_overrides or []))
        self._topics = topics
        try:
            self._setup(name)
        except BaseException:
            self.destroy_node()
            raise

    # -- wiring ------------------------------------------------------------------------------

    def _setup(self, name: Optional[str]) -> None:
        self._configure(name)
        self._init_state()
        self._wire()
        cfg, n = self.config, self.agent_name
        self.health = AgentHealth(f"{self.graph.own_name}: health", n, None if cfg.lockstep else cfg.period_s,
                                   report_period_s=DIAGNOSTICS_PERIOD_S)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, self.names.diagnostics, DIAGNOSTICS_QOS)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._publish_description()
        self._repeat_description = self.create_timer(DESCRIPTION_REPEAT_S, self._on_repeat_description)
        self._discover()
        self.get_logger().info(
            f"agent {n}: {self.config.footprint.describe()}, priority {self.config.priority:g}, "
            f"{self.config.law}, {'lockstep' if self.config.lockstep else 'realtime'} "
            f"at {self.config.rate_hz:g} Hz"
            f", cmd_vel publisher {gid_text(self.cmd_vel_gid)}"
            + (f"; shared control by {', '.join(cfg.operators)} on {self.names.agent_topic(n, OPERATOR_TOPIC)}"
               if cfg.operators else ""))

    def _configure(self, name: Optional[str]) -> None:
        """Declare the parameters (the scenario's body as their defaults, when one is given) and validate them."""
        defaults = {"name": name} if name else {}
        given = getattr(self, "_parameter_overrides", {})
        if "scenario" in given and given["scenario"].value:  # the body from the scenario, unless given too
            own = name or (given["name"].value if "name" in given else "") or self.get_namespace().strip("/")
            defaults.update(scenario_defaults(str(given["scenario"].value), own.split("/")[-1]))
        parameters.declare(self, AGENT_PARAMETERS, defaults or None)
        values = self._parameter_values()
        if not values["name"]:
            values["name"] = self.get_namespace().strip("/").split("/")[-1]
        namespace = self.get_namespace()
        #: The agent's ward: the namespace its node's namespace is in, and the names of its topics there.
        self.names = WardNames(parent_namespace(namespace))
        self.config: AgentConfig = agent_config(values, ward_namespace=self.names.namespace)
        if namespace.rstrip("/").rsplit("/", 1)[-1] != self.config.name:
            raise ConfigError(SOURCE, "name", f"{self.config.name}: the agent's node must be in the namespace "
                              f"<ward>/{self.config.name}, not {namespace} (a namespace pushed on a process is "
                              "given to the AgentNode made in it as process_args, as main() does)")
        parameters.finish(self, AGENT_PARAMETERS)
        warm_up()  # load the compiled law now, not in the first control period
        self.agent_name = self.config.name
        self._pending_config: Optional[AgentConfig] = None

    def _init_state(self) -> None:
        """What the agent knows and counts, before anything is heard (the inbox and graph watcher too)."""
        cfg = self.config
        self.peers = PeerTable(cfg.params.convergence.symmetric_rectangle_heading, stale_after_s=cfg.stale_after_s,
                               stale_speed_m_s=cfg.params.limits.max_linear_speed,
                               stale_margin_max_m=cfg.stale_margin_max_m, rewind_after_s=cfg.period_s,
                               wait_for_descriptions=True)
        self.responder = Responder(cfg.lockstep, cfg.period_s)
        self.urgency = UrgencyTracker(cfg.priority, cfg.params, self._symmetric(cfg), cfg.urgency)
        self._own = own_bodies(cfg, np.zeros(3))
        self._pose: Optional[np.ndarray] = None
        # when the own state answered was published (latency compensation)
        self._own_source_ns: Optional[int] = None
        self.latency = LatencyClock()
        self.sent = CommandHistory(cfg.max_latency_s + cfg.period_s)
        self._goal: Optional[np.ndarray] = None if cfg.goal is None else np.asarray(cfg.goal)
        self._goal_held = cfg.goal is None  # no goal given: hold the first pose (reset with a new run)
        self._last_twist: Optional[np.ndarray] = None
        self._answer_subscribers = 0  # subscriptions matched with the command publisher at the last answer
        #: Per neighbour, the last valid description of every publisher heard, and the one taken.
        self.descriptions = Claimants()
        self._stopped = False
        self._unknown_said: tuple = ()  # the undescribed bodies of the ward state last said (agent_answer)
        #: Why the simulator ended the run (its /furniture_sim/run), None while it runs.
        self._run_ended: Optional[str] = None
        #: The neighbours followed: present in the graph (a /<x>/description with a publisher) or still sending
        #: states; their descriptions come on /ward/descriptions (rc.WARD_DESCRIPTIONS_TOPIC).
        self._followed: set[str] = set()
        self._identified: list[IdentifiedSubscription] = []
        self._odom_reader: Optional[OdometryReader] = None  # the own odometry's
        #: The bodies of the last ward state taken (None before the first): a described neighbour
        #: missing from it sends no state and is not waited for.
        self._ward_names: Optional[frozenset] = None
        self._ward_names_seen: Optional[tuple] = None  # the names tuple _ward_names was made from
        self._last_ward = None  # the last ward state taken: a neighbour described later takes its state from it
        # realtime: the ward state is read when answering (PeerInbox), and while a state waits for
        # its neighbours a timer looks again every PEER_WAIT_FRACTION of a period;
        # lockstep (deterministic, not a scale setting): one callback per message
        self._inbox: Optional[PeerInbox] = (None if cfg.lockstep
                                            else PeerInbox(self.get_namespace(), self.context, self.names))
        self._retry = None
        self._drained_for_ns: Optional[int] = None  # the pending state of the last full inbox drain
        self._describing = False  # descriptions are being taken from the inbox: answer after, not during
        if self._topics is None:  # one agent in this process: its own topic list
            self._topics = TopicList(rescan_s=RESCAN_PERIODS * cfg.discovery_period_s)
        self.graph = GraphWatcher(self, rc.DESCRIPTION_TYPE, self._topics, self.names)
        #: The publisher every odometry is taken from (the simulator), and every neighbour's description.
        self.odom_sources = SourceTable(cfg.source_timeout_s)
        self._throttle = WarningThrottle(WARNING_PERIOD_S)
        self._neighbour_log = WarningThrottle(NEIGHBOUR_LOG_PERIOD_S)
        self._published_priority = cfg.priority
        self._description_stamp_ns: Optional[int] = None
        #: Counters for tests and diagnostics (:func:`~furniture_dsm.ros.agent_reports.new_stats`).
        self.stats = new_stats()
        self.last_decision = None

    def _wire(self) -> None:
        """Publishers, subscriptions and timers."""
        cfg, n = self.config, self.agent_name
        self._desc_pub = self.create_publisher(AgentDescription, self.names.agent_topic(n, "description"), LATCHED_QOS)
        # the same description on the shared topic, the one the neighbours read (O(N) endpoints in the ward)
        self._ward_desc_pub = self.create_publisher(AgentDescription, self.names.ward_descriptions,
                                                    ward_descriptions_qos(1))
        self._footprint_pub = self.create_publisher(PolygonStamped, self.names.agent_topic(n, "footprint"), LATCHED_QOS)
        self._cmd_pub = self.create_publisher(Twist, self.names.agent_topic(n, "cmd_vel"), COMMAND_QOS)
        #: The GID of this agent's cmd_vel publisher, announced in its description.
        self.cmd_vel_gid = publisher_gid(self._cmd_pub)
        # odometry arrives raw with its publisher and is read by an OdometryReader (N x N per step)
        self._own_odom = self._identify(Odometry, self.names.agent_topic(n, "odom"), self._on_own_odom,
                                        source_time=True)
        self.create_subscription(PoseStamped, self.names.agent_topic(n, "goal"), self._on_goal, STATE_QOS, raw=True)
        self._identify(String, self.names.run, self._on_run, LATCHED_SUBSCRIPTION_QOS)
        self._wire_walls()
        if self._inbox is None:  # lockstep: one callback per ward state and description; realtime: the inbox
            self._identify(WardState, self.names.ward_state, self._on_ward_state)
            self._identify(AgentDescription, self.names.ward_descriptions, self._on_shared_description,
                           WARD_DESCRIPTIONS_SUBSCRIPTION_QOS)
        #: Shared control: the operator's twist, while it comes, sets the goal the law aims at.
        self.operator = OperatorInput(cfg.operator_timeout_s)
        if cfg.operators:
            self._identify(Twist, self.names.agent_topic(n, OPERATOR_TOPIC), self._on_operator,
                           OPERATOR_SUBSCRIPTION_QOS)
        self._watchdog = self.create_timer(self.config.period_s, self._on_watchdog)
        if self._inbox is not None:
            self._retry = self.create_timer(PEER_WAIT_FRACTION * self.config.period_s, self._try_answer)
            self._retry.cancel()
        self._discovery = self.create_timer(self.config.discovery_period_s, self._discover)

    def _on_repeat_description(self) -> None:
        """Send the description again until the first ward state came (:data:`DESCRIPTION_REPEAT_S`)."""
        if self._last_ward is not None:
            self._repeat_description.cancel()
            return
        self._publish_description(self._published_priority, footprint=False, repeat=True)

    def _identify(self, msg_type, topic: str, callback, qos=ODOM_SUBSCRIPTION_QOS,
                  source_time: bool = False) -> IdentifiedSubscription:
        """A subscription whose callback gets ``(data, publisher GID)`` (and ``source_ns``, see
        :class:`IdentifiedSubscription`)."""
        sub = IdentifiedSubscription(self, msg_type, topic, qos, callback, source_time=source_time)
        self._identified.append(sub)
        return sub

    def _unidentify(self, sub) -> None:
        if isinstance(sub, IdentifiedSubscription):
            self._identified.remove(sub)
            sub.destroy()
        elif sub is not None:  # None: a neighbour's odometry held by the inbox
            self.destroy_subscription(sub)

    def _parameter_values(self) -> dict:
        return parameters.values(self, AGENT_PARAMETERS)

    @staticmethod
    def _symmetric(cfg: AgentConfig) -> bool:
        return cfg.params.convergence.symmetric_rectangle_heading and cfg.footprint.pi_symmetric

    def _publish_description(self, priority: Optional[float] = None, footprint: bool = True,
                             repeat: bool = False) -> None:
        """The latched description (with ``priority``: default the current effective one); ``repeat``: the
        same one sent again before the start, counted apart (``description_repeats``)."""
        priority = self.urgency.priority if priority is None else float(priority)
        stamp_ns = max(0, self.stats["last_stamp_ns"])  # the latest state's (simulated) time
        msg = rc.description_msg(self.agent_name, self.config.footprint, priority, self.config.law, stamp_ns,
                                 self.cmd_vel_gid)
        self._desc_pub.publish(msg)
        self._ward_desc_pub.publish(msg)
        self._published_priority = priority
        self.stats["description_repeats" if repeat else "descriptions"] += 1
        if footprint:
            self._footprint_pub.publish(rc.footprint_polygon_msg(self.agent_name, self.config.footprint))

    # -- parameters ----------------------------------------------------------------------------

    def _validate_parameters(self, changed: list[Parameter]) -> SetParametersResult:
        values = self._parameter_values()
        values["name"] = self.agent_name
        for p in changed:
            if p.name in values:
                values[p.name] = parameters.plain(p)
        reload = any(p.name == "params_file" for p in changed)
        try:
            self._pending_config = agent_config(values, None if reload else self.config.params,
                                                ward_namespace=self.names.namespace)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, changed: list[Parameter]) -> None:
        new, self._pending_config = self._pending_config, None
        if new is None:
            return
        old, self.config = self.config, new
        if (old.footprint, old.priority, old.law) != (new.footprint, new.priority, new.law):
            self.urgency = UrgencyTracker(new.priority, new.params, self._symmetric(new), new.urgency)
            self._own = own_bodies(new, np.zeros(3))
            self._publish_description()
        if new.goal != old.goal and new.goal is not None:
            self._goal_held = False
            self._set_goal(np.asarray(new.goal, float))
        self.peers.stale_after_s = new.stale_after_s
        self.peers.stale_margin_max_m = new.stale_margin_max_m
        self.peers.stale_speed_m_s = new.params.limits.max_linear_speed
        self.peers.rewind_after_s = new.period_s
        self.odom_sources.timeout_s = new.source_timeout_s
        self.operator.timeout_s = new.operator_timeout_s
        self.sent.keep_ns = int((new.max_latency_s + new.period_s) * 1e9)  # the latency parameters are read per answer
        if new.rate_hz != old.rate_hz:
            self.responder.period_s = new.period_s
            self.health.deadline_s = None if new.lockstep else new.period_s
            self.destroy_timer(self._watchdog)
            self._watchdog = self.create_timer(new.period_s, self._on_watchdog)
            if self._retry is not None:
                self.destroy_timer(self._retry)
                self._retry = self.create_timer(PEER_WAIT_FRACTION * new.period_s, self._try_answer)
                self._retry.cancel()
        if new.discovery_period_s != old.discovery_period_s:
            self.destroy_timer(self._discovery)
            self._discovery = self.create_timer(new.discovery_period_s, self._discover)
            self._topics.rescan_s = RESCAN_PERIODS * new.discovery_period_s

    def _now_s(self) -> float:
        return time.monotonic()

    def destroy_node(self) -> None:
        for sub in list(getattr(self, "_identified", ())):
            self._unidentify(sub)
        inbox = getattr(self, "_inbox", None)
        if inbox is not None:
            self._inbox = None
            inbox.destroy()
        super().destroy_node()

    @property
    def goal(self) -> Optional[np.ndarray]:
        """The current goal [x, y, yaw] (map), None before it is known."""
        return None if self._goal is None else self._goal.copy()


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``agent_node``; exit 2 with one line ``error: parameter: FIELD: PROBLEM``.

    Ends cleanly on SIGINT/SIGTERM (exit 0) after commanding zero.
    """
    argv = list(sys.argv if argv is None else argv)
    if answer_help(argv, "agent_node", "[--ros-args -p name:=NAME [-p scenario:=ward] [-p KEY:=VALUE ...]]",
                   "One piece of furniture: its own rclpy node, deciding its velocity with safe-HDSM from its "
                   "neighbours (/ward/state, /ward/descriptions) and publishing /<name>/cmd_vel (docs/ros.md).",
                   AGENT_PARAMETERS):
        return 0

    def stopped(node: AgentNode, why: str) -> None:
        node.stop_command()
        node.drain_peers()
        node.get_logger().info(f"{why}: stopping; {node.stats_line()}")

    status, _node = run_node(argv, lambda: AgentNode(name_from_args(argv), process_args=argv), on_stop=stopped)
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
