"""``agent_node``: one piece of furniture, deciding its own motion from what it hears (ROS 2).

Run: ``ros2 run furniture_dsm agent_node --ros-args -p name:=bed1 -p goal:="[4.0, 2.0, 0.0]"``
(parameters in :data:`furniture_dsm.agent_core.AGENT_PARAMETERS`; ``-p name:=X`` also puts the
node in namespace ``/X``, so several agents never share a node name).

Topics of agent ``<name>``:

- publishes ``/<name>/description`` (std_msgs/String, JSON: footprint, margin, control points,
  priority) and ``/<name>/footprint`` (geometry_msgs/PolygonStamped, body frame), both latched
  (reliable, transient local), and ``/<name>/cmd_vel`` (geometry_msgs/Twist, body frame, REP 103;
  reliable, transient local, depth 1: a simulator that matches late still gets the last command);
- subscribes ``/<name>/odom`` (nav_msgs/Odometry), ``/<name>/goal`` (geometry_msgs/PoseStamped in
  ``map``) and, for every other agent found in the ROS graph (a ``/<other>/description`` with a
  publisher), its description and then its odometry. No central list: agents that appear are
  subscribed; an agent is dropped once neither its description nor its odometry has a publisher.

The node only wires; the logic is in :mod:`furniture_dsm.agent_core` and the message conversion
in :mod:`furniture_dsm.ros_convert`. It never spins itself: ``main()`` does.
"""

from __future__ import annotations

import sys
import time
import traceback
from typing import Optional, Sequence

import numpy as np
import rclpy
from geometry_msgs.msg import PolygonStamped, PoseStamped, Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from . import ros_convert as rc
from . import ros_runtime
from .ros_runtime import StopSignals, spin_until
from .agent_core import AGENT_PARAMETERS, AgentConfig, PeerTable, Responder, agent_config, decide, own_bodies
from .errors import ConfigError

__all__ = ["AgentNode", "LATCHED_QOS", "STATE_QOS", "COMMAND_QOS", "main", "name_from_args"]

#: Descriptions and footprints: the last one, for late joiners (like robot_description).
LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Odometry and goals: reliable (lockstep must not lose a state), volatile.
STATE_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
#: Commands: reliable and transient local with depth 1, so that a subscriber that matches just
#: after a command was sent still receives it (lockstep would otherwise wait forever).
COMMAND_QOS = LATCHED_QOS

_DESCRIPTION_TYPE = "std_msgs/msg/String"


def name_from_args(argv: Sequence[str]) -> Optional[str]:
    """The value of ``-p name:=X`` / ``--param name:=X`` among ROS arguments, else None."""
    args = list(argv)
    for i, a in enumerate(args[:-1]):
        if a in ("-p", "--param") and args[i + 1].startswith("name:="):
            return args[i + 1].split(":=", 1)[1]
    return None


def _parameter_value(p: Parameter):
    v = p.value
    if isinstance(v, (list, tuple)) or hasattr(v, "tolist"):
        return list(v)
    return v


class AgentNode(Node):
    """One agent: parameters, publishers, subscriptions and timers around :mod:`agent_core`.

    Parameters
    ----------
    name : the agent's name (also the node namespace); None: from the ``name`` parameter.
    context, parameter_overrides, cli_args : passed to :class:`rclpy.node.Node`.

    Raises
    ------
    ConfigError
        A parameter is invalid (``parameter: FIELD: PROBLEM``); the node is destroyed first.
    """

    def __init__(self, name: Optional[str] = None, *, context=None,
                 parameter_overrides: Optional[Sequence[Parameter]] = None, cli_args=None):
        namespace = f"/{name}" if name and rc.agent_of_topic(f"/{name}/x", "x") else None
        super().__init__("agent", namespace=namespace, context=context, cli_args=cli_args,
                         parameter_overrides=list(parameter_overrides or []))
        try:
            self._setup(name)
        except BaseException:
            self.destroy_node()
            raise

    # -- wiring ------------------------------------------------------------------------------

    def _setup(self, name: Optional[str]) -> None:
        for spec in AGENT_PARAMETERS:
            default = spec.default
            if spec.name == "name" and name:
                default = name
            self.declare_parameter(spec.name, default, ParameterDescriptor(
                description=spec.description, read_only=spec.read_only, dynamic_typing=True))
        values = self._parameter_values()
        if not values["name"]:
            values["name"] = self.get_namespace().strip("/").split("/")[-1]
        self.config: AgentConfig = agent_config(values)
        self.agent_name = self.config.name
        self._pending_config: Optional[AgentConfig] = None

        self.peers = PeerTable(self.config.params.convergence.symmetric_rectangle_heading)
        self.responder = Responder(self.config.lockstep, self.config.period_s)
        self._own = own_bodies(self.config, np.zeros(3))
        self._pose: Optional[np.ndarray] = None
        self._goal: Optional[np.ndarray] = None if self.config.goal is None else np.asarray(self.config.goal)
        self._stopped = False
        self._peer_subs: dict[str, list] = {}
        #: Counters for tests and diagnostics.
        self.stats = {"answers": 0, "odom": 0, "peer_odom": 0, "duplicates": 0, "deferred": 0, "forced": 0,
                      "errors": 0}
        self.last_decision = None

        n = self.agent_name
        self._desc_pub = self.create_publisher(String, rc.agent_topic(n, "description"), LATCHED_QOS)
        self._footprint_pub = self.create_publisher(PolygonStamped, rc.agent_topic(n, "footprint"), LATCHED_QOS)
        self._cmd_pub = self.create_publisher(Twist, rc.agent_topic(n, "cmd_vel"), COMMAND_QOS)
        # odometry arrives raw and is read by ros_convert.odometry_state_cdr (N x N messages per step)
        self.create_subscription(Odometry, rc.agent_topic(n, "odom"), self._on_own_odom, STATE_QOS, raw=True)
        self.create_subscription(PoseStamped, rc.agent_topic(n, "goal"), self._on_goal, STATE_QOS)
        self._watchdog = self.create_timer(self.config.period_s, self._on_watchdog)
        self._discovery = self.create_timer(self.config.discovery_period_s, self._discover)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._publish_description()
        self._discover()
        self.get_logger().info(
            f"agent {n}: {self.config.footprint.kind} {self.config.footprint.length:g} x "
            f"{self.config.footprint.width:g} m, margin {self.config.footprint.margin:g} m, priority "
            f"{self.config.priority:g}, {self.config.algorithm}, {'lockstep' if self.config.lockstep else 'realtime'}"
            f" at {self.config.rate_hz:g} Hz")

    def _parameter_values(self) -> dict:
        return {spec.name: _parameter_value(self.get_parameter(spec.name)) for spec in AGENT_PARAMETERS}

    def _publish_description(self) -> None:
        self._desc_pub.publish(rc.description_msg(self.config.footprint, self.config.priority))
        self._footprint_pub.publish(rc.footprint_polygon_msg(self.agent_name, self.config.footprint))

    # -- parameters ----------------------------------------------------------------------------

    def _validate_parameters(self, changed: list[Parameter]) -> SetParametersResult:
        values = self._parameter_values()
        values["name"] = self.agent_name
        for p in changed:
            if p.name in values:
                values[p.name] = _parameter_value(p)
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
        if (old.footprint, old.priority) != (new.footprint, new.priority):
            self._own = own_bodies(new, np.zeros(3))
            self._publish_description()
        if new.goal != old.goal and new.goal is not None:
            self._goal = np.asarray(new.goal, float)
        if new.rate_hz != old.rate_hz:
            self.responder.period_s = new.period_s
            self.destroy_timer(self._watchdog)
            self._watchdog = self.create_timer(new.period_s, self._on_watchdog)
        if new.discovery_period_s != old.discovery_period_s:
            self.destroy_timer(self._discovery)
            self._discovery = self.create_timer(new.discovery_period_s, self._discover)

    # -- callbacks ------------------------------------------------------------------------------

    def _now_s(self) -> float:
        return time.monotonic()

    def _on_own_odom(self, data: bytes) -> None:
        stamp, pose, _ = rc.odometry_state_cdr(data)
        self.stats["odom"] += 1
        self._pose = pose
        self._stopped = False
        if self._goal is None:
            self._goal = pose.copy()  # no goal given: hold this place (and yield)
        if self.responder.own_state(stamp, self._now_s()):
            self._try_answer()
            if self.responder.deferred:
                self.stats["deferred"] += 1
        else:
            self.stats["duplicates"] += 1

    def _on_peer_odom(self, name: str, data: bytes) -> None:
        stamp, pose, twist = rc.odometry_state_cdr(data)
        self.stats["peer_odom"] += 1
        self.peers.observe(name, stamp, pose, twist)
        if self.responder.pending_ns is not None:
            self._try_answer()

    def _on_peer_description(self, name: str, msg: String) -> None:
        try:
            footprint, priority = rc.description_from_json(msg.data, rc.agent_topic(name, "description"))
        except ConfigError as exc:
            self.get_logger().warning(f"ignoring description: {exc}")
            return
        if self.peers.describe(name, footprint, priority):
            self.get_logger().info(f"neighbour {name}: {footprint.kind}, margin {footprint.margin:g} m, "
                                   f"priority {priority:g}")
        subs = self._peer_subs.get(name)
        if subs is not None and len(subs) == 1:  # description known: now follow its odometry
            subs.append(self.create_subscription(
                Odometry, rc.agent_topic(name, "odom"), lambda m, n=name: self._on_peer_odom(n, m), STATE_QOS,
                raw=True))
        if self.responder.pending_ns is not None:
            self._try_answer()

    def _on_goal(self, msg: PoseStamped) -> None:
        try:
            self._goal = rc.goal_from_pose_stamped(msg, rc.agent_topic(self.agent_name, "goal"))
        except ConfigError as exc:
            self.get_logger().warning(f"ignoring goal: {exc}")
            return
        self.get_logger().info(f"new goal {np.round(self._goal, 3).tolist()}")

    def _on_watchdog(self) -> None:
        now = self._now_s()
        if self.responder.overdue(now):
            self.stats["forced"] += 1
            self._try_answer()
        elif self.responder.deferred:
            self._try_answer()
        elif not self._stopped and self.responder.odometry_stale(now, self.config.odom_timeout_s):
            self._cmd_pub.publish(rc.twist_msg((0.0, 0.0, 0.0)))
            self._stopped = True
            self.get_logger().warning(f"no odometry for {self.config.odom_timeout_s:g} s: stopping")

    def _discover(self) -> None:
        """Follow the agents of the ROS graph.

        An agent appears with a ``/<x>/description`` topic that has a publisher. It leaves when
        neither its description nor its odometry has a publisher any more: a body whose agent
        process died but whose odometry is still reported is still there, and still avoided.
        """
        alive = set()
        for topic, types in self.get_topic_names_and_types():
            other = rc.agent_of_topic(topic, "description")
            if other is None or other == self.agent_name or _DESCRIPTION_TYPE not in types:
                continue
            if self.count_publishers(topic) > 0:
                alive.add(other)
        for other in set(self._peer_subs) - alive:
            if self.count_publishers(rc.agent_topic(other, "odom")) > 0:
                alive.add(other)
        for other in sorted(alive - set(self._peer_subs)):
            self._peer_subs[other] = [self.create_subscription(
                String, rc.agent_topic(other, "description"),
                lambda m, n=other: self._on_peer_description(n, m), LATCHED_QOS)]
        for other in sorted(set(self._peer_subs) - alive):
            for sub in self._peer_subs.pop(other):
                self.destroy_subscription(sub)
            if self.peers.forget(other):
                self.get_logger().info(f"neighbour {other} left")
        if self.responder.pending_ns is not None:
            self._try_answer()

    # -- the decision ------------------------------------------------------------------------------

    def _try_answer(self) -> None:
        if self._pose is None or self._goal is None or not self.responder.ready(self.peers, self._now_s()):
            return
        try:
            decision = decide(self.config, self._pose, self._goal, self.peers, self._own)
            twist = decision.twist_body
        except Exception:  # noqa: BLE001 - a robot that cannot decide stops, and says why
            self.stats["errors"] += 1
            self.get_logger().error(f"cannot compute a command, stopping:\n{traceback.format_exc()}",
                                    throttle_duration_sec=5.0)
            decision, twist = None, np.zeros(3)
        self._cmd_pub.publish(rc.twist_msg(twist))
        self.responder.answered(self._now_s())
        self.stats["answers"] += 1
        self.last_decision = decision

    @property
    def goal(self) -> Optional[np.ndarray]:
        """The current goal [x, y, yaw] (map), None before it is known."""
        return None if self._goal is None else self._goal.copy()


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``agent_node``; exit 2 with one line ``error: parameter: FIELD: PROBLEM``.

    Ends cleanly on SIGINT/SIGTERM (exit 0).
    """
    argv = list(sys.argv if argv is None else argv)
    with StopSignals() as stop:
        ros_runtime.init(argv)
        node = None
        try:
            try:
                node = AgentNode(name_from_args(argv))
            except ConfigError as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
            executor = ros_runtime.make_executor()
            executor.add_node(node)
            try:
                spin_until(executor, lambda: False, stop)
            finally:
                executor.shutdown()
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
