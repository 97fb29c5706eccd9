"""Urgency: an agent's priority rises while it makes no progress (the ``yield-hdsm`` law).

The paper's failure (Sec VIII): an agent far from its goal is blocked by neighbours that sit at
their goals and no longer react to it. Under ``yield-hdsm`` each agent watches its own progress
and, when it has not come closer to its goal for a while, raises the priority it publishes. Its
neighbours then treat it as more important, exactly as they treat a person (Sec III, Eq 7 and the
priority-aware safety module): they widen their critical region around it and are pushed out of
its way, then return to their goals. The blocked agent, in turn, modulates less around
lower-priority neighbours. Everything stays decentralised: each agent decides from its own
progress and from the priorities its neighbours publish.

The state is two numbers per agent, updated once per control step; these functions are pure,
so the in-process simulator and the ROS agent node share them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import UrgencyParams

__all__ = ["Progress", "initial_progress", "restart", "update_progress", "observe", "urgency_level",
           "effective_priority"]


@dataclass(frozen=True)
class Progress:
    """Per-agent progress state.

    Attributes
    ----------
    best_distance : (n,) m, the closest the agent has come to its (current) goal.
    stalled_s : (n,) s, the time without progress: grows with time, shrinks with progress (see update_progress).
    """

    best_distance: np.ndarray
    stalled_s: np.ndarray


def initial_progress(n: int) -> Progress:
    """State of ``n`` agents that have just received their goals."""
    return Progress(np.full(n, np.inf), np.zeros(n))


def restart(state: Progress, rows) -> Progress:
    """The state with agents ``rows`` (indices or a mask) restarted: they have just received new goals."""
    best, stalled = state.best_distance.copy(), state.stalled_s.copy()
    best[rows], stalled[rows] = np.inf, 0.0
    return Progress(best, stalled)


def update_progress(state: Progress, distance, converged, dt: float, params: UrgencyParams) -> Progress:
    """Advance the state by one control step of ``dt`` seconds.

    Parameters
    ----------
    distance : (n,) m, current centre-to-goal distance. converged : (n,) bool, at the goal.

    The stall time grows by ``dt`` and shrinks by the progress made (how much the best distance
    improved) over ``progress_speed``: an agent that comes closer to its goal at least that fast on
    average is never stalled, one that oscillates or creeps (new best distances now and then, but
    slower than that) is. An agent at its goal is never stalled. A new goal should restart with
    :func:`initial_progress`.
    """
    distance = np.asarray(distance, float)
    converged = np.asarray(converged, bool)
    improvement = np.maximum(state.best_distance - distance, 0.0)
    best = np.minimum(state.best_distance, distance)
    stalled = np.maximum(state.stalled_s + dt - improvement / params.progress_speed, 0.0)
    return Progress(best, np.where(converged, 0.0, stalled))


def observe(state: Progress, pose, goal, arrived, dt: float, params: UrgencyParams) -> Progress:
    """Count one state into the progress: :func:`update_progress` with the centre-to-goal distances.

    The one rule both adapters apply: the in-process simulator to every agent at once, the ROS agent
    (:class:`furniture_dsm.agent.progress.UrgencyTracker`) to itself over the states it answers.

    Parameters
    ----------
    pose, goal : (n, 3) map frame (m, m, rad). arrived : (n,) bool, at the goal
        (:func:`furniture_dsm.law.arrival.arrived`). dt : s since the previous state counted.
    """
    pose, goal = np.asarray(pose, float).reshape(-1, 3), np.asarray(goal, float).reshape(-1, 3)
    distance = np.hypot(pose[:, 0] - goal[:, 0], pose[:, 1] - goal[:, 1])
    return update_progress(state, distance, arrived, dt, params)


def urgency_level(state: Progress, params: UrgencyParams) -> np.ndarray:
    """(n,) urgency in [0, 1]: 0 until ``stall_delay_s`` without progress, then a linear ramp over ``ramp_s``."""
    return np.clip((state.stalled_s - params.stall_delay_s) / params.ramp_s, 0.0, 1.0)


def effective_priority(base_priority, state: Progress, params: UrgencyParams) -> np.ndarray:
    """(n,) priority an agent publishes: ``base * max_priority_factor ** urgency`` (geometric ramp)."""
    return np.asarray(base_priority, float) * params.max_priority_factor ** urgency_level(state, params)
