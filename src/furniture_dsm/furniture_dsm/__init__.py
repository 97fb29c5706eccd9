"""furniture_dsm: safe-HDSM obstacle avoidance for swarms of holonomic mobile furniture.

The pure modules (``geometry``, ``modulation``, ``controller``, ``params``) never import rclpy;
``agent_node`` is the thin ROS 2 adapter.
"""

__version__ = "0.1.0"
