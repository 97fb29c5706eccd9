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

from .bodies import PACKED_FIELDS, Bodies, Command
from .jit import njit
from .kinematics import (attractor_velocity, clip_kernel, control_point_weights, drag_blend, drag_heading,
                         rigid_body_fit, rigid_point_velocity, speed_scale, target_heading, turn_rate)
from .laws import INITIAL_POINTS, STOP_EMERGENCY, STOP_ONE_SIDED, law_of
from .modulation import MIN_BASIS_DETERMINANT, modulate_point
from .params import Params
from .perception import in_range
from .safety import critical_gamma, one_sided_stop, priority_factor, safety_push
from .shapes import shape_field
from .shapes.base import basis_determinant_min
from .walls import PackedWalls, pack_walls, wall_field

__all__ = ["compute_twists", "agent_twist", "with_walls", "pack_params", "PACKED_PARAMS", "warm_up"]

# Columns of Bodies.packed, named from bodies.PACKED_FIELDS (plain ints: numba compiles them as constants).
_COLUMN = {name: i for i, name in enumerate(PACKED_FIELDS)}
X, Y, YAW, VX, VY, OMEGA = (_COLUMN[f] for f in ("x", "y", "yaw", "vx", "vy", "omega"))
KERNEL, PA, PB, PC, MARGIN, PRIORITY = (_COLUMN[f] for f in ("kernel", "a", "b", "c", "margin", "priority"))
DRAG, LONG_AXIS, DRAG_SYMMETRY = _COLUMN["drag_factor"], _COLUMN["long_axis_yaw"], _COLUMN["drag_symmetry"]
SYMMETRIC, NPOINTS = _COLUMN["symmetric"], _COLUMN["n_points"]
FIRST_POINT = len(PACKED_FIELDS)

#: The packed parameter vector the compiled law reads, declared once: each entry's index name and where
#: its value is in :class:`Params` (``group.field``). :func:`pack_params` packs it, the index constants
#: below are looked up here by name (plain ints: numba compiles them as constants), and
#: ``tests/test_controller.py`` unpacks every entry by name.
PACKED_PARAMS: tuple[tuple[str, str], ...] = (
    ("GAIN", "modulation.linear_gain"), ("GAMMA_FLOOR", "modulation.gamma_floor"),
    ("WEIGHT_EPS", "modulation.weight_epsilon"), ("RATIO_MAX", "modulation.priority_exponent_max"),
    ("TAIL", "modulation.tail_effect"), ("ANGULAR_GAIN", "drag.angular_gain"), ("ALPHA", "drag.alpha"),
    ("DRAG_K", "drag.k"), ("MIN_SPEED", "drag.min_speed_for_heading"), ("GAMMA_STOP", "safety.gamma_stop"),
    ("GAMMA_MIN", "safety.gamma_min"), ("GAMMA_MAX", "safety.gamma_max"), ("D_C", "safety.d_c"),
    ("GAIN_MAX", "safety.priority_gain_max"), ("GAIN_DECADE", "safety.priority_gain_per_decade"),
    ("ITERATIONS", "urgency.stop_projection_iterations"), ("VMAX", "limits.max_linear_speed"),
    ("WMAX", "limits.max_angular_speed"), ("IN_POSITION", "inputs.max_abs_position"),
    ("IN_SPEED", "inputs.max_linear_speed"), ("IN_OMEGA", "inputs.max_angular_speed"), ("IN_SIZE", "inputs.max_size"),
    ("IN_PRIORITY", "inputs.priority_range"), ("TOLERANCE", "convergence.position_tolerance"),
    ("APPROACH_RATE", "safety.stop_approach_rate"), ("IN_YAW", "inputs.max_abs_yaw"),
    ("WALL_FACTOR", "safety.wall_factor"),
)
_PARAM = {name: i for i, (name, _) in enumerate(PACKED_PARAMS)}
GAIN, GAMMA_FLOOR, WEIGHT_EPS, RATIO_MAX, TAIL = (_PARAM[n] for n in ("GAIN", "GAMMA_FLOOR", "WEIGHT_EPS",
                                                                     "RATIO_MAX", "TAIL"))
ANGULAR_GAIN, ALPHA, DRAG_K, MIN_SPEED = (_PARAM[n] for n in ("ANGULAR_GAIN", "ALPHA", "DRAG_K", "MIN_SPEED"))
GAMMA_STOP, GAMMA_MIN, GAMMA_MAX, D_C = (_PARAM[n] for n in ("GAMMA_STOP", "GAMMA_MIN", "GAMMA_MAX", "D_C"))
GAIN_MAX, GAIN_DECADE, ITERATIONS, APPROACH_RATE = (_PARAM[n] for n in ("GAIN_MAX", "GAIN_DECADE", "ITERATIONS",
                                                                       "APPROACH_RATE"))
VMAX, WMAX, TOLERANCE, WALL_FACTOR = (_PARAM[n] for n in ("VMAX", "WMAX", "TOLERANCE", "WALL_FACTOR"))
IN_POSITION, IN_SPEED, IN_OMEGA, IN_SIZE, IN_PRIORITY, IN_YAW = (_PARAM[n] for n in (
    "IN_POSITION", "IN_SPEED", "IN_OMEGA", "IN_SIZE", "IN_PRIORITY", "IN_YAW"))


def pack_params(params: Params) -> np.ndarray:
    """The numbers the compiled law reads, as one float64 vector (:data:`PACKED_PARAMS`, in its order)."""
    values = []
    for _, path in PACKED_PARAMS:
        group, name = path.split(".")
        values.append(float(getattr(getattr(params, group), name)))
    return np.array(values, float)


@njit
def plausible(body, prm):
    """A neighbour's state and footprint are finite and within ``params.inputs`` (what the law accepts)."""
    for c in range(body.shape[0]):
        if c >= FIRST_POINT and math.isnan(body[c]):
            continue  # control-point padding
        if not math.isfinite(body[c]):
            return False
    size = prm[IN_SIZE]
    ok = (abs(body[X]) <= prm[IN_POSITION] and abs(body[Y]) <= prm[IN_POSITION] and abs(body[YAW]) <= prm[IN_YAW]
          and math.hypot(body[VX], body[VY]) <= prm[IN_SPEED] and abs(body[OMEGA]) <= prm[IN_OMEGA]
          and 0.0 <= body[PA] <= size and 0.0 <= body[PB] <= size and 0.0 <= body[PC] <= size
          and 0.0 <= body[MARGIN] <= size and body[PA] + body[PB] + body[PC] + body[MARGIN] > 0.0
          and 1.0 / prm[IN_PRIORITY] <= body[PRIORITY] <= prm[IN_PRIORITY]
          # Eq 4's basis stays exact on and outside the footprint (not too thin for its length)
          and basis_determinant_min(body[PA], body[PB], body[PC] + body[MARGIN]) >= MIN_BASIS_DETERMINANT)
    if not ok:
        return False
    for c in range(FIRST_POINT, body.shape[0]):
        if not math.isnan(body[c]) and abs(body[c]) > size:
            return False
    for c in range(FIRST_POINT, body.shape[0] - 1, 2):
        if math.isnan(body[c]) != math.isnan(body[c + 1]):
            return False  # half a control point: not padding (both NaN), and its constraint (#22) would be lost
    return True


@njit
def _field_of(kernel, px, py, body, cos_yaw, sin_yaw):
    """The field of ``body``'s inflated footprint at (px, py)."""
    return shape_field(kernel, px, py, body[X], body[Y], cos_yaw, sin_yaw, body[PA], body[PB], body[PC] + body[MARGIN])


@njit(inline="always")  # a stage of agent_twist: inlined there, callable alone (tests)
def control_points(me, c, s):
    """The agent's control points (Sec II-A): ``(arm, body_points, k)``: ``arm`` (K, 2) the first ``k``
    rows ``x_i - x_c`` in the map frame (m), ``body_points`` (K, 2) the same in the body frame; ``c, s``
    the cosine and sine of its yaw. Padding (NaN) rows of the packed row are skipped."""
    kmax = (me.shape[0] - FIRST_POINT) // 2
    arm = np.empty((kmax, 2))
    body_pts = np.empty((kmax, 2))
    k = 0
    for q in range(kmax):
        bx = me[FIRST_POINT + 2 * q]
        by = me[FIRST_POINT + 2 * q + 1]
        if math.isnan(bx):
            continue
        body_pts[k, 0] = bx
        body_pts[k, 1] = by
        arm[k, 0] = c * bx - s * by
        arm[k, 1] = s * bx + c * by
        k += 1
    return arm, body_pts, k


@njit(inline="always")  # a stage of agent_twist: inlined there, callable alone (tests)
def visible_neighbours(obstacles, visible, prm):
    """The indices of the visible neighbours in a canonical order (by position: x, then y), so that the
    sums over them, and the command to the last bit, do not depend on how the caller numbered them (the
    swarm, a node's name order); ``(indices, True)`` if any visible one is implausible (the agent stops:
    a neighbour is never ignored)."""
    m = obstacles.shape[0]
    idx = np.empty(m, np.int64)
    count = 0
    for j in range(m):
        if visible[j]:
            if not plausible(obstacles[j], prm):
                return idx[:0], True
            idx[count] = j
            count += 1
    idx = idx[:count]
    idx = idx[np.argsort(obstacles[idx, Y], kind="mergesort")]
    idx = idx[np.argsort(obstacles[idx, X], kind="mergesort")]
    return idx, False


@njit(inline="always")  # a stage of agent_twist: inlined there, callable alone (tests)
def neighbour_fields(x, y, arm, n_pts, me_priority, obstacles, idx):
    """Sec II-B for every neighbour ``idx`` at the centre (row 0) and each control point (rows 1..):
    ``gamma`` (P, Q), ``normal`` and ``reference`` (P, Q, 2), and per neighbour its linear ``velocity``
    (Q, 2) and the priority ``ratio`` p_self / p_other (Q,) of Eq 7."""
    count = idx.shape[0]
    gamma = np.empty((n_pts, count))
    normal = np.empty((n_pts, count, 2))
    reference = np.empty((n_pts, count, 2))
    velocity = np.empty((count, 2))
    ratio = np.empty(count)
    for q in range(count):
        o = obstacles[idx[q]]
        oc, osn = math.cos(o[YAW]), math.sin(o[YAW])
        kernel = int(o[KERNEL])
        for p in range(n_pts):
            px = x if p == 0 else x + arm[p - 1, 0]
            py = y if p == 0 else y + arm[p - 1, 1]
            g, _, nx, ny, rx, ry = _field_of(kernel, px, py, o, oc, osn)
            gamma[p, q] = g
            normal[p, q, 0] = nx
            normal[p, q, 1] = ny
            reference[p, q, 0] = rx
            reference[p, q, 1] = ry
        velocity[q, 0] = o[VX]
        velocity[q, 1] = o[VY]
        ratio[q] = me_priority / o[PRIORITY]
    return gamma, normal, reference, velocity, ratio


@njit(inline="always")  # a stage of agent_twist: inlined there, callable alone (tests)
def with_walls(fields, x, y, arm, n_pts, segments, wall_start):
    """The :func:`neighbour_fields` tuple with one more obstacle per wall (:mod:`~furniture_dsm.law.walls`),
    appended after the neighbours; without walls ``fields`` itself (the law without walls is the law as
    before, bit for bit).

    A wall's column holds its Gamma, normal and reference (the centreline's closest point: r = n, Eq 4)
    at the centre and each control point; its velocity is 0 (static, Eq 2) and its priority ratio of
    Eq 7 is 1 whatever the agent's own priority (delta = 1 / Gamma, Eq 5 as printed: a wall is never of
    lower rank than the agent, so neither an urgent bed nor a person's priority weakens its reaction to
    a wall; docs/interpretation.md #39). Every stage that follows takes the walls as it takes a body
    neighbour: the fusion (Eq 2-8) and the point weights (Eq 6), the safety module (Eq 13-16, the wall's
    factor ``safety.wall_factor`` in place of the priority factor: #40) and the stops (Sec VI: the
    printed emergency stop at Gamma <= Gamma_stop, the one-sided stop's rows of the agent's own control
    points, #41); a wall has no control points of its own.
    ``segments`` (S, 6), ``wall_start`` (W + 1,): :class:`~furniture_dsm.law.walls.PackedWalls`."""
    n_walls = wall_start.shape[0] - 1
    if n_walls <= 0:
        return fields
    gamma, normal, reference, velocity, ratio = fields
    count = gamma.shape[1]
    m = count + n_walls
    g2 = np.empty((n_pts, m))
    n2 = np.empty((n_pts, m, 2))
    r2 = np.empty((n_pts, m, 2))
    v2 = np.zeros((m, 2))
    q2 = np.ones(m)
    g2[:, :count] = gamma
    n2[:, :count] = normal
    r2[:, :count] = reference
    v2[:count] = velocity
    q2[:count] = ratio
    for w in range(n_walls):
        for p in range(n_pts):
            px, py = x, y
            if p > 0:
                px += arm[p - 1, 0]
                py += arm[p - 1, 1]
            g, _, nx, ny, rx, ry = wall_field(px, py, segments, wall_start[w], wall_start[w + 1])
            g2[p, count + w] = g
            n2[p, count + w, 0] = nx
            n2[p, count + w, 1] = ny
            r2[p, count + w, 0] = rx
            r2[p, count + w, 1] = ry
    return g2, n2, r2, v2, q2


@njit(inline="always")  # a stage of agent_twist: inlined there, callable alone (tests)
def point_weights(gamma, n_pts, k, eps):
    """Eq 6's weights of the ``k`` control points from the smallest Gamma at each, and that smallest
    Gamma over the control points (inf without neighbours): ``(weights, min_gamma)``."""
    count = gamma.shape[1]
    gmin_pt = np.full(n_pts, np.inf)
    for p in range(n_pts):
        for q in range(count):
            gmin_pt[p] = min(gmin_pt[p], gamma[p, q])
    min_gamma = np.inf
    for p in range(1, n_pts):
        min_gamma = min(min_gamma, gmin_pt[p])
    weights = np.empty(max(k, 1))
    control_point_weights(gmin_pt[1:], k, eps, weights)
    return weights, min_gamma


@njit(inline="always")  # a stage of agent_twist: inlined there, callable alone (tests)
def initial_velocities(me, goal, arm, body_pts, k, fields, prm, initial, drag, centre_moving_frame):
    """The control points' velocities before their modulation, and the prior turn rate: ``(u, omega0)``,
    ``u`` (K, 2) m/s. hdsm (Sec II-C): each point's own attractor, that point at the goal pose (Eq 1),
    omega0 = 0. Otherwise Eq 9 at the centre, modulated there (Eq 2) around the neighbours as they stand
    (their velocities enter once, at the control points: docs/interpretation.md #25), the heading of
    Eq 11-12 (with ``drag``), and the rigid-body velocities of the points (Eq 10). ``fields``: the
    :func:`neighbour_fields` tuple."""
    gamma, normal, reference, velocity, ratio = fields
    x, y, yaw = me[X], me[Y], me[YAW]
    vmax = prm[VMAX]
    count = gamma.shape[1]
    u = np.empty((max(k, 1), 2))
    if initial == INITIAL_POINTS:
        cg, sg = math.cos(goal[2]), math.sin(goal[2])
        for i in range(k):
            gx = goal[0] + cg * body_pts[i, 0] - sg * body_pts[i, 1]
            gy = goal[1] + sg * body_pts[i, 0] + cg * body_pts[i, 1]
            u[i, 0], u[i, 1] = attractor_velocity(x + arm[i, 0], y + arm[i, 1], gx, gy, prm[GAIN], vmax)
        return u, 0.0
    px0, py0 = attractor_velocity(x, y, goal[0], goal[1], prm[GAIN], vmax)
    still = velocity if centre_moving_frame else np.zeros_like(velocity)
    v0x, v0y = modulate_point(px0, py0, gamma[0], normal[0], reference[0], still, ratio, count, prm[GAMMA_FLOOR],
                              prm[RATIO_MAX], prm[WEIGHT_EPS], prm[TAIL] != 0.0)
    a1 = 0.0
    phi_d = yaw
    if drag:
        distance = math.hypot(goal[0] - x, goal[1] - y)
        a1 = drag_blend(distance, me[DRAG], prm[ALPHA], prm[DRAG_K])
        phi_d = drag_heading(yaw, v0x, v0y, me[LONG_AXIS], me[DRAG_SYMMETRY], prm[MIN_SPEED])
    omega0 = turn_rate(yaw, target_heading(yaw, goal[2], me[SYMMETRIC] != 0.0, phi_d, a1), prm[ANGULAR_GAIN])
    # a control point at the centre (a circle's) is the point just modulated: it starts from the prior
    # velocity, so it is modulated once (as in hdsm)
    for i in range(k):
        if arm[i, 0] == 0.0 and arm[i, 1] == 0.0 and not centre_moving_frame:
            u[i, 0], u[i, 1] = px0, py0
        else:
            u[i, 0], u[i, 1] = rigid_point_velocity(v0x, v0y, omega0, arm[i, 0], arm[i, 1])
    return u, omega0


@njit(inline="always")  # a stage of agent_twist: inlined there, callable alone (tests)
def modulated_fit(u, arm, k, weights, omega0, fields, prm):
    """Eq 3 at each control point (its velocity ``u[i]`` modulated around every neighbour, fused), then
    the rigid-body fit of Eq 6: ``(vx, vy, omega)``."""
    gamma, normal, reference, velocity, ratio = fields
    count = gamma.shape[1]
    for i in range(k):
        u[i, 0], u[i, 1] = modulate_point(u[i, 0], u[i, 1], gamma[1 + i], normal[1 + i], reference[1 + i], velocity,
                                          ratio, count, prm[GAMMA_FLOOR], prm[RATIO_MAX], prm[WEIGHT_EPS],
                                          prm[TAIL] != 0.0)
    return rigid_body_fit(arm, u, weights, k, omega0)


@njit(inline="always")  # a stage of agent_twist: inlined there, callable alone (tests)
def safety_stage(me, goal, obstacles, idx, gamma, normal, arm, weights, n_pts, prm):
    """The safety module (Eq 13-16): ``(dvx, dvy, domega, active)``, the push added to the command.
    Eq 13's d is the distance to the goal region (within the position tolerance the agent has arrived
    and Gamma_c is Gamma_min): a neighbour resting at its own goal does not push an arrived agent out of
    its region (docs/interpretation.md #27). A wall (:func:`with_walls`) enters with the factor
    ``safety.wall_factor`` in place of the priority factor: its critical region is that much narrower
    (docs/interpretation.md #40)."""
    count = gamma.shape[1]  # the neighbours idx, then the walls (with_walls), weighted by safety.wall_factor
    factor = np.full(count, prm[WALL_FACTOR])
    for q in range(idx.shape[0]):
        factor[q] = priority_factor(me[PRIORITY], obstacles[idx[q], PRIORITY], prm[GAIN_DECADE], prm[GAIN_MAX])
    distance = math.hypot(goal[0] - me[X], goal[1] - me[Y])
    gc = critical_gamma(max(distance - prm[TOLERANCE], 0.0), prm[GAMMA_MIN], prm[GAMMA_MAX], prm[D_C])
    return safety_push(gamma, normal, factor, count, n_pts, gc, arm, weights, prm[GAMMA_FLOOR], prm[WEIGHT_EPS])


@njit(inline="always")  # a stage of agent_twist: inlined there, callable alone (tests)
def stop_constraints(me, obstacles, idx, gamma, normal, arm, k, c, s, stop_rule, prm):
    """The stop stage's constraints (Sec VI, docs/interpretation.md #22, #26): ``(rows, n_rows)``, each
    row ``[n_x, n_y, arm x n, allowed]`` for :func:`~furniture_dsm.law.safety.one_sided_stop`. Pairs that
    could reach the stop zone within the speed limits are constrained: the zone is approached no faster
    than ``rate (Gamma - Gamma_stop)``, and inside it not at all. One-sided: the agent's own control
    points near a neighbour's zone; both rules: its own inflated footprint near a neighbour's control
    point (the body's point there may not move onto it)."""
    gs, rate = prm[GAMMA_STOP], prm[APPROACH_RATE]
    x, y = me[X], me[Y]
    count = idx.shape[0]
    columns = gamma.shape[1]  # the neighbours, then the walls (with_walls), which have no control points
    reach = math.hypot(me[PA], me[PB]) + me[PC]  # the body's reach (m): the metric of omega
    band = gs + (prm[VMAX] + prm[WMAX] * (reach + me[MARGIN])) / rate
    rows = np.empty((k * columns + count * (obstacles.shape[1] - FIRST_POINT) // 2, 4))
    n_rows = 0
    if stop_rule == STOP_ONE_SIDED:
        for i in range(k):  # own control point i near neighbour (or wall) q's stop zone: (v + omega J arm_i) . n
            for q in range(columns):
                g = gamma[1 + i, q]
                if g <= band:
                    nx, ny = normal[1 + i, q, 0], normal[1 + i, q, 1]
                    rows[n_rows, 0] = nx
                    rows[n_rows, 1] = ny
                    rows[n_rows, 2] = arm[i, 0] * ny - arm[i, 1] * nx
                    rows[n_rows, 3] = rate * max(g - gs, 0.0)
                    n_rows += 1
    kernel = int(me[KERNEL])
    reach_me = reach + me[MARGIN] + (band - 1.0)
    for q in range(count):
        o = obstacles[idx[q]]
        oc, osn = math.cos(o[YAW]), math.sin(o[YAW])
        for t in range((o.shape[0] - FIRST_POINT) // 2):
            bx = o[FIRST_POINT + 2 * t]
            by = o[FIRST_POINT + 2 * t + 1]
            if math.isnan(bx):
                continue
            px = o[X] + oc * bx - osn * by
            py = o[Y] + osn * bx + oc * by
            if math.hypot(px - x, py - y) > reach_me:
                continue  # too far to reach the stop zone within the speed limits
            g, _, nx, ny, _, _ = _field_of(kernel, px, py, me, c, s)
            if g <= band:
                rows[n_rows, 0] = -nx
                rows[n_rows, 1] = -ny
                rows[n_rows, 2] = -((px - x) * ny - (py - y) * nx)
                rows[n_rows, 3] = rate * max(g - gs, 0.0)
                n_rows += 1
    return rows, n_rows


@njit
def agent_twist(me, goal, obstacles, visible, segments, wall_start, prm, initial, drag, safety, stop_rule,
                centre_moving_frame, out):
    """The command of one agent (Sec II-VI): writes ``out[:3] = (vx, vy, omega)`` (map frame), composing
    the stages above in the order the paper gives them.

    Parameters
    ----------
    me : (F,) the agent's packed row (Bodies.packed). goal : (3,) [x, y, yaw], map.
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
    u, omega0 = initial_velocities(me, goal, arm, body_pts, k, fields, prm, initial, drag, centre_moving_frame)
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
            vx, vy, omega, stopped = one_sided_stop(vx, vy, omega, rows, n_rows, int(prm[ITERATIONS]), reach)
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
def _swarm(agents, goals, obstacles, visible, segments, wall_start, prm, initial, drag, safety, stop_rule,
           centre_moving_frame, twist, stop, active, min_gamma, bad):
    for i in range(agents.shape[0]):
        stop[i], active[i], min_gamma[i], bad[i] = agent_twist(agents[i], goals[i], obstacles, visible[i], segments,
                                                               wall_start, prm, initial, drag, safety, stop_rule,
                                                               centre_moving_frame, twist[i])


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
        empty: none, and the commands are those of the law without walls, bit for bit.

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
    twist = np.empty((n, 3))
    stop = np.empty(n, np.bool_)
    active = np.empty(n, np.bool_)
    min_gamma = np.empty(n)
    bad = np.empty(n, np.bool_)
    _swarm(agents.packed, goals, obstacles.packed, visible, packed_walls.segments, packed_walls.start,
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
