"""Outside ROS 2 nodes for the tests: plain rclpy, stock QoS, no furniture_dsm code (as a new user's or an
intruder's node would be). Run as a process of its own:

    python tests/outside_node.py twist --node teleop --topic /bed1/cmd_vel --vx 0.5 --hz 20 --seconds 30
    python tests/outside_node.py ghost --name ghost --x 20 --y 20 --seconds 30
    python tests/outside_node.py description --name bed2 --priority 1000 --seconds 30    # a spoofed one
    python tests/outside_node.py description --name bed2 --pad-bytes 600000 --seconds 30  # a huge one
    python tests/outside_node.py odom --node odom_spoofer --name bed2 --x 50 --y 50 --hz 20   # spoofed odometry
    python tests/outside_node.py ward --node ward_spoofer --name bed2 --x 50 --y 50 --hz 20   # a spoofed ward state

Every publisher has rclpy's default QoS (reliable, volatile, depth 10) except descriptions and
footprints, which are latched (transient local, depth 1) as the description topics are (a description
goes out on /<name>/description and on /ward/descriptions, as an agent's does). It prints
``ready`` once its publishers have been created, and publishes until ``--seconds`` have passed.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import rclpy
from furniture_msgs.msg import AgentDescription, WardState
from geometry_msgs.msg import Point, Point32, PolygonStamped, Twist
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _description(name: str, radius: float, priority: float, pad: int) -> AgentDescription:
    msg = AgentDescription()
    msg.header.frame_id = f"{name}/base_link"
    msg.protocol_version = AgentDescription.PROTOCOL_VERSION
    msg.shape = "circle"
    msg.dimension_names = ["radius"]
    msg.dimensions = [radius]
    msg.margin = 0.5
    msg.control_points = [Point()]
    msg.priority = priority
    msg.algorithm = "x" * pad  # padding: a huge message
    return msg


def main(argv=None) -> int:
    try:
        return _run(argv)
    except (KeyboardInterrupt, RuntimeError):  # stopped: SIGINT/SIGTERM shut rclpy's context down (RCLError)
        return 0


def _run(argv) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("kind", choices=("twist", "ghost", "description", "odom", "ward"))
    p.add_argument("--node", default="outsider")
    p.add_argument("--topic", default="/bed1/cmd_vel")
    p.add_argument("--name", default="ghost")
    p.add_argument("--vx", type=float, default=5.0)
    p.add_argument("--hz", type=float, default=100.0)
    p.add_argument("--x", type=float, default=20.0)
    p.add_argument("--y", type=float, default=20.0)
    p.add_argument("--priority", type=float, default=1.0)
    p.add_argument("--pad-bytes", type=int, default=0)
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--as-agent", action="store_true",
                   help="description: be node /<name>/agent announcing a cmd_vel publisher of its own (verified)")
    args = p.parse_args(argv)
    rclpy.init()
    node = rclpy.create_node("agent", namespace=f"/{args.name}") if args.as_agent else rclpy.create_node(args.node)
    end = time.monotonic() + args.seconds
    if args.kind == "odom":  # another node's odometry of an existing body
        return _publish_odometry(node, args.name, args.x, args.y, args.hz, end)
    if args.kind == "ward":  # another node's ward state: the body --name at (x, y), and a phantom "wall" body
        return _publish_ward(node, args.name, args.x, args.y, args.hz, end)
    if args.kind == "twist":
        pub = node.create_publisher(Twist, args.topic, 10)  # the stock default profile
        msg = Twist()
        msg.linear.x = args.vx
        print("ready", flush=True)
        while time.monotonic() < end:
            pub.publish(msg)
            time.sleep(1.0 / args.hz)
        return 0
    # on the body's own topic and on the shared one the agents read (as an agent publishes its own)
    descs = [node.create_publisher(AgentDescription, topic, LATCHED)
             for topic in (f"/{args.name}/description", "/ward/descriptions")]
    description = _description(args.name, 0.3, args.priority, args.pad_bytes)
    if args.as_agent:
        from furniture_dsm.ros.identity import publisher_gid

        description.cmd_vel_publisher_gid = publisher_gid(node.create_publisher(Twist, f"/{args.name}/cmd_vel", 10))
    for desc in descs:
        desc.publish(description)
    if args.kind == "description":  # again and again, at --hz
        print("ready", flush=True)
        while time.monotonic() < end:
            time.sleep(1.0 / args.hz)
            for desc in descs:
                desc.publish(description)
        return 0
    footprint = node.create_publisher(PolygonStamped, f"/{args.name}/footprint", LATCHED)
    poly = PolygonStamped()
    poly.header.frame_id = f"{args.name}/base_link"
    poly.polygon.points = [Point32(x=0.3 * math.cos(a / 8 * math.pi), y=0.3 * math.sin(a / 8 * math.pi))
                           for a in range(16)]
    footprint.publish(poly)
    return _publish_odometry(node, args.name, args.x, args.y, 20.0, end)


def _publish_odometry(node, name: str, x: float, y: float, hz: float, end: float) -> int:
    """``/<name>/odom`` at (x, y), stamped from 0 by the wall clock, at ``hz`` until ``end`` (monotonic s)."""
    odom = node.create_publisher(Odometry, f"/{name}/odom", 10)
    msg = Odometry()
    msg.header.frame_id = "map"
    msg.child_frame_id = f"{name}/base_link"
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    msg.pose.pose.orientation.w = 1.0
    print("ready", flush=True)
    start = time.monotonic()
    while time.monotonic() < end:
        t = time.monotonic() - start
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int((t % 1.0) * 1e9)
        odom.publish(msg)
        time.sleep(1.0 / hz)
    return 0


def _publish_ward(node, name: str, x: float, y: float, hz: float, end: float) -> int:
    """``/ward/state`` holding ``name`` at (x, y), at rest, stamped by the wall clock from 0, at ``hz``."""
    pub = node.create_publisher(WardState, "/ward/state", 10)
    msg = WardState()
    msg.header.frame_id = "map"
    msg.names = [name]
    msg.x, msg.y, msg.yaw, msg.vx, msg.vy, msg.omega = [x], [y], [0.0], [0.0], [0.0], [0.0]
    print("ready", flush=True)
    start = time.monotonic()
    while time.monotonic() < end:
        t = time.monotonic() - start
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int((t % 1.0) * 1e9)
        msg.stamps_ns = [int(t * 1e9)]
        msg.tick += 1
        pub.publish(msg)
        time.sleep(1.0 / hz)
    return 0


if __name__ == "__main__":
    sys.exit(main())
