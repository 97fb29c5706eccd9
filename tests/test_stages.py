"""law.controller's stages, one kernel at a time (issue 24: agent_twist was one 191-line function).

agent_twist composes control_points, visible_neighbours, neighbour_fields, point_weights,
initial_velocities, modulated_fit, safety_stage and stop_constraints; the composed law is pinned
bit for bit by tests/test_controller_regression.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from furniture_dsm.law import Bodies, Circle, Params, Rectangle
from furniture_dsm.law.layout import pack_params
from furniture_dsm.law.stages import (control_points, initial_velocities, modulated_fit, neighbour_fields,
                                      point_weights, safety_stage, stop_constraints, visible_neighbours)
from furniture_dsm.law.laws import INITIAL_CENTRE, INITIAL_POINTS, STOP_ONE_SIDED

P = Params()
PRM = pack_params(P)
BED = Rectangle(2.0, 1.0, 0.9)


def _rows(shapes, poses, twists=None, priority=None):
    n = len(shapes)
    return Bodies.from_shapes(shapes, poses, np.zeros((n, 3)) if twists is None else twists,
                              priority=priority).packed


def test_control_points_are_the_body_points_rotated_into_the_map():
    me = _rows([BED], [[1.0, 2.0, math.pi / 2]])[0]
    arm, body, k = control_points(me, math.cos(me[2]), math.sin(me[2]))
    assert k == 2
    np.testing.assert_allclose(body[:k], [[0.4, 0.0], [-0.4, 0.0]])
    np.testing.assert_allclose(arm[:k], [[0.0, 0.4], [0.0, -0.4]], atol=1e-15)


def test_visible_neighbours_come_in_a_canonical_order_and_an_implausible_one_stops():
    rows = _rows([BED, BED, BED], [[3.0, 0.0, 0.0], [-3.0, 1.0, 0.0], [-3.0, -1.0, 0.0]])
    idx, bad = visible_neighbours(rows, np.array([True, True, True]), PRM)
    assert not bad and list(idx) == [2, 1, 0]  # by x, then y
    idx, bad = visible_neighbours(rows, np.array([True, False, True]), PRM)
    assert list(idx) == [2, 0]
    rows[1, 0] = np.nan  # a neighbour at NaN: never ignored
    assert visible_neighbours(rows, np.array([True, True, True]), PRM)[1]


def test_neighbour_fields_are_the_footprints_fields_at_the_centre_and_the_points():
    rows = _rows([BED, Circle(0.3, 0.5)], [[0.0, 0.0, 0.3], [2.5, 1.0, 0.0]], priority=[1.0, 4.0])
    me = rows[0]
    arm, _, k = control_points(me, math.cos(me[2]), math.sin(me[2]))
    gamma, normal, reference, velocity, ratio = neighbour_fields(me[0], me[1], arm, 1 + k, 1.0, rows, np.array([1]))
    points = np.vstack([[0.0, 0.0], arm[:k]])
    f = Circle(0.3, 0.5).field(points, (2.5, 1.0, 0.0))
    np.testing.assert_allclose(gamma[:, 0], f.gamma, rtol=0, atol=1e-12)
    np.testing.assert_allclose(normal[:, 0], f.normal, rtol=0, atol=1e-12)
    np.testing.assert_allclose(reference[:, 0], f.reference, rtol=0, atol=1e-12)
    assert ratio[0] == pytest.approx(1.0 / 4.0)


def test_point_weights_favour_the_point_nearest_a_neighbour():
    gamma = np.array([[3.0], [1.5], [4.0]])  # centre, point 1, point 2
    weights, min_gamma = point_weights(gamma, 3, 2, P.modulation.weight_epsilon)
    assert min_gamma == 1.5 and weights[0] > weights[1] and weights[:2].sum() == pytest.approx(1.0)
    weights, min_gamma = point_weights(np.empty((3, 0)), 3, 2, P.modulation.weight_epsilon)
    assert min_gamma == np.inf and weights[:2] == pytest.approx([0.5, 0.5])


def test_initial_velocities_in_free_space_eq1_and_eq9_eq10():
    me = _rows([BED], [[0.0, 0.0, 0.0]])[0]
    arm, body, k = control_points(me, 1.0, 0.0)
    empty = neighbour_fields(0.0, 0.0, arm, 1 + k, 1.0, np.empty((0, me.shape[0])), np.zeros(0, np.int64))
    goal = np.array([0.5, 0.0, 0.3])
    u, omega0 = initial_velocities(me, goal, goal[:2], arm, body, k, empty, PRM, INITIAL_POINTS, False, False)
    assert omega0 == 0.0  # hdsm: each point's own attractor, to that point at the goal pose (Eq 1)
    for i in range(k):
        target = goal[:2] + np.array([[math.cos(0.3), -math.sin(0.3)], [math.sin(0.3), math.cos(0.3)]]) @ body[i]
        np.testing.assert_allclose(u[i], (target - arm[i]) * P.modulation.linear_gain, atol=1e-12)
    u, omega0 = initial_velocities(me, goal, goal[:2], arm, body, k, empty, PRM, INITIAL_CENTRE, False, False)
    assert omega0 == pytest.approx(P.drag.angular_gain * 0.3)  # no drag: toward the goal heading (Eq 9)
    for i in range(k):  # Eq 10: the rigid-body velocities of the points
        np.testing.assert_allclose(u[i], [0.5 - omega0 * arm[i, 1], omega0 * arm[i, 0]], atol=1e-12)
    vx, vy, omega = modulated_fit(u, arm, k, np.array([0.5, 0.5]), omega0, empty, PRM)
    assert (vx, vy, omega) == pytest.approx((0.5, 0.0, omega0))  # nothing to avoid: Eq 6 returns the motion


def test_safety_and_stop_stages_act_only_near_a_neighbour():
    for gap, near in ((10.0, False), (2.3, True)):
        rows = _rows([BED, BED], [[0.0, 0.0, 0.0], [gap, 0.0, math.pi]])
        me = rows[0]
        arm, _, k = control_points(me, 1.0, 0.0)
        idx = np.array([1])
        gamma, normal, *_ = neighbour_fields(0.0, 0.0, arm, 1 + k, 1.0, rows, idx)
        weights, _ = point_weights(gamma, 1 + k, k, P.modulation.weight_epsilon)
        dvx, dvy, dw, active = safety_stage(me, np.array([5.0, 0.0, 0.0]), rows, idx, gamma, normal, arm, weights,
                                            1 + k, PRM)
        assert active == near and (dvx < 0.0) == near  # pushed back, away from the neighbour ahead
        _, n_rows = stop_constraints(me, rows, idx, gamma, normal, arm, k, 1.0, 0.0, STOP_ONE_SIDED, PRM)
        assert (n_rows > 0) == near
