"""One agent's logic without ROS: its configuration, its view of the neighbours, when it answers.

Pure (no rclpy): the ROS agent node (:mod:`furniture_dsm.ros.agent_node`) only wires topics to it.
"""

from .core import (AGENT_PARAMETERS, DESCRIPTION_MIN_PERIOD_S, AgentConfig, Decision, Peer, PeerTable, Responder,
                   UrgencyTracker, WarningThrottle, agent_config, decide, own_bodies)

__all__ = ["AGENT_PARAMETERS", "DESCRIPTION_MIN_PERIOD_S", "AgentConfig", "Decision", "Peer", "PeerTable",
           "Responder", "UrgencyTracker", "WarningThrottle", "agent_config", "decide", "own_bodies"]
