"""``agent_node``: one piece of furniture, deciding its own motion from what it hears (ROS 2).

Run: ``ros2 run furniture_dsm agent_node --ros-args -p name:=bed1 -p goal:="[4.0, 2.0, 0.0]"``
(parameters in :data:`furniture_dsm.agent.config.AGENT_PARAMETERS`; ``-p name:=X`` also puts the
node in namespace ``/X``, so several agents never share a node name).

Topics of agent ``<name>``:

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
:mod:`furniture_dsm.ros.convert`. It never spins itself: ``main()`` does.
"""

from __future__ import annotations

import sys
import time
import traceback
from typing import Optional, Sequence

import numpy as np
import rclpy.duration
from geometry_msgs.msg import PolygonStamped, PoseStamped, Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import String
from furniture_msgs.msg import AgentDescription, WardState


from ..agent.config import AGENT_PARAMETERS, DESCRIPTION_MIN_PERIOD_S, AgentConfig, agent_config, scenario_defaults
from ..agent.decision import decide, latency_compensated, own_bodies, too_late
from ..agent.health import AgentHealth
from ..agent.latency import CommandHistory, LatencyClock
from ..agent.neighbours import PeerTable
from ..agent.operator import ANY_OPERATOR, OperatorInput
from ..agent.progress import UrgencyTracker
from ..agent.responder import Responder
from ..agent.throttle import WarningThrottle
from ..errors import ConfigError, bounded
from ..scenario import NAME_PATTERN
from ..law.controller import warm_up
from ..law.inputs import check_state
from ..sources import FOREIGN, REBOUND, Claimants, SourceTable
from . import convert as rc
from .cdr import twist_cdr
from . import parameters
from .diagnostics import DIAGNOSTICS_PERIOD_S, DIAGNOSTICS_TOPIC, diagnostic_array
from .graph import RESCAN_PERIODS, GraphWatcher, TopicList
from .identity import IdentifiedSubscription, gid_text, publisher_gid
from .odometry import OdometryReader
from .peers import PeerInbox
from .qos import (COMMAND_QOS, DIAGNOSTICS_QOS, LATCHED_QOS, LATCHED_SUBSCRIPTION_QOS, ODOM_SUBSCRIPTION_QOS,
                  OPERATOR_SUBSCRIPTION_QOS, STATE_QOS, WARD_DESCRIPTIONS_SUBSCRIPTION_QOS, ward_descriptions_qos)
from .run_status import RUN_TOPIC, parse_run
from .ward_state import WARD_STATE_TOPIC, ward_state_from_cdr
from .runtime import answer_help, run_node

__all__ = ["AgentNode", "main", "name_from_args"]
#: At most one warning per kind of bad input (topic and field) per this period (s).
WARNING_PERIOD_S = 5.0
#: At most one "neighbour X: ..." line per this many seconds (s); the others are counted in it.
NEIGHBOUR_LOG_PERIOD_S = 1.0
#: Until its first ward state (the simulator took every agent and started), the description is sent
#: again this often (s). Sent once, a latched sample can be lost: a reader's history is shared by every
#: writer of the topic, so a stranger re-describing the bed 10 times before the simulator read it
#: pushed the bed's own out, and the simulator waited for it until its start-up timeout (a CI run).
DESCRIPTION_REPEAT_S = 1.0
#: Where an operator steers the agent (shared control, parameter ``operators``): ``/<name>/operator/cmd_vel``.
OPERATOR_TOPIC = "operator/cmd_vel"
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


class AgentNode(Node):
    """One agent: parameters, publishers, subscriptions and timers around :mod:`furniture_dsm.agent`.

    Parameters
    ----------
    name : the agent's name (also the node namespace); None: from the ``name`` parameter.
    context, parameter_overrides, cli_args : passed to :class:`rclpy.node.Node`.
    topics : the graph's topic list shared with the other agents of this process (a container),
        or None (its own).

    Raises
    ------
    ConfigError
        A parameter is invalid (``parameter: FIELD: PROBLEM``); the node is destroyed first.
    """

    def __init__(self, name: Optional[str] = None, *, context=None,
                 parameter_overrides: Optional[Sequence[Parameter]] = None, cli_args=None,
                 topics: Optional[TopicList] = None):
        # an invalid name is not made a namespace (rclpy would raise its own traceback): _setup's check
        # of the name parameter gives the one-line error
        namespace = f"/{name}" if name and NAME_PATTERN.match(name) else None
        super().__init__("agent", namespace=namespace, context=context, cli_args=cli_args,
                         parameter_overrides=list(parameter_overrides or []))
        self._topics = topics
        try:
            self._setup(name)
        except BaseException:
            self.destroy_node()
            raise

    # -- wiring ------------------------------------------------------------------------------

    def _setup(self, name: Optional[str]) -> None:
        defaults = {"name": name} if name else {}
        given = getattr(self, "_parameter_overrides", {})
        if "scenario" in given and given["scenario"].value:  # the body from the scenario, unless given too
            own = name or (given["name"].value if "name" in given else "") or self.get_namespace().strip("/")
            defaults.update(scenario_defaults(str(given["scenario"].value), own.split("/")[-1]))
        parameters.declare(self, AGENT_PARAMETERS, defaults or None)
        values = self._parameter_values()
        if not values["name"]:
            values["name"] = self.get_namespace().strip("/").split("/")[-1]
        self.config: AgentConfig = agent_config(values)
        parameters.finish(self, AGENT_PARAMETERS)
        warm_up()  # load the compiled law now, not in the first control period
        self.agent_name = self.config.name
        self._pending_config: Optional[AgentConfig] = None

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
        self._last_ward = None  # the last ward state taken: a neighbour described later takes its state from it
        # realtime: the ward state is read when answering (PeerInbox), and while a state waits for
        # its neighbours a timer looks again every PEER_WAIT_FRACTION of a period;
        # lockstep (deterministic, not a scale setting): one callback per message
        self._inbox: Optional[PeerInbox] = None if cfg.lockstep else PeerInbox(self.get_namespace(), self.context)
        self._retry = None
        self._drained_for_ns: Optional[int] = None  # the pending state of the last full inbox drain
        self._describing = False  # descriptions are being taken from the inbox: answer after, not during
        if self._topics is None:  # one agent in this process: its own topic list
            self._topics = TopicList(rescan_s=RESCAN_PERIODS * cfg.discovery_period_s)
        self.graph = GraphWatcher(self, rc.DESCRIPTION_TYPE, self._topics)
        #: The publisher every odometry is taken from (the simulator), and every neighbour's description.
        self.odom_sources = SourceTable(cfg.source_timeout_s)
        self._throttle = WarningThrottle(WARNING_PERIOD_S)
        self._neighbour_log = WarningThrottle(NEIGHBOUR_LOG_PERIOD_S)
        self._published_priority = cfg.priority
        self._description_stamp_ns: Optional[int] = None
        #: Counters for tests and diagnostics: ``rejected`` counts dropped bad messages by
        #: ``topic: field``; ``foreign`` messages ignored because another publisher than the one the
        #: topic is taken from sent them, by topic; ``published`` every cmd_vel sent (answers,
        #: repeated answers and watchdog stops); ``restarts``: new runs (a clock that went back, a new
        #: simulator).
        self.stats = {"answers": 0, "odom": 0, "peer_odom": 0, "duplicates": 0, "deferred": 0, "forced": 0,
                      "errors": 0, "published": 0, "watchdog_stops": 0, "out_of_order": 0, "stale_answers": 0,
                      "descriptions": 0, "rejected": {}, "foreign": {}, "repeated": 0, "resent": 0, "restarts": 0,
                      "cmd_vel_publishers_max": 0, "odom_publishers_max": 0, "ward_state_publishers_max": 0,
                      "last_stamp_ns": -1, "horizon_max_s": 0.0, "compensated": 0,
                      "horizon_sum_s": 0.0, "too_late": 0, "run_commands": 0, "unverified": 0,
                      "bad_input": 0, "operator_commands": 0, "ward_states": 0, "description_repeats": 0}
        self.last_decision = None

        n = self.agent_name
        self._desc_pub = self.create_publisher(AgentDescription, rc.agent_topic(n, "description"), LATCHED_QOS)
        # the same description on the shared topic, the one the neighbours read (O(N) endpoints in the ward)
        self._ward_desc_pub = self.create_publisher(AgentDescription, rc.WARD_DESCRIPTIONS_TOPIC,
                                                    ward_descriptions_qos(1))
        self._footprint_pub = self.create_publisher(PolygonStamped, rc.agent_topic(n, "footprint"), LATCHED_QOS)
        self._cmd_pub = self.create_publisher(Twist, rc.agent_topic(n, "cmd_vel"), COMMAND_QOS)
        #: The GID of this agent's cmd_vel publisher, announced in its description.
        self.cmd_vel_gid = publisher_gid(self._cmd_pub)
        # odometry arrives raw with its publisher and is read by an OdometryReader (N x N per step)
        self._identify(Odometry, rc.agent_topic(n, "odom"), self._on_own_odom, source_time=True)
        self.create_subscription(PoseStamped, rc.agent_topic(n, "goal"), self._on_goal, STATE_QOS, raw=True)
        self._identify(String, RUN_TOPIC, self._on_run, LATCHED_SUBSCRIPTION_QOS)
        if self._inbox is None:  # lockstep: one callback per ward state and description; realtime: the inbox
            self._identify(WardState, WARD_STATE_TOPIC, self._on_ward_state)
            self._identify(AgentDescription, rc.WARD_DESCRIPTIONS_TOPIC, self._on_shared_description,
                           WARD_DESCRIPTIONS_SUBSCRIPTION_QOS)
        #: Shared control: the operator's twist, while it comes, sets the goal the law aims at.
        self.operator = OperatorInput(cfg.operator_timeout_s)
        if cfg.operators:
            self._identify(Twist, rc.agent_topic(n, OPERATOR_TOPIC), self._on_operator,
                           OPERATOR_SUBSCRIPTION_QOS)
        self._watchdog = self.create_timer(self.config.period_s, self._on_watchdog)
        if self._inbox is not None:
            self._retry = self.create_timer(PEER_WAIT_FRACTION * self.config.period_s, self._try_answer)
            self._retry.cancel()
        self._discovery = self.create_timer(self.config.discovery_period_s, self._discover)
        self.health = AgentHealth(f"{self.graph.own_name}: health", n, None if cfg.lockstep else cfg.period_s)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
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
            + (f"; shared control by {', '.join(cfg.operators)} on {rc.agent_topic(n, OPERATOR_TOPIC)}"
               if cfg.operators else ""))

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

    def _warn(self, key: str, text: str) -> None:
        """A throttled warning about bad input (one per ``key`` per WARNING_PERIOD_S), counted;
        its text bounded (:func:`furniture_dsm.errors.bounded`)."""
        rejected = self.stats["rejected"]
        rejected[key] = rejected.get(key, 0) + 1
        self._say(key, text)

    def _say(self, key: str, text: str) -> None:
        held = self._throttle(key, self._now_s())
        if held is not None:
            self.get_logger().warning(bounded(text) + (f" ({held} more like it in the last {WARNING_PERIOD_S:g} s)"
                                                       if held else ""))

    def _foreign(self, topic: str, gid: bytes, what: str, why: Optional[str] = None,
                 count_as: Optional[str] = None) -> None:
        """A message of ``topic`` from another publisher than the one it is taken from: ignored, counted (under
        ``count_as``, default the topic), warned (``why``: the reason, default: the topic is taken from another
        publisher)."""
        foreign = self.stats["foreign"]
        counted = count_as or topic
        foreign[counted] = foreign.get(counted, 0) + 1
        key = f"{counted}: foreign"
        if self._throttle.would_say(key, self._now_s()):
            node = self.graph.node_of(topic, gid) or "a node the graph does not know yet"
            bound = self.odom_sources.bound(topic) or self.descriptions.table.bound(topic)
            why = why or f"it is taken from {self.graph.node_of(topic, bound) or 'its first publisher'}"
            self._say(key, f"ignoring {what} on {topic} from {node} (publisher {gid_text(gid)}): {why}")

    # -- parameters ----------------------------------------------------------------------------

    def _validate_parameters(self, changed: list[Parameter]) -> SetParametersResult:
        values = self._parameter_values()
        values["name"] = self.agent_name
        for p in changed:
            if p.name in values:
                values[p.name] = parameters.plain(p)
        reload = any(p.name == "params_file" for p in changed)
        try:
            self._pending_config = agent_config(values, None if reload else self.config.params)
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

    # -- callbacks ------------------------------------------------------------------------------

    def _now_s(self) -> float:
        return time.monotonic()

    def _odometry(self, name: str, data: bytes, gid: bytes) -> Optional[tuple]:
        """The agent's own odometry, checked and from its one publisher: ``(stamp, pose, twist, rebound)``,
        or None (dropped: too large, bad, or from a foreign publisher)."""
        topic = rc.agent_topic(name, "odom")
        try:
            rc.check_size(data, "odom", topic)
            if self._odom_reader is None:
                self._odom_reader = OdometryReader(name, topic)
            stamp, pose, twist = self._odom_reader(data)
            check_state(pose, twist, self.config.params.inputs, topic)  # the law's bounds, at the door
        except ConfigError as exc:
            self._warn(f"{topic}: {exc.field}", f"dropping odometry: {exc}")
            return None
        verdict = self._from_state_source(topic, gid, "odometry", self.config.own_odom_source)
        if verdict is None:
            return None
        return stamp, pose, twist, verdict == REBOUND

    def _from_state_source(self, topic: str, gid: bytes, what: str, source: Optional[str] = None) -> Optional[str]:
        """Whether a message of ``topic`` (the own odometry, the ward state) comes from the publisher of
        node ``source`` (default: the state source): the :mod:`furniture_dsm.sources` verdict, or None
        (dropped: foreign, or from a publisher the graph has not named yet)."""
        source = source or self.config.state_source
        if gid != self.odom_sources.bound(topic):  # a publisher not taken yet: is it the source?
            node = self.graph.node_of(topic, gid)
            if node is None:  # the graph has not named it yet (a few ms after its first message): not yet
                self.stats["unverified"] += 1
                return None
            if node != source:
                field = "odom_source" if source != self.config.state_source else "state_source"
                self._foreign(topic, gid, what, f"only {source}'s are acted on (parameter {field})")
                return None
        verdict = self.odom_sources.check(topic, gid, self._now_s(), lambda: self.graph.publisher_gids(topic))
        if verdict == FOREIGN:
            self._foreign(topic, gid, what)
            return None
        return verdict

    def _on_own_odom(self, data: bytes, gid: bytes, source_ns: int) -> None:
        got = self._odometry(self.agent_name, data, gid)
        if got is None:
            return
        stamp, pose, _, rebound = got
        self.stats["odom"] += 1
        kind = self.responder.classify(stamp, pose)
        if rebound:
            self._restart(stamp, f"its odometry now comes from another publisher ({gid_text(gid)}): "
                                 "a restarted simulator")
        elif kind == Responder.REWIND:
            last = self.responder.last_answered_ns
            self._restart(stamp, f"its clock went back from {last / 1e9:.3f} s to {stamp / 1e9:.3f} s")
        elif kind == Responder.REPEAT:
            self._repeat_answer()
            return
        elif kind == Responder.OLD:
            self.stats["duplicates"] += 1  # an older state than the one answered: keep the pose
            return
        elif self._run_ended is not None:
            return  # a state of the run that ended, taken after the simulator said so: not answered
        self.stats["last_stamp_ns"] = max(self.stats["last_stamp_ns"], stamp)
        self._pose, self._own_source_ns = pose, source_ns
        self.latency.observe(stamp, source_ns)
        if self._stopped:
            self.get_logger().info("odometry is back: resuming")
        self._stopped = False
        if self._goal is None:
            self._set_goal(pose.copy())  # no goal given: hold this place (and yield)
        if self.responder.own_state(stamp, self._now_s(), pose):
            self._try_answer()
            if self.responder.deferred:
                self.stats["deferred"] += 1
        else:
            self.stats["duplicates"] += 1

    def _restart(self, stamp_ns: int, why: str) -> None:
        """A new run (the simulator restarted, the clock went back): forget the old one's states,
        progress and answers, and take this state as its first."""
        self.stats["restarts"] += 1
        forgotten = self.peers.rewind(stamp_ns)
        self.responder.reset()
        self.urgency.reset()
        self.latency.reset()
        self.sent.reset()
        self._last_twist = None
        self._drained_for_ns = None
        self._last_ward = None
        self._run_ended = None
        self.stats["run_commands"] = 0
        self.stats["last_stamp_ns"] = stamp_ns
        if self._goal_held:
            self._goal = None  # hold the first pose of the new run
        self.get_logger().warning(
            f"restart: {why}; starting over from {stamp_ns / 1e9:.3f} s (answers, urgency and "
            f"{len(forgotten)} neighbour states of the old run forgotten)")

    def _repeat_answer(self) -> None:
        """The state answered last came again: a lockstep simulator republishes a state it has no
        answer to. If a subscriber matched the command publisher after the answer went out, the answer
        may never have reached it (volatile: a simulator that matched late has not got it): send the same
        command again. Otherwise do not (the simulator has it; a command carries no stamp, so a second
        copy arriving after the step could be taken as the answer to the next state)."""
        self.stats["repeated"] += 1
        subscribers = self._cmd_pub.get_subscription_count()
        if (self._last_twist is not None and self.config.lockstep and subscribers > self._answer_subscribers
                and self._run_ended is None):
            self._publish_command(self._last_twist)
            self._answer_subscribers = subscribers
            self.stats["resent"] += 1

    def _on_ward_state(self, data: bytes, gid: bytes) -> None:
        """Lockstep: a ward state, one callback per message."""
        if self._ward_state(data, gid) and self.responder.pending_ns is not None:
            self._try_answer()

    def _ward_state(self, data: bytes, gid: bytes) -> bool:
        """Read a ward state (every body's state at one tick) and record the described neighbours' states;
        False if it was dropped (too large, malformed, foreign). A body outside the law's input bounds is
        dropped alone, with its name and field."""
        topic = WARD_STATE_TOPIC
        # who sent it first (a GID lookup): a foreign publisher's ward states are not even parsed
        verdict = self._from_state_source(topic, gid, "the ward state")
        if verdict is None:
            return False
        try:
            ward = ward_state_from_cdr(data, self.config.params.inputs, topic)
        except ConfigError as exc:
            self._warn(f"{topic}: {exc.field}", f"dropping the ward state: {exc}")
            return False
        self.stats["ward_states"] += 1
        for name, exc in ward.dropped:
            if name != self.agent_name:
                self._warn(f"{topic}: {exc.field}", f"dropping {name}'s state: {exc}")
        if verdict == REBOUND:
            self.get_logger().info(f"the ward state now comes from another publisher ({gid_text(gid)})")
        self._last_ward = ward
        names = frozenset(ward.names)
        if names != self._ward_names:
            self._ward_names = names
            for other in sorted(set(self.peers.names()) | (names - {self.agent_name})):
                self._expect_states(other)
        rebound = verdict == REBOUND
        for i, name in enumerate(ward.names):
            peer = self.peers.get(name)
            if name == self.agent_name or peer is None or peer.footprint is None:
                continue  # the own state comes from the own odometry; an undescribed body is not a neighbour yet
            self._observe(name, ward, i, rebound)
        return True

    def _observe(self, name: str, ward, i: int, rebound: bool = False) -> None:
        """Record body ``i`` of ward state ``ward`` as neighbour ``name``'s state."""
        if rebound:
            self.peers.clear_state(name)
        if self.peers.observe(name, int(ward.stamps_ns[i]), ward.pose[i], ward.twist[i]):
            self.stats["peer_odom"] += 1
        elif not rebound:
            self.stats["out_of_order"] += 1

    @staticmethod
    def _description_key(name: str) -> str:
        """How ``name``'s description is named in tables, counters and warnings: ``/ward/descriptions[name]``."""
        return f"{rc.WARD_DESCRIPTIONS_TOPIC}[{name}]"

    def _on_shared_description(self, data: bytes, gid: bytes) -> None:
        """A description on /ward/descriptions: whose it is says its header.frame_id; whether its publisher
        may say so, :meth:`_settle` (the same check as for a description of its own topic)."""
        topic = rc.WARD_DESCRIPTIONS_TOPIC
        key = topic
        try:
            def parse(m):
                nonlocal key
                name = rc.description_name(m, topic)
                key = self._description_key(name)
                return name, rc.description_from_msg(m, name, key, self.config.params.inputs)

            name, desc = rc.decode(data, "description", AgentDescription, topic, parse)
        except ConfigError as exc:
            self._warn(f"{key}: {exc.field}", f"ignoring description: {exc}")
            return
        if name == self.agent_name:
            return  # its own (or a stranger's claim to be it: the simulator polices its cmd_vel)
        self.descriptions.add(name, gid, desc)
        if name in self._followed:  # else settled when the graph shows it (_discover)
            self._settle(name, arrived=gid)

    def _verified(self, name: str, gid: bytes) -> bool:
        """The publisher ``gid`` of ``name``'s description is who it should be: the node the convention
        gives ``name``'s agent (``/<name>/agent``), announcing a cmd_vel publisher the graph shows for
        that node; the state source (the simulator speaks for the bodies nobody controls); or the one
        node that publishes ``/<name>/odom`` (e.g. a person tracker beside the relay). Unknown to the
        graph yet: not verified, and not taken (:meth:`_settle`)."""
        node = self.graph.node_of(rc.WARD_DESCRIPTIONS_TOPIC, gid)
        if node is None:
            return False
        desc = self.descriptions.get(name, gid)
        if (node == f"/{name}/agent" and desc.cmd_vel_gid
                and self.graph.node_of(rc.agent_topic(name, "cmd_vel"), desc.cmd_vel_gid) == node):
            return True
        if node == self.config.state_source:
            return True
        return set(self.graph.publishers(rc.agent_topic(name, "odom")).values()) == {node}

    def _settle(self, name: str, arrived: Optional[bytes] = None) -> None:
        """Take ``name``'s description from the verified publisher :func:`furniture_dsm.sources.choose`
        picks among those heard; the one that just ``arrived``, if another, is foreign (ignored, counted,
        warned). Never from an unverified one: until the graph names a verified publisher the neighbour
        stays undescribed (settled again at every discovery period), and a first answer waits for it."""
        topic, key = rc.WARD_DESCRIPTIONS_TOPIC, self._description_key(name)
        now = self._now_s()
        chosen, bound, verified = self.descriptions.settle(
            name, key, now, lambda g: self._verified(name, g),
            lambda: self.descriptions.table.replaceable(key, now, lambda: self.graph.publisher_gids(topic)),
            unverified=False)
        if chosen is None:
            self.stats["unverified"] += 1
            return
        if chosen != bound and bound is not None:
            self.get_logger().warning(
                f"neighbour {name}: its description is now taken from {self.graph.node_of(topic, chosen)} "
                f"({'verified' if verified else 'the previous publisher is gone'}), not from "
                f"{self.graph.node_of(topic, bound) or gid_text(bound)}")
        if arrived is not None and arrived != chosen:
            self._foreign(topic, arrived, f"a description of {name}",
                          f"{name}'s is taken from {self.graph.node_of(topic, chosen) or 'its first publisher'}", key)
            if chosen == bound:
                return
        desc = self.descriptions.get(name, chosen)
        self._expect_states(name)
        try:
            changed = self.peers.describe(name, desc.footprint, desc.priority, key,
                                          replace=chosen != bound and bound is not None)
        except ConfigError as exc:
            self._warn(f"{key}: {exc.field}", f"ignoring description: {exc}")
            return
        if changed:
            # throttled here, before rclpy's logger: every call of it, held back or not, inspects the stack
            # to find its caller (a millisecond; 10 agents of a container hearing 100 neighbours: seconds)
            held = self._neighbour_log("described", self._now_s())
            if held is not None:
                self.get_logger().info(f"neighbour {name}: {desc.footprint.kind}, margin {desc.footprint.margin:g} m, "
                                       f"priority {desc.priority:g}"
                                       + (f" ({held} more neighbours described in the last "
                                          f"{NEIGHBOUR_LOG_PERIOD_S:g} s)" if held else ""))
        ward = self._last_ward
        if ward is not None and self.peers.get(name).pose is None and name in ward.names:
            self._observe(name, ward, ward.names.index(name))  # its state came before its description
        if self.responder.pending_ns is not None and not self._describing:
            self._try_answer()

    def _expect_states(self, name: str) -> None:
        """Tell the peer table whether ``name`` sends states: it is in the last ward state (or none has come
        yet): a described body the ward state does not hold (a stranger's description) is not waited for."""
        self.peers.expect_states(name, self._ward_names is None or name in self._ward_names)

    def _set_goal(self, goal: np.ndarray) -> None:
        self._goal = goal
        self.urgency.reset()

    def _on_goal(self, data: bytes) -> None:
        topic = rc.agent_topic(self.agent_name, "goal")
        try:
            goal = rc.decode(data, "goal", PoseStamped, topic, lambda m: rc.goal_from_pose_stamped(m, topic))
        except ConfigError as exc:
            self._warn(f"{topic}: {exc.field}", f"ignoring goal: {exc}")
            return
        self._goal_held = False
        self._set_goal(goal)
        self.get_logger().info(f"new goal {np.round(self._goal, 3).tolist()}")

    def _on_operator(self, data: bytes, gid: bytes) -> None:
        """Shared control (:mod:`furniture_dsm.agent.operator`): a twist of an allowed operator steers."""
        topic = rc.agent_topic(self.agent_name, OPERATOR_TOPIC)
        node = self.graph.node_of(topic, gid)
        if node is None and ANY_OPERATOR not in self.config.operators:
            self.stats["unverified"] += 1  # the graph names a new publisher a little after its first message
            return
        if ANY_OPERATOR not in self.config.operators and node not in self.config.operators:
            self._foreign(topic, gid, "an operator's twist", f"operators are {', '.join(self.config.operators)}")
            return
        try:
            twist = rc.decode(data, "cmd_vel", Twist, topic, rc.twist_body)
            if not np.all(np.isfinite(twist)):
                raise ConfigError(topic, "twist", f"must be finite, got {twist.tolist()}")
        except ConfigError as exc:
            self._warn(f"{topic}: {exc.field}", f"ignoring operator command: {exc}")
            return
        self.stats["operator_commands"] += 1
        if self.operator.command(twist, node or "an operator", self._now_s()):
            self.get_logger().info(f"shared control: operator {node or gid_text(gid)} steers {self.agent_name} "
                                   f"(the law keeps the margins; back to the goal after "
                                   f"{self.config.operator_timeout_s:g} s of silence)")

    def _on_watchdog(self) -> None:
        now = self._now_s()
        last_own = self.responder.last_own_s
        if last_own is None or now - last_own >= self.config.period_s:
            self.drain_peers()  # the neighbours' states are at most a period old even without own states
        if self.responder.overdue(now):
            self.stats["forced"] += 1
            self._try_answer()
        elif self.responder.deferred:
            self._try_answer()
        elif not self._stopped and self.responder.odometry_stale(now, self.config.odom_timeout_s):
            self._publish_command(np.zeros(3))
            self.sent.sent(time.time_ns(), np.zeros(3))
            self.stats["watchdog_stops"] += 1
            self._stopped = True
            self.get_logger().warning(f"no odometry for {self.config.odom_timeout_s:g} s: stopping")

    def _discover(self) -> None:
        """Follow the agents of the ROS graph.

        An agent appears with a ``/<x>/description`` topic that has a publisher. It leaves when
        neither its description nor its odometry has a publisher any more: a body whose agent
        process died but whose odometry is still reported is still there, and still avoided.
        """
        self._drain_descriptions()  # first: a neighbour that just appeared may have described itself already
        alive = self.graph.agents(known=self._followed, exclude=self.agent_name, publishing=self._publishing)
        for other in sorted(self._followed - alive):
            self._followed.discard(other)
            self.descriptions.forget(other, self._description_key(other))
            if self.peers.forget(other):
                self.get_logger().info(f"neighbour {other} left")
        for other in sorted(alive - self._followed):
            self._followed.add(other)
            for gid in self.descriptions.gids(other):  # what it (and anyone else) said before the graph showed it
                self._settle(other, arrived=gid)
        for other in self.descriptions.unsettled():
            # descriptions from several publishers, or from one not verified yet (the graph learns
            # node names late): settled again, e.g. a stranger's before the agent's, or a restarted agent
            if other in self._followed:
                self._settle(other)
        for other in self.peers.stateless():  # an odometry publisher may have come or gone since
            self._expect_states(other)
        if self.graph.new_scan():
            self._check_publishers()
        if self.responder.pending_ns is not None:
            self._try_answer()

    def _drain_descriptions(self) -> None:
        """Realtime: take the neighbours' descriptions waiting in the inbox; the caller answers after."""
        if self._inbox is None:
            return
        self._describing = True
        try:
            self._inbox.drain_descriptions(self._on_shared_description)
        finally:
            self._describing = False

    def _publishing(self, name: str) -> Optional[bool]:
        """True if the last ward state holds a followed neighbour (a body whose agent died is still there,
        and still avoided); None (ask the graph) otherwise."""
        in_ward = name in self._followed and self._ward_names is not None and name in self._ward_names
        return True if in_ward else None

    def _check_publishers(self) -> None:
        """Report more than one publisher on the own cmd_vel (another node drives this body), odom or the
        ward state."""
        n = self.agent_name
        for topic, key, owner in ((rc.agent_topic(n, "cmd_vel"), "cmd_vel_publishers_max", self.graph.own_name),
                                  (rc.agent_topic(n, "odom"), "odom_publishers_max", None),
                                  (WARD_STATE_TOPIC, "ward_state_publishers_max", self.config.state_source)):
            warning = self.graph.police(topic, owner)
            self.stats[key] = self.graph.publishers_max[topic]
            if warning is not None:
                self._say(f"{topic}: publishers", warning)  # misuse, reported; not a message dropped

    # -- the decision ------------------------------------------------------------------------------

    def _state_age(self, now_ns: int) -> tuple[float, Optional[float]]:
        """Realtime: ``(horizon_s, age_s)`` of the own state answered now (stamp time, wall time);
        ``(0, None)`` in lockstep or before any own state."""
        if self.config.lockstep or self._own_source_ns is None:
            return 0.0, None
        return self.latency.horizon_s(self._own_source_ns, now_ns), max(now_ns - self._own_source_ns, 0) / 1e9

    def _try_answer(self) -> None:
        if self._run_ended is not None:  # nothing is answered once the simulator ended the run
            if self._retry is not None:
                self._retry.cancel()
            return
        if self.responder.pending_ns is not None and too_late(self.config, self._state_age(time.time_ns())[0]):
            # the answer will be a stop whatever the neighbours say: do not read them (an overloaded
            # machine needs its CPU to catch up) and do not wait for them
            self.responder.force()
        elif self._inbox is not None:
            pending = self.responder.pending_ns
            if pending is None or pending != self._drained_for_ns:
                self._drain_descriptions()  # looking again for the same state: only the ward state can change
                self._drained_for_ns = pending
            self._inbox.drain(self._ward_state)
        pending = self.responder.pending_ns
        ward_behind = (self.config.lockstep and pending is not None
                       and (self._last_ward is None or self._last_ward.stamp_ns < pending))
        if (ward_behind  # lockstep: the neighbours of this state come in its ward state, published with it
                or self._pose is None or self._goal is None or not self.responder.ready(self.peers, self._now_s())):
            if self._retry is not None:
                if self.responder.pending_ns is None:
                    self._retry.cancel()
                elif self._retry.is_canceled():
                    self._retry.reset()  # look again shortly: the neighbours' states of this stamp are on their way
            return
        stamp = self.responder.pending_ns
        priority = self.urgency.priority
        if priority != float(self._own.priority[0]):
            self._own = own_bodies(self.config, np.zeros(3), priority)
        self._maybe_publish_priority(priority, stamp)
        now_ns = time.time_ns()
        horizon, age = self._state_age(now_ns)
        compensated = latency_compensated(self.config, stamp, horizon)
        if age is not None:
            self.stats["horizon_max_s"] = max(self.stats["horizon_max_s"], horizon)
            self.stats["horizon_sum_s"] += horizon
            self.stats["compensated"] += compensated
        try:
            predicted = None
            if compensated:
                predicted = self.sent.predict(self._pose, self._own_source_ns, now_ns, self.latency.rate,
                                              self.config.max_latency_s)
            goal = self.operator.goal(self._pose, self._goal, self.config.params, self._now_s())
            decision = decide(self.config, self._pose, goal, self.peers, self._own, stamp, horizon, predicted)
            twist = decision.twist_body
            if decision.command.bad_input[0]:  # never a silent stop: every door checks the same bounds first
                self.stats["bad_input"] += 1
                self._say("bad input", "stopped by the law's input check: a neighbour's state or description is "
                                       f"outside params.inputs (neighbours: {', '.join(decision.neighbours)})")
            if decision.too_late:
                self.stats["too_late"] += 1
                self._say("too late", f"own odometry {horizon:.2f} s old when answered (> max_latency_s "
                                      f"{self.config.max_latency_s:g} s: is the machine overloaded, or the "
                                      "publisher's clock behind this one?): stopping")
        except Exception:  # noqa: BLE001 - a robot that cannot decide stops, and says why
            self.stats["errors"] += 1
            self.get_logger().error(f"cannot compute a command, stopping:\n{traceback.format_exc()}",
                                    throttle_duration_sec=5.0)
            decision, twist = None, np.zeros(3)
        self._publish_command(twist)
        self.sent.sent(time.time_ns(), twist)
        self._last_twist = np.array(twist, float)
        self._answer_subscribers = self._cmd_pub.get_subscription_count()
        now = self._now_s()
        arrival_s = self.responder.pending_since_s
        self.responder.answered(now)
        if self._retry is not None:
            self._retry.cancel()
        self.health.answered(None if arrival_s is None else now - arrival_s,
                             emergency_stop=decision is not None and bool(decision.command.emergency_stop[0]),
                             error=decision is None, neighbours=() if decision is None else decision.neighbours,
                             state_age_s=age, compensated=compensated,
                             too_late=decision is not None and decision.too_late,
                             bad_input=decision is not None and bool(decision.command.bad_input[0]))
        self.stats["answers"] += 1
        if self.peers.stale:
            self.stats["stale_answers"] += 1
        self.urgency.update(stamp, self._pose, self._goal)
        self.last_decision = decision

    def _maybe_publish_priority(self, priority: float, stamp_ns: int) -> None:
        """yield-hdsm: republish the description when the effective priority changed, at most every
        DESCRIPTION_MIN_PERIOD_S of stamp time (a return to the base priority goes out at once)."""
        if priority == self._published_priority:
            return
        last = self._description_stamp_ns
        if (last is not None and priority != self.config.priority
                and stamp_ns - last < DESCRIPTION_MIN_PERIOD_S * 1e9):
            return
        self._description_stamp_ns = stamp_ns
        self._publish_description(priority, footprint=False)

    def _publish_diagnostics(self) -> None:
        """/diagnostics: this agent's health over the last period (:mod:`furniture_dsm.agent.health`)."""
        last_own = self.responder.last_own_s
        status = self.health.report(odometry_age_s=None if last_own is None else self._now_s() - last_own,
                                    watchdog_stopped=self._stopped, stale=self.peers.stale,
                                    priority=self.urgency.priority, base_priority=self.config.priority,
                                    rejected=self.stats["rejected"], foreign=self.stats["foreign"],
                                    restarts=self.stats["restarts"], run_ended=self._run_ended,
                                    run_commands=self.stats["run_commands"],
                                    operator=self.operator.node if self.operator.steering(self._now_s()) else None,
                                    operator_commands=self.stats["operator_commands"])
        self._diagnostics_pub.publish(diagnostic_array([status], self.get_clock().now().nanoseconds))

    def drain_peers(self) -> int:
        """Realtime: record every neighbour odometry waiting in the inbox (e.g. before the counters
        are reported); returns how many."""
        return 0 if self._inbox is None else self._inbox.drain(self._ward_state)

    def destroy_node(self) -> None:
        for sub in list(getattr(self, "_identified", ())):
            self._unidentify(sub)
        inbox = getattr(self, "_inbox", None)
        if inbox is not None:
            self._inbox = None
            inbox.destroy()
        super().destroy_node()

    def _publish_command(self, twist) -> None:
        """Send ``twist`` (body frame) on /<name>/cmd_vel and count it (``published``; ``run_commands``
        for the run under way). Written as CDR bytes (:func:`~furniture_dsm.ros.cdr.twist_cdr`): every period,
        without a message object."""
        self._cmd_pub.publish(twist_cdr(twist))
        self.stats["published"] += 1
        self.stats["run_commands"] += 1

    def _on_run(self, data: bytes, gid: bytes) -> None:
        """/furniture_sim/run from the simulator (the node publishing this agent's odometry): once it
        says the run ended, stop on purpose: one zero command, nothing answered any more, and the count
        of this run's commands in /diagnostics at once (the simulator waits for them before it closes
        its bag; :mod:`.run_status`)."""
        odom_topic = rc.agent_topic(self.agent_name, "odom")
        odom = self.odom_sources.bound(odom_topic)
        node = self.graph.node_of(RUN_TOPIC, gid)
        if odom is None or node is None or node != self.graph.node_of(odom_topic, odom):
            return  # not this agent's simulator (or no run of it yet): nothing to stop
        try:
            ended = rc.decode(data, "run", String, RUN_TOPIC, lambda m: parse_run(m.data))
        except (ConfigError, ValueError) as exc:
            self._warn(f"{RUN_TOPIC}: data", f"ignoring {RUN_TOPIC}: {exc}")
            return
        if ended is None or self._run_ended is not None:
            return
        self._run_ended = ended
        self._publish_command(np.zeros(3))
        self.sent.sent(time.time_ns(), np.zeros(3))
        self._last_twist = np.zeros(3)
        self._stopped = True
        self.get_logger().info(f"the run ended ({ended}): stopped after {self.stats['run_commands']} commands")
        self._publish_diagnostics()

    def stop_command(self, timeout_s: float = 0.5) -> None:
        """Command zero (the node is shutting down: a bed without its controller stands still) and
        wait up to ``timeout_s`` for the simulator to acknowledge it."""
        try:
            self._publish_command(np.zeros(3))
        except Exception as exc:  # noqa: BLE001 - shutting down: the simulator's timeout covers the rest
            self.get_logger().warning(f"zero command at shutdown failed: {exc}")
            return
        if timeout_s > 0.0:
            self.wait_stop_acknowledged(timeout_s)

    def wait_stop_acknowledged(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for the simulator to acknowledge the commands sent."""
        try:
            self._cmd_pub.wait_for_all_acked(rclpy.duration.Duration(seconds=timeout_s))
        except Exception as exc:  # noqa: BLE001 - shutting down: the simulator's timeout covers the rest
            self.get_logger().warning(f"zero command at shutdown failed: {exc}")

    def stats_line(self) -> str:
        """One line of counters (``key=value``), logged at exit; scripts/load_test.py parses it."""
        st = self.stats
        rejected = sum(st["rejected"].values())
        foreign = sum(st["foreign"].values())
        return (f"stats: published={st['published']} answers={st['answers']} odom={st['odom']} "
                f"peer_odom={st['peer_odom']} rejected={rejected} foreign={foreign} restarts={st['restarts']} "
                f"watchdog_stops={st['watchdog_stops']} errors={st['errors']} descriptions={st['descriptions']} "
                f"last_stamp_ns={st['last_stamp_ns']} horizon_max_s={st['horizon_max_s']:.3f} "
                f"compensated={st['compensated']} horizon_mean_s={st['horizon_sum_s'] / max(st['answers'], 1):.3f} "
                f"too_late={st['too_late']}")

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

    status, _node = run_node(argv, lambda: AgentNode(name_from_args(argv)), on_stop=stopped)
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
