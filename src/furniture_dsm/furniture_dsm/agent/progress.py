"""yield-hdsm's watch of the agent's own progress: :class:`UrgencyTracker`.

It gives the priority the agent uses and publishes, from the law's urgency rule
(:mod:`furniture_dsm.law.urgency`, which this module applies to one agent over its answered states).
"""

from __future__ import annotations

from typing import Optional

from ..law import Params
from ..law.arrival import arrived_kernel
from ..law.urgency import effective_priority, initial_progress, observe
from .config import NS_PER_S

__all__ = ["UrgencyTracker"]


class UrgencyTracker:
    """yield-hdsm's watch of the agent's own progress (:mod:`furniture_dsm.law.urgency`), for one agent.

    The priority used (and published) when answering state k is ``effective_priority(base, P_k)``,
    where ``P_k`` is the progress state after updating with the goal distances of the states
    answered before k (the in-process simulator's rule); :meth:`update` is called with state k
    after answering it. ``dt`` of an update is the stamp difference to the previous one (0 for the
    first), so skipped states (realtime) count with their time. A new goal resets the state.
    Disabled (another law): the priority stays ``base``.
    """

    def __init__(self, base_priority: float, params: Params, symmetric: bool, enabled: bool):
        self.base = float(base_priority)
        self.params = params
        self.symmetric = bool(symmetric)
        self.enabled = bool(enabled)
        self.reset()

    def reset(self) -> None:
        """A new goal: no progress measured yet."""
        self.state = initial_progress(1)
        self._last_stamp_ns: Optional[int] = None
        self._priority = self._effective()

    @property
    def priority(self) -> float:
        """The effective priority from the current state (computed when the state changes: every
        answer asks for it)."""
        return self._priority

    def _effective(self) -> float:
        if not self.enabled:
            return self.base
        return float(effective_priority([self.base], self.state, self.params.urgency)[0])

    def converged(self, pose, goal) -> bool:
        """At the goal (:func:`furniture_dsm.law.arrival.arrived_kernel`, as everywhere)."""
        c = self.params.convergence
        return bool(arrived_kernel(float(pose[0]), float(pose[1]), float(pose[2]), float(goal[0]), float(goal[1]),
                                   float(goal[2]), bool(self.symmetric), c.position_tolerance, c.yaw_tolerance,
                                   False))

    def update(self, stamp_ns: int, pose, goal) -> None:
        """Count state ``stamp_ns`` (pose, goal: (3,) map) into the progress."""
        if not self.enabled:
            return
        dt = 0.0 if self._last_stamp_ns is None else max(0.0, (stamp_ns - self._last_stamp_ns) / NS_PER_S)
        self._last_stamp_ns = int(stamp_ns)
        self.state = observe(self.state, pose, goal, [self.converged(pose, goal)], dt, self.params.urgency)
        self._priority = self._effective()
