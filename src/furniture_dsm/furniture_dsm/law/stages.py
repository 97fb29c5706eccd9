"""The stages of the compiled law (:func:`furniture_dsm.law.controller.agent_twist`), a kernel each.

Each stage is inlined into ``agent_twist`` (``inline="always"``) and callable alone, as its tests call
it (``tests/test_stages.py``): control points, visible neighbours, their fields (Sec II-B) and the
walls' (:mod:`~furniture_dsm.law.walls`), the point weights (Eq 6), the initial velocities (Eq 1,
9-12), the modulated rigid-body fit (Eq 3, 6), the safety module (Eq 13-16) and the stops (Sec VI).
Frames and units: map frame, metres, radians (REP 103).
"""

from __future__ import annotations

import math

import numpy as np

from .jit import njit
from .kinematics import (attractor_velocity, control_point_weights, drag_blend, drag_heading,
                         rigid_body_fit, rigid_point_velocity, target_heading, turn_rate)
from .laws import INITIAL_POINTS, STOP_ONE_SIDED
from .layout import (ALPHA, ANGULAR_GAIN, APPROACH_RATE, DRAG, DRAG_K, DRAG_SYMMETRY, D_C, FIRST_POINT, GAIN,
                     GAIN_DECADE, GAIN_MAX, GAMMA_FLOOR, GAMMA_MAX, GAMMA_MIN, GAMMA_STOP,
                     IN_OMEGA, IN_POSITION, IN_PRIORITY, IN_SIZE, IN_SPEED, IN_YAW, KERNEL,
                     LONG_AXIS, MARGIN, MIN_SPEED, OMEGA, PA, PB, PC, PRIORITY, RATIO_MAX,
                     SYMMETRIC, TAIL, TOLERANCE, VMAX, VX, VY, WALL_FACTOR, WEIGHT_EPS, WMAX, X,
                     Y, YAW)
from .modulation import MIN_BASIS_DETERMINANT, modulate_point
from .safety import critical_gamma, priority_factor, safety_push
from .shapes import shape_field
from .shapes.base import basis_determinant_min
from .walls import wall_field

__all__ = ["plausible", "control_points", "visible_neighbours", "neighbour_fields", "with_walls", "point_weights",
           "initial_velocities", "modulated_fit", "safety_stage", "stop_constraints"]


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
def initial_velocities(me, goal, aim, arm, body_pts, k, fields, prm, initial, drag, centre_moving_frame):
    """The control points' velocities before their modulation, and the prior turn rate: ``(u, omega0)``,
    ``u`` (K, 2) m/s. hdsm (Sec II-C): each point's own attractor, that point at the goal pose (Eq 1),
    omega0 = 0. Otherwise Eq 9 at the centre, modulated there (Eq 2) around the neighbours as they stand
    (their velocities enter once, at the control points: docs/interpretation.md #25), the heading of
    Eq 11-12 (with ``drag``), and the rigid-body velocities of the points (Eq 10). ``fields``: the
    :func:`neighbour_fields` tuple. ``aim`` (2,): the attractors' position (the goal's, or a route's
    point past walls: law.route, docs/interpretation.md #43); the goal's yaw and its distance (Eq 11) stay."""
    gamma, normal, reference, velocity, ratio = fields
    x, y, yaw = me[X], me[Y], me[YAW]
    vmax = prm[VMAX]
    count = gamma.shape[1]
    u = np.empty((max(k, 1), 2))
    if initial == INITIAL_POINTS:
        cg, sg = math.cos(goal[2]), math.sin(goal[2])
        for i in range(k):
            gx = aim[0] + cg * body_pts[i, 0] - sg * body_pts[i, 1]
            gy = aim[1] + sg * body_pts[i, 0] + cg * body_pts[i, 1]
            u[i, 0], u[i, 1] = attractor_velocity(x + arm[i, 0], y + arm[i, 1], gx, gy, prm[GAIN], vmax)
        return u, 0.0
    px0, py0 = attractor_velocity(x, y, aim[0], aim[1], prm[GAIN], vmax)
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
