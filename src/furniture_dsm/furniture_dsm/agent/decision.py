"""The agent's command: :func:`decide`, one call of :func:`furniture_dsm.law.compute_twists`.

The same call the in-process simulator makes, on the agent itself (:func:`own_bodies`) and its
neighbours (:class:`~furniture_dsm.agent.neighbours.PeerTable`), converted to the body frame and
guaranteed finite and within the limits (:class:`Decision`). Realtime, a late state is decided for
the moment the command takes effect (:func:`latency_compensated`, :func:`predict`) or, too late to
act on (:func:`too_late`), answered with zero (docs/latency.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..law import Bodies, Command, advance_poses, clip_twist, compute_twists, map_to_body_twist
from .config import NS_PER_S, AgentConfig
from .neighbours import PeerTable

__all__ = ["Decision", "own_bodies", "predict", "latency_compensated", "too_late", "decide"]


@dataclass(frozen=True)
class Decision:
    """A command: ``twist_body`` [vx, vy, omega] (body frame, finite, within limits) and the core's output."""

    twist_body: np.ndarray
    command: Command
    neighbours: tuple = field(default=())
    #: The state was too old to act on (``max_latency_s``): the command is zero, the law did not run.
    too_late: bool = False


def own_bodies(config: AgentConfig, pose, priority: Optional[float] = None) -> Bodies:
    """The agent itself as a one-body snapshot at ``pose`` (``priority``: default the configured one)."""
    return Bodies.from_shapes([config.footprint], np.asarray(pose, float).reshape(1, 3),
                                  priority=[config.priority if priority is None else priority],
                                  symmetric_rectangles=config.params.convergence.symmetric_rectangle_heading)


def predict(config: AgentConfig, obstacles: Bodies, obstacle_stamps_ns, stamp_ns: int, horizon_s: float) -> Bodies:
    """Latency compensation of the neighbours (docs/latency.md; not in the paper, which assumes no
    delay): every neighbour moved to ``stamp_ns + horizon_s``, the moment the command takes effect.

    Each moves with its last map-frame twist (:func:`~furniture_dsm.law.advance_poses`, the
    simulator's own step) from its own stamp (``obstacle_stamps_ns``, (m,) ns; a newer one is not
    moved back), every horizon bounded by ``config.max_latency_s``. Each neighbour's margin
    grows by ``latency_margin_speed_m_s`` times its horizon: a constant-twist prediction is first
    order, and a neighbour's own reaction in that time is unknown.
    """
    if len(obstacles) == 0:
        return obstacles
    h_max = config.max_latency_s
    target_ns = stamp_ns + min(max(float(horizon_s), 0.0), h_max) * NS_PER_S
    h = np.clip((target_ns - np.asarray(obstacle_stamps_ns, np.int64)) / NS_PER_S, 0.0, h_max)
    moved = advance_poses(obstacles.pose, obstacles.twist, h)
    return obstacles.replace(pose=moved, margin=obstacles.margin + config.latency_margin_speed_m_s * h)


def latency_compensated(config: AgentConfig, stamp_ns: Optional[int], horizon_s: float) -> bool:
    """:func:`decide` compensates a latency of ``horizon_s`` (s) for a state of ``stamp_ns``."""
    return (config.latency_compensation and not config.lockstep and stamp_ns is not None
            and config.latency_threshold_s < horizon_s <= config.max_latency_s)


def too_late(config: AgentConfig, horizon_s: float) -> bool:
    """Realtime: a state answered ``horizon_s`` after its stamp is too old to act on (:func:`decide` stops)."""
    return not config.lockstep and horizon_s > config.max_latency_s


def decide(config: AgentConfig, pose, goal, peers: PeerTable, own: Optional[Bodies] = None,
           stamp_ns: Optional[int] = None, horizon_s: float = 0.0, predicted_pose=None, walls=None) -> Decision:
    """The agent's command from its pose, goal and neighbours: one call of :func:`~furniture_dsm.law.compute_twists`.

    Parameters
    ----------
    pose, goal : (3,) [x, y, yaw], map frame. peers : the neighbours (complete ones are obstacles).
    own : the agent's one-body snapshot at ``pose`` (built if None).
    stamp_ns : the stamp of the own state answered: neighbours older than the table's
        ``stale_after_s`` are stale (see :class:`PeerTable`); None: none is.
    horizon_s : how long after ``stamp_ns`` the command takes effect (realtime: the own state's
        age). With ``config.latency_compensation``, ``stamp_ns`` and a horizon beyond
        ``latency_threshold_s`` (and up to ``max_latency_s``; beyond it the command is zero,
        ``too_late``), the agent decides at ``predicted_pose`` ((3,), where its commands
        took it meanwhile, :class:`CommandHistory`; None: ``pose``) among neighbours moved there
        too (:func:`predict`).
    walls : the static walls (:class:`~furniture_dsm.law.walls.PackedWalls` or Walls; None: none), as the
        simulator gives them to the law.
    """
    pose = np.asarray(pose, float)
    names, obstacles = peers.bodies(stamp_ns)
    if too_late(config, horizon_s):
        return Decision(twist_body=np.zeros(3), command=Command.neutral(np.zeros((1, 3))), neighbours=tuple(names),
                        too_late=True)
    if latency_compensated(config, stamp_ns, horizon_s):
        obstacles = predict(config, obstacles, peers.stamps_ns(names), stamp_ns, horizon_s)
        if predicted_pose is not None:
            pose = np.asarray(predicted_pose, float)
    agent = own_bodies(config, pose) if own is None else own.replace_state(pose=pose.reshape(1, 3))
    visible = np.ones((1, len(names)), bool)
    cmd = compute_twists(agent, np.asarray(goal, float).reshape(1, 3), obstacles, visible, config.params,
                         config.law, walls=walls)
    lim = config.params.limits
    body = map_to_body_twist(cmd.twist[0], pose[2])
    body = clip_twist(body, lim.max_linear_speed, lim.max_angular_speed)
    if not np.all(np.isfinite(body)):
        body = np.zeros(3)
    return Decision(twist_body=body, command=cmd, neighbours=tuple(names))
