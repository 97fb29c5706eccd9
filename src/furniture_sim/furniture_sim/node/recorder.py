"""What the simulator node records into its bag, and how.

Every topic of a run is registered at once when the bag opens (one ``metadata.yaml`` write):
``/scenario`` and ``/params`` (std_msgs/String, YAML: they make the bag self-describing), every
body's odometry, description and footprint, ``/clock``, ``/markers``, ``/tf``, and every
controlled agent's ``cmd_vel`` and ``goal``. Log times are simulated time (ns); the latched
topics and the scenario are logged at 0 when they arrive before the start.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import yaml
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from furniture_dsm.law import Params, params_to_dict
from furniture_dsm.ros.convert import MAP_FRAME, agent_topic, body_frame

from ..bag import BagWriter, tf_message_cdr
from ..scenario import Scenario, scenario_to_dict

__all__ = ["Recorder", "bag_topics", "SCENARIO_TOPIC", "PARAMS_TOPIC", "CLOCK_TOPIC", "MARKERS_TOPIC", "TF_TOPIC"]

SCENARIO_TOPIC = "/scenario"
PARAMS_TOPIC = "/params"
CLOCK_TOPIC = "/clock"
MARKERS_TOPIC = "/markers"
TF_TOPIC = "/tf"


def bag_topics(scenario: Scenario) -> list[tuple]:
    """Every recorded topic of a run of ``scenario`` as ``(name, msgtype, latched)``."""
    topics = [(SCENARIO_TOPIC, "std_msgs/msg/String", True), (PARAMS_TOPIC, "std_msgs/msg/String", True)]
    topics += [(agent_topic(a.name, "odom"), "nav_msgs/msg/Odometry", False) for a in scenario.agents]
    topics += [(CLOCK_TOPIC, "rosgraph_msgs/msg/Clock", False),
               (MARKERS_TOPIC, "visualization_msgs/msg/MarkerArray", False),
               (TF_TOPIC, "tf2_msgs/msg/TFMessage", False)]
    for a in scenario.agents:
        topics += [(agent_topic(a.name, "description"), "std_msgs/msg/String", True),
                   (agent_topic(a.name, "footprint"), "geometry_msgs/msg/PolygonStamped", True)]
        if a.controlled:
            topics += [(agent_topic(a.name, "cmd_vel"), "geometry_msgs/msg/Twist", False),
                       (agent_topic(a.name, "goal"), "geometry_msgs/msg/PoseStamped", False)]
    return topics


def _yaml_string(data: dict) -> bytes:
    return serialize_message(String(data=yaml.safe_dump(data, sort_keys=False)))


class Recorder:
    """The bag of a run (``directory`` None: records nothing, every call is a no-op).

    Opening it writes ``/scenario`` and ``/params`` at log time 0.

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
        self.bag.add_topics(bag_topics(scenario))
        self.record(SCENARIO_TOPIC, _yaml_string(scenario_to_dict(scenario)), 0)
        self.record(PARAMS_TOPIC, _yaml_string(params_to_dict(params)), 0)

    @property
    def enabled(self) -> bool:
        """A bag is open."""
        return self.bag is not None

    def record(self, topic: str, data: bytes, stamp_ns: int) -> None:
        """Write one serialized message at log time ``stamp_ns`` (nothing once closed)."""
        if self.bag is not None:
            self.bag.write(topic, int(stamp_ns), data)

    def record_tf(self, stamp_ns: int, names: Sequence[str], poses) -> None:
        """``/tf`` of a step: ``map -> <name>/base_link`` at each pose ``[x, y, yaw]``."""
        if self.bag is not None:
            transforms = [(MAP_FRAME, body_frame(n), float(p[0]), float(p[1]), float(p[2]))
                          for n, p in zip(names, poses)]
            self.record(TF_TOPIC, tf_message_cdr(int(stamp_ns), transforms), stamp_ns)

    def message_counts(self) -> dict[str, int]:
        """Messages recorded per topic (empty without a bag; final once closed)."""
        return self.bag.message_counts() if self.bag is not None else dict(self._closed_counts)

    def close(self) -> None:
        """Finalize the bag; later records are dropped (idempotent)."""
        if self.bag is not None:
            self.bag.close()
            self._closed_counts = self.bag.message_counts()
            self.bag = None
