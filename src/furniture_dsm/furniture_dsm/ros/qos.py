"""QoS profiles of every furniture_dsm topic, in one place (the agent node and the simulator node).

- Descriptions and footprints: reliable, transient local, depth 1 (latched, like
  robot_description): a late joiner gets the last one.
- Odometry, goals, clock, markers, diagnostics: reliable, volatile.
- ``/tf``: reliable, volatile, depth 100 (tf2_ros' dynamic broadcaster QoS).
- Commands: reliable and transient local with depth 1 (a subscriber that matches just after a
  command was sent still receives it); the simulator reads them with a deeper history, so that a
  command superseded before it was taken is still recorded.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["LATCHED_QOS", "STATE_QOS", "COMMAND_QOS", "CMD_SUBSCRIPTION_QOS", "CLOCK_QOS", "TF_QOS",
           "DIAGNOSTICS_QOS"]

#: Descriptions and footprints: the last one, for late joiners (like robot_description).
LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Odometry and goals: reliable (lockstep must not lose a state), volatile.
STATE_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
#: Commands: reliable and transient local with depth 1, so that a subscriber that matches just
#: after a command was sent still receives it (lockstep would otherwise wait forever).
COMMAND_QOS = LATCHED_QOS
#: The simulator's cmd_vel subscriptions: COMMAND_QOS with a deeper reader history, so that a command
#: superseded by the next one before the simulator took it (an overloaded machine) is still recorded.
CMD_SUBSCRIPTION_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: /clock.
CLOCK_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
#: /tf: as tf2_ros' TransformBroadcaster (DynamicBroadcasterQoS), so tf2 listeners and RViz match.
TF_QOS = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)
#: /diagnostics: as diagnostic_updater publishes it.
DIAGNOSTICS_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
