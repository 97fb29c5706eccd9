"""Metrics of a recorded run (Sec VII-A): convergence, relative distance (Eq 17), collisions, clearance.

All computed from a :class:`~furniture_sim.simulator.Trajectory` after the fact, vectorised over
time and agent pairs, so the in-process simulator, the evaluation and a replayed ROS bag are
measured by the same code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from furniture_dsm.law import Params, footprint_distance, heading_error, obstacle_field, points_to_map

from .simulator import Trajectory

__all__ = ["RunMetrics", "compute_metrics", "pair_clearance", "control_point_gamma"]


@dataclass(frozen=True)
class RunMetrics:
    """Metrics of one run.

    Attributes
    ----------
    converged : every controlled agent ends within tolerance of its goal.
    agent_converged : (N,) bool at the last step (uncontrolled agents: True).
    convergence_step : (N,) int, first step from which the agent stays converged (-1: never).
    path_length : (N,) m, centre path length until the agent's convergence (or the end).
    straight_distance : (N,) m, start-to-goal distance.
    relative_distance : float, Eq 17 over controlled agents with a straight distance above the
        position tolerance (NaN if none).
    virtual_collision : a control point inside another agent's margin (Gamma < 1) at any step.
    virtual_collision_steps : number of steps with at least one.
    overlap : true footprints intersect at any step (from the geometry, independently of Gamma).
    min_clearance : m, smallest distance between true footprints over all pairs and steps
        (negative: penetration depth); inf with one agent.
    agent_min_clearance : (N,) m, each agent's smallest clearance to any other.
    min_gamma : smallest Gamma of any agent at any other agent's control point.
    """

    converged: bool
    agent_converged: np.ndarray
    convergence_step: np.ndarray
    path_length: np.ndarray
    straight_distance: np.ndarray
    relative_distance: float
    virtual_collision: bool
    virtual_collision_steps: int
    overlap: bool
    min_clearance: float
    agent_min_clearance: np.ndarray
    min_gamma: float


def pair_clearance(traj: Trajectory) -> np.ndarray:
    """(T, N, N) distance between true footprints at every step (inf on the diagonal)."""
    t, n = traj.pose.shape[:2]
    out = np.full((t, n, n), np.inf)
    if n < 2:
        return out
    i, j = np.triu_indices(n, 1)
    b = traj.bodies()
    he, rr = b.half_extents, b.body_rounding
    pa = traj.pose[:, i].reshape(-1, 3)
    pb = traj.pose[:, j].reshape(-1, 3)
    q = len(i)
    d = footprint_distance(pa, np.tile(he[i], (t, 1)), np.tile(rr[i], t), pb, np.tile(he[j], (t, 1)),
                           np.tile(rr[j], t)).reshape(t, q)
    out[:, i, j] = d
    out[:, j, i] = d
    return out


def control_point_gamma(traj: Trajectory) -> np.ndarray:
    """(T, N, N) smallest Gamma of agent j (its margin) at agent i's control points (inf on the diagonal)."""
    t, n = traj.pose.shape[:2]
    out = np.full((t, n, n), np.inf)
    if n < 2:
        return out
    b = traj.bodies()
    params = b.shape_params.copy()
    params[:, 2] += b.margin  # the inflated footprints
    valid = b.point_valid  # (N, K)
    cps = np.where(valid[..., None], b.control_points, 0.0)
    cp_map = points_to_map(traj.pose.reshape(-1, 3), np.tile(cps, (t, 1, 1))).reshape(t, n, -1, 2)
    for j in range(n):  # one obstacle at a time keeps memory at O(T N K)
        f = obstacle_field(cp_map, traj.pose[:, None, None, j:j + 1, :2], traj.pose[:, None, None, j:j + 1, 2],
                           params[j:j + 1], b.kernel[j:j + 1])
        g = np.where(valid[None], f.gamma[..., 0], np.inf).min(axis=-1)  # (T, N)
        g[:, j] = np.inf
        out[:, :, j] = g
    return out


def compute_metrics(traj: Trajectory, params: Params) -> RunMetrics:
    """All metrics of one trajectory (see :class:`RunMetrics`)."""
    n = traj.n_agents
    c = params.convergence
    sym = traj.bodies(params).symmetric
    dist = np.hypot(traj.pose[..., 0] - traj.goal[:, 0], traj.pose[..., 1] - traj.goal[:, 1])  # (T, N)
    yaw_err = np.abs(heading_error(traj.pose[..., 2], traj.goal[None, :, 2], sym[None]))
    at_goal = (dist <= c.position_tolerance) & (yaw_err <= c.yaw_tolerance)
    at_goal |= ~traj.controlled[None]
    agent_converged = at_goal[-1]
    # first step from which the agent stays at its goal
    stays = np.flip(np.logical_and.accumulate(np.flip(at_goal, 0), axis=0), 0)
    conv_step = np.where(stays.any(0), stays.argmax(0), -1)
    steps = np.linalg.norm(np.diff(traj.pose[..., :2], axis=0), axis=-1)  # (T-1, N)
    upto = np.where(conv_step >= 0, conv_step, len(traj.t) - 1)
    mask = np.arange(steps.shape[0])[:, None] < upto[None]
    path = (steps * mask).sum(0)
    straight = np.hypot(traj.pose[0, :, 0] - traj.goal[:, 0], traj.pose[0, :, 1] - traj.goal[:, 1])
    moving = traj.controlled & (straight > c.position_tolerance)
    rel = float(np.mean(path[moving] / straight[moving])) if moving.any() else float("nan")
    gam = control_point_gamma(traj)
    vc = (gam < 1.0).any(axis=(1, 2))
    clear = pair_clearance(traj)
    agent_clear = clear.min(axis=(0, 2)) if n > 1 else np.full(n, np.inf)
    min_clear = float(clear.min()) if n > 1 else float("inf")
    return RunMetrics(
        converged=bool(agent_converged.all()),
        agent_converged=agent_converged,
        convergence_step=conv_step,
        path_length=path,
        straight_distance=straight,
        relative_distance=rel,
        virtual_collision=bool(vc.any()),
        virtual_collision_steps=int(vc.sum()),
        overlap=bool(min_clear < 0.0),
        min_clearance=min_clear,
        agent_min_clearance=agent_clear,
        min_gamma=float(gam.min()) if n > 1 else float("inf"),
    )
