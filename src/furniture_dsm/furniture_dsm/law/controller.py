"""The control law composed from its kernels: one implementation for every caller.

The ROS agent node (one agent, its neighbours as obstacles), the in-process simulator and the
evaluation (the whole swarm at once) all call :func:`compute_twists`, which runs the compiled
:func:`agent_twist` for each agent. That function only composes the per-equation kernels of
:mod:`~furniture_dsm.law.modulation` (Eq 2-5, 7), :mod:`~furniture_dsm.law.kinematics` (Eq 1, 6,
9-12) and :mod:`~furniture_dsm.law.safety` (Eq 13-16, stops), in the stages that the law's
:class:`~furniture_dsm.law.laws.Law` selects; it decides only from one frozen snapshot of what
the agent observes (its own pose and goal, its neighbours' pose, velocity, footprint, priority)
and the static walls of the map, if any (:mod:`~furniture_dsm.law.walls`, :func:`with_walls`).

Frames and units: map frame, metres, radians, yaw counter-clockwise (REP 103). A twist is
``[vx, vy, omega]`` in the map frame (m/s, m/s, rad/s).
"""

from __future__ import annotations

import math

import numpy as np

from .bodies import Bodies, Command
from .jit import njit
from .kinematics import clip_kernel, speed_scale
from .laws import STOP_EMERGENCY, STOP_ONE_SIDED, law_of
from .layout import (GAMMA_STOP, ITERATIONS, PA, PACKED_PARAMS, PB, PC, PRIORITY, VMAX, WEIGHT_EPS, WMAX, X, Y, YAW,
                     pack_params)
from .params import Params
from .perception import in_range
from .safety import one_sided_stop
from .stages import (control_points, initial_velocities, modulated_fit, neighbour_fields, point_weights,
                     safety_stage, stop_constraints, visible_neighbours, with_walls)
from .route import route_aims
from .walls import PackedWalls, pack_walls

__all__ = ["compute_twists", "agent_twist", "with_walls", "pack_params", "PACKED_PARAMS", "warm_up"]


@njit
def agent_twist(me, goal, aim, obstacles, visible, segments, wall_start, prm, initial, drag, safety, stop_rule,
                centre_moving_frame, out):
    """The command of one agent (Sec II-VI): writes ``out[:3] = (vx, vy, omega)`` (map frame), composing
    the stages above in the order the paper gives them.

    Parameters
    ----------
    me : (F,) the agent's packed row (Bodies.packed). goal : (3,) [x, y, yaw], map. aim : (2,) the
        attractor's point (the goal's position, or a route's point past walls: law.route).
    obstacles : (M, F') packed rows of everything it may see; ``visible`` (M,) bool.
    segments, wall_start : the static walls (:class:`~furniture_dsm.law.walls.PackedWalls`; no rows: none).
    prm : :func:`pack_params`. initial, drag, safety, stop_rule, centre_moving_frame : the law's stages (Law.flags).

    Returns ``(emergency_stop, safety_active, min_gamma, bad_input)``; with bad input the command is
    zero and ``min_gamma`` NaN (unknown).
    """
    c, s = math.cos(me[YAW]), math.sin(me[YAW])
    vmax = prm[VMAX]
    arm, body_pts, k = control_points(me, c, s)
    n_pts = 1 + k
    idx, bad = visible_neighbours(obstacles, visible, prm)
    if bad:
        out[0] = out[1] = out[2] = 0.0
        return True, False, np.nan, True
    fields = with_walls(neighbour_fields(me[X], me[Y], arm, n_pts, me[PRIORITY], obstacles, idx), me[X], me[Y], arm,
                        n_pts, segments, wall_start)
    gamma, normal = fields[0], fields[1]
    weights, min_gamma = point_weights(gamma, n_pts, k, prm[WEIGHT_EPS])
    u, omega0 = initial_velocities(me, goal, aim, arm, body_pts, k, fields, prm, initial, drag,
                                   centre_moving_frame)
    vx, vy, omega = modulated_fit(u, arm, k, weights, omega0, fields, prm)
    active = False
    stop = False
    if safety:
        dvx, dvy, dw, active = safety_stage(me, goal, obstacles, idx, gamma, normal, arm, weights, n_pts, prm)
        vx += dvx
        vy += dvy
        omega += dw
    if stop_rule != 0:
        stop = stop_rule == STOP_EMERGENCY and min_gamma <= prm[GAMMA_STOP]  # Sec VI as printed
        rows, n_rows = stop_constraints(me, obstacles, idx, gamma, normal, arm, k, c, s, stop_rule, prm)
        if n_rows > 0:
            reach = math.hypot(me[PA], me[PB]) + me[PC]
            vx, vy, omega, stopped = one_sided_stop(vx, vy, omega, rows, n_rows, int(prm[ITERATIONS]), reach,
                                                    stop_rule == STOP_ONE_SIDED)
            stop = stop or stopped
            # the limits by one common factor: clipping omega alone would undo the projection
            s_lim = min(speed_scale(math.hypot(vx, vy), vmax), speed_scale(abs(omega), prm[WMAX]))
            vx, vy, omega = vx * s_lim, vy * s_lim, omega * s_lim
    vx, vy, omega = clip_kernel(vx, vy, omega, vmax, prm[WMAX])
    if stop or not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(omega)):
        vx = vy = omega = 0.0
    out[0] = vx
    out[1] = vy
    out[2] = omega
    return stop, active, min_gamma, False


@njit
def _swarm(agents, goals, aims, obstacles, visible, segments, wall_start, prm, initial, drag, safety, stop_rule,
           centre_moving_frame, twist, stop, active, min_gamma, bad):
    for i in range(agents.shape[0]):
        stop[i], active[i], min_gamma[i], bad[i] = agent_twist(agents[i], goals[i], aims[i], obstacles, visible[i],
                                                               segments, wall_start, prm, initial, drag, safety,
                                                               stop_rule, centre_moving_frame, twist[i])


_PACKED: dict = {}


def _packed_params(params: Params) -> np.ndarray:
    """pack_params, cached per Params object (frozen, so its numbers never change)."""
    entry = _PACKED.get(id(params))
    if entry is None or entry[0] is not params:
        if len(_PACKED) > 64:
            _PACKED.clear()
        entry = (params, pack_params(params))
        _PACKED[id(params)] = entry
    return entry[1]


def compute_twists(agents: Bodies, goals, obstacles: Bodies, visible, params: Params,
                   law=None, walls=None) -> Command:
    """Velocity commands of ``n`` agents from one snapshot (Sec II-VI).

    Parameters
    ----------
    agents : Bodies (n): the agents to command (their own pose, footprint, priority).
    goals : (n, 3) goal poses [x, y, yaw] (m, m, rad), map frame.
    obstacles : Bodies (m): everything the agents may see (the swarm, or one agent's neighbours).
    visible : (n, m) bool: obstacle j is a neighbour of agent i (False for the agent itself); with
        ``params.perception.range_m`` > 0, only those whose centre is within that range too
        (:func:`~furniture_dsm.law.perception.in_range`, not in the paper).
    params : Params. law : a law's name in :data:`~furniture_dsm.law.laws.LAWS` or a
        :class:`~furniture_dsm.law.laws.Law` (default ``params.law``).
    walls : static walls every agent avoids (:class:`~furniture_dsm.law.walls.Wall` objects or
        :class:`~furniture_dsm.law.walls.PackedWalls`, packed once by a caller that steps); None or
        empty: none, and the commands are those of the law without walls, bit for bit. With walls, an
        agent whose goal is behind one heads for its route's next point (``params.routing``: law.route).

    Returns
    -------
    Command, with ``twist`` (n, 3) in the map frame, bounded by ``params.limits``, never NaN.

    Examples
    --------
    A bed heading for a goal 5 m ahead, with a person (priority 1000) standing beside its path:

    >>> from furniture_dsm.law import Bodies, Circle, Rectangle, compute_twists, load_params
    >>> bed = Bodies.from_shapes([Rectangle(2.0, 1.0, 0.9)], pose=[[0.0, 0.0, 0.0]])
    >>> person = Bodies.from_shapes([Circle(0.3, 0.6)], pose=[[2.5, 1.5, 0.0]], priority=[1000.0])
    >>> cmd = compute_twists(bed, [[5.0, 0.0, 0.0]], person, visible=[[True]], params=load_params())
    >>> cmd.twist.round(3).tolist()  # [vx, vy, omega], map frame: it veers away at the speed limit
    [[0.259, -0.966, -1.0]]
    >>> bool(cmd.safety_active[0]), bool(cmd.emergency_stop[0])  # the safety module pushed; no stop
    (True, False)
    >>> compute_twists(bed, [[5.0, 0.0, 0.0]], person, [[False]], load_params()).twist.tolist()  # unseen
    [[1.0, 0.0, 0.0]]
    """
    stages = law_of(params.law if law is None else law)
    n, m = len(agents), len(obstacles)
    goals = np.ascontiguousarray(goals, dtype=float).reshape(n, 3)
    visible = np.ascontiguousarray(visible, dtype=np.bool_).reshape(n, m)
    if params.perception.range_m > 0.0:  # a sensing range (not in the paper; off by default): law.perception
        visible = visible & in_range(agents.pose, obstacles.pose, params.perception.range_m)
    packed_walls = walls if isinstance(walls, PackedWalls) else pack_walls(walls)
    aims = route_aims(packed_walls, agents.pose, goals, params.routing)  # law.route (not in the paper)
    if aims is None:
        aims = goals  # the kernel reads an aim's x, y: the goals' own rows, no copy on the path without walls
    twist = np.empty((n, 3))
    stop = np.empty(n, np.bool_)
    active = np.empty(n, np.bool_)
    min_gamma = np.empty(n)
    bad = np.empty(n, np.bool_)
    _swarm(agents.packed, goals, aims, obstacles.packed, visible, packed_walls.segments, packed_walls.start,
           _packed_params(params), *stages.flags, twist, stop, active, min_gamma, bad)
    return Command(twist=twist, emergency_stop=stop, safety_active=active, min_gamma=min_gamma, bad_input=bad)


def warm_up() -> None:
    """Run every law, and the helpers that callers use per step, once on a small scene: compiles (cold
    cache) or loads (warm) every kernel, so that a node's first control period is not the one that pays."""
    from .arrival import arrived, arrived_kernel
    from .frames import heading_error, wrap_angle
    from .kinematics import clip_twist
    from .laws import LAWS
    from .shapes import Circle, Rectangle, obstacle_field

    shapes = [Rectangle(2.0, 1.0, 0.9), Circle(0.3, 0.5)]
    bodies = Bodies.from_shapes(shapes, [[0.0, 0.0, 0.0], [3.0, 0.5, 1.0]], [[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]])
    goals = np.array([[4.0, 1.0, 0.5], [-1.0, 0.0, 0.0]])
    visible = ~np.eye(2, dtype=bool)
    from .walls import Wall

    room = [Wall(((-6.0, -4.0), (6.0, -4.0), (6.0, 4.0), (-6.0, 4.0), (-6.0, -4.0)), 0.2, 0.9)]
    for name in LAWS:
        compute_twists(bodies, goals, bodies, visible, Params(), name)
        compute_twists(bodies, goals, bodies, visible, Params(), name, walls=room)
    clip_twist(np.zeros(3), 1.0, 1.0)
    heading_error(0.0, 1.0, True)
    heading_error(np.zeros(2), np.ones(2), np.array([True, False]))
    wrap_angle(np.zeros(2))
    in_range(np.zeros((1, 3)), np.ones((2, 3)), 1.0)
    obstacle_field(np.zeros((1, 2)), np.ones((1, 2)), np.zeros(1), np.ones((1, 3)))
    arrived(np.zeros((2, 3)), np.ones((2, 3)), np.array([True, False]), Params().convergence)
    arrived_kernel(0.0, 0.0, 0.0, 1.0, 1.0, 1.0, True, 0.1, 0.1, False)
