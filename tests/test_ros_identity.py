"""furniture_dsm.ros.identity: the publisher GID of every message, as the graph knows it, on both executors."""

from __future__ import annotations

import subprocess
import sys

import pytest
from geometry_msgs.msg import Twist
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.serialization import deserialize_message

from furniture_dsm.ros import convert as rc
from furniture_dsm.ros.identity import PARTICIPANT_PREFIX, IdentifiedSubscription, gid_text, publisher_gid
from furniture_dsm.ros.qos import COMMAND_QOS

from ros_helpers import RosHarness

pytestmark = pytest.mark.ros

#: An outside process publishing 5 m/s on /bed1/cmd_vel with a stock default-QoS publisher.
OUTSIDER = """
import sys, time, rclpy
from geometry_msgs.msg import Twist
rclpy.init()
node = rclpy.create_node("outsider")
pub = node.create_publisher(Twist, "/bed1/cmd_vel", 10)
msg = Twist()
msg.linear.x = 5.0
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    pub.publish(msg)
    time.sleep(0.01)
"""


@pytest.mark.parametrize("executor", [SingleThreadedExecutor, EventsExecutor], ids=["single", "events"])
def test_every_message_carries_its_publishers_gid(ros_domain, executor):
    """Two publishers in this process and one in another: each message is attributed to its own
    publisher, with the GID the graph reports for it (so the struct layout read through ctypes is right)."""
    with RosHarness(ros_domain) as ros:
        ros.executor.shutdown()
        ros.executor = executor(context=ros.context)
        agent, intruder, sim = ros.node("agent"), ros.node("intruder"), ros.node("sim")
        mine = agent.create_publisher(Twist, "/bed1/cmd_vel", COMMAND_QOS)
        theirs = intruder.create_publisher(Twist, "/bed1/cmd_vel", COMMAND_QOS)
        got = []
        sub = IdentifiedSubscription(sim, Twist, "/bed1/cmd_vel", COMMAND_QOS,
                                     lambda d, g: got.append((deserialize_message(d, Twist).linear.x, g)))
        outsider = subprocess.Popen([sys.executable, "-c", OUTSIDER, "30"])
        try:
            assert ros.spin_until(lambda: sub.get_publisher_count() == 3
                                  and any(x == 5.0 for x, _ in got), 20.0)
            for _ in range(5):
                mine.publish(rc.twist_msg([1.0, 0.0, 0.0]))
                theirs.publish(rc.twist_msg([2.0, 0.0, 0.0]))
            assert ros.spin_until(lambda: sum(1 for x, _ in got if x in (1.0, 2.0)) == 10, 10.0)

            def graph():
                return {bytes(i.endpoint_gid): i.node_name for i in sim.get_publishers_info_by_topic("/bed1/cmd_vel")}

            # the graph learns an endpoint's node a little after the endpoint
            assert ros.spin_until(lambda: set(graph().values()) == {"agent", "intruder", "outsider"}, 10.0)
            graph = graph()
            own = {1.0: publisher_gid(mine), 2.0: publisher_gid(theirs)}
            readers = [bytes(i.endpoint_gid) for i in sim.get_subscriptions_info_by_topic("/bed1/cmd_vel")]
        finally:
            outsider.kill()
            outsider.wait()
    by_speed = {x: {g for y, g in got if y == x} for x in (1.0, 2.0, 5.0)}
    assert by_speed[1.0] == {own[1.0]} and by_speed[2.0] == {own[2.0]}
    assert len(by_speed[5.0]) == 1
    assert {graph[g] for x in (1.0, 2.0, 5.0) for g in by_speed[x]} == {"agent", "intruder", "outsider"}
    assert len(gid_text(own[1.0])) == 32
    # one process's endpoints share their participant's prefix (the simulator's start gate reads a
    # container's shared ward-state subscription by it); another process's differ
    P = PARTICIPANT_PREFIX
    outsider_gid = next(iter(by_speed[5.0]))
    assert own[1.0][:P] == own[2.0][:P] == readers[0][:P] and own[1.0] != own[2.0]
    assert outsider_gid[:P] != own[1.0][:P]


@pytest.mark.parametrize("executor", [SingleThreadedExecutor, EventsExecutor], ids=["single", "events"])
def test_messages_are_delivered_in_arrival_order_when_a_timer_also_delivers_them(ros_domain, executor):
    """The EventsExecutor takes a waitable's messages when they arrive and delivers them later, as a task
    behind the events queued meanwhile: a timer among those that delivered what waited (the agent's
    watchdog, the simulator's step) got the newer messages first, and the older ones came after (agents
    at 200 beds saw their clock go back). Both executors: every message once, in the order sent."""
    import threading
    import time

    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int32

    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)  # nothing dropped
    with RosHarness(ros_domain) as ros:
        ros.executor.shutdown()
        ros.executor = executor(context=ros.context)
        node, src = ros.node("reader"), ros.node("writer")
        got = []

        def slow(data, gid):
            got.append(deserialize_message(data, Int32).data)
            time.sleep(0.004)  # a busy node: messages pile up behind each callback

        sub = IdentifiedSubscription(node, Int32, "/counter", qos, slow)
        node.create_timer(0.003, sub.deliver_waiting)
        pub = src.create_publisher(Int32, "/counter", qos)
        assert ros.spin_until(lambda: sub.get_publisher_count() == 1 and pub.get_subscription_count() == 1, 10.0)

        def send():
            for k in range(300):
                pub.publish(Int32(data=k))
                time.sleep(0.001)

        writer = threading.Thread(target=send)
        writer.start()
        try:
            assert ros.spin_until(lambda: len(got) >= 300, 30.0), len(got)
        finally:
            writer.join()
    assert got == list(range(300))
