"""The live view (issue 25): ``foxglove_live`` serves the run over foxglove-sdk's WebSocket server, and a
plain WebSocket client (subprotocol ``foxglove.sdk.v1``) sees the channels, with their ROS 2 schemas, and
the simulator's messages, byte for byte."""

from __future__ import annotations

import json
import os
import socket
import struct
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
import yaml
from geometry_msgs.msg import PolygonStamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.serialization import deserialize_message
from tf2_msgs.msg import TFMessage
from websockets.sync.client import connect

from furniture_dsm.errors import ConfigError
from furniture_dsm.ros import convert as rc
from furniture_dsm.ros.qos import STATE_QOS
from furniture_sim.bag.types import message_definition
from furniture_sim.node.foxglove_bridge import (DEFAULT_PORT, LATCHED_QOS, VOLATILE_QOS, FoxgloveBridge,
                                               bridge_config, subscription_qos)
from furniture_sim.run_support import check_port
from ros_helpers import processes_mentioning, start_run

SUBPROTOCOL = "foxglove.sdk.v1"
#: messageData: opcode 1, uint32 subscription id, uint64 log time (ns), then the payload (CDR here).
MESSAGE_DATA = 0x01
HEADER = struct.Struct("<BIQ")
UNKNOWN_CHANNEL = "Unknown channel ID: "
TIMEOUT_S = 30.0
TYPES = {"/tf": "tf2_msgs/msg/TFMessage", "/markers": "visualization_msgs/msg/MarkerArray",
         "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray", "/ward/state": "furniture_msgs/msg/WardState",
         "/ward/descriptions": "furniture_msgs/msg/AgentDescription", "/clock": "rosgraph_msgs/msg/Clock",
         "/scenario": "std_msgs/msg/String", "/rosout": "rcl_interfaces/msg/Log"}
BODY_TYPES = {"odom": "nav_msgs/msg/Odometry", "footprint": "geometry_msgs/msg/PolygonStamped",
              "description": "furniture_msgs/msg/AgentDescription"}


# -- a plain Foxglove WebSocket client --------------------------------------------------------------

class Client:
    """A Foxglove WebSocket client on ``websockets`` alone: what the app does, as far as a test needs."""

    def __init__(self, url: str, timeout_s: float = TIMEOUT_S):
        deadline = time.monotonic() + timeout_s
        while True:  # the server may not listen yet (a process starting)
            try:
                self.ws = connect(url, subprotocols=[SUBPROTOCOL], max_queue=None, open_timeout=timeout_s)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        self.server_info = None
        self.channels: dict[int, dict] = {}  # advertised and not withdrawn, by channel id
        self.unadvertised: list[int] = []
        self.data: list[tuple[int, int, bytes]] = []  # (subscription id, log time ns, payload)
        self._next_id = 0
        self._asked: dict[int, int] = {}  # channel id -> subscription id

    def _take(self, timeout_s: float) -> None:
        """Read one frame (TimeoutError when none comes within ``timeout_s``)."""
        frame = self.ws.recv(timeout=max(timeout_s, 0.01))
        if isinstance(frame, bytes):
            op, sid, log_time = HEADER.unpack_from(frame)
            if op == MESSAGE_DATA:
                self.data.append((sid, log_time, frame[HEADER.size:]))
            return
        msg = json.loads(frame)
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            self.channels.update({c["id"]: c for c in msg["channels"]})
        elif msg["op"] == "unadvertise":
            self.unadvertised += msg["channelIds"]
            for cid in msg["channelIds"]:
                self.channels.pop(cid, None)
        elif msg["op"] == "status" and msg["message"].startswith(UNKNOWN_CHANNEL):
            # foxglove-sdk 0.30.3 may reject a subscription sent within a millisecond of the advertisement
            # of a channel made while this client was connected (measured: 1 in 3 runs here): ask again
            cid = int(msg["message"][len(UNKNOWN_CHANNEL):])
            if cid in self.channels and cid in self._asked:
                self._send_subscribe(cid, self._asked[cid])

    def wait_for(self, condition, timeout_s: float = TIMEOUT_S) -> bool:
        """Read frames until ``condition()`` holds (True) or ``timeout_s`` passes (False)."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            try:
                self._take(left)
            except TimeoutError:
                return condition()
        return True

    def topics(self) -> dict[str, dict]:
        return {c["topic"]: c for c in self.channels.values()}

    def subscribe(self, topic: str) -> int:
        """Subscribe to ``topic``'s channel; returns the subscription id."""
        self._next_id += 1
        channel = self.topics()[topic]["id"]
        self._asked[channel] = self._next_id
        self._send_subscribe(channel, self._next_id)
        return self._next_id

    def _send_subscribe(self, channel: int, sid: int) -> None:
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sid, "channelId": channel}]}))

    def payloads(self, sid: int) -> list[bytes]:
        return [p for s, _t, p in self.data if s == sid]

    def close(self) -> None:
        self.ws.close()


@contextmanager
def spinning(harness):
    """Spin ``harness``'s executor on a thread of its own while the test talks WebSocket (blocking)."""
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            harness.executor.spin_once(timeout_sec=0.02)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(10.0)


def free_port() -> int:
    """A TCP port the OS says is free now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _scenario(path: Path) -> Path:
    """One bed driving 20 m (a run of about 20 s, longer than any test here needs) and a chair nobody controls."""
    path.write_text(yaml.safe_dump(dict(dt=0.05, max_steps=2000, agents=[
        dict(name="bed1", shape="rectangle", length=2.0, width=1.0, margin=0.9, start=[0.0, 0.0, 0.0],
             goal=[20.0, 0.0, 0.0]),
        dict(name="chair1", shape="circle", radius=0.3, margin=0.4, start=[0.0, 4.0, 0.0], controlled=False),
    ]), sort_keys=False))
    return path


# -- the parts ------------------------------------------------------------------------------------

@pytest.mark.parametrize("values, field", [
    ({"port": 70000}, "port"), ({"port": -1}, "port"), ({"topics": "("}, "topics"), ({"host": " "}, "host"),
    ({"graph_period_s": 0.0}, "graph_period_s"),
])
def test_a_bad_parameter_is_one_error_naming_it(values, field):
    with pytest.raises(ConfigError) as err:
        bridge_config(values)
    assert err.value.field == field


@pytest.mark.parametrize("durabilities, expected", [
    ([DurabilityPolicy.TRANSIENT_LOCAL], LATCHED_QOS),
    ([DurabilityPolicy.TRANSIENT_LOCAL, DurabilityPolicy.TRANSIENT_LOCAL], LATCHED_QOS),
    ([DurabilityPolicy.TRANSIENT_LOCAL, DurabilityPolicy.VOLATILE], VOLATILE_QOS),
    ([DurabilityPolicy.VOLATILE], VOLATILE_QOS),
    ([], VOLATILE_QOS),
])
def test_latched_only_when_every_publisher_latches(durabilities, expected):
    assert subscription_qos(durabilities) is expected


def test_check_port_says_a_port_in_use_in_one_line():
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen(1)
        port = held.getsockname()[1]
        with pytest.raises(ConfigError) as err:
            check_port("127.0.0.1", port)
    assert str(err.value).startswith(f"--foxglove: {port}: in use on 127.0.0.1")
    check_port("127.0.0.1", port)  # released: free again
    check_port("127.0.0.1", 0)


@pytest.mark.ros
def test_a_port_in_use_exits_2_with_one_line(ros_domain):
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen(1)
        port = held.getsockname()[1]
        res = subprocess.run([sys.executable, "-m", "furniture_sim.node.foxglove_bridge", "--ros-args", "-p",
                              f"port:={port}"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        f"error: parameter: port: cannot serve on 127.0.0.1:{port}: Failed to bind port: Address already in use "
        "(os error 98)"]


# -- a simulator and the bridge in this process -------------------------------------------------------

@pytest.mark.ros
def test_the_client_sees_every_channel_and_the_simulators_odometry_byte_for_byte(ros, tmp_path):
    bridge = ros.add(FoxgloveBridge(context=ros.context,
                                    parameter_overrides=[Parameter("port", value=0),
                                                         Parameter("graph_period_s", value=0.2)]))
    sent = {}  # what the simulator published on /bed1/odom: stamp (ns) -> CDR bytes
    probe = ros.node("probe")
    probe.create_subscription(Odometry, "/bed1/odom", lambda d: sent.setdefault(_stamp_ns(d), d),
                              STATE_QOS, raw=True)  # reliable: it must hold every one
    sim, _agents = start_run(ros, _scenario(tmp_path / "s.yaml"), mode="realtime")  # after the bridge: new topics
    with spinning(ros):
        client = Client(bridge.url)
        wanted = {**TYPES, **{f"/{n}/{k}": t for n in ("bed1", "chair1") for k, t in BODY_TYPES.items()}}
        assert client.wait_for(lambda: client.server_info is not None and set(wanted) <= set(client.topics())), \
            sorted(client.topics())
        assert client.server_info["name"] == "foxglove_live"
        for topic, msgtype in wanted.items():
            channel = client.topics()[topic]
            assert (channel["encoding"], channel["schemaEncoding"], channel["schemaName"]) == ("cdr", "ros2msg",
                                                                                              msgtype), topic
            assert channel["schema"] == message_definition(msgtype), topic
        assert "\nMSG: std_msgs/Header\n" in client.topics()["/bed1/odom"]["schema"]  # with its dependencies
        assert bridge.bridged["/bed1/odom"].subscription is None  # nobody watching: not subscribed
        odom = client.subscribe("/bed1/odom")
        assert client.wait_for(lambda: len(client.payloads(odom)) >= 10)
        t_log = [t for s, t, _p in client.data if s == odom]
    trajectory = sim.run.trajectory()  # row k: state k, recorded when it is stepped (not the newest yet)
    row_of = {round(t * 1e9): k for k, t in enumerate(trajectory.t)}
    assert all(abs(t - time.time_ns()) < 120e9 for t in t_log)  # log time: when received, wall clock
    compared = []
    for data in client.payloads(odom):
        msg = deserialize_message(data, Odometry)
        stamp, pose, _twist = rc.odometry_state(msg)
        assert data == sent[stamp]  # the bytes the simulator published, unchanged
        assert (msg.header.frame_id, msg.child_frame_id) == ("map", "bed1/base_link")
        if stamp in row_of:
            assert pose == pytest.approx(trajectory.pose[row_of[stamp], 0], abs=1e-12)
            compared.append(pose[0])
    assert len(compared) >= 9 and max(compared) > min(compared)  # the bed moved while watched
    client.close()


def _stamp_ns(data: bytes) -> int:
    return rc.odometry_state(deserialize_message(data, Odometry))[0]


@pytest.mark.ros
def test_latched_topics_reach_each_new_client_and_departed_topics_are_withdrawn(ros, tmp_path):
    bridge = ros.add(FoxgloveBridge(context=ros.context,
                                    parameter_overrides=[Parameter("port", value=0),
                                                         Parameter("graph_period_s", value=0.2)]))
    _sim, agents = start_run(ros, _scenario(tmp_path / "s.yaml"), mode="realtime")
    with spinning(ros):
        first = Client(bridge.url)
        assert first.wait_for(lambda: "/bed1/footprint" in first.topics())
        sub1 = first.subscribe("/bed1/footprint")
        assert first.wait_for(lambda: first.payloads(sub1))
        second = Client(bridge.url)  # later: the footprint was published once, long before
        assert second.wait_for(lambda: "/bed1/footprint" in second.topics())
        sub2 = second.subscribe("/bed1/footprint")
        assert second.wait_for(lambda: second.payloads(sub2))
        polygon = deserialize_message(second.payloads(sub2)[0], PolygonStamped)
        assert polygon.header.frame_id == "bed1/base_link" and len(polygon.polygon.points) == 4
        footprint = first.topics()["/bed1/footprint"]["id"]
    ros.remove(agents["bed1"])  # (the executor is not spinning: removed between two spins)
    with spinning(ros):  # its footprint has no publisher left: unadvertised
        assert first.wait_for(lambda: footprint in first.unadvertised, 15.0)
    first.close()
    second.close()


# -- end to end: run_scenario.sh --foxglove --------------------------------------------------------

def _script(repo_root: Path) -> list[str]:
    return ["bash", str(repo_root / "scripts" / "run_scenario.sh")]


@pytest.mark.ros
def test_run_scenario_with_a_port_in_use_exits_2_and_writes_nothing(repo_root, tmp_path):
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen(1)
        port = held.getsockname()[1]
        res = subprocess.run([*_script(repo_root), "three_beds", "--foxglove", str(port), "--bag", str(tmp_path / "b")],
                             capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        f"error: --foxglove: {port}: in use on 127.0.0.1 (another live view or server?); choose another port: "
        "--foxglove PORT"]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.ros
@pytest.mark.long
def test_run_scenario_serves_the_run_live(repo_root, tmp_path):
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    port, bag = free_port(), tmp_path / "three_beds"
    proc = subprocess.Popen([*_script(repo_root), str(repo_root / "config/scenarios/three_beds.yaml"), "--bag",
                             str(bag), "--timeout", "100", "--foxglove", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        client = Client(f"ws://127.0.0.1:{port}", timeout_s=120.0)
        names = ("bed1", "bed2", "bed3")
        wanted = {**TYPES, **{f"/{n}/{k}": t for n in names for k, t in BODY_TYPES.items()}}
        assert client.wait_for(lambda: set(wanted) <= set(client.topics()), 60.0), sorted(client.topics())
        assert all(client.topics()[t]["schemaName"] == msgtype for t, msgtype in wanted.items())
        tf = client.subscribe("/tf")
        assert client.wait_for(lambda: len(client.payloads(tf)) >= 5, 60.0)
        frames = {t.child_frame_id for t in deserialize_message(client.payloads(tf)[-1], TFMessage).transforms}
        assert frames == {f"{n}/base_link" for n in names}
        client.close()
        out, err = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err[-3000:]
    (sample,) = [line for line in (repo_root / "README.md").read_text().splitlines()
                 if line.startswith("# run_scenario: live view on ")]
    assert sample.removeprefix("# ").replace(f":{DEFAULT_PORT}", f":{port}") in err.splitlines()  # the README's line
    assert "all: converged 3/3" in out
    log = (Path(f"{bag}.logs") / "foxglove.log").read_text()
    assert "SIGTERM: stopping; forwarded" in log and "Traceback" not in log
    assert processes_mentioning(f"port:={port}") == {}  # the bridge stopped with the run
