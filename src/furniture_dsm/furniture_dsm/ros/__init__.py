"""The ROS 2 adapters: the agent node, message conversions at the edge, QoS, process plumbing.

Thin by design: every decision is made by :mod:`furniture_dsm.agent` and :mod:`furniture_dsm.law`.
"""
