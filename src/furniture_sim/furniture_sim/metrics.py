"""Metrics of a recorded run (Sec VII-A): convergence, relative distance (Eq 17), collisions, clearance.

All computed from a :class:`~furniture_sim.simulator.Trajectory` after the fact, so the in-process
simulator, the evaluation and a replayed ROS bag are measured by the same code. The loops over
steps, pairs and control points are compiled (:mod:`furniture_sim.metric_kernels`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from furniture_dsm.law import Bodies, Params
from furniture_dsm.law.arrival import arrived
from furniture_dsm.law.walls import pack_walls

from .metric_kernels import clearance_series, gamma_series, run_extremes, wall_extremes
from .simulator import Trajectory

__all__ = ["RunMetrics", "compute_metrics", "pair_clearance", "control_point_gamma", "snapshot_gamma", "GammaProbe",
           "point_inputs", "inside_margin"]


@dataclass(frozen=True)
class RunMetrics:
    """Metrics of one run.

    Attributes
    ----------
    converged : every controlled agent ends within tolerance of its goal.
    agent_converged : (N,) bool at the last step (uncontrolled agents: True).
    convergence_step : (N,) int, first step from which the agent stays converged (-1: never).
    path_length : (N,) m, centre path length until the agent's convergence (or the end; a body
        nobody controls: the whole run).
    straight_distance : (N,) m, start-to-goal distance.
    relative_distance : float, Eq 17 over controlled agents with a straight distance above the
        position tolerance (NaN if none).
    virtual_collision : a control point inside another agent's margin (Gamma < 1) at any step.
    virtual_collision_steps : number of steps with at least one.
    overlap : true footprints intersect at any step (from the geometry, independently of Gamma), or a
        controlled agent's footprint touches a wall (``wall_clearance <= 0``).
    min_clearance : m, smallest distance between true footprints over all pairs and steps
        (negative: penetration depth); inf with one agent.
    agent_min_clearance : (N,) m, each agent's smallest clearance to any other.
    min_gamma : smallest Gamma of any agent at any other agent's control point.
    wall_clearance : m, smallest distance from a controlled agent's true footprint to a wall's true
        surface over the run (<= 0: contact; inf without walls). Uncontrolled bodies are left out (a table
        may stand against a wall): their distances are in ``agent_wall_clearance``.
    agent_wall_clearance : (N,) m, each body's smallest distance to a wall's surface.
    wall_min_gamma : smallest Gamma of a wall (inflated by its margin) at a controlled agent's control
        point (< 1: inside a wall's margin; inf without walls).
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
    wall_clearance: float
    agent_wall_clearance: np.ndarray
    wall_min_gamma: float


def pair_clearance(traj: Trajectory) -> np.ndarray:
    """(T, N, N) distance between true footprints at every step (inf on the diagonal), m."""
    t, n = traj.pose.shape[:2]
    out = np.full((t, n, n), np.inf)
    if n < 2:
        return out
    b = traj.bodies()
    clearance_series(np.ascontiguousarray(traj.pose, float), np.ascontiguousarray(b.half_extents),
                     np.ascontiguousarray(b.body_rounding), out)
    return out


def control_point_gamma(traj: Trajectory) -> np.ndarray:
    """(T, N, N) smallest Gamma of agent j (its margin) at agent i's control points (inf on the diagonal)."""
    return snapshot_gamma(traj.pose, traj.bodies())


def snapshot_gamma(pose, bodies: Bodies) -> np.ndarray:
    """(T, N, N) as :func:`control_point_gamma`, for bodies ``bodies`` (their footprints and control
    points; the poses are ``pose`` (T, N, 3) or (N, 3), the leading axis then dropped)."""
    pose = np.asarray(pose, float)
    single = pose.ndim == 2
    pose = np.ascontiguousarray(pose[None] if single else pose)
    t, n = pose.shape[:2]
    out = np.full((t, n, n), np.inf)
    if n >= 2:
        gamma_series(pose, *point_inputs(bodies), out)
    return out[0] if single else out


class GammaProbe:
    """The smallest Gamma of any agent's margin at any other agent's control point, one snapshot at a
    time: for simulators that check every step (ORCA's), with the kernel inputs prepared once.

    Parameters
    ----------
    bodies : the agents (their footprints, margins and control points; poses are given per call).
    """

    def __init__(self, bodies: Bodies):
        self._inputs = point_inputs(bodies)
        self._out = np.empty((1, len(bodies), len(bodies)))

    def __call__(self, pose) -> float:
        """Smallest Gamma at poses ``pose`` (N, 3); inf with one agent."""
        if self._out.shape[1] < 2:
            return float("inf")
        gamma_series(np.ascontiguousarray(pose, float)[None], *self._inputs, self._out)
        return float(self._out.min())


def point_inputs(bodies: Bodies) -> tuple:
    """The control points (N, K, 2, real ones first), their counts (N,), kernel ids (N,) and inflated
    kernel parameters (N, 3) of ``bodies``, as the compiled kernels take them."""
    valid = bodies.point_valid
    order = np.argsort(~valid, axis=1, kind="stable")  # real points first, whatever the padding
    cps = np.where(valid[..., None], bodies.control_points, 0.0)
    cps = np.ascontiguousarray(np.take_along_axis(cps, order[..., None], axis=1))
    params = bodies.shape_params.copy()
    params[:, 2] += bodies.margin  # the inflated footprints
    return cps, valid.sum(axis=1).astype(np.int64), np.ascontiguousarray(bodies.kernel, np.int64), params


def compute_metrics(traj: Trajectory, params: Params) -> RunMetrics:
    """All metrics of one trajectory (see :class:`RunMetrics`)."""
    n = traj.n_agents
    c = params.convergence
    b = traj.bodies(params)
    sym = b.symmetric
    at_goal = arrived(traj.pose, traj.goal[None], sym[None], c)  # (T, N)
    at_goal |= ~traj.controlled[None]
    agent_converged = at_goal[-1]
    # first step from which the agent stays at its goal
    stays = np.flip(np.logical_and.accumulate(np.flip(at_goal, 0), axis=0), 0)
    conv_step = np.where(stays.any(0), stays.argmax(0), -1)
    steps = np.linalg.norm(np.diff(traj.pose[..., :2], axis=0), axis=-1)  # (T-1, N)
    # a body nobody controls has no goal to reach: its whole path counts (a scripted person walks on)
    upto = np.where(traj.controlled & (conv_step >= 0), conv_step, len(traj.t) - 1)
    mask = np.arange(steps.shape[0])[:, None] < upto[None]
    path = (steps * mask).sum(0)
    straight = np.hypot(traj.pose[0, :, 0] - traj.goal[:, 0], traj.pose[0, :, 1] - traj.goal[:, 1])
    moving = traj.controlled & (straight > c.position_tolerance)
    rel = float(np.mean(path[moving] / straight[moving])) if moving.any() else float("nan")
    agent_clear = np.full(n, np.inf)
    vc = np.zeros(len(traj.t), bool)
    min_gamma = float("inf")
    if n > 1:
        radius = np.hypot(b.half_extents[:, 0], b.half_extents[:, 1]) + b.body_rounding
        min_gamma = float(run_extremes(np.ascontiguousarray(traj.pose, float), np.ascontiguousarray(b.half_extents),
                                       np.ascontiguousarray(b.body_rounding), radius, *point_inputs(b),
                                       radius + b.margin, agent_clear, vc))
    min_clear = float(agent_clear.min())
    wall_clear, agent_wall_clear, wall_gamma = _wall_metrics(traj, b)
    return RunMetrics(
        converged=bool(agent_converged.all()),
        agent_converged=agent_converged,
        convergence_step=conv_step,
        path_length=path,
        straight_distance=straight,
        relative_distance=rel,
        virtual_collision=bool(vc.any()),
        virtual_collision_steps=int(vc.sum()),
        overlap=bool(min_clear < 0.0 or wall_clear <= 0.0),
        min_clearance=min_clear,
        agent_min_clearance=agent_clear,
        min_gamma=min_gamma,
        wall_clearance=wall_clear,
        agent_wall_clearance=agent_wall_clear,
        wall_min_gamma=wall_gamma,
    )


def _wall_metrics(traj: Trajectory, bodies: Bodies) -> tuple:
    """``(wall_clearance, agent_wall_clearance (N,), wall_min_gamma)`` of :class:`RunMetrics`."""
    n = traj.n_agents
    clear = np.full(n, np.inf)
    gamma = np.full(n, np.inf)
    if traj.walls:
        packed = pack_walls(traj.walls)
        cps, n_points, _, _ = point_inputs(bodies)
        wall_extremes(np.ascontiguousarray(traj.pose, float), np.ascontiguousarray(bodies.half_extents),
                      np.ascontiguousarray(bodies.body_rounding), cps, n_points, packed.segments, packed.start,
                      clear, gamma)
    controlled = np.asarray(traj.controlled, bool)
    wall_clear = float(clear[controlled].min()) if controlled.any() else float("inf")
    wall_gamma = float(gamma[controlled].min()) if controlled.any() else float("inf")
    return wall_clear, clear, wall_gamma


def inside_margin(traj: Trajectory, params: Params) -> str:
    """Where the scene itself has a control point inside another agent's margin (Gamma < 1):
    ``"start"``, ``"goal"``, ``"start+goal"`` or ``""``.

    A property of the scene, not of the law: no law avoids a virtual collision it starts in, and
    none converges without one to goals set inside each other's margins. The ``paper`` family
    draws such scenes as the authors' generator does (about 1 in 400); the campaign reports them.
    """
    probe = GammaProbe(traj.bodies(params))
    where = [name for name, pose in (("start", traj.pose[0]), ("goal", traj.goal)) if probe(pose) < 1.0]
    return "+".join(where)

