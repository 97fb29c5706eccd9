"""furniture_dsm: safe-HDSM obstacle avoidance for swarms of holonomic mobile furniture.

Subpackages (docs/architecture.md):

- :mod:`furniture_dsm.law`: the control law, pure and compiled (never imports rclpy);
- :mod:`furniture_dsm.agent`: one agent's logic without ROS (configuration, neighbours, when to answer);
- :mod:`furniture_dsm.ros`: the ROS 2 adapters (agent node, message conversions, QoS).

``errors`` (the one error type for bad input) and ``spec`` (the one parameter specification) are
shared by all three.
"""

__version__ = "0.2.0"
