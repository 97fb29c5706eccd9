"""What an outside ROS 2 node and outside bag readers see of a real run (issue 12).

``scripts/run_scenario.sh three_beds`` (the scenario by name) runs the simulator and three agent
processes in this test's ROS domain; a probe node of this process, on a context of its own,
subscribes as any rclpy node would: typed agent descriptions, live ``/tf`` and ``/diagnostics``,
and the graph's type hashes and QoS of every topic. The bag the run leaves is then read with
rosbags and with the mcap library: every topic's type description hash is filled, equal to what
rosbags computes and to what the live graph reported, and its recorded QoS equals the live one.
"""

from __future__ import annotations

import math
import subprocess
import threading
import time
from pathlib import Path

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from furniture_msgs.msg import AgentDescription
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosReliability
from tf2_msgs.msg import TFMessage

from furniture_dsm.health import ERROR, OK, WARN
from furniture_dsm.ros import convert as rc
from furniture_dsm.ros.diagnostics import health_from_status
from furniture_dsm.ros.qos import DIAGNOSTICS_QOS, LATCHED_QOS, TF_QOS
from furniture_sim.bag import recorded_topics
from furniture_sim.bag.types import type_hash

from ros_helpers import RosHarness, processes_mentioning

pytestmark = [pytest.mark.ros, pytest.mark.slow]

AGENTS = ("bed1", "bed2", "bed3")
RUN_TIMEOUT_S = 150
SEEN_TIMEOUT_S = 90.0
#: How often the outsider asks the graph for types and QoS while it waits.
GRAPH_LOOK_PERIOD_S = 0.5


class Outsider:
    """A plain rclpy node that knows nothing of furniture_dsm but its message types."""

    def __init__(self, ros: RosHarness):
        self.node = ros.node("outsider")
        self.descriptions: dict[str, AgentDescription] = {}
        self.tf_children: set = set()
        self.tf_parents: set = set()
        self.diagnostics: dict[str, list] = {}
        self.hashes: dict[str, str] = {}
        self.qos: dict[str, tuple] = {}
        self._looked_s = 0.0
        for n in AGENTS:
            self.node.create_subscription(AgentDescription, f"/{n}/description",
                                          lambda m, n=n: self.descriptions.__setitem__(n, m), LATCHED_QOS)
        self.node.create_subscription(TFMessage, "/tf", self._on_tf, TF_QOS)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, DIAGNOSTICS_QOS)

    def _on_tf(self, msg: TFMessage) -> None:
        self.tf_children |= {t.child_frame_id for t in msg.transforms}
        self.tf_parents |= {t.header.frame_id for t in msg.transforms}

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.diagnostics.setdefault(status.name, []).append(health_from_status(status))

    def look_at_graph(self) -> None:
        """Every topic's type hash and its publishers' QoS, as the graph reports them."""
        for topic, _types in self.node.get_topic_names_and_types():
            for info in self.node.get_publishers_info_by_topic(topic):
                self.hashes.setdefault(topic, str(info.topic_type_hash))
                self.qos.setdefault(topic, (info.qos_profile.reliability, info.qos_profile.durability))

    def seen_everything(self) -> bool:
        if time.monotonic() - self._looked_s > GRAPH_LOOK_PERIOD_S:
            self.look_at_graph()
            self._looked_s = time.monotonic()
        statuses = {f"/{n}/agent: health" for n in AGENTS} | {"/furniture_sim: simulator"}
        return (set(self.descriptions) == set(AGENTS) and self.tf_children >= {f"{n}/base_link" for n in AGENTS}
                and statuses <= set(self.diagnostics)
                and all(any(s.value("state") == "running" for s in self.diagnostics[name])
                        for name in ("/furniture_sim: simulator",)))


@pytest.fixture(scope="module")
def run(repo_root, tmp_path_factory):
    """A realtime run of three_beds by name, watched by an outside node: (result, bag, outsider)."""
    from conftest import lock_domain, release_domain

    bag = tmp_path_factory.mktemp("interfaces") / "three_beds"
    domain_id, lock = lock_domain()
    try:
        with RosHarness(domain_id) as ros:
            outsider = Outsider(ros)
            proc = subprocess.Popen(["bash", str(repo_root / "scripts" / "run_scenario.sh"), "three_beds",
                                     "--bag", str(bag), "--domain-id", str(domain_id), "--timeout", "100"],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            out: list[str] = []
            err: list[str] = []
            readers = [threading.Thread(target=lambda s=s, o=o: o.extend(s), daemon=True)
                       for s, o in ((proc.stdout, out), (proc.stderr, err))]
            for r in readers:
                r.start()
            try:
                seen = ros.spin_until(outsider.seen_everything, SEEN_TIMEOUT_S)
                outsider.look_at_graph()
                ros.spin_until(lambda: proc.poll() is not None, RUN_TIMEOUT_S)
            finally:
                if proc.poll() is None:
                    proc.kill()
                proc.wait(timeout=30)
            for r in readers:
                r.join(5)
    finally:
        release_domain(lock)
    assert seen, (sorted(outsider.diagnostics), outsider.tf_children, sorted(outsider.descriptions),
                  "".join(err[-20:]))
    return proc.returncode, "".join(out), "".join(err), bag, outsider


def test_run_by_scenario_name_ends_and_leaves_nothing(run):
    code, out, err, bag, _ = run
    assert code == 0, err[-3000:]
    assert "run_scenario: three_beds" in err  # resolved from config/scenarios/three_beds.yaml
    assert "all: converged 3/3" in out
    assert processes_mentioning(str(bag)) == {}


def test_an_outside_node_gets_typed_descriptions(run):
    *_, outsider = run
    for name, msg in outsider.descriptions.items():
        assert msg.protocol_version == AgentDescription.PROTOCOL_VERSION
        assert msg.header.frame_id == f"{name}/base_link"
        assert (msg.shape, list(msg.dimension_names)) == ("rectangle", ["length", "width"])
        assert msg.algorithm and msg.priority > 0
        footprint, _priority, _law, gid = rc.description_from_msg(msg, name)
        assert len(gid) == rc.GID_BYTES  # the agent announces its cmd_vel publisher
        assert len(footprint.control_points) == len(msg.control_points) >= 1
    assert outsider.hashes["/bed1/description"] == type_hash("furniture_msgs/msg/AgentDescription")


def test_an_outside_node_gets_live_tf(run):
    *_, outsider = run
    assert outsider.tf_parents == {"map"}
    assert outsider.tf_children == {f"{n}/base_link" for n in AGENTS}
    assert outsider.qos["/tf"] == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
    assert outsider.hashes["/tf"] == type_hash("tf2_msgs/msg/TFMessage")  # the stand-in is upstream's type


def test_an_outside_node_gets_diagnostics_of_every_node(run):
    *_, outsider = run
    sim = outsider.diagnostics["/furniture_sim: simulator"]
    assert all(s.hardware_id == "simulator" and s.level in (OK, WARN, ERROR) for s in sim)
    running = [s for s in sim if s.value("state") == "running"]
    assert running and all(float(s.value("nominal_rate_hz")) == 20.0 for s in running)
    assert any(s.value("rate_hz") != "none" and float(s.value("rate_hz")) > 5.0 for s in running)
    assert all(s.value("foreign_publishers") == "" for s in sim)
    for n in AGENTS:
        agent = outsider.diagnostics[f"/{n}/agent: health"]
        keys = {k for k, _ in agent[-1].values}
        assert {"odometry_age_s", "watchdog_stopped", "stale_neighbours", "emergency_stop", "priority",
                "control_latency_mean_ms", "control_latency_max_ms", "missed_deadlines"} <= keys
        assert all(s.hardware_id == n for s in agent)
        answering = [s for s in agent if s.value("answers") != "0"]
        assert answering and all(0.0 <= float(s.value("control_latency_max_ms")) < math.inf for s in answering)


def test_the_summary_reads_the_diagnostics_back(run):
    _, out, *_ = run
    lines = out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("diagnostics (/diagnostics"))
    reported = {line.strip().split(": ")[0] for line in lines[start + 1:] if line.startswith("  /")}
    assert reported == {"/furniture_sim", *(f"/{n}/agent" for n in AGENTS)}


def _hashes_and_qos_with_rosbags(bag: Path) -> dict:
    out = {}
    with AnyReader([bag]) as reader:
        for c in reader.connections:
            (qos,) = c.ext.offered_qos_profiles
            out[c.topic] = (c.msgtype, c.digest, qos.reliability, qos.durability)
        described = [c for c in reader.connections if c.topic.endswith("/description")]
        for c, _t, raw in reader.messages(connections=described):
            msg = reader.deserialize(raw, c.msgtype)  # typed, from the bag's own schema
            assert msg.protocol_version == AgentDescription.PROTOCOL_VERSION
    return out


def test_bag_hashes_are_filled_and_equal_rosbags_and_the_live_graph(run):
    *_, bag, outsider = run
    rosbags_view = _hashes_and_qos_with_rosbags(bag)
    (mcap_file,) = bag.glob("*.mcap")
    with mcap_file.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        channels = {c.topic: c for c in reader.get_summary().channels.values()}
        decoded = {}
        for _schema, channel, _message, msg in reader.iter_decoded_messages(
                topics=["/bed1/description", "/diagnostics", "/tf"]):
            decoded.setdefault(channel.topic, msg)
    assert set(channels) == set(rosbags_view)
    for topic, (msgtype, digest, _rel, _dur) in rosbags_view.items():
        assert digest.startswith("RIHS01_") and len(digest) == len("RIHS01_") + 64, topic
        assert digest == type_hash(msgtype) == channels[topic].metadata["topic_type_hash"], topic
        if topic in outsider.hashes:
            assert digest == outsider.hashes[topic], topic
    assert {t for t in rosbags_view if t in outsider.hashes} >= {"/tf", "/diagnostics", "/bed1/description",
                                                                 "/bed1/cmd_vel", "/bed1/odom", "/clock"}
    assert decoded["/bed1/description"].shape == "rectangle"  # mcap-ros2-support decodes the typed messages
    assert decoded["/tf"].transforms and decoded["/diagnostics"].status


RELIABILITY = {ReliabilityPolicy.RELIABLE: QosReliability.RELIABLE, ReliabilityPolicy.BEST_EFFORT:
               QosReliability.BEST_EFFORT}
DURABILITY = {DurabilityPolicy.VOLATILE: QosDurability.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL:
              QosDurability.TRANSIENT_LOCAL}


def test_bag_qos_equals_the_live_qos(run):
    *_, bag, outsider = run
    rosbags_view = _hashes_and_qos_with_rosbags(bag)
    # every recorded topic was published live, but the goals (nobody sent one in this run)
    assert set(outsider.qos) >= {t for t in rosbags_view if not t.endswith("/goal")}
    for topic, (_msgtype, _digest, reliability, durability) in rosbags_view.items():
        if topic in outsider.qos:
            live_reliability, live_durability = outsider.qos[topic]
            assert (reliability, durability) == (RELIABILITY[live_reliability], DURABILITY[live_durability]), topic
    recorded = {t.name: t.qos[0] for t in recorded_topics(bag)}
    # cmd_vel by ROS convention (what a stock Twist publisher offers): reliable, volatile, depth 10
    assert (recorded["/bed1/cmd_vel"].reliability, recorded["/bed1/cmd_vel"].durability,
            recorded["/bed1/cmd_vel"].depth) == ("reliable", "volatile", 10)
    assert outsider.qos["/bed1/cmd_vel"] == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
    assert recorded["/tf"].depth == 100 and not recorded["/tf"].latched
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert all(t["topic_metadata"]["type_description_hash"] for t in meta["topics_with_message_count"])


def _bag_topics(bag: Path) -> dict:
    return {t.name: t for t in recorded_topics(bag)}


#: RViz display classes and the message type each shows.
RVIZ_DISPLAY_TYPES = {"rviz_default_plugins/MarkerArray": "visualization_msgs/msg/MarkerArray",
                      "rviz_default_plugins/Marker": "visualization_msgs/msg/Marker",
                      "rviz_default_plugins/Polygon": "geometry_msgs/msg/PolygonStamped"}


def test_the_rviz_config_shows_what_a_run_publishes(run, repo_root):
    *_, bag, outsider = run
    topics = _bag_topics(bag)
    config = yaml.safe_load((repo_root / "config" / "furniture.rviz").read_text())["Visualization Manager"]
    assert config["Global Options"]["Fixed Frame"] == "map" and outsider.tf_parents == {"map"}
    displays = {d["Class"]: d for d in config["Displays"]}
    assert {"rviz_default_plugins/Grid", "rviz_default_plugins/TF", "rviz_default_plugins/MarkerArray"} <= set(displays)
    for cls, display in displays.items():
        if "Topic" not in display:
            continue
        topic = display["Topic"]["Value"]
        assert topics[topic].msgtype == RVIZ_DISPLAY_TYPES[cls], topic
        qos = topics[topic].qos[0]
        assert display["Topic"]["Reliability Policy"].lower() == qos.reliability
        assert display["Topic"]["Durability Policy"].lower().replace(" ", "_") == qos.durability
    assert config["Views"]["Current"]["Class"] == "rviz_default_plugins/TopDownOrtho"


def test_the_foxglove_layout_shows_what_a_bag_holds(run, repo_root):
    import json

    *_, bag, outsider = run
    topics = _bag_topics(bag)
    layout = json.loads((repo_root / "config" / "furniture.foxglove.json").read_text())
    panels = layout["configById"]
    three_d = panels["3D!furniture"]
    assert three_d["followTf"] == "map" and set(three_d["topics"]) == {"/markers", "/tf"}
    referenced = set(three_d["topics"]) | {three_d["publish"]["poseTopic"],
                                           panels["DiagnosticSummary!furniture"]["topicToRender"],
                                           panels["RawMessages!furniture"]["topicPath"].split(".")[0]}
    referenced |= {p["value"].split(".")[0] for p in panels["Plot!furniture"]["paths"]}
    assert referenced <= set(topics), referenced - set(topics)
    assert topics["/diagnostics"].msgtype == "diagnostic_msgs/msg/DiagnosticArray"

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)  # every panel is placed, none is missing
