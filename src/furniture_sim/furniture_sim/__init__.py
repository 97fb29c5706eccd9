"""furniture_sim: scenarios, the in-process and ROS 2 kinematic simulators, evaluation and replay."""

__version__ = "0.2.0"
