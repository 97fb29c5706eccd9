"""What the simulator node records into its bag, and how.

Every topic of a run is registered at once when the bag opens (one ``metadata.yaml`` write), each
with its type description hash and the QoS its publishers offer live (:data:`furniture_dsm.ros.qos`),
so that ``ros2 bag play`` and ``furniture-replay --republish`` publish it as the run did:
``/scenario`` and ``/params`` (std_msgs/String, YAML, latched: they make the bag self-describing),
every body's odometry, description and footprint, ``/clock``, ``/markers``, ``/tf``,
``/diagnostics`` (every node's), and every controlled agent's ``cmd_vel`` and ``goal``. Log times
are simulated time (ns); what arrives before the start is logged at 0.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import yaml
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from furniture_dsm.law import Params, params_to_dict
from furniture_dsm.ros.convert import DESCRIPTION_TYPE, agent_topic
from furniture_dsm.ros.diagnostics import DIAGNOSTICS_TOPIC
from furniture_dsm.ros.run_status import RUN_TOPIC
from furniture_dsm.ros.walls import WALL_MARKERS_TOPIC, WALLS_TOPIC, WALLS_TYPE, wall_markers, walls_msg
from furniture_dsm.ros.ward_state import WARD_STATE_TOPIC, WARD_STATE_TYPE
from furniture_dsm.ros.qos import CLOCK_QOS, COMMAND_QOS, DIAGNOSTICS_QOS, LATCHED_QOS, STATE_QOS, TF_QOS

from ..bag import BagWriter, TopicQos
from furniture_dsm.scenario import Scenario, scenario_to_dict

__all__ = ["Recorder", "bag_topics", "body_topics", "topic_qos", "qos_profile", "scenario_string", "params_string",
           "SCENARIO_TOPIC", "PARAMS_TOPIC", "CLOCK_TOPIC", "MARKERS_TOPIC", "TF_TOPIC"]

SCENARIO_TOPIC = "/scenario"
PARAMS_TOPIC = "/params"
CLOCK_TOPIC = "/clock"
MARKERS_TOPIC = "/markers"
TF_TOPIC = "/tf"

_RELIABILITY = {ReliabilityPolicy.RELIABLE: "reliable", ReliabilityPolicy.BEST_EFFORT: "best_effort"}
_DURABILITY = {DurabilityPolicy.VOLATILE: "volatile", DurabilityPolicy.TRANSIENT_LOCAL: "transient_local"}
_HISTORY = {HistoryPolicy.KEEP_LAST: "keep_last", HistoryPolicy.KEEP_ALL: "keep_all"}


def topic_qos(profile: QoSProfile) -> TopicQos:
    """The rosbag2 record of an rclpy QoS profile (history, depth, reliability, durability)."""
    return TopicQos(depth=int(profile.depth) or 1, reliability=_RELIABILITY[profile.reliability],
                    durability=_DURABILITY[profile.durability], history=_HISTORY[profile.history])


def qos_profile(qos: TopicQos) -> QoSProfile:
    """The rclpy QoS profile of a recorded one (:func:`topic_qos` inverted)."""
    def inverse(table, value):
        return next(k for k, v in table.items() if v == value)

    return QoSProfile(depth=qos.depth, history=inverse(_HISTORY, qos.history),
                      reliability=inverse(_RELIABILITY, qos.reliability),
                      durability=inverse(_DURABILITY, qos.durability))


def body_topics(name: str) -> list[tuple[str, str, QoSProfile]]:
    """The recorded topics of a body that announces itself (description, footprint, odometry), e.g.
    one not in the scenario: ``(name, msgtype, the QoS its publishers are expected to offer)``."""
    return [(agent_topic(name, "description"), DESCRIPTION_TYPE, LATCHED_QOS),
            (agent_topic(name, "footprint"), "geometry_msgs/msg/PolygonStamped", LATCHED_QOS),
            (agent_topic(name, "odom"), "nav_msgs/msg/Odometry", STATE_QOS)]


def bag_topics(scenario: Scenario) -> list[tuple[str, str, QoSProfile]]:
    """Every recorded topic of a run of ``scenario``: ``(name, msgtype, the live QoS)``."""
    topics = [(SCENARIO_TOPIC, "std_msgs/msg/String", LATCHED_QOS), (PARAMS_TOPIC, "std_msgs/msg/String", LATCHED_QOS),
              (RUN_TOPIC, "std_msgs/msg/String", LATCHED_QOS)]
    if scenario.walls:
        topics += [(WALLS_TOPIC, WALLS_TYPE, LATCHED_QOS),
                   (WALL_MARKERS_TOPIC, "visualization_msgs/msg/MarkerArray", LATCHED_QOS)]
    topics += [(agent_topic(a.name, "odom"), "nav_msgs/msg/Odometry", STATE_QOS) for a in scenario.agents]
    topics += [(WARD_STATE_TOPIC, WARD_STATE_TYPE, STATE_QOS),
               (CLOCK_TOPIC, "rosgraph_msgs/msg/Clock", CLOCK_QOS),
               (MARKERS_TOPIC, "visualization_msgs/msg/MarkerArray", STATE_QOS),
               (TF_TOPIC, "tf2_msgs/msg/TFMessage", TF_QOS),
               (DIAGNOSTICS_TOPIC, "diagnostic_msgs/msg/DiagnosticArray", DIAGNOSTICS_QOS)]
    for a in scenario.agents:
        topics += [(agent_topic(a.name, "description"), DESCRIPTION_TYPE, LATCHED_QOS),
                   (agent_topic(a.name, "footprint"), "geometry_msgs/msg/PolygonStamped", LATCHED_QOS)]
        if a.controlled:
            topics += [(agent_topic(a.name, "cmd_vel"), "geometry_msgs/msg/Twist", COMMAND_QOS),
                       (agent_topic(a.name, "goal"), "geometry_msgs/msg/PoseStamped", STATE_QOS)]
    return topics


def scenario_string(scenario: Scenario) -> String:
    """``/scenario``: the scenario as YAML."""
    return String(data=yaml.safe_dump(scenario_to_dict(scenario), sort_keys=False))


def params_string(params: Params) -> String:
    """``/params``: the control-law parameters as YAML."""
    return String(data=yaml.safe_dump(params_to_dict(params), sort_keys=False))


class Recorder:
    """The bag of a run (``directory`` None: records nothing, every call is a no-op).

    Opening it writes ``/scenario``, ``/params`` and (a scene with walls) ``/ward/walls`` and
    ``/ward/wall_markers`` at log time 0.

    Raises
    ------
    ValueError
        ``directory`` exists and is not empty (see :class:`~furniture_sim.bag.BagWriter`).
    """

    def __init__(self, directory: Optional[Path], scenario: Scenario, params: Params):
        self.bag: Optional[BagWriter] = None
        self._closed_counts: dict[str, int] = {}
        if directory is None:
            return
        self.bag = BagWriter(Path(directory))
        self.bag.add_topics([(name, msgtype, topic_qos(qos)) for name, msgtype, qos in bag_topics(scenario)])
        self.record(SCENARIO_TOPIC, serialize_message(scenario_string(scenario)), 0)
        self.record(PARAMS_TOPIC, serialize_message(params_string(params)), 0)
        if scenario.walls:
            self.record(WALLS_TOPIC, serialize_message(walls_msg(scenario.walls)), 0)
            self.record(WALL_MARKERS_TOPIC, serialize_message(wall_markers(scenario.walls)), 0)

    @property
    def enabled(self) -> bool:
        """A bag is open."""
        return self.bag is not None

    def add_body(self, name: str) -> None:
        """Record the topics of a body not in the scenario from now on (:func:`body_topics`)."""
        if self.bag is not None:
            self.bag.add_topics([(n, msgtype, topic_qos(qos)) for n, msgtype, qos in body_topics(name)])

    def record(self, topic: str, data: bytes, stamp_ns: int) -> None:
        """Write one serialized message at log time ``stamp_ns`` (nothing once closed)."""
        if self.bag is not None:
            self.bag.write(topic, int(stamp_ns), data)

    def message_counts(self) -> dict[str, int]:
        """Messages recorded per topic (empty without a bag; final once closed)."""
        return self.bag.message_counts() if self.bag is not None else dict(self._closed_counts)

    def close(self) -> None:
        """Finalize the bag; later records are dropped (idempotent)."""
        if self.bag is not None:
            self.bag.close()
            self._closed_counts = self.bag.message_counts()
            self.bag = None
