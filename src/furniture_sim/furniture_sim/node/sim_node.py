"""``sim_node``: the kinematic simulator of a scenario over ROS 2, recording a rosbag2/MCAP bag.

Run: ``ros2 run furniture_sim sim_node --ros-args -p scenario:=config/scenarios/three_beds.yaml
-p mode:=lockstep -p bag:=out/run1`` (parameters in :data:`furniture_sim.node.config.SIM_PARAMETERS`).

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
:mod:`furniture_dsm.ros.graph` watches the graph, :mod:`furniture_dsm.ros.convert` converts.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
from geometry_msgs.msg import PolygonStamped, PoseStamped, Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from diagnostic_msgs.msg import DiagnosticArray
from furniture_msgs.msg import AgentDescription, WardState
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from furniture_dsm.agent.throttle import WarningThrottle
from furniture_dsm.errors import ConfigError, bounded
from furniture_dsm.ros import convert as rc
from furniture_dsm.ros import parameters
from furniture_dsm.ros.diagnostics import DIAGNOSTICS_PERIOD_S, DIAGNOSTICS_TOPIC, diagnostic_array
from furniture_dsm.ros.graph import UNKNOWN_NODE, GraphWatcher, TopicList
from furniture_dsm.ros.identity import IdentifiedSubscription, gid_text
from furniture_dsm.ros.markers import SceneMarkers
from furniture_dsm.ros.qos import (ward_descriptions_qos, CLOCK_QOS, CMD_SUBSCRIPTION_QOS, DIAGNOSTICS_QOS, LATCHED_QOS,
                                   LATCHED_SUBSCRIPTION_QOS, ODOM_SUBSCRIPTION_QOS, STATE_QOS, TF_QOS)
from furniture_dsm.ros.run_status import RUN_TOPIC, RUNNING, ended_text
from furniture_dsm.ros.runtime import answer_help, run_node
from furniture_sim.simulator import warm_up as warm_up_simulation
from furniture_dsm.ros.ward_state import WARD_STATE_TOPIC, ward_state_msg
from furniture_dsm.sources import Claimants, SourceTable

from ..outputs import atomic_write
from .config import ANY_OPERATOR, SIM_PARAMETERS, SimConfig, sim_config
from .core import SimRun
from .health import SimHealth
from .recorder import (CLOCK_TOPIC, MARKERS_TOPIC, PARAMS_TOPIC, SCENARIO_TOPIC, TF_TOPIC, Recorder, params_string,
                       scenario_string)
from .start_gate import START, STARTUP_TIMEOUT, StartGate

__all__ = ["SimNode", "main"]
#: How often the start condition is checked while waiting for the agents (s).
READY_POLL_S = 0.05
#: Why a run never started (exit status 2): another node publishes a body's odometry, or an agent
#: describes another body than the scenario's (:attr:`SimNode.refusal` says which).
REFUSED = "refused"
#: How often the graph is policed and the run's wall-time limits are checked (s).
WATCH_PERIOD_S = 1.0
#: The graph's topic list is scanned again at least this often (s), and at once when its nodes change
#: (graph.TopicList): a ghost announced by a node already in the graph is found this late at most.
GRAPH_RESCAN_S = 2.0
#: Lockstep: republish the current state when not every agent answered it within this (s of wall time).
STALL_REPUBLISH_S = 2.0
#: Lockstep: at most one warning about the agents that have not answered per this period (s).
STALL_WARN_S = 5.0
#: At most one warning per kind of bad input or misuse per this period (s).
WARNING_PERIOD_S = 5.0


class SimNode(Node):
    """The simulator: parameters, publishers, subscriptions and timers around :class:`SimRun`.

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
        parameters.declare(self, SIM_PARAMETERS)
        self.config: SimConfig = sim_config(parameters.values(self, SIM_PARAMETERS))
        parameters.finish(self, SIM_PARAMETERS)
        cfg = self.config
        sc = cfg.scenario
        self.run = SimRun(sc, cfg.params, lockstep=cfg.lockstep, cmd_timeout_s=cfg.cmd_timeout_s,
                          max_steps=cfg.max_steps, stop_when_still=cfg.stop_when_still, limits=cfg.limits)
        self.started_s: Optional[float] = None
        self.ended_s: Optional[float] = None
        created_s = time.monotonic()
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
        self._throttle = WarningThrottle(WARNING_PERIOD_S)
        # the topic list is scanned again only when the graph may have changed (graph.TopicList)
        self.graph = GraphWatcher(self, rc.DESCRIPTION_TYPE, TopicList(rescan_s=GRAPH_RESCAN_S))
        #: Bad input dropped, by ``topic: field``.
        self.rejected: dict[str, int] = {}
        self.published = {"odom": 0, "ward_state": 0, "clock": 0, "markers": 0, "tf": 0, "diagnostics": 0}
        self.recorder = Recorder(Path(cfg.bag) if cfg.bag else None, sc, cfg.params)

        self._odom_pub = {a.name: self.create_publisher(Odometry, rc.agent_topic(a.name, "odom"), STATE_QOS)
                          for a in sc.agents}
        #: Shared perception: every body's state in one message per tick (furniture_dsm.ros.ward_state).
        self._ward_pub = self.create_publisher(WardState, WARD_STATE_TOPIC, STATE_QOS)
        self._clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
        self._markers_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, STATE_QOS)
        self._tf_pub = self.create_publisher(TFMessage, TF_TOPIC, TF_QOS)
        self._latched_pubs = []
        self._run_pub = self.create_publisher(String, RUN_TOPIC, LATCHED_QOS)
        #: The end of the run: commands received per (agent, publisher GID); each agent's count of the
        #: commands it sent in the run, from its /diagnostics once the run ended (run_status).
        self._cmd_received: dict[tuple[str, bytes], int] = {}
        self._run_commands: dict[str, int] = {}
        self._drained = False
        for topic, msg in ((SCENARIO_TOPIC, scenario_string(sc)), (PARAMS_TOPIC, params_string(cfg.params))):
            pub = self.create_publisher(String, topic, LATCHED_QOS)  # (recorded when the bag opened)
            pub.publish(msg)
            self._latched_pubs.append(pub)
        self.health = SimHealth(f"{self.graph.own_name}: simulator", sc.dt, not cfg.lockstep)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics, DIAGNOSTICS_QOS, raw=True)
        uncontrolled = [a for a in sc.agents if not a.controlled]
        # the bodies nobody controls, described on /ward/descriptions too (where the agents read them):
        # one writer, latched with a depth of one per body, so that a late agent gets every one
        self._ward_desc_pub = (self.create_publisher(AgentDescription, rc.WARD_DESCRIPTIONS_TOPIC,
                                                     ward_descriptions_qos(len(uncontrolled)))
                               if uncontrolled else None)
        for a in sc.agents:
            if a.controlled:
                self._subscribe_agent(a.name)
            else:
                self._speak_for(a)
        self.gate = StartGate(self.run.controlled,
                              cmd_publishers=lambda n: self._cmd_subs[n].get_publisher_count(),
                              described=lambda n: self.cmd_sources.bound(rc.agent_topic(n, "cmd_vel")) is not None,
                              odom_subscribers=lambda n: self._odom_pub[n].get_subscription_count(),
                              ward_subscribers=self._ward_subscribers,
                              startup_timeout_s=cfg.startup_timeout_s, created_s=created_s)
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
        fp_topic = rc.agent_topic(name, "footprint")
        self.subscribe_commands(name)
        self.create_subscription(PoseStamped, rc.agent_topic(name, "goal"), lambda d: self._on_goal(name, d),
                                 STATE_QOS, raw=True)
        self._identify(AgentDescription, rc.agent_topic(name, "description"),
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
        self._cmd_subs[name] = self._identify(Twist, rc.agent_topic(name, "cmd_vel"),
                                              lambda d, g: self._on_cmd(name, d, g), CMD_SUBSCRIPTION_QOS)

    def _speak_for(self, agent) -> None:
        """A body nobody controls: the simulator publishes (and records) its description and footprint."""
        desc = serialize_message(rc.description_msg(agent.name, agent.footprint, agent.priority))
        fp = serialize_message(rc.footprint_polygon_msg(agent.name, agent.footprint))
        for topic, msgtype, data in ((rc.agent_topic(agent.name, "description"), AgentDescription, desc),
                                     (rc.agent_topic(agent.name, "footprint"), PolygonStamped, fp)):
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

    # -- reporting -------------------------------------------------------------------------------

    def _warn(self, key: str, text: str) -> None:
        """A throttled warning (one per ``key`` per WARNING_PERIOD_S), its text bounded."""
        held = self._throttle(key, time.monotonic())
        if held is not None:
            self.get_logger().warning(bounded(text) + (f" ({held} more like it in the last {WARNING_PERIOD_S:g} s)"
                                                       if held else ""))

    @staticmethod
    def _count(table: dict, topic: str, gid: bytes) -> None:
        per = table.setdefault(topic, {})
        per[gid] = per.get(gid, 0) + 1

    def _node_of(self, topic: str, gid: bytes) -> str:
        """The node of a publisher (remembered once the graph knows it), else ``publisher <GID>``."""
        if gid not in self._names:
            node = self.graph.node_of(topic, gid)
            if node is None:
                return f"publisher {gid_text(gid)}"
            self._names[gid] = node
        return self._names[gid]

    def _named(self, table: dict) -> dict[str, dict[str, int]]:
        out: dict[str, dict[str, int]] = {}
        for topic, per in table.items():
            named = out.setdefault(topic, {})
            for gid, count in per.items():
                who = self._node_of(topic, gid)
                named[who] = named.get(who, 0) + count
        return out

    @property
    def ignored_commands(self) -> dict[str, dict[str, int]]:
        """Commands ignored (neither the agent nor an allowed operator): ``topic -> {node: count}``."""
        return self._named(self._ignored)

    @property
    def outside_descriptions(self) -> dict[str, dict[str, int]]:
        """Descriptions of a running agent from another publisher: ``topic -> {node: count}``."""
        return self._named(self._outside)

    def _reject(self, key: str, text: str) -> None:
        self.rejected[key] = self.rejected.get(key, 0) + 1
        self._warn(key, text)

    def _record(self, topic: str, data: bytes, stamp_ns: Optional[int] = None) -> None:
        """Record at ``stamp_ns`` (default: the current state's stamp)."""
        if self.recorder is not None and not self._closed:
            self.recorder.record(topic, data, self.run.stamp_ns if stamp_ns is None else stamp_ns)

    @property
    def publishers_max(self) -> dict:
        """Largest publisher count seen per policed topic."""
        return self.graph.publishers_max

    @property
    def foreign_publishers(self) -> dict:
        """``topic -> node names`` that published on a topic they do not own."""
        return self.graph.foreign_publishers

    # -- start ----------------------------------------------------------------------------------

    def not_ready(self) -> list[str]:
        """What the start still waits for (empty: every agent is up and subscribed)."""
        return self.gate.missing()

    def _check_ready(self) -> None:
        if self.started_s is not None or self.done is not None:
            return
        decision = self.gate.poll(time.monotonic(), self.config.startup_timeout_s)
        if decision == START:
            self._refuse_odometry_intruders()
            if self.done is None:
                self._start()
        elif decision == STARTUP_TIMEOUT:
            self.get_logger().error(f"agents did not come up within {self.config.startup_timeout_s:g} s: "
                                    f"{'; '.join(self.not_ready())}")
            self._finish(STARTUP_TIMEOUT)

    def _refuse(self, why: str) -> None:
        """End before the start, for ``why`` (one line; main() prints it and exits 2)."""
        self.refusal = why
        self.get_logger().error(why)
        self._finish(REFUSED)

    def _refuse_odometry_intruders(self) -> bool:
        """Refuse the run (exit 2, one line) if another node publishes a body's odometry; True if refused.
        Asked at the start. The middleware may discover a node that was there before only later (seen:
        0.9 s after a start 1 s after this node), or not name its node for a long time (seen: over 100 s):
        then, as for one that appears during the run, the agents ignore it (they act only on odometry of
        their state source's, a node the graph names) and the simulator polices it."""
        foreign = self._odometry_intruders()
        if not foreign:
            return False
        self._refuse(f"{foreign[0]}: another node publishes this body's odometry (only this simulator may: the "
                     "agents would be steered by it); refusing to start"
                     + (f" ({len(foreign) - 1} more such topics)" if len(foreign) > 1 else ""))
        return True

    def _odometry_intruders(self) -> list[str]:
        """``/<name>/odom: node, ...`` for every body whose odometry another named node than this one
        publishes (a publisher the graph has not named yet is not counted: see the caller)."""
        me, out = self.graph.own_name, []
        for name in self.run.names:
            topic = rc.agent_topic(name, "odom")
            nodes = {n for n in self.graph.publisher_nodes(topic) if UNKNOWN_NODE not in n} - {me}
            if nodes:
                out.append(f"{topic}: {', '.join(sorted(nodes))}")
        return out

    def _start(self) -> None:
        self.destroy_timer(self._ready_timer)
        self.started_s = time.monotonic()
        self._last_progress_s = self.started_s
        self.get_logger().info(f"every agent is up: {self.config.mode} run starts")
        self._say_run(RUNNING)
        self._publish_state()
        if not self.config.lockstep:
            self._tick_timer = self.create_timer(self.config.scenario.dt, self._on_tick)

    # -- stepping ----------------------------------------------------------------------------------

    def _publish_state(self) -> None:
        stamp, pose, twist = self.run.state()
        # the ward state first: an agent answers once it has its own state and its neighbours' of that
        # stamp, and the neighbours' are in this one message
        names = self.run.names
        ward = serialize_message(ward_state_msg(stamp, self.run.step_index, names, np.full(len(names), stamp),
                                                pose, twist))
        self._state_ward = ward
        if self.config.ward_state:
            self._ward_pub.publish(ward)
            self.published["ward_state"] += 1
        # serialize first, then publish in a tight loop: the spread of these publications adds to every
        # agent's latency
        odoms = [serialize_message(rc.odometry_msg(name, stamp, pose[i], twist[i]))
                 for i, name in enumerate(self.run.names)]
        self._state_odoms = odoms
        sent_s = {}
        for name, data in zip(self.run.names, odoms):
            self._odom_pub[name].publish(data)
            sent_s[name] = time.monotonic()
        self.published["odom"] += len(odoms)
        self.published["clock"] += 1
        if self.config.ward_state:
            self._record(WARD_STATE_TOPIC, ward, stamp)
        for name, data in zip(self.run.names, odoms):
            self._record(rc.agent_topic(name, "odom"), data, stamp)
        clock = serialize_message(rc.clock_msg(stamp))
        self._clock_pub.publish(clock)
        self._record(CLOCK_TOPIC, clock, stamp)
        if self.run.step_index % self.config.marker_every == 0:
            markers = serialize_message(self._markers.update(pose, self.run.goals, stamp))
            self._markers_pub.publish(markers)
            self.published["markers"] += 1
            self._record(MARKERS_TOPIC, markers, stamp)
        tf = serialize_message(rc.tf_msg(stamp, self.run.names, pose))
        self._tf_pub.publish(tf)
        self.published["tf"] += 1
        self._record(TF_TOPIC, tf, stamp)
        self.run.published(time.monotonic(), sent_s)

    def _advance(self, now_s: float) -> None:
        reason = self.run.step(now_s)
        self._last_progress_s = now_s
        if reason is not None:
            self._finish(reason)
        else:
            self._publish_state()

    def _ward_subscribers(self) -> int:
        """Subscriptions of the ward state (the relay's when this node does not publish it; 0 if none)."""
        if self.config.ward_state:
            return self._ward_pub.get_subscription_count()
        return self.count_subscribers(WARD_STATE_TOPIC)

    def _on_tick(self) -> None:
        now = time.monotonic()
        self._tick_times.append(now)
        if self.done is None:
            self._advance(now)

    def _on_cmd(self, name: str, data: bytes, gid: bytes) -> None:
        topic = rc.agent_topic(name, "cmd_vel")
        now = time.monotonic()
        agent = self.cmd_sources.bound(topic)
        operator = gid != agent and self._operator_allowed(topic, gid)
        if gid != agent and not operator:
            if name in self.descriptions.names() and gid in self._claimed_cmd(name):
                self._held.setdefault(name, {})[gid] = data  # from an agent not taken yet: obeyed once taken
            who = self._node_of(topic, gid)
            self._count(self._ignored, topic, gid)
            if self.started_s is not None:
                self.run.stats[name].ignored += 1
            self._warn(f"{topic}: ignored", f"ignoring a command on {topic} from {who}: only {name}'s agent "
                       f"(cmd_vel publisher {gid_text(agent) if agent else 'not announced yet'}) drives {name}"
                       + ("" if self.config.allow_teleop else " (allow_teleop is empty)"))
            return
        if not operator:
            self.cmd_sources.heard(topic, now)
        try:
            twist = rc.decode(data, "cmd_vel", Twist, topic, rc.twist_body)
        except ConfigError as exc:
            self._reject(f"{topic}: {exc.field}", f"dropping command: {exc}")
            return
        # a command after the run ended (an agent's stop) is recorded 1 ns after the run's last state, so
        # that replay takes the answer to that state as its twist, not the stop
        self._record(topic, data, None if self.done is None else self.run.stamp_ns + 1)
        if not operator:
            self._cmd_received[(name, gid)] = self._cmd_received.get((name, gid), 0) + 1
        if self.started_s is None or self.done is not None:
            return
        st = self.run.stats[name]
        before = (st.non_finite, st.clipped_speed)
        if operator:
            self.run.operate(name, twist, now)
            answered = False
        else:
            answered = self.run.receive(name, twist, now)
        if st.non_finite > before[0]:
            self._warn(f"{topic}: non_finite", f"{topic}: non-finite command {twist.tolist()}: applied as zero")
        elif st.clipped_speed > before[1]:
            lim = self.config.limits
            self._warn(f"{topic}: clipped", f"{topic}: command {np.round(twist, 3).tolist()} beyond the limits "
                       f"({lim.max_linear_speed:g} m/s, {lim.max_angular_speed:g} rad/s): clipped")
        if answered and self.config.lockstep:
            self._advance(now)

    def _operator_allowed(self, topic: str, gid: bytes) -> bool:
        """``gid`` may drive the body of ``topic`` (``allow_teleop``: any publisher, or its node is named)."""
        allowed = self.config.allow_teleop
        if not allowed:
            return False
        if ANY_OPERATOR in allowed:
            return True
        if self._operators.get(gid) is None:  # the graph may learn of a new publisher after its first message
            self._operators[gid] = self.graph.node_of(topic, gid)
        return self._operators[gid] in allowed

    def _on_goal(self, name: str, data: bytes) -> None:
        topic = rc.agent_topic(name, "goal")
        try:
            goal = rc.decode(data, "goal", PoseStamped, topic, lambda m: rc.goal_from_pose_stamped(m, topic))
        except ConfigError as exc:
            self._reject(f"{exc.source}: {exc.field}", f"ignoring goal: {exc}")
            return
        self._record(topic, data)
        self.run.set_goal(name, goal)

    def _on_footprint(self, topic: str, data: bytes) -> None:
        try:
            rc.check_size(data, "footprint", topic)
        except ConfigError as exc:
            self._reject(f"{topic}: size", f"dropping footprint: {exc}")
            return
        self._record(topic, data, 0 if self.started_s is None else None)

    def _on_description(self, name: str, data: bytes, gid: bytes) -> None:
        topic = rc.agent_topic(name, "description")
        try:
            rc.check_size(data, "description", topic)
        except ConfigError as exc:
            self._reject(f"{topic}: size", f"agent {name}: {exc}")
            return
        seen = self._recorded_descriptions.setdefault(topic, {})
        if seen.get(bytes(gid)) != data:  # an agent repeats its description until the start: recorded once
            seen[bytes(gid)] = bytes(data)
            self._record(topic, data, 0 if self.started_s is None else None)
        try:
            desc = rc.description_from_msg(deserialize_message(data, AgentDescription), name, topic,
                                           self.config.params.inputs)
            if not desc.cmd_vel_gid:
                raise ConfigError(topic, "cmd_vel_publisher_gid", "empty: the agent of a controlled body must "
                                  "announce its cmd_vel publisher; ignored")
        except Exception as exc:  # noqa: BLE001 - bad or malformed: the sender's fault
            bound = self.descriptions.table.bound(topic)
            if bound is not None and gid != bound:  # not even a description: from a stranger, while the agent runs
                self._outside_description(name, gid, bound)
            elif isinstance(exc, ConfigError):
                self._reject(f"{exc.source}: {exc.field}", f"agent {name}: {exc}")
            else:
                self._reject(f"{topic}: malformed", f"agent {name}: {topic}: malformed ({type(exc).__name__})")
            return
        self.descriptions.add(name, gid, desc)
        self._settle(name, arrived=gid)

    def _verified(self, name: str, gid: bytes) -> bool:
        """The description publisher ``gid`` is ``name``'s agent as the graph tells it: node
        ``/<name>/agent``, announcing a cmd_vel publisher of that same node."""
        node = self.graph.node_of(rc.agent_topic(name, "description"), gid)
        cmd = self.descriptions.get(name, gid).cmd_vel_gid
        return node == f"/{name}/agent" and self.graph.node_of(rc.agent_topic(name, "cmd_vel"), cmd) == node

    def _settle(self, name: str, arrived: Optional[bytes] = None) -> None:
        """Decide who ``name``'s agent is among the publishers of its description
        (:func:`furniture_dsm.sources.choose`: a verified one first; a running agent is replaced only
        once it is gone, :meth:`_replaceable`); its announced cmd_vel publisher is the one obeyed. A
        description that just ``arrived`` from another publisher is an outside one: flagged, ignored."""
        topic, cmd_topic = rc.agent_topic(name, "description"), rc.agent_topic(name, "cmd_vel")
        now = time.monotonic()
        silent_s = self.cmd_sources.silent_s(cmd_topic, now)
        chosen, bound, verified = self.descriptions.settle(name, topic, now, lambda g: self._verified(name, g),
                                                           lambda: self._replaceable(name, now))
        if chosen is None:
            return
        if chosen != bound:
            old_cmd = self.cmd_sources.bound(cmd_topic)
            desc = self.descriptions.get(name, chosen)
            cmd_gid = desc.cmd_vel_gid
            if old_cmd != cmd_gid:
                self.cmd_sources.bind(cmd_topic, cmd_gid, now)
                if old_cmd is not None:
                    why = (f"verified: node /{name}/agent"
                           if verified and bound is not None and not self._verified(name, bound)
                           else f"the old one's {gid_text(old_cmd)} silent {silent_s:.1f} s or gone from the graph")
                    self.get_logger().warning(f"agent {name}: its commands now come from {gid_text(cmd_gid)} "
                                              f"({self._node_of(topic, chosen)}; {why})")
            body = self.config.scenario.agent(name).footprint
            if desc.footprint != body and self.started_s is None and self.done is None:
                # one body, one geometry: the neighbours would avoid the described one, this simulator
                # would move the scenario's
                self._refuse(f"{topic}: footprint: agent {name} describes {desc.footprint.describe()}, the scenario "
                             f"{body.describe()}: refusing to start (start the agent with the scenario's geometry)")
                return
            if desc.footprint != body:
                self._reject(f"{topic}: footprint", f"agent {name} describes its footprint unlike the "
                             f"scenario ({desc.footprint}); the simulation keeps the scenario's")
            held = self._held.pop(name, {}).get(cmd_gid)
            if held is not None and self.config.lockstep:
                self._on_cmd(name, held, cmd_gid)  # its answer to the state it got before it was taken
        if arrived is not None and arrived != chosen:
            self._outside_description(name, arrived, chosen)

    def _outside_description(self, name: str, gid: bytes, agent: bytes) -> None:
        """A description of ``name`` from ``gid`` while ``agent`` is its agent: flagged (counted, warned), ignored."""
        topic = rc.agent_topic(name, "description")
        self._count(self._outside, topic, gid)
        self._warn(f"{topic}: outside", f"outside description of {name} from {self._node_of(topic, gid)}: flagged "
                   f"and ignored ({name}'s agent is {self._node_of(topic, agent)})")

    def _replaceable(self, name: str, now_s: float) -> bool:
        """``name``'s agent may be replaced: its cmd_vel publisher left the graph, or (once the run has
        started) it has been silent for ``source_timeout_s``."""
        topic = rc.agent_topic(name, "cmd_vel")
        timeout = self.config.source_timeout_s if self.started_s is not None else float("inf")
        return self.cmd_sources.replaceable(topic, now_s, lambda: self.graph.publisher_gids(topic), timeout)

    def _review_claims(self) -> None:
        """Agents described by several publishers, or by one not verified yet (the graph learns node
        names late): settled again (a stranger's description before the agent's, a restarted agent)."""
        for name in self.descriptions.unsettled():
            self._settle(name)

    def _claimed_cmd(self, name: str) -> set:
        """The cmd_vel publishers announced by every description of ``name`` heard."""
        topic = rc.agent_topic(name, "description")
        out = set()
        for gid in self.descriptions.gids(name):
            out.add(self.descriptions.get(name, gid).cmd_vel_gid)
        out.discard(self.cmd_sources.bound(rc.agent_topic(name, "cmd_vel")))
        del topic
        return out

    # -- bodies not in the scenario ---------------------------------------------------------------

    def find_ghosts(self) -> None:
        """Every ``/<x>/description`` of the description type with a publisher, for an ``x`` not in the
        scenario, is a body the agents avoid that the simulator does not simulate: flagged (ERROR in
        /diagnostics), recorded (its description, footprint and odometry) and reported."""
        for topic, types in self.graph.topics.get(self):
            x = rc.agent_of_topic(topic, "description")
            if x is None or x in self.run.index or rc.DESCRIPTION_TYPE not in types:
                continue
            nodes = self.graph.publisher_nodes(topic)
            named = {p for p in nodes if UNKNOWN_NODE not in p}  # the graph names an endpoint's node late
            if x in self.ghosts:
                self.ghosts[x]["publishers"] = sorted(set(self.ghosts[x]["publishers"]) | named)
            elif nodes:
                self._follow_ghost(x, sorted(named))

    def _follow_ghost(self, name: str, publishers: list) -> None:
        ghost = {"publishers": publishers, "description": 0, "footprint": 0, "odom": 0}
        self.ghosts[name] = ghost
        if self.recorder is not None:
            self.recorder.add_body(name)
        for kind, msg_type, qos in (("description", AgentDescription, LATCHED_SUBSCRIPTION_QOS),
                                    ("footprint", PolygonStamped, LATCHED_SUBSCRIPTION_QOS),
                                    ("odom", Odometry, ODOM_SUBSCRIPTION_QOS)):
            topic = rc.agent_topic(name, kind)
            self.create_subscription(msg_type, topic, lambda d, t=topic, k=kind: self._on_ghost(name, t, k, d), qos,
                                     raw=True)
        self._warn(f"/{name}/description: not in the scenario",
                     f"a body not in the scenario announces itself: /{name}/description from "
                     f"{', '.join(publishers) or 'a node the graph does not name yet'}; "
                     "the agents avoid it, the simulator does not move it; flagged and recorded")

    def _on_ghost(self, name: str, topic: str, kind: str, data: bytes) -> None:
        try:
            rc.check_size(data, kind, topic)
        except ConfigError as exc:
            self._reject(f"{topic}: size", f"dropping a message of a body not in the scenario: {exc}")
            return
        self.ghosts[name][kind] += 1
        self._record(topic, data, 0 if self.started_s is None else None)

    def _on_diagnostics(self, data: bytes) -> None:
        self._record(DIAGNOSTICS_TOPIC, data, 0 if self.started_s is None else None)
        if self.done is not None and not self._drained:  # the agents' count of their commands
            try:
                statuses = rc.decode(data, "diagnostics", DiagnosticArray, DIAGNOSTICS_TOPIC).status
            except ConfigError:
                return
            for status in statuses:
                values = {kv.key: kv.value for kv in status.values}
                if status.hardware_id in self.run.stats and values.get("run", "").startswith("ended"):
                    try:
                        self._run_commands[status.hardware_id] = int(values.get("run_commands", ""))
                    except ValueError:
                        continue

    def _publish_diagnostics(self) -> None:
        """/diagnostics: the simulator's health over the last period (:mod:`.health`)."""
        st = self.run.stats.values()
        interventions = {k: sum(getattr(s, k) for s in st) for k in ("clipped_speed", "non_finite",
                                                                       "clipped_acceleration")}
        status = self.health.report(time.monotonic(), step_index=self.run.step_index,
                                    started=self.started_s is not None, done=self.done,
                                    waiting_for=self.not_ready() if self.started_s is None else [],
                                    interventions=interventions, foreign_publishers=self.graph.foreign_publishers,
                                    ignored_commands=self.ignored_commands,
                                    outside_descriptions=self.outside_descriptions, ghosts=sorted(self.ghosts),
                                    rejected=sum(self.rejected.values()))
        self._diagnostics_pub.publish(diagnostic_array([status], self.get_clock().now().nanoseconds))
        self.published["diagnostics"] += 1

    def check_publishers(self) -> None:
        """Misuse on the graph: a cmd_vel with more than one publisher (someone else tries to drive the
        body; its commands are ignored, see :meth:`_on_cmd`), an odometry with a publisher other than
        this simulator (spoofed states; the ward state too), a description or footprint of a body from another node than
        its agent (or, for a body nobody controls, this simulator). Counted and warned."""
        me = self.graph.own_name
        topics = []
        for n in self.run.names:
            if n in self.run.controlled:
                cmd, desc = rc.agent_topic(n, "cmd_vel"), rc.agent_topic(n, "description")
                agent = self.graph.node_of(desc, self.descriptions.table.bound(desc) or b"") or f"/{n}/agent"
                topics += [(cmd, agent), (desc, agent), (rc.agent_topic(n, "footprint"), agent)]
            else:
                topics += [(rc.agent_topic(n, "description"), me), (rc.agent_topic(n, "footprint"), me)]
            topics.append((rc.agent_topic(n, "odom"), me))
        if self.config.ward_state:
            topics.append((WARD_STATE_TOPIC, me))  # spoofed ward states: the agents ignore them, the run says so
        operators = set(self.config.allow_teleop)
        for topic, owner in topics:
            allowed = ()
            if operators and topic.endswith("/cmd_vel"):  # an allowed operator is no intruder: said once, INFO
                nodes = set(self.graph.publisher_nodes(topic)) - {owner}
                allowed = nodes if ANY_OPERATOR in operators else nodes & operators
                for node in sorted(allowed - self._operators_said.get(topic, set())):
                    self.get_logger().info(f"operator {node} publishes on {topic} (allowed: its commands replace the "
                                           "agent's while they come, raw control)")
                    self._operators_said.setdefault(topic, set()).add(node)
            warning = self.graph.police(topic, owner, allowed=allowed)
            if warning is not None:
                self._warn(f"{topic}: publishers", warning)

    def _watch(self) -> None:
        now = time.monotonic()
        if self.done is not None:
            return
        self._review_claims()
        self.find_ghosts()
        if self.started_s is None:
            return
        if self.graph.new_scan():
            self.check_publishers()
        if self.config.timeout_s and now - self.started_s > self.config.timeout_s:
            self.get_logger().warning(f"timeout: {self.config.timeout_s:g} s of wall time")
            self._finish("timeout")
        elif self.config.lockstep and now - self._last_progress_s > STALL_REPUBLISH_S:
            # an agent that (re)started after the state went out never saw it, or an answer was lost
            # (sent before this node matched its publisher): send the state again; an agent that
            # answered it answers again with the same command (counted as a duplicate); not recorded twice
            if self.config.ward_state:
                self._ward_pub.publish(self._state_ward)
            for name, data in zip(self.run.names, self._state_odoms):
                self._odom_pub[name].publish(data)
            if now - self._last_warning_s > STALL_WARN_S:
                self.get_logger().warning(f"step {self.run.step_index}: still waiting for "
                                          f"{', '.join(self.run.waiting_for())}")
                self._last_warning_s = now

    # -- the end ------------------------------------------------------------------------------------

    def _finish(self, reason: str) -> None:
        if self.done is not None:
            return
        self.run.stop(reason)
        self.done = self.run.stopped_by
        self.ended_s = time.monotonic()
        if self._tick_timer is not None:
            self._tick_timer.cancel()
        self.get_logger().info(self.summary())
        if self.started_s is not None:
            self._say_run(ended_text(self.done))
            self._drain_timer = self.create_timer(READY_POLL_S, lambda: None)  # wakes the executor's done check
        else:
            self._drained = True

    def _say_run(self, text: str) -> None:
        """/furniture_sim/run (latched, recorded): ``running`` or ``ended: <reason>`` (run_status)."""
        msg = String(data=text)
        self._run_pub.publish(msg)
        self._record(RUN_TOPIC, serialize_message(msg), None if self.started_s is not None else 0)

    def drained(self) -> bool:
        """The run has ended and every live agent's commands of the run are in (as many received from its
        cmd_vel publisher as its /diagnostics says it sent), or ``end_drain_s`` has passed (said once,
        naming the agents missing). An agent whose cmd_vel publisher left the graph is not waited for."""
        if self._drained or self.done is None:
            return self._drained
        missing = []
        for name in self.run.controlled:
            topic = rc.agent_topic(name, "cmd_vel")
            gid = self.cmd_sources.bound(topic)
            if gid is None or gid not in self.graph.publisher_gids(topic):
                continue
            want = self._run_commands.get(name)
            if want is None or self._cmd_received.get((name, gid), 0) < want:
                missing.append(name)
        if missing and time.monotonic() - self.ended_s < self.config.end_drain_s:
            return False
        if missing:
            self.get_logger().warning(f"the run ended {self.config.end_drain_s:g} s ago and {', '.join(missing)} "
                                      "did not confirm their commands: the bag may lack their last ones")
        self._drained = True
        return True

    def wall_s(self) -> float:
        """Wall time since the start (s; 0 before it), up to the end once ended."""
        if self.started_s is None:
            return 0.0
        return (self.ended_s or time.monotonic()) - self.started_s

    def summary(self) -> str:
        """One line: why the run ended, steps, simulated and wall time, converged agents, misuse seen."""
        conv = self.run.converged_names()
        st = self.run.stats.values()
        return (f"ended_by={self.done or 'running'} steps={self.run.step_index} "
                f"sim_time={self.run.sim.t:.2f} s wall={self.wall_s():.2f} s "
                f"converged={len(conv)}/{len(self.run.controlled)} "
                f"clipped_speed={sum(s.clipped_speed for s in st)} "
                f"clipped_acceleration={sum(s.clipped_acceleration for s in st)} "
                f"non_finite={sum(s.non_finite for s in st)} rejected={sum(self.rejected.values())} "
                f"foreign_publishers={self.graph.foreign_count()} "
                f"ignored_commands={sum(sum(v.values()) for v in self.ignored_commands.values())} "
                f"outside_descriptions={sum(sum(v.values()) for v in self.outside_descriptions.values())} "
                f"ghosts={','.join(sorted(self.ghosts)) or 'none'}")

    def timing(self) -> dict:
        """Reply latency and deadline statistics per agent, and the realtime tick jitter (JSON-ready)."""
        ticks = np.diff(np.asarray(self._tick_times)) if len(self._tick_times) > 1 else np.zeros(0)
        dt = self.config.scenario.dt
        return {
            "mode": self.config.mode,
            "dt_s": dt,
            "steps": self.run.step_index,
            "ended_by": self.done,
            "wall_s": self.wall_s(),
            "tick_period_ms_mean": float(ticks.mean() * 1e3) if ticks.size else None,
            "tick_period_ms_max": float(ticks.max() * 1e3) if ticks.size else None,
            # the first period holds the start (the first states, the bag's first writes: 0.3-0.5 s here),
            # so the steady run's longest period is given apart
            "tick_period_ms_max_after_first": float(ticks[1:].max() * 1e3) if ticks.size > 1 else None,
            # where the longest period ended: wall s after the first tick, and how many ticks in
            "tick_period_max_at_s": float(self._tick_times[int(ticks.argmax()) + 1] - self._tick_times[0])
            if ticks.size else None,
            "tick_period_max_at_tick": int(ticks.argmax()) + 1 if ticks.size else None,
            "late_ticks": int(np.sum(ticks > 1.5 * dt)) if ticks.size else 0,
            "limits": dict(self.config.limits.__dict__),
            "agents": {n: st.summary() for n, st in self.run.stats.items()},
            "rejected": dict(self.rejected),
            "publishers_max": dict(self.graph.publishers_max),
            "foreign_publishers": {t: sorted(v) for t, v in self.graph.foreign_publishers.items()},
            "ignored_commands": {t: dict(v) for t, v in self.ignored_commands.items()},
            "outside_descriptions": {t: dict(v) for t, v in self.outside_descriptions.items()},
            "ghosts": {n: dict(g) for n, g in self.ghosts.items()},
            "allow_teleop": list(self.config.allow_teleop),
            "published": dict(self.published),
            "recorded": self.recorder.message_counts() if self.recorder is not None else {},
        }

    def close(self) -> None:
        """End the run if needed, close the bag, write the trajectory and statistics (idempotent)."""
        if self._closed:
            return
        self._closed = True
        run = getattr(self, "run", None)
        if run is not None and self.done is None:
            self._finish("shutdown" if self.started_s is not None else "startup_abandoned")
        if self.recorder is not None:
            self.recorder.close()
        if run is None:
            return
        if self.config.trajectory_file and run.rows:
            run.trajectory().save(self.config.trajectory_file)
        if self.config.stats_file:  # through a temporary removed on every path (outputs.atomic_output)
            atomic_write(self.config.stats_file, json.dumps(self.timing(), indent=2, allow_nan=True))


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
