"""Tests for furniture_sim.bag: rosbag2/MCAP recording, read-back by three readers, crash recovery.
"""

from __future__ import annotations

import math
import os
import queue
import signal
import struct
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
import yaml

from geometry_msgs.msg import Point
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import String
from visualization_msgs.msg import Marker, MarkerArray

from furniture_sim.bag.types import type_hash
from furniture_sim.bag import (LATCHED, VOLATILE, BagWriter, TopicQos, deserialize, read_bag, recorded_topics,
                               tf_message_cdr)

NS_PER_S = 1_000_000_000
T0_NS = 1_700_000_000 * NS_PER_S
ODOM_PERIOD_NS = 50_000_000  # 20 Hz
N_ODOM = 25
N_MARKERS = 5
MAP_TEXT = "warehouse map v1"
TF_YAW_RAD = 0.3
# Wall time the crash-test writer runs before SIGKILL, and the loss the module promises.
CRASH_RUN_S = 2.5
MAX_LOSS_NS = 1 * NS_PER_S
CRASH_FLUSH_PERIOD_S = 0.5
STARTUP_DEADLINE_S = 60.0
POLL_S = 0.02

TOPICS = {
    "/robot_1/odom": "nav_msgs/msg/Odometry",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/markers": "visualization_msgs/msg/MarkerArray",
    "/map_meta": "std_msgs/msg/String",
}
EXPECTED_COUNTS = {"/robot_1/odom": N_ODOM, "/tf": N_ODOM, "/markers": N_MARKERS, "/map_meta": 1}


def _odom(i: int) -> Odometry:
    msg = Odometry()
    msg.header.frame_id = "map"
    msg.child_frame_id = "robot_1/base_link"
    msg.pose.pose.position.x = 0.1 * i
    msg.pose.pose.position.y = -0.2 * i
    msg.twist.twist.linear.x = 0.5
    msg.twist.twist.angular.z = 0.01 * i
    return msg


def _markers(i: int) -> MarkerArray:
    array = MarkerArray()
    for k in range(2):
        marker = Marker()
        marker.header.frame_id = "map"
        marker.ns = "footprints"
        marker.id = 10 * i + k
        marker.type = Marker.LINE_STRIP
        marker.scale.x = 0.02
        marker.color.g = 1.0
        marker.color.a = 1.0
        marker.points = [Point(x=float(i), y=float(k)), Point(x=float(i) + 1.0, y=float(k))]
        array.markers.append(marker)
    return array


def _tf(i: int) -> bytes:
    stamp_ns = T0_NS + i * ODOM_PERIOD_NS
    return tf_message_cdr(
        stamp_ns,
        [
            ("map", "robot_1/base_link", 0.1 * i, 2.0, TF_YAW_RAD),
            ("map", "robot_2", -1.0, 0.0, 0.0),
        ],
    )


@pytest.fixture
def recorded_bag(tmp_path: Path) -> Path:
    """A closed bag with every topic of TOPICS, values derived from the message index."""
    directory = tmp_path / "run_1"
    with BagWriter(directory) as writer:
        writer.add_topic("/map_meta", TOPICS["/map_meta"], latched=True)
        for name in ("/robot_1/odom", "/tf", "/markers"):
            writer.add_topic(name, TOPICS[name])
        writer.write("/map_meta", T0_NS, serialize_message(String(data=MAP_TEXT)))
        for i in range(N_ODOM):
            t_ns = T0_NS + i * ODOM_PERIOD_NS
            writer.write("/robot_1/odom", t_ns, serialize_message(_odom(i)))
            writer.write("/tf", t_ns, _tf(i))
            if i < N_MARKERS:
                writer.write("/markers", t_ns, serialize_message(_markers(i)))
        assert writer.message_counts() == EXPECTED_COUNTS
    return directory


def _bag_info(directory: Path) -> dict:
    text = (directory / "metadata.yaml").read_text()
    return yaml.safe_load(text)["rosbag2_bagfile_information"]


def _check_message(topic: str, t_ns: int, msg: object) -> None:
    """Field values of a decoded message (rosbags or mcap_ros2 object, same attribute names)."""
    i = (t_ns - T0_NS) // ODOM_PERIOD_NS
    if topic == "/robot_1/odom":
        assert msg.child_frame_id == "robot_1/base_link"
        assert msg.pose.pose.position.x == pytest.approx(0.1 * i)
        assert msg.pose.pose.position.y == pytest.approx(-0.2 * i)
        assert msg.twist.twist.angular.z == pytest.approx(0.01 * i)
    elif topic == "/tf":
        first, second = msg.transforms
        assert (first.header.frame_id, first.child_frame_id, second.child_frame_id) == (
            "map", "robot_1/base_link", "robot_2"
        )
        assert first.header.stamp.sec * NS_PER_S + first.header.stamp.nanosec == t_ns
        assert first.transform.translation.x == pytest.approx(0.1 * i)
        assert first.transform.rotation.z == pytest.approx(math.sin(TF_YAW_RAD / 2))
        assert first.transform.rotation.w == pytest.approx(math.cos(TF_YAW_RAD / 2))
    elif topic == "/markers":
        assert [m.id for m in msg.markers] == [10 * i, 10 * i + 1]
        assert msg.markers[1].points[1].x == pytest.approx(i + 1.0)
        assert msg.markers[0].ns == "footprints"
    else:
        assert msg.data == MAP_TEXT


def test_metadata_yaml_counts_match(recorded_bag: Path) -> None:
    assert sorted(p.name for p in recorded_bag.iterdir()) == ["metadata.yaml", "run_1_0.mcap"]
    info = _bag_info(recorded_bag)
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["run_1_0.mcap"]
    assert info["message_count"] == sum(EXPECTED_COUNTS.values())
    assert info["starting_time"]["nanoseconds_since_epoch"] == T0_NS
    assert info["duration"]["nanoseconds"] == (N_ODOM - 1) * ODOM_PERIOD_NS
    topics = info["topics_with_message_count"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in topics}
    assert counts == EXPECTED_COUNTS
    for entry in info["topics_with_message_count"]:
        meta = entry["topic_metadata"]
        assert meta["type"] == TOPICS[meta["name"]] and meta["serialization_format"] == "cdr"
        # RIHS01 as rosbags computes it (what a ROS 2 Jazzy graph reports for the type)
        assert meta["type_description_hash"] == get_typestore(Stores.ROS2_JAZZY).hash_rihs01(meta["type"])
        assert meta["type_description_hash"].startswith("RIHS01_")
        durability = meta["offered_qos_profiles"][0]["durability"]
        assert durability == ("transient_local" if meta["name"] == "/map_meta" else "volatile")


def test_rosbags_reader_decodes_every_message(recorded_bag: Path) -> None:
    typestore = get_typestore(Stores.ROS2_JAZZY)
    counts: dict[str, int] = {}
    with Reader(recorded_bag) as reader:
        durability = {
            c.topic: c.ext.offered_qos_profiles[0].durability for c in reader.connections
        }
        assert durability["/map_meta"] == QosDurability.TRANSIENT_LOCAL
        assert durability["/robot_1/odom"] == QosDurability.VOLATILE
        for connection, t_ns, raw in reader.messages():
            msg = typestore.deserialize_cdr(raw, connection.msgtype)
            _check_message(connection.topic, t_ns, msg)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    assert counts == EXPECTED_COUNTS


def test_rosbags_anyreader_decodes_every_message(recorded_bag: Path) -> None:
    counts: dict[str, int] = {}
    with AnyReader([recorded_bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == EXPECTED_COUNTS
        for connection, t_ns, raw in reader.messages():
            _check_message(connection.topic, t_ns, reader.deserialize(raw, connection.msgtype))
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    assert counts == EXPECTED_COUNTS


def test_mcap_reader_decodes_every_message(recorded_bag: Path) -> None:
    counts: dict[str, int] = {}
    with (recorded_bag / "run_1_0.mcap").open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        assert summary.statistics.message_count == sum(EXPECTED_COUNTS.values())
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert (schema.name, schema.encoding, channel.message_encoding) == (
                TOPICS[channel.topic], "ros2msg", "cdr"
            )
            assert channel.metadata["topic_type_hash"] == type_hash(schema.name)
            _check_message(channel.topic, message.log_time, decoded)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == EXPECTED_COUNTS


def test_read_bag_finalized(recorded_bag: Path) -> None:
    messages = read_bag(recorded_bag)
    assert messages.report.finalized
    listed = list(messages)
    assert messages.report.exhausted and messages.report.message_count == len(listed)
    assert messages.report.truncated_bytes == 0 and messages.report.stop_reason is None
    assert [m.log_time_ns for m in listed] == sorted(m.log_time_ns for m in listed)
    counts: dict[str, int] = {}
    for message in listed:
        assert message.msgtype == TOPICS[message.topic]
        msg = deserialize(message.msgtype, message.cdr)
        _check_message(message.topic, message.log_time_ns, msg)
        counts[message.topic] = counts.get(message.topic, 0) + 1
    assert counts == EXPECTED_COUNTS
    # The same file read directly, and rclpy reads the bytes back identically.
    single = list(read_bag(recorded_bag / "run_1_0.mcap"))
    assert single == listed
    odom = next(m for m in listed if m.topic == "/robot_1/odom")
    assert deserialize_message(odom.cdr, Odometry).child_frame_id == "robot_1/base_link"


CRASH_WRITER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from rclpy.serialization import serialize_message
    from nav_msgs.msg import Odometry
    from furniture_sim.bag import BagWriter, tf_message_cdr

    writer = BagWriter(Path(sys.argv[1]), flush_period_s=float(sys.argv[2]))
    writer.add_topic("/odom", "nav_msgs/msg/Odometry")
    writer.add_topic("/tf", "tf2_msgs/msg/TFMessage")
    odom = Odometry()
    i = 0
    while True:
        t_ns = time.time_ns()
        odom.pose.pose.position.x = float(i)
        writer.write("/odom", t_ns, serialize_message(odom))
        writer.write("/tf", t_ns, tf_message_cdr(t_ns, [("map", "r1", float(i), 0.0, 0.0)]))
        print(t_ns, flush=True)  # after write() returned: this message was handed over
        i += 1
        time.sleep(0.002)
    """
)


def _pump_lines(stream, lines: queue.Queue) -> None:
    for line in stream:
        lines.put(line)
    lines.put(None)


def test_sigkill_loses_at_most_one_second(tmp_path: Path) -> None:
    directory = tmp_path / "crashed"
    env = dict(os.environ)
    proc = subprocess.Popen(
        [sys.executable, "-c", CRASH_WRITER, str(directory), str(CRASH_FLUSH_PERIOD_S)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    lines: queue.Queue = queue.Queue()
    pump = threading.Thread(target=_pump_lines, args=(proc.stdout, lines), daemon=True)
    pump.start()
    printed: list[int] = []
    try:
        printed.append(int(lines.get(timeout=STARTUP_DEADLINE_S)))
        kill_at = time.monotonic() + CRASH_RUN_S
        while time.monotonic() < kill_at:
            try:
                line = lines.get(timeout=POLL_S)
            except queue.Empty:
                continue
            assert line is not None, f"writer exited early: {proc.stderr.read()}"
            printed.append(int(line))
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=STARTUP_DEADLINE_S)
    pump.join(timeout=STARTUP_DEADLINE_S)
    while (line := lines.get_nowait()) is not None:  # lines still in the pipe at the kill
        printed.append(int(line))
    assert proc.returncode == -signal.SIGKILL

    # metadata.yaml was written at open and lists the topics even though close() never ran.
    topics = _bag_info(directory)["topics_with_message_count"]
    assert [t["topic_metadata"]["name"] for t in topics] == ["/odom", "/tf"]

    messages = read_bag(directory)
    assert not messages.report.finalized
    recovered = list(messages)
    assert messages.report.exhausted and messages.report.stop_reason is None
    odom = [m for m in recovered if m.topic == "/odom"]
    # A gap-free prefix of what the writer reported, reaching to within MAX_LOSS_NS of the end.
    assert [m.log_time_ns for m in odom] == printed[: len(odom)]
    assert odom[-1].log_time_ns >= printed[-1] - MAX_LOSS_NS
    for k, message in enumerate(odom):
        assert deserialize_message(message.cdr, Odometry).pose.pose.position.x == float(k)
    tf_times = [m.log_time_ns for m in recovered if m.topic == "/tf"]
    assert tf_times == printed[: len(tf_times)] and len(tf_times) >= len(odom) - 1
    for message in recovered[:: max(1, len(recovered) // 50)]:
        assert deserialize(message.msgtype, message.cdr) is not None

    # The mcap library reads the same prefix when streaming (log_time_order=False: the default
    # would sort, i.e. read to the end, and the truncated tail would raise before any yield).
    decoded = 0
    with (directory / "crashed_0.mcap").open("rb") as stream:
        reader = NonSeekingReader(stream, decoder_factories=[DecoderFactory()])
        try:
            for _, channel, _, msg in reader.iter_decoded_messages(log_time_order=False):
                if channel.topic == "/odom":
                    assert msg.pose.pose.position.x == float(decoded // 2)
                decoded += 1
        except (EndOfFile, McapError, struct.error):
            pass  # the tail record was cut by the kill
    assert decoded == len(recovered)


TRUNCATION_STRIDE_BYTES = 61  # odd stride: cuts land in every kind of record field


def test_recovers_prefix_at_every_truncation_point(tmp_path: Path) -> None:
    """A cut anywhere (a kill mid-write) yields a prefix of the messages and never raises."""
    with BagWriter(tmp_path / "full", chunk_size_bytes=512) as writer:  # about one chunk per message
        writer.add_topic("/robot_1/odom", TOPICS["/robot_1/odom"])
        writer.add_topic("/tf", TOPICS["/tf"])
        for i in range(N_ODOM):
            writer.write("/robot_1/odom", T0_NS + i * ODOM_PERIOD_NS, serialize_message(_odom(i)))
            writer.write("/tf", T0_NS + i * ODOM_PERIOD_NS, _tf(i))
    data = writer.mcap_path.read_bytes()
    cut_file = tmp_path / "cut.mcap"
    cut_file.write_bytes(data[:-1])  # footer cut: the recovery path reads everything in file order
    in_file_order = list(read_bag(cut_file))
    assert len(in_file_order) == 2 * N_ODOM

    previous_count = 0
    for cut in [*range(0, len(data), TRUNCATION_STRIDE_BYTES), len(data) - 1]:
        cut_file.write_bytes(data[:cut])
        messages = read_bag(cut_file)
        recovered = list(messages)
        assert not messages.report.finalized and messages.report.stop_reason is None
        assert recovered == in_file_order[: len(recovered)]
        assert len(recovered) >= previous_count
        previous_count = len(recovered)
    assert previous_count == 2 * N_ODOM


def test_idle_message_becomes_readable_without_close(tmp_path: Path) -> None:
    flush_period_s = 0.1
    with BagWriter(tmp_path / "idle", flush_period_s=flush_period_s) as writer:
        writer.add_topic("/map_meta", "std_msgs/msg/String", latched=True)
        writer.write("/map_meta", T0_NS, serialize_message(String(data=MAP_TEXT)))
        deadline = time.monotonic() + 50 * flush_period_s
        while not (found := list(read_bag(writer.mcap_path))) and time.monotonic() < deadline:
            time.sleep(POLL_S)
        assert [deserialize(m.msgtype, m.cdr).data for m in found] == [MAP_TEXT]
        assert not read_bag(writer.mcap_path).report.finalized
    assert read_bag(writer.mcap_path).report.finalized


def test_refuses_non_empty_directory(tmp_path: Path) -> None:
    (tmp_path / "old.txt").write_text("keep me")
    with pytest.raises(ValueError, match="non-empty"):
        BagWriter(tmp_path)
    assert (tmp_path / "old.txt").read_text() == "keep me"


def test_accepts_existing_empty_directory(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with BagWriter(tmp_path / "empty") as writer:
        assert writer.mcap_path == tmp_path / "empty" / "empty_0.mcap"
    assert read_bag(tmp_path / "empty").report.finalized


def test_close_is_idempotent_and_final(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / "b")
    writer.add_topic("/chatter", "std_msgs/msg/String")
    writer.write("/chatter", T0_NS, serialize_message(String(data="hi")))
    writer.close()
    size = writer.mcap_path.stat().st_size
    writer.close()
    assert writer.mcap_path.stat().st_size == size
    with pytest.raises(ValueError, match="closed"):
        writer.write("/chatter", T0_NS, serialize_message(String(data="late")))
    with pytest.raises(ValueError, match="closed"):
        writer.add_topic("/other", "std_msgs/msg/String")
    assert writer.message_counts() == {"/chatter": 1}


def test_context_manager_finalizes_on_error(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match="boom"), BagWriter(tmp_path / "b") as writer:
        writer.add_topic("/chatter", "std_msgs/msg/String")
        writer.write("/chatter", T0_NS, serialize_message(String(data="hi")))
        raise RuntimeError("boom")
    messages = read_bag(tmp_path / "b")
    assert messages.report.finalized and len(list(messages)) == 1


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (lambda w: w.add_topic("chatter", "std_msgs/msg/String"), "absolute"),
        (lambda w: w.add_topic("/x", "std_msgs/String"), "unknown message type"),
        (lambda w: w.add_topic("/known", "std_msgs/msg/String"), "already registered"),
        (lambda w: w.write("/nope", T0_NS, serialize_message(String())), "not registered"),
        (lambda w: w.write("/known", -1, serialize_message(String())), "non-negative"),
        (lambda w: w.write("/known", 1.5, serialize_message(String())), "non-negative"),
        (lambda w: w.write("/known", T0_NS, b"\x07\x07\x00\x00abc"), "encapsulation"),
    ],
)
def test_rejects_invalid_use(tmp_path: Path, action, match: str) -> None:
    with BagWriter(tmp_path / "b") as writer:
        writer.add_topic("/known", "std_msgs/msg/String")
        with pytest.raises(ValueError, match=match):
            action(writer)


@pytest.mark.parametrize("flush_period_s", [0.0, -1.0, math.nan, math.inf])
def test_rejects_invalid_flush_period(tmp_path: Path, flush_period_s: float) -> None:
    with pytest.raises(ValueError, match="flush_period_s"):
        BagWriter(tmp_path / "b", flush_period_s=flush_period_s)
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize(
    ("yaw_rad", "expected_zw"),
    [
        (0.0, (0.0, 1.0)),
        (math.pi / 2, (math.sqrt(0.5), math.sqrt(0.5))),
        (-math.pi / 2, (-math.sqrt(0.5), math.sqrt(0.5))),
        (math.pi, (1.0, 0.0)),
    ],
)
def test_tf_message_cdr_yaw_to_quaternion(
    yaw_rad: float, expected_zw: tuple[float, float]
) -> None:
    stamp_ns = T0_NS + 123
    cdr = tf_message_cdr(stamp_ns, [("map", "r1", 1.5, -2.0, yaw_rad)])
    msg = deserialize("tf2_msgs/msg/TFMessage", cdr)
    (transform,) = msg.transforms
    assert (transform.header.stamp.sec, transform.header.stamp.nanosec) == (T0_NS // NS_PER_S, 123)
    assert (transform.transform.translation.x, transform.transform.translation.y) == (1.5, -2.0)
    rotation = transform.transform.rotation
    assert (rotation.x, rotation.y) == (0.0, 0.0)
    assert (rotation.z, rotation.w) == pytest.approx(expected_zw, abs=1e-12)


def test_tf_message_cdr_edge_cases() -> None:
    assert deserialize("tf2_msgs/msg/TFMessage", tf_message_cdr(0, [])).transforms == []
    with pytest.raises(ValueError, match="stamp_ns"):
        tf_message_cdr(-1, [])
    with pytest.raises(ValueError, match="finite"):
        tf_message_cdr(0, [("map", "r1", math.nan, 0.0, 0.0)])
    with pytest.raises(ValueError, match="non-empty"):
        tf_message_cdr(0, [("", "r1", 0.0, 0.0, 0.0)])


# -- many topics: metadata.yaml written lazily, once ------------------------------------------------


def _metadata_inode(directory: Path) -> int:
    """metadata.yaml is replaced (tmp + rename) on every write: a new inode each time."""
    return (directory / "metadata.yaml").stat().st_ino


def test_add_topics_writes_metadata_once_and_lists_every_topic(tmp_path: Path) -> None:
    names = [f"/bed{i}/odom" for i in range(55)]
    # a long flush period: only add_topics, write and close can rewrite metadata.yaml
    writer = BagWriter(tmp_path / "many", flush_period_s=60.0)
    at_open = _metadata_inode(tmp_path / "many")  # at open: an empty but valid metadata.yaml
    assert _bag_info(tmp_path / "many")["topics_with_message_count"] == []
    ids = writer.add_topics([(n, "nav_msgs/msg/Odometry") for n in names] + [("/map", "std_msgs/msg/String", True)])
    assert len(set(ids)) == 56 and _metadata_inode(tmp_path / "many") == at_open  # nothing rewritten yet
    writer.write(names[0], T0_NS, serialize_message(_odom(0)))  # the first write flushes it
    after_write = _metadata_inode(tmp_path / "many")
    assert after_write != at_open
    listed = [t["topic_metadata"]["name"] for t in _bag_info(tmp_path / "many")["topics_with_message_count"]]
    assert listed == [*names, "/map"]
    writer.write(names[1], T0_NS + 1, serialize_message(_odom(1)))  # within the period: no rewrite
    assert _metadata_inode(tmp_path / "many") == after_write
    writer.close()
    assert _metadata_inode(tmp_path / "many") != after_write


def test_add_topic_metadata_reaches_disk_without_a_write(tmp_path: Path) -> None:
    """A recording killed before its first message still lists its topics (the flusher writes them)."""
    with BagWriter(tmp_path / "idle", flush_period_s=0.05) as writer:
        writer.add_topic("/a", "std_msgs/msg/String")
        writer.add_topic("/b", "std_msgs/msg/String", latched=True)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            topics = _bag_info(tmp_path / "idle")["topics_with_message_count"]
            if len(topics) == 2:
                break
            time.sleep(POLL_S)
        assert [t["topic_metadata"]["name"] for t in topics] == ["/a", "/b"]


def test_add_topics_is_all_or_nothing(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "bad") as writer:
        writer.add_topic("/a", "std_msgs/msg/String")
        for entries in ([("/b", "std_msgs/msg/String"), ("relative", "std_msgs/msg/String")],
                        [("/b", "std_msgs/msg/String"), ("/c", "no_such/msg/Type")],
                        [("/b", "std_msgs/msg/String"), ("/a", "std_msgs/msg/String")],
                        [("/b", "std_msgs/msg/String"), ("/b", "std_msgs/msg/String")]):
            with pytest.raises(ValueError):
                writer.add_topics(entries)
        assert writer.message_counts() == {"/a": 0}


# -- metadata.yaml: recorded topics and QoS ---------------------------------------------------------


def test_recorded_topics_give_back_the_registered_qos(tmp_path: Path) -> None:
    qos = TopicQos(depth=1, durability="transient_local")
    with BagWriter(tmp_path / "b") as writer:
        writer.add_topic("/cmd", "geometry_msgs/msg/Twist", qos=qos)
        writer.add_topic("/odom", "nav_msgs/msg/Odometry")
        writer.add_topic("/map", "std_msgs/msg/String", latched=True)
    topics = {t.name: t for t in recorded_topics(tmp_path / "b")}
    assert topics["/cmd"].qos == (qos,) and topics["/cmd"].qos[0].latched
    assert topics["/odom"].qos == (VOLATILE,) and topics["/map"].qos == (LATCHED,)
    assert topics["/odom"].msgtype == "nav_msgs/msg/Odometry" and topics["/odom"].message_count == 0
    assert recorded_topics(tmp_path / "no_bag") == []


@pytest.mark.parametrize("field, value", [("depth", 0), ("reliability", "sometimes"), ("durability", "forever"),
                                          ("history", "keep_some")])
def test_topic_qos_rejects_values_rosbag2_does_not_know(field: str, value) -> None:
    with pytest.raises(ValueError, match=field):
        TopicQos(**{field: value})


def _chunked_bag(tmp_path: Path) -> Path:
    with BagWriter(tmp_path / "full", chunk_size_bytes=512) as writer:  # about one chunk per message
        writer.add_topic("/robot_1/odom", TOPICS["/robot_1/odom"])
        for i in range(N_ODOM):
            writer.write("/robot_1/odom", T0_NS + i * ODOM_PERIOD_NS, serialize_message(_odom(i)))
    return writer.mcap_path


@pytest.mark.parametrize("finalized", [True, False])
def test_a_corrupt_chunk_loses_only_its_own_messages(tmp_path: Path, finalized: bool) -> None:
    """A flipped byte inside one chunk (disk or copy damage): every other chunk is still read, in either
    mode, and the report names the damage; never a traceback."""
    path = _chunked_bag(tmp_path)
    data = bytearray(path.read_bytes())
    good = list(read_bag(path))
    # damage one byte in the middle of the 10th chunk (opcode 0x06; compressed, so any byte matters)
    chunks, at = [], 8
    while at + 9 <= len(data):
        (length,) = struct.unpack_from("<Q", data, at + 1)
        if data[at] == 0x06:
            chunks.append((at, at + 9 + length))
        at += 9 + length
    begin, end = chunks[9]
    data[(begin + end) // 2] ^= 0xFF
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(data if finalized else data[:-1])
    it = read_bag(damaged)
    messages = list(it)
    assert it.report.stop_reason and "corrupt" in it.report.stop_reason, it.report
    assert 1 <= len(good) - len(messages) <= 2, (len(good), len(messages))  # one chunk's worth
    lost = {m.log_time_ns for m in good} - {m.log_time_ns for m in messages}
    assert lost and len(lost) == len(good) - len(messages)
    kept = {m.log_time_ns: m.cdr for m in messages}
    assert all(kept[m.log_time_ns] == m.cdr for m in good if m.log_time_ns in kept)


def test_a_bag_carries_its_own_message_definitions(tmp_path: Path) -> None:
    """A type this installation does not know (another project's interface package), and a known type
    recorded with another definition (an older interface version), decode with the definitions
    recorded in the bag's schemas."""
    from mcap.writer import Writer

    store = get_typestore(Stores.ROS2_JAZZY)
    thing_def = "float64 x\nstring label\n"
    old_point_def = "float64 x\nfloat64 y\n"  # geometry_msgs/Point without z
    from rosbags.typesys import get_types_from_msg
    store.register(get_types_from_msg(thing_def, "other_pkg/msg/Thing"))
    thing = store.types["other_pkg/msg/Thing"](x=2.5, label="cart")
    thing_cdr = bytes(store.serialize_cdr(thing, "other_pkg/msg/Thing"))
    point_cdr = struct.pack("<4sdd", b"\x00\x01\x00\x00", 1.25, -3.5)
    path = tmp_path / "foreign.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        for topic, name, definition, cdr in (("/thing", "other_pkg/msg/Thing", thing_def, thing_cdr),
                                             ("/point", "geometry_msgs/msg/Point", old_point_def, point_cdr)):
            sid = w.register_schema(name=name, encoding="ros2msg", data=definition.encode())
            cid = w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid)
            w.add_message(channel_id=cid, log_time=T0_NS, publish_time=T0_NS, data=cdr)
        w.finish()
    by_topic = {m.topic: m for m in read_bag(path)}
    t = deserialize(by_topic["/thing"].msgtype, by_topic["/thing"].cdr, by_topic["/thing"].definition)
    assert (t.x, t.label) == (2.5, "cart")
    p = deserialize(by_topic["/point"].msgtype, by_topic["/point"].cdr, by_topic["/point"].definition)
    assert (p.x, p.y) == (1.25, -3.5) and not hasattr(p, "z")
    # the installed definition is untouched for everyone else
    assert deserialize("geometry_msgs/msg/Point", serialize_message(Point(x=1.0, y=2.0, z=3.0))).z == 3.0
