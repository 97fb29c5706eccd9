"""``sim_node``: the kinematic simulator of a scenario over ROS 2, recording a rosbag2/MCAP bag.

Run: ``ros2 run furniture_sim sim_node --ros-args -p scenario:=config/scenarios/three_beds.yaml
-p mode:=lockstep -p bag:=out/run1`` (parameters in :data:`furniture_sim.sim_core.SIM_PARAMETERS`).

- Publishes ``/<name>/odom`` of every body (frame ``map``, child ``<name>/base_link``, twist in the
  child frame), ``/clock`` (rosgraph_msgs/Clock, simulated time) and ``/markers``
  (visualization_msgs/MarkerArray in ``map``: footprint, margin, goal, label per agent).
  Uncontrolled bodies of the scenario get their ``/<name>/description`` and ``/<name>/footprint``
  from here, so agents see them like any other.
- Subscribes ``/<name>/cmd_vel`` (body frame) and ``/<name>/goal`` of every controlled agent.
- Starts once every controlled agent is up (its ``cmd_vel`` publisher seen, every odometry topic
  subscribed by every agent), then steps in ``realtime`` (every dt of wall time) or ``lockstep``
  (once every agent answered the state). Simulated time starts at 0 and advances dt per step.
- Records every topic above, ``/tf`` (map -> ``<name>/base_link`` per step, serialized by rosbags:
  there is no tf2_msgs wheel, so ``/tf`` is recorded but not published), the agents' descriptions
  and footprints, and ``/scenario`` and ``/params`` (std_msgs/String, YAML) that make the bag
  self-describing. Log times are simulated time. The bag is closed, complete, on every normal
  end: the run ending, SIGINT, SIGTERM.

The node wires; :mod:`furniture_sim.sim_core` decides; :mod:`furniture_dsm.ros.convert` converts.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import rclpy
import yaml
from geometry_msgs.msg import PolygonStamped, PoseStamped, Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from furniture_dsm.agent.core import WarningThrottle
from furniture_dsm.errors import ConfigError
from furniture_dsm.law import params_to_dict
from furniture_dsm.ros import convert as rc
from furniture_dsm.ros import parameters
from furniture_dsm.ros import runtime as ros_runtime
from furniture_dsm.ros.qos import CLOCK_QOS, CMD_SUBSCRIPTION_QOS, LATCHED_QOS, STATE_QOS
from furniture_dsm.ros.runtime import StopSignals, spin_until

from .scenario import scenario_to_dict
from .sim_core import SIM_PARAMETERS, SimConfig, SimRun, sim_config

__all__ = ["SimNode", "main", "SCENARIO_TOPIC", "PARAMS_TOPIC", "CLOCK_TOPIC", "MARKERS_TOPIC", "TF_TOPIC"]

SCENARIO_TOPIC = "/scenario"
PARAMS_TOPIC = "/params"
CLOCK_TOPIC = "/clock"
MARKERS_TOPIC = "/markers"
TF_TOPIC = "/tf"
#: How often the start condition is checked while waiting for the agents (s).
READY_POLL_S = 0.05
#: Lockstep: republish the current state when not every agent answered it within this (s of wall time).
STALL_REPUBLISH_S = 2.0
#: Lockstep: at most one warning about the agents that have not answered per this period (s).
STALL_WARN_S = 5.0
#: At most one warning per kind of bad input or misuse per this period (s).
WARNING_PERIOD_S = 5.0
class SimNode(Node):
    """The simulator: parameters, publishers, subscriptions, timers and the bag around :class:`SimRun`.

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
        self.bag = None
        self.done: Optional[str] = None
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
        self.config: SimConfig = sim_config(self._values())
        parameters.finish(self, SIM_PARAMETERS)
        cfg = self.config
        sc = cfg.scenario
        self.run = SimRun(sc, cfg.params, lockstep=cfg.lockstep, cmd_timeout_s=cfg.cmd_timeout_s,
                          max_steps=cfg.max_steps, stop_when_still=cfg.stop_when_still, limits=cfg.limits)
        self.started_s: Optional[float] = None
        self.ended_s: Optional[float] = None
        self._created_s = time.monotonic()
        self._markers = rc.SceneMarkers(sc.names, [a.footprint for a in sc.agents],
                                        [a.controlled for a in sc.agents])
        self._descriptions: dict[str, str] = {}
        self._last_progress_s = self._created_s
        self._last_warning_s = self._created_s
        self._state_odoms: list = []
        self._tick_timer = None
        self._tick_times: list[float] = []
        self._throttle = WarningThrottle(WARNING_PERIOD_S)
        #: Misuse seen on the graph: topic -> largest publisher count, and the foreign node names.
        self.publishers_max: dict[str, int] = {}
        self.foreign_publishers: dict[str, set] = {}
        #: Bad input dropped, by ``topic: field``.
        self.rejected: dict[str, int] = {}
        self.published = {"odom": 0, "clock": 0, "markers": 0}

        if cfg.bag:
            from .bag import BagWriter

            self.bag = BagWriter(Path(cfg.bag))
            self.bag.add_topics(self._bag_topics())
        self._record(SCENARIO_TOPIC, serialize_message(String(data=yaml.safe_dump(scenario_to_dict(sc),
                                                                                      sort_keys=False))), 0)
        self._record(PARAMS_TOPIC, serialize_message(String(data=yaml.safe_dump(params_to_dict(cfg.params),
                                                                                    sort_keys=False))), 0)

        self._odom_pub = {}
        for a in sc.agents:
            topic = rc.agent_topic(a.name, "odom")
            self._odom_pub[a.name] = self.create_publisher(Odometry, topic, STATE_QOS)
        self._clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
        self._markers_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, STATE_QOS)

        self._latched_pubs = []
        for a in sc.agents:
            desc_topic, fp_topic = rc.agent_topic(a.name, "description"), rc.agent_topic(a.name, "footprint")
            if a.controlled:
                cmd_topic, goal_topic = rc.agent_topic(a.name, "cmd_vel"), rc.agent_topic(a.name, "goal")
                self.create_subscription(Twist, cmd_topic, lambda d, n=a.name: self._on_cmd(n, d), CMD_SUBSCRIPTION_QOS,
                                         raw=True)
                self.create_subscription(PoseStamped, goal_topic, lambda d, n=a.name: self._on_goal(n, d),
                                         STATE_QOS, raw=True)
                self.create_subscription(String, desc_topic, lambda d, n=a.name: self._on_description(n, d),
                                         LATCHED_QOS, raw=True)
                self.create_subscription(PolygonStamped, fp_topic, lambda d, t=fp_topic: self._record(t, d, 0),
                                         LATCHED_QOS, raw=True)
            else:  # the simulator speaks for the bodies nobody controls
                desc = serialize_message(rc.description_msg(a.footprint, a.priority))
                fp = serialize_message(rc.footprint_polygon_msg(a.name, a.footprint))
                for topic, msgtype, data in ((desc_topic, String, desc), (fp_topic, PolygonStamped, fp)):
                    pub = self.create_publisher(msgtype, topic, LATCHED_QOS)
                    pub.publish(data)
                    self._latched_pubs.append(pub)
                    self._record(topic, data, 0)

        self._ready_timer = self.create_timer(READY_POLL_S, self._check_ready)
        self.create_timer(1.0, self._watch)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.get_logger().info(
            f"{Path(cfg.scenario_path).name}: {len(sc.agents)} bodies ({len(self.run.controlled)} controlled), "
            f"dt {sc.dt:g} s, {cfg.mode}; waiting for {', '.join(self.run.controlled)}"
            + (f"; recording {cfg.bag}" if cfg.bag else ""))

    def _values(self) -> dict:
        return parameters.values(self, SIM_PARAMETERS)

    def _validate_parameters(self, changed: list[Parameter]) -> SetParametersResult:
        values = self._values()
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
                                   "startup_timeout_s": new.startup_timeout_s, "marker_every": new.marker_every})
        self.run.cmd_timeout_s = new.cmd_timeout_s
        return SetParametersResult(successful=True)

    # -- recording ----------------------------------------------------------------------------

    def _bag_topics(self) -> list[tuple]:
        """Every recorded topic as ``(name, msgtype, latched)``, registered at once (one metadata write)."""
        topics = [(SCENARIO_TOPIC, "std_msgs/msg/String", True), (PARAMS_TOPIC, "std_msgs/msg/String", True)]
        agents = self.config.scenario.agents
        topics += [(rc.agent_topic(a.name, "odom"), "nav_msgs/msg/Odometry", False) for a in agents]
        topics += [(CLOCK_TOPIC, "rosgraph_msgs/msg/Clock", False),
                   (MARKERS_TOPIC, "visualization_msgs/msg/MarkerArray", False),
                   (TF_TOPIC, "tf2_msgs/msg/TFMessage", False)]
        for a in agents:
            topics += [(rc.agent_topic(a.name, "description"), "std_msgs/msg/String", True),
                       (rc.agent_topic(a.name, "footprint"), "geometry_msgs/msg/PolygonStamped", True)]
            if a.controlled:
                topics += [(rc.agent_topic(a.name, "cmd_vel"), "geometry_msgs/msg/Twist", False),
                           (rc.agent_topic(a.name, "goal"), "geometry_msgs/msg/PoseStamped", False)]
        return topics

    def _warn(self, key: str, text: str) -> None:
        """A throttled warning (one per ``key`` per WARNING_PERIOD_S)."""
        held = self._throttle(key, time.monotonic())
        if held is not None:
            self.get_logger().warning(text + (f" ({held} more like it in the last {WARNING_PERIOD_S:g} s)"
                                              if held else ""))

    def _reject(self, key: str, text: str) -> None:
        self.rejected[key] = self.rejected.get(key, 0) + 1
        self._warn(key, text)

    def _record(self, topic: str, data: bytes, stamp_ns: Optional[int] = None) -> None:
        if self.bag is not None and not self._closed:
            self.bag.write(topic, self.run.stamp_ns if stamp_ns is None else int(stamp_ns), data)

    # -- start ----------------------------------------------------------------------------------

    def not_ready(self) -> list[str]:
        """What the start still waits for (empty: every agent is up and subscribed)."""
        out = []
        n_ctrl = len(self.run.controlled)
        for name in self.run.controlled:
            topic = rc.agent_topic(name, "cmd_vel")
            if self.count_publishers(topic) == 0:
                out.append(f"{name} (no {topic} publisher)")
            elif name not in self._descriptions:
                out.append(f"{name} (no description)")
        if not out:
            for name, pub in self._odom_pub.items():
                if pub.get_subscription_count() < n_ctrl:
                    out.append(f"{rc.agent_topic(name, 'odom')} ({pub.get_subscription_count()}/{n_ctrl} agents)")
        return out

    def _check_ready(self) -> None:
        if self.started_s is not None or self.done is not None:
            return
        if not self.not_ready():
            self._start()
            return
        waited = time.monotonic() - self._created_s
        if self.config.startup_timeout_s and waited > self.config.startup_timeout_s:
            self.get_logger().error(f"agents did not come up within {self.config.startup_timeout_s:g} s: "
                                    f"{'; '.join(self.not_ready())}")
            self._finish("startup_timeout")

    def _start(self) -> None:
        self.destroy_timer(self._ready_timer)
        self.started_s = time.monotonic()
        self._last_progress_s = self.started_s
        self.get_logger().info(f"every agent is up: {self.config.mode} run starts")
        self._publish_state()
        if not self.config.lockstep:
            self._tick_timer = self.create_timer(self.config.scenario.dt, self._on_tick)

    # -- stepping ----------------------------------------------------------------------------------

    def _publish_state(self) -> None:
        stamp, pose, twist = self.run.state()
        # serialize first, then publish in a tight loop: an agent answers only once it has every
        # neighbour's state, so the spread of these publications adds to every agent's latency
        odoms = [serialize_message(rc.odometry_msg(name, stamp, pose[i], twist[i]))
                 for i, name in enumerate(self.run.names)]
        self._state_odoms = odoms
        sent_s = {}
        for name, data in zip(self.run.names, odoms):
            self._odom_pub[name].publish(data)
            sent_s[name] = time.monotonic()
        self.published["odom"] += len(odoms)
        self.published["clock"] += 1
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
        if self.bag is not None:
            from .bag import tf_message_cdr

            tf = tf_message_cdr(stamp, [(rc.MAP_FRAME, rc.body_frame(n), float(p[0]), float(p[1]), float(p[2]))
                                        for n, p in zip(self.run.names, pose)])
            self._record(TF_TOPIC, tf, stamp)
        self.run.published(time.monotonic(), sent_s)

    def _advance(self, now_s: float) -> None:
        reason = self.run.step(now_s)
        self._last_progress_s = now_s
        if reason is not None:
            self._finish(reason)
        else:
            self._publish_state()

    def _on_tick(self) -> None:
        now = time.monotonic()
        self._tick_times.append(now)
        if self.done is None:
            self._advance(now)

    def _on_cmd(self, name: str, data: bytes) -> None:
        self._record(rc.agent_topic(name, "cmd_vel"), data)
        if self.started_s is None or self.done is not None:
            return
        topic = rc.agent_topic(name, "cmd_vel")
        try:
            twist = rc.twist_body(deserialize_message(data, Twist))
        except Exception as exc:  # noqa: BLE001 - a malformed payload is the sender's fault
            self._reject(f"{topic}: malformed", f"dropping command on {topic}: malformed ({type(exc).__name__})")
            return
        st = self.run.stats[name]
        before = (st.non_finite, st.clipped_speed)
        now = time.monotonic()
        answered = self.run.receive(name, twist, now)
        if st.non_finite > before[0]:
            self._warn(f"{topic}: non_finite", f"{topic}: non-finite command {twist.tolist()}: applied as zero")
        elif st.clipped_speed > before[1]:
            lim = self.config.limits
            self._warn(f"{topic}: clipped", f"{topic}: command {np.round(twist, 3).tolist()} beyond the limits "
                       f"({lim.max_linear_speed:g} m/s, {lim.max_angular_speed:g} rad/s): clipped")
        if answered and self.config.lockstep:
            self._advance(now)

    def _on_goal(self, name: str, data: bytes) -> None:
        self._record(rc.agent_topic(name, "goal"), data)
        try:
            goal = rc.goal_from_pose_stamped(deserialize_message(data, PoseStamped), rc.agent_topic(name, "goal"))
        except ConfigError as exc:
            self._reject(f"{exc.source}: {exc.field}", f"ignoring goal: {exc}")
            return
        self.run.set_goal(name, goal)

    def _on_description(self, name: str, data: bytes) -> None:
        self._record(rc.agent_topic(name, "description"), data, 0 if self.started_s is None else None)
        text = deserialize_message(data, String).data
        self._descriptions[name] = text
        try:
            footprint, priority = rc.description_from_json(text, rc.agent_topic(name, "description"))
        except ConfigError as exc:
            self._reject(f"{exc.source}: {exc.field}", f"agent {name}: {exc}")
            return
        # the priority may differ (yield-hdsm raises it while an agent is stalled); the shape may not
        spec = self.config.scenario.agent(name)
        if footprint != spec.footprint:
            self._reject(f"/{name}/description: footprint", f"agent {name} describes its footprint unlike the "
                         f"scenario ({footprint}); the simulation keeps the scenario's")

    def check_publishers(self) -> None:
        """Misuse on the graph: a cmd_vel with more than one publisher (someone else drives the body),
        an odometry with a publisher other than this simulator (spoofed states). Counted and warned."""
        me = f"{self.get_namespace().rstrip('/')}/{self.get_name()}"
        topics = [(rc.agent_topic(n, "cmd_vel"), 1) for n in self.run.controlled]
        topics += [(rc.agent_topic(n, "odom"), 1) for n in self.run.names]
        for topic, expected in topics:
            infos = self.get_publishers_info_by_topic(topic)
            n = len(infos)
            if n > self.publishers_max.get(topic, 0):
                self.publishers_max[topic] = n
            if n > expected:
                nodes = {f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos}
                owner = me if topic.endswith("/odom") else f"/{topic.split('/')[1]}/agent"
                foreign = nodes - {owner}
                self.foreign_publishers.setdefault(topic, set()).update(foreign)
                self._warn(f"{topic}: publishers", f"{topic} has {n} publishers ({', '.join(sorted(nodes))}): "
                           "another node publishes on it (an intruder, or a restarted process whose old instance "
                           "the middleware has not timed out yet)")

    def _watch(self) -> None:
        now = time.monotonic()
        if self.started_s is not None and self.done is None:
            self.check_publishers()
        if self.done is not None or self.started_s is None:
            return
        if self.config.timeout_s and now - self.started_s > self.config.timeout_s:
            self.get_logger().warning(f"timeout: {self.config.timeout_s:g} s of wall time")
            self._finish("timeout")
        elif self.config.lockstep and now - self._last_progress_s > STALL_REPUBLISH_S:
            # an agent that (re)started after the state went out never saw it: send it again (the
            # others ignore a stamp they already answered); not recorded twice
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

    def summary(self) -> str:
        """One line: why the run ended, steps, simulated and wall time, converged agents, misuse seen."""
        wall = (self.ended_s or time.monotonic()) - self.started_s if self.started_s is not None else 0.0
        conv = self.run.converged_names()
        st = self.run.stats.values()
        return (f"ended_by={self.done or 'running'} steps={self.run.step_index} "
                f"sim_time={self.run.sim.t:.2f} s wall={wall:.2f} s "
                f"converged={len(conv)}/{len(self.run.controlled)} "
                f"clipped_speed={sum(s.clipped_speed for s in st)} "
                f"clipped_acceleration={sum(s.clipped_acceleration for s in st)} "
                f"non_finite={sum(s.non_finite for s in st)} rejected={sum(self.rejected.values())} "
                f"foreign_publishers={sum(len(v) for v in self.foreign_publishers.values())}")

    def timing(self) -> dict:
        """Reply latency and deadline statistics per agent, and the realtime tick jitter (JSON-ready)."""
        ticks = np.diff(np.asarray(self._tick_times)) if len(self._tick_times) > 1 else np.zeros(0)
        dt = self.config.scenario.dt
        return {
            "mode": self.config.mode,
            "dt_s": dt,
            "steps": self.run.step_index,
            "ended_by": self.done,
            "wall_s": ((self.ended_s or time.monotonic()) - self.started_s) if self.started_s else 0.0,
            "tick_period_ms_mean": float(ticks.mean() * 1e3) if ticks.size else None,
            "tick_period_ms_max": float(ticks.max() * 1e3) if ticks.size else None,
            "late_ticks": int(np.sum(ticks > 1.5 * dt)) if ticks.size else 0,
            "limits": dict(self.config.limits.__dict__),
            "agents": {n: st.summary() for n, st in self.run.stats.items()},
            "rejected": dict(self.rejected),
            "publishers_max": dict(self.publishers_max),
            "foreign_publishers": {t: sorted(v) for t, v in self.foreign_publishers.items()},
            "published": dict(self.published),
            "recorded": self.bag.message_counts() if self.bag is not None else {},
        }

    def close(self) -> None:
        """End the run if needed, close the bag, write the trajectory and statistics (idempotent)."""
        if self._closed:
            return
        self._closed = True
        run = getattr(self, "run", None)
        if run is not None and self.done is None:
            self._finish("shutdown" if self.started_s is not None else "startup_abandoned")
        if self.bag is not None:
            self.bag.close()
        if run is None:
            return
        if self.config.trajectory_file and run.rows:
            run.trajectory().save(self.config.trajectory_file)
        if self.config.stats_file:
            path = Path(self.config.stats_file)
            tmp = path.with_name(f".{path.name}.tmp")
            tmp.write_text(json.dumps(self.timing(), indent=2, allow_nan=True))
            tmp.replace(path)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``sim_node``.

    Exit status: 0 when the run ended (converged or not, or stopped by SIGINT/SIGTERM), 1 when the
    agents never came up, 2 with one line ``error: ...`` for a bad parameter or scenario.
    """
    argv = list(sys.argv if argv is None else argv)
    with StopSignals() as stop:
        ros_runtime.init(argv)
        node = None
        try:
            try:
                node = SimNode()
            except ConfigError as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
            executor = ros_runtime.make_executor()
            executor.add_node(node)
            try:
                why = spin_until(executor, lambda: node.done is not None and node.config.exit_on_done, stop)
            finally:
                executor.shutdown()
            if why != "done":
                node.get_logger().info(f"{why}: stopping")
        finally:
            if node is not None:
                node.close()
                node.destroy_node()
            rclpy.try_shutdown()
    print(f"sim_node: {node.summary()}", file=sys.stderr)
    return 1 if node.done == "startup_timeout" else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
