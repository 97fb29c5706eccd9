"""``ward_relay``: the ward state for robots with their own localisation (ROS 2).

Run: ``ros2 run furniture_dsm ward_relay --ros-args -p names:=bed1,bed2,chair1`` (or
``-p scenario:=ward``: every body of the scenario). Then start the agents with
``-p state_source:=/ward_relay -p odom_source:=/<the driver node>``.

The agents take their neighbours from one message per tick, ``/ward/state``
(:mod:`furniture_dsm.ros.ward_state`). Under the simulator, the simulator publishes it. On real
robots each robot's localisation publishes its ``/<name>/odom`` (nav_msgs/Odometry, REP 105), and
this node gathers them: it subscribes to every named body's odometry and publishes the latest state
of each as one ward state, as soon as every body has a state newer than the last one sent (one
message per tick of synchronised odometry), and at ``rate`` otherwise (each body's own stamp in
``stamps_ns``: the agents judge staleness per body). So the agent code is the same on real robots
and in simulation.

Integrity as in the agents: each odometry is taken from one publisher (:mod:`furniture_dsm.sources`;
with ``odom_source`` set, only from that node), messages outside the law's input bounds are dropped,
and what was ignored is counted, warned and reported in ``/diagnostics``.
"""

from __future__ import annotations

import sys
import time
from typing import Optional, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from furniture_msgs.msg import WardState
from nav_msgs.msg import Odometry
from rclpy.node import Node

from ..agent.throttle import WarningThrottle
from ..errors import ConfigError, bounded
from ..health import OK, WARN, HealthStatus
from ..law import load_params
from ..law.inputs import check_state
from ..scenario import load_scenario, resolve_scenario
from ..sources import FOREIGN, SourceTable
from ..spec import Spec, check
from . import convert as rc
from . import parameters
from .diagnostics import DIAGNOSTICS_PERIOD_S, diagnostic_array
from .graph import GraphWatcher, TopicList
from .identity import IdentifiedSubscription, gid_text
from .names import WardNames
from .odometry import OdometryReader
from .qos import DIAGNOSTICS_QOS, ODOM_SUBSCRIPTION_QOS, STATE_QOS
from .runtime import answer_help, run_node
from .ward_state import ward_state_msg

__all__ = ["WardRelay", "RELAY_PARAMETERS", "main"]

SOURCE = "parameter"
NODE_NAME = "ward_relay"
#: At most one warning per kind of bad input per this period (s).
WARNING_PERIOD_S = 5.0

RELAY_PARAMETERS: tuple[Spec, ...] = (
    Spec("names", "str", "", "-", "the bodies whose /<name>/odom make up the ward state, comma-separated; "
         "empty: the scenario's", read_only=True),
    Spec("scenario", "str", "", "-", "a scenario file or name: its bodies are the names (when names is unset)",
         read_only=True),
    Spec("rate", "float", 20.0, "Hz", "the ward state goes out at least this often while odometry comes (and "
         "at once when every body has a newer state)", gt=0.0, le=1000.0, read_only=True),
    Spec("odom_source", "str", "", "-", "the node whose odometry is relayed (a relative name: in the relay's "
         "ward, its namespace); empty: the first publisher of each topic (another one replaces it once it is silent "
         "for source_timeout_s)"),
    Spec("source_timeout_s", "float", 3.0, "s", "a silent odometry publisher is replaced after this long", gt=0.0),
    Spec("params_file", "str", "", "-", "control-law parameter YAML (its input bounds); empty: config/params.yaml"),
)


def _names(values: dict) -> list[str]:
    names = [n.strip() for n in values["names"].split(",") if n.strip()]
    if not names:
        if not values["scenario"]:
            raise ConfigError(SOURCE, "names", "give the bodies (-p names:=bed1,bed2) or -p scenario:=NAME")
        scenario = load_scenario(resolve_scenario(values["scenario"], SOURCE, "scenario"))
        names = [a.name for a in scenario.agents]
    for n in names:
        if not rc.agent_of_topic(f"/{n}/odom", "odom") == n:
            raise ConfigError(SOURCE, "names", f"{n!r} is not a body name")
    if len(set(names)) != len(names):
        raise ConfigError(SOURCE, "names", "a name is given twice")
    return names


class WardRelay(Node):
    """Gathers every named body's ``/<name>/odom`` into ``/ward/state`` (see the module docstring)."""

    def __init__(self, *, context=None, parameter_overrides=None, cli_args=None):
        super().__init__(NODE_NAME, context=context, cli_args=cli_args,
                         parameter_overrides=list(parameter_overrides or []))
        try:
            parameters.declare(self, RELAY_PARAMETERS)
            values = {spec.name: check(spec, value, SOURCE, spec.name)
                      for spec, value in zip(RELAY_PARAMETERS, parameters.values(self, RELAY_PARAMETERS).values())}
            self.names = _names(values)
            try:
                self.inputs = load_params(values["params_file"] or None).inputs
            except ConfigError as exc:
                raise ConfigError(SOURCE, "params_file", str(exc)) from None
            self.odom_source = values["odom_source"]
            parameters.finish(self, RELAY_PARAMETERS)
        except BaseException:
            self.destroy_node()
            raise
        n = len(self.names)
        self._index = {name: i for i, name in enumerate(self.names)}
        self.stamps = np.full(n, -1, np.int64)
        self.pose = np.zeros((n, 3))
        self.twist = np.zeros((n, 3))
        self._sent_stamp = -1  # every body newer than this: publish at once
        self._changed = False
        self.tick = 0
        self.stats = {"odom": 0, "published": 0, "rejected": 0, "foreign": 0}
        self.sources = SourceTable(values["source_timeout_s"])
        #: The ward's names: this node's namespace is the ward's (:mod:`.names`).
        self.ward = WardNames(self.get_namespace())
        self.odom_source = self.ward.node(self.odom_source) if self.odom_source else ""
        self.graph = GraphWatcher(self, rc.DESCRIPTION_TYPE, TopicList(), self.ward)
        self._throttle = WarningThrottle(WARNING_PERIOD_S)
        self._readers = {name: OdometryReader(name, self.ward.agent_topic(name, "odom")) for name in self.names}
        self._subs = [IdentifiedSubscription(self, Odometry, self.ward.agent_topic(name, "odom"), ODOM_SUBSCRIPTION_QOS,
                                             lambda d, g, nm=name: self._on_odom(nm, d, g)) for name in self.names]
        self._pub = self.create_publisher(WardState, self.ward.ward_state, STATE_QOS)
        self.create_timer(1.0 / values["rate"], self._on_timer)
        self._diagnostics = self.create_publisher(DiagnosticArray, self.ward.diagnostics, DIAGNOSTICS_QOS)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        self.get_logger().info(f"relaying {n} bodies' odometry ({', '.join(self.names)}) to {self.ward.ward_state}"
                               + (f", from {self.odom_source} only" if self.odom_source else ""))

    def _warn(self, key: str, text: str) -> None:
        held = self._throttle(key, time.monotonic())
        if held is not None:
            self.get_logger().warning(bounded(text) + (f" ({held} more like it)" if held else ""))

    def _on_odom(self, name: str, data: bytes, gid: bytes) -> None:
        topic = self.ward.agent_topic(name, "odom")
        try:
            rc.check_size(data, "odom", topic)
            stamp, pose, twist = self._readers[name](data)
            check_state(pose, twist, self.inputs, topic)
        except ConfigError as exc:
            self.stats["rejected"] += 1
            self._warn(f"{topic}: {exc.field}", f"dropping odometry: {exc}")
            return
        if self.odom_source and gid != self.sources.bound(topic):
            node = self.graph.node_of(topic, gid)
            if node != self.odom_source:
                if node is not None:
                    self.stats["foreign"] += 1
                    self._warn(f"{topic}: foreign", f"ignoring odometry on {topic} from {node} "
                                                    f"(publisher {gid_text(gid)}): "
                                                    f"only {self.odom_source}'s is relayed")
                return
        if self.sources.check(topic, gid, time.monotonic(), lambda: self.graph.publisher_gids(topic)) == FOREIGN:
            self.stats["foreign"] += 1
            self._warn(f"{topic}: foreign", f"ignoring odometry on {topic} from publisher {gid_text(gid)}: it is "
                                            "taken from another one")
            return
        i = self._index[name]
        if stamp < self.stamps[i]:
            return  # older than the state held
        self.stamps[i], self.pose[i], self.twist[i] = stamp, pose, twist
        self.stats["odom"] += 1
        self._changed = True
        if self.stamps.min() > self._sent_stamp:  # every body has a state newer than the last sent: a tick
            self._publish()

    def _on_timer(self) -> None:
        if self._changed:
            self._publish()

    def _publish(self) -> None:
        known = self.stamps >= 0
        if not known.any():
            return
        names = [n for n, k in zip(self.names, known) if k]
        stamp = int(self.stamps[known].max())
        self._pub.publish(ward_state_msg(stamp, self.tick, names, self.stamps[known], self.pose[known],
                                         self.twist[known]))
        self.tick += 1
        self.stats["published"] += 1
        self._sent_stamp = int(self.stamps[known].min()) if known.all() else self._sent_stamp
        self._changed = False

    def _publish_diagnostics(self) -> None:
        missing = [n for n, s in zip(self.names, self.stamps) if s < 0]
        problems = []
        if missing:
            problems.append(f"no odometry yet from {', '.join(missing)}")
        if self.stats["foreign"] or self.stats["rejected"]:
            problems.append(f"{self.stats['foreign']} foreign and {self.stats['rejected']} bad odometries ignored")
        status = HealthStatus(f"{self.get_fully_qualified_name()}: ward relay", NODE_NAME, WARN if problems else OK,
                              "; ".join(problems) or f"relaying {len(self.names)} bodies",
                              tuple((k, str(v)) for k, v in self.stats.items()))
        self._diagnostics.publish(diagnostic_array([status], self.get_clock().now().nanoseconds))

    def destroy_node(self) -> None:
        for sub in getattr(self, "_subs", ()):
            sub.destroy()
        super().destroy_node()


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``ward_relay``; exit 2 with one line for a bad parameter."""
    argv = list(sys.argv if argv is None else argv)
    if answer_help(argv, "ward_relay", "[--ros-args -p names:=[...] | -p scenario:=ward ...]",
                   "Robots with their own localisation: every /<name>/odom gathered into one /ward/state per "
                   "period, the message the agents read (docs/ros.md).", RELAY_PARAMETERS):
        return 0
    status, _node = run_node(argv, lambda: WardRelay())
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
