"""One agent's logic without ROS: its configuration, its view of the neighbours, when it answers.

Pure (no rclpy): the ROS agent node (:mod:`furniture_dsm.ros.agent_node`) only wires topics to it.
One module per concept: ``config`` (parameters), ``neighbours`` (the neighbour table),
``responder`` (when it answers), ``progress`` (yield-hdsm's urgency), ``throttle`` (warnings),
``latency`` (how late a command takes effect), ``decision`` (the command), ``operator`` (shared
control), ``health``; ``core`` re-exports the names it held before the split.
"""

from .config import AGENT_PARAMETERS, DESCRIPTION_MIN_PERIOD_S, AgentConfig, agent_config
from .decision import Decision, decide, own_bodies
from .neighbours import Peer, PeerTable
from .progress import UrgencyTracker
from .responder import Responder
from .throttle import WarningThrottle

__all__ = ["AGENT_PARAMETERS", "DESCRIPTION_MIN_PERIOD_S", "AgentConfig", "Decision", "Peer", "PeerTable",
           "Responder", "UrgencyTracker", "WarningThrottle", "agent_config", "decide", "own_bodies"]
