"""law.kinematics: Eq 1, 6, 9-12 and the limits, one kernel at a time."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from furniture_dsm.law import Circle, Params, Rectangle, clip_twist, wrap_angle
from furniture_dsm.law.kinematics import (attractor_velocity, clip_kernel, control_point_weights, drag_blend,
                                          drag_heading, rigid_body_fit, rigid_point_velocity, speed_scale,
                                          target_heading, turn_rate)

P = Params()
D = P.drag


def test_attractor_eq1_eq9_is_bounded_by_the_speed_limit():
    assert attractor_velocity(0.0, 0.0, 0.3, -0.4, 1.0, 1.0) == pytest.approx((0.3, -0.4))
    assert attractor_velocity(0.0, 0.0, 6.0, 8.0, 1.0, 1.0) == pytest.approx((0.6, 0.8))
    assert attractor_velocity(1.0, 1.0, 1.0, 1.0, 1.0, 1.0) == (0.0, 0.0)
    assert speed_scale(0.0, 1.0) == 1.0 and speed_scale(4.0, 1.0) == 0.25


def test_drag_blend_eq12():
    assert drag_blend(0.0, 2.0, D.alpha, D.k) == 0.0
    assert drag_blend(100.0, 2.0, D.alpha, D.k) == pytest.approx(1.0, abs=1e-3)
    assert drag_blend(1.5, 2.0, D.alpha, D.k) == pytest.approx(0.5 * 1.5 / 1.51)
    values = [drag_blend(d, 2.0, D.alpha, D.k) for d in np.linspace(0, 10, 101)]
    assert np.all(np.diff(values) >= 0)


PI = np.pi  # a rectangle's drag symmetry


def test_drag_heading_is_the_nearer_alignment():
    # moving along +x: aligned headings are 0 and pi; from yaw 3 the nearer is pi
    assert drag_heading(3.0, 1.0, 0.0, 0.0, PI, D.min_speed_for_heading) == pytest.approx(np.pi)
    assert drag_heading(0.2, 1.0, 0.0, 0.0, PI, D.min_speed_for_heading) == pytest.approx(0.0)
    assert drag_heading(0.7, 0.0, 0.0, 0.0, PI, D.min_speed_for_heading) == 0.7  # at rest: keep the heading
    # across -pi: yaw -3.1 moving along -x aligns at -pi (the same as pi), not at 0
    phi = drag_heading(-3.1, -1.0, 0.0, 0.0, PI, D.min_speed_for_heading)
    assert abs(wrap_angle(phi - np.pi)) < 1e-9 and abs(phi - -3.1) < 0.05
    # a long axis along body y: aligned at -pi/2 when moving along +x
    assert drag_heading(-0.2, 1.0, 0.0, np.pi / 2, PI, D.min_speed_for_heading) == pytest.approx(-np.pi / 2)


def test_a_circle_has_no_drag_heading_and_a_square_the_nearest_of_four():
    """Sec V-A: a circle is invariant to rotation (phi_d = yaw at any speed); a square's drag repeats
    every pi/2, so it aligns an axis with the motion by the smallest turn (docs/interpretation.md #34)."""
    for yaw in (-3.0, -1.0, 0.0, 0.4, 2.9):
        assert drag_heading(yaw, 0.0, 1.0, 0.0, 0.0, D.min_speed_for_heading) == yaw
        sq = drag_heading(yaw, 0.0, 1.0, 0.0, np.pi / 2, D.min_speed_for_heading)
        assert abs(wrap_angle(sq - yaw)) <= np.pi / 4 + 1e-12  # never more than an eighth of a turn
        assert abs(np.sin(2 * (sq - np.pi / 2))) < 1e-12  # an axis along +y
    assert drag_heading(0.0, 0.0, 1.0, 0.0, np.pi / 2, D.min_speed_for_heading) == pytest.approx(0.0)
    assert drag_heading(0.0, 0.0, 1.0, 0.0, PI, D.min_speed_for_heading) == pytest.approx(np.pi / 2)


def test_shapes_declare_their_drag_symmetry():
    assert Rectangle(2.0, 1.0, 0.9).drag_symmetry == np.pi and Rectangle(1.0, 2.0, 0.9).drag_symmetry == np.pi
    assert Rectangle(0.6, 0.6, 0.3).drag_symmetry == np.pi / 2 and Circle(0.3, 0.6).drag_symmetry == 0.0


def test_target_heading_blends_along_the_short_arc_eq12():
    assert target_heading(0.0, 1.0, False, 0.0, 0.0) == pytest.approx(1.0)  # a1 = 0: the goal heading
    assert target_heading(0.0, 1.0, False, 0.4, 1.0) == pytest.approx(0.4)  # a1 = 1: the drag heading
    assert target_heading(0.0, 3.0, False, -3.0, 0.5) == pytest.approx(wrap_angle(3.0 + 0.5 * wrap_angle(-6.0)))
    assert target_heading(0.0, np.pi, True, 0.0, 0.0) == pytest.approx(0.0)  # symmetric: goal + pi is nearer


def test_turn_rate_eq9():
    assert turn_rate(0.0, 0.5, D.angular_gain) == pytest.approx(1.5)
    assert turn_rate(3.0, -3.0, 2.0) == pytest.approx(2.0 * (2 * np.pi - 6.0))  # wrapped


def test_rigid_point_velocity_eq10():
    assert rigid_point_velocity(1.0, 0.0, 1.0, 0.4, 0.0) == pytest.approx((1.0, 0.4))
    assert rigid_point_velocity(0.0, 0.0, 2.0, 0.0, 0.5) == pytest.approx((-1.0, 0.0))


def test_control_point_weights_favour_the_closest():
    out = np.empty(2)
    control_point_weights(np.array([1.5, 3.0]), 2, P.modulation.weight_epsilon, out)
    assert np.allclose(out, [0.8, 0.2])  # 1/0.5 : 1/2
    control_point_weights(np.array([np.inf, np.inf]), 2, P.modulation.weight_epsilon, out)
    assert np.allclose(out, [0.5, 0.5])  # nothing seen: equal
    control_point_weights(np.array([2.0, np.inf]), 2, P.modulation.weight_epsilon, out)
    assert np.allclose(out, [1.0, 0.0])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(0.01, 1)), min_size=2, max_size=5),
       st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))
def test_rigid_body_fit_eq6_is_exact_in_free_space(points, vx, vy, omega):
    arm = np.array([p[:2] for p in points])
    w = np.array([p[2] for p in points])
    w = w / w.sum()
    spread = (w[:, None] * (arm - (w[:, None] * arm).sum(0)) ** 2).sum()
    assume(spread > 1e-2)  # control points of a real body are spread out (a bed's: 0.16 m^2)
    u = np.array([vx, vy]) + omega * np.stack((-arm[:, 1], arm[:, 0]), -1)
    fx, fy, fw = rigid_body_fit(arm, u, w, len(points), 0.123)
    assert np.allclose([fx, fy], [vx, vy], atol=1e-6)
    assert fw == pytest.approx(omega, abs=1e-6)


def test_rigid_body_fit_single_point_keeps_omega_prior():
    vx, vy, w = rigid_body_fit(np.zeros((1, 2)), np.array([[0.3, 0.1]]), np.ones(1), 1, 0.7)
    assert (vx, vy) == pytest.approx((0.3, 0.1)) and w == pytest.approx(0.7)


def test_rigid_body_fit_follows_the_heavier_point():
    # two points at +-0.4 m: one still, one moving 1 m/s sideways; weights 0.9 / 0.1
    arm = np.array([[0.4, 0.0], [-0.4, 0.0]])
    u = np.array([[0.0, 0.0], [0.0, 1.0]])
    vx, vy, w = rigid_body_fit(arm, u, np.array([0.9, 0.1]), 2, 0.0)
    assert abs(vy + w * 0.4) < 0.1 + 1e-9  # the heavy point barely moves


def test_clip_eq_limits():
    assert np.allclose(clip_kernel(3.0, 4.0, -2.0, 1.0, 0.5), [0.6, 0.8, -0.5])
    assert np.allclose(clip_twist(np.array([[3.0, 4.0, -2.0], [0.1, 0.0, 0.2]]), 1.0, 0.5),
                       [[0.6, 0.8, -0.5], [0.1, 0.0, 0.2]])
    assert clip_twist(np.array([0.0, 0.0, 0.0]), 1.0, 1.0).shape == (3,)
    assert math.isnan(clip_kernel(math.nan, 0.0, 0.0, 1.0, 1.0)[0])  # the law zeroes non-finite commands
