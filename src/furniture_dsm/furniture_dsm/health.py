"""A node's health as ROS diagnostics report it, without ROS: a level, a message, key-values.

The levels are those of ``diagnostic_msgs/DiagnosticStatus``; :mod:`furniture_dsm.ros.diagnostics`
turns a :class:`HealthStatus` into one. The agents' health is :mod:`furniture_dsm.agent.health`,
the simulator's :mod:`furniture_sim.node.health`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

__all__ = ["OK", "WARN", "ERROR", "STALE", "LEVEL_NAMES", "HealthStatus", "worst", "summarize"]

#: diagnostic_msgs/DiagnosticStatus levels.
OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}


@dataclass(frozen=True)
class HealthStatus:
    """One component's health.

    Attributes
    ----------
    name : str
        What is reported on, e.g. ``/bed1/agent: health``.
    hardware_id : str
        The body it concerns (the agent's name; ``simulator`` for the simulator).
    level : int
        :data:`OK`, :data:`WARN`, :data:`ERROR` or :data:`STALE`.
    message : str
        One line: what is wrong first, or ``ok``.
    values : tuple of (key, value) str pairs
        The measurements, with units in the keys (``control_latency_max_ms``).
    """

    name: str
    hardware_id: str
    level: int
    message: str
    values: tuple[tuple[str, str], ...] = ()

    def value(self, key: str) -> str:
        """The value of ``key`` (KeyError if absent)."""
        return dict(self.values)[key]


def worst(levels: Iterable[int]) -> int:
    """The worst of some levels (:data:`OK` for none)."""
    return max(levels, default=OK)


def summarize(problems: list[tuple[int, str]]) -> tuple[int, str]:
    """``(level, message)`` of ``(level, text)`` problems: the worst level, the texts worst first."""
    if not problems:
        return OK, "ok"
    ordered = sorted(problems, key=lambda p: -p[0])
    return ordered[0][0], "; ".join(text for _, text in ordered)

