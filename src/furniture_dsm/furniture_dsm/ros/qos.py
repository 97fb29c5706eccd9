"""QoS profiles of every furniture_dsm topic, in one place, by ROS 2 convention (every node uses these).

- Commands (``cmd_vel``): reliable, volatile, depth 10: what rclpy's and rclcpp's default profile
  gives ``create_publisher(Twist, "cmd_vel", 10)`` (teleop_twist_keyboard, Nav2's controllers), so
  a stock Twist publisher matches the simulator. Volatile: a late-joining subscriber never gets a
  command computed for an old state. (A lockstep command lost before the simulator matched is
  recovered: the simulator republishes a state nobody answered, and the agent answers it again.)
- Odometry: published reliable (lockstep must not lose a state), subscribed best effort, which
  matches reliable and best-effort publishers (many drivers publish sensor-like odometry best
  effort, as ``rclpy.qos.qos_profile_sensor_data``); on a reliable publisher the samples still
  arrive in order.
- Descriptions and footprints: reliable, transient local, depth 1 (latched, like
  robot_description): a late joiner gets the last one.
- Goals, clock, markers, diagnostics: reliable, volatile, depth 10 (the defaults).
- ``/tf``: reliable, volatile, depth 100 (tf2_ros' dynamic broadcaster QoS).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["LATCHED_QOS", "LATCHED_SUBSCRIPTION_QOS", "STATE_QOS", "ODOM_SUBSCRIPTION_QOS", "COMMAND_QOS",
           "CMD_SUBSCRIPTION_QOS", "OPERATOR_SUBSCRIPTION_QOS", "CLOCK_QOS",
           "TF_QOS", "DIAGNOSTICS_QOS", "DEFAULT_DEPTH", "WARD_DESCRIPTIONS_DEPTH",
           "WARD_DESCRIPTIONS_SUBSCRIPTION_QOS", "ward_descriptions_qos"]

#: rclpy's (and rclcpp's) default history depth, ``create_publisher(..., 10)``.
DEFAULT_DEPTH = 10


def _profile(depth: int, reliability: ReliabilityPolicy, durability: DurabilityPolicy) -> QoSProfile:
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=reliability, durability=durability)


#: Descriptions and footprints: the last one, for late joiners (like robot_description).
LATCHED_QOS = _profile(1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
#: Subscriptions of descriptions and footprints: latched too, with room for several publishers' last
#: samples (a keyless topic has one history for every writer: at depth 1 another node publishing on a
#: bed's description could overwrite the bed's own latched one before it is taken, and it is sent once).
LATCHED_SUBSCRIPTION_QOS = _profile(DEFAULT_DEPTH, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
#: Published odometry, goals, markers: reliable (lockstep must not lose a state), volatile.
STATE_QOS = _profile(DEFAULT_DEPTH, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
#: Odometry subscriptions: best effort, so that best-effort publishers (real drivers) match too.
ODOM_SUBSCRIPTION_QOS = _profile(DEFAULT_DEPTH, ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
#: Commands: the ROS default profile (reliable, volatile, depth 10), as teleop and Nav2 publish them.
COMMAND_QOS = _profile(DEFAULT_DEPTH, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
#: The simulator's cmd_vel subscriptions: the same; depth 10 keeps a command superseded before the
#: simulator took it (an overloaded machine) for the record.
CMD_SUBSCRIPTION_QOS = COMMAND_QOS
#: An agent's operator subscription (shared control): best effort, so that reliable and best-effort
#: operators (teleop_twist_keyboard, joystick drivers) both match.
OPERATOR_SUBSCRIPTION_QOS = ODOM_SUBSCRIPTION_QOS
#: /clock.
CLOCK_QOS = _profile(DEFAULT_DEPTH, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
#: /tf: as tf2_ros' TransformBroadcaster (DynamicBroadcasterQoS), so tf2 listeners and RViz match.
TF_QOS = _profile(100, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
#: /diagnostics: as diagnostic_updater publishes it.
DIAGNOSTICS_QOS = _profile(DEFAULT_DEPTH, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
#: /ward/descriptions holds every body's description in one history (a keyless topic): a reader's
#: depth must hold the burst of a ward joining at once (every writer's latched sample) and the
#: yield-hdsm republishing between two reads. 1024 descriptions: about 0.3 MB at most.
WARD_DESCRIPTIONS_DEPTH = 1024
WARD_DESCRIPTIONS_SUBSCRIPTION_QOS = _profile(WARD_DESCRIPTIONS_DEPTH, ReliabilityPolicy.RELIABLE,
                                              DurabilityPolicy.TRANSIENT_LOCAL)


def ward_descriptions_qos(bodies: int = 1) -> QoSProfile:
    """The profile of a writer on /ward/descriptions speaking for ``bodies`` bodies (an agent 1, the
    simulator those nobody controls): latched, depth ``bodies``, so that a late reader gets each one's last."""
    return _profile(max(1, int(bodies)), ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
