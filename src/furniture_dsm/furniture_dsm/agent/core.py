"""Compatibility: the names :mod:`furniture_dsm.agent.core` held before it was split by concept.

Import from the modules that hold them now; this one only re-exports them (the same objects), so
that older imports keep working:

- :mod:`furniture_dsm.agent.config`: :data:`AGENT_PARAMETERS`, :class:`AgentConfig`,
  :func:`agent_config`, :func:`scenario_defaults`, :data:`NAME_PATTERN_TEXT`,
  :data:`DESCRIPTION_MIN_PERIOD_S` (and ``SOURCE``, ``NS_PER_S``, ``_state_source``).
- :mod:`furniture_dsm.agent.neighbours`: the neighbour table, :class:`Peer`, :class:`PeerTable`.
- :mod:`furniture_dsm.agent.responder`: when the agent answers, :class:`Responder`.
- :mod:`furniture_dsm.agent.progress`: yield-hdsm's progress watch, :class:`UrgencyTracker`.
- :mod:`furniture_dsm.agent.throttle`: :class:`WarningThrottle`.
- :mod:`furniture_dsm.agent.latency`: :class:`LatencyClock`, :class:`CommandHistory`.
- :mod:`furniture_dsm.agent.decision`: the command, :class:`Decision`, :func:`own_bodies`,
  :func:`predict`, :func:`latency_compensated`, :func:`too_late`, :func:`decide`.

Replacing a name here (a monkeypatch) does not reach the code that uses it: patch it where it
is defined.
"""

from __future__ import annotations

from .config import (AGENT_PARAMETERS, DESCRIPTION_MIN_PERIOD_S, NAME_PATTERN_TEXT, NS_PER_S, SOURCE,  # noqa: F401
                     _SPECS, AgentConfig, _shape_dimensions, _state_source, _value, agent_config, scenario_defaults)
from .decision import Decision, decide, latency_compensated, own_bodies, predict, too_late  # noqa: F401
from .latency import CommandHistory, LatencyClock
from .neighbours import Peer, PeerTable
from .progress import UrgencyTracker
from .responder import Responder
from .throttle import WarningThrottle

__all__ = [
    "AGENT_PARAMETERS",
    "AgentConfig",
    "agent_config",
    "scenario_defaults",
    "Peer",
    "PeerTable",
    "Responder",
    "UrgencyTracker",
    "WarningThrottle",
    "DESCRIPTION_MIN_PERIOD_S",
    "Decision",
    "LatencyClock",
    "CommandHistory",
    "decide",
    "predict",
    "latency_compensated",
    "too_late",
    "NAME_PATTERN_TEXT",
]
