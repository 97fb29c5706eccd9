"""Modulation with priorities (Eq 2-5, 7, 8) on hand-computed cases and as invariants."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from furniture_dsm.geometry import Footprint, obstacle_field
from furniture_dsm.modulation import combine, eigenvalue_delta, modulate, modulate_each, obstacle_point_velocity
from furniture_dsm.params import ModulationParams

P = ModulationParams()
UNIT_CIRCLE = Footprint.circle(0.5, 0.5)  # inflated radius 1: Gamma = distance from the centre
BED = Footprint.rectangle(2.0, 1.0, 0.9)


def fields(points, obstacles):
    """obstacles: list of (footprint, pose)."""
    fp = [o[0] for o in obstacles]
    pose = np.array([o[1] for o in obstacles], float)
    return obstacle_field(np.asarray(points, float), pose[:, :2], pose[:, 2], np.array([f.half_extents for f in fp]),
                          np.array([f.rounding for f in fp]))


def mod(velocity, point, obstacles, obstacle_twist=None, ratio=1.0):
    f = fields([point], obstacles)
    twist = np.zeros((len(obstacles), 3)) if obstacle_twist is None else np.asarray(obstacle_twist, float)
    vo = obstacle_point_velocity(f, None, twist)
    return modulate(np.asarray([velocity], float), f, vo, np.full((1, len(obstacles)), ratio), P)[0]


def test_eigenvalues_eq5_eq7_eq8():
    assert eigenvalue_delta(2.0, 1.0, P) == pytest.approx(0.5)  # Eq 5: lambda_r = 0.5, lambda_e = 1.5
    assert eigenvalue_delta(2.0, 2.0, P) == pytest.approx(0.25)  # Eq 7: (1/2)^2
    assert eigenvalue_delta(2.0, 0.5, P) == pytest.approx(np.sqrt(0.5))
    for ratio in (1e-3, 1.0, 1e3):
        assert eigenvalue_delta(1.0, ratio, P) == pytest.approx(1.0)  # Eq 8: lambda_r = 0 at Gamma = 1
    assert eigenvalue_delta(np.inf, 1.0, P) == 0.0  # unseen obstacle: identity


def test_head_on_velocity_is_slowed_eq3():
    # point at distance 2 (Gamma = 2), moving straight at the obstacle: lambda_r = 1 - 1/2
    assert np.allclose(mod([-1.0, 0.0], [2.0, 0.0], [(UNIT_CIRCLE, (0, 0, 0))]), [-0.5, 0.0])


def test_oblique_velocity_eq3():
    # a_r = -1 along r, a_e = 1 along t: (1 - 1/2)(-1) r + (1 + 1/2)(1) t
    assert np.allclose(mod([-1.0, 1.0], [2.0, 0.0], [(UNIT_CIRCLE, (0, 0, 0))]), [-0.5, 1.5])


def test_no_tail_effect():
    # leaving the obstacle: only the tangential part is stretched (none here)
    assert np.allclose(mod([1.0, 0.0], [2.0, 0.0], [(UNIT_CIRCLE, (0, 0, 0))]), [1.0, 0.0])
    tail = ModulationParams(tail_effect=True)
    f = fields([[2.0, 0.0]], [(UNIT_CIRCLE, (0, 0, 0))])
    out = modulate(np.array([[1.0, 0.0]]), f, np.zeros((1, 1, 2)), np.ones((1, 1)), tail)
    assert np.allclose(out, [[0.5, 0.0]])


def test_moving_obstacle_eq2_passive_agent_yields():
    # an agent at rest (f = 0) 1 m outside an obstacle that approaches at 0.5 m/s:
    # M (0 - v_o) + v_o = (-0.25, 0) + (0.5, 0): it moves away at 0.25 m/s
    out = mod([0.0, 0.0], [2.0, 0.0], [(UNIT_CIRCLE, (0, 0, 0))], obstacle_twist=[[0.5, 0.0, 0.0]])
    assert np.allclose(out, [0.25, 0.0])


def test_moving_obstacle_rotation_is_not_an_obstacle_velocity():
    out = mod([0.0, 0.0], [2.0, 0.0], [(UNIT_CIRCLE, (0, 0, 0))], obstacle_twist=[[0.0, 0.0, 1.0]])
    assert np.allclose(out, [0.0, 0.0])


def test_priority_limits_eq7():
    # p_self >> p_other: D ~ I, the velocity is not modulated
    v = mod([-1.0, 0.3], [1.5, 0.0], [(UNIT_CIRCLE, (0, 0, 0))], ratio=1e3)
    assert np.allclose(v, [-1.0, 0.3], atol=1e-9)
    # p_self << p_other: delta ~ 1 everywhere, the radial part vanishes even far away
    v = mod([-1.0, 0.0], [6.0, 0.0], [(UNIT_CIRCLE, (0, 0, 0))], ratio=1e-3)
    assert abs(v[0]) < 2e-3


def test_higher_priority_other_means_stronger_avoidance():
    far = [(UNIT_CIRCLE, (0, 0, 0))]
    slow = [abs(mod([-1.0, 0.0], [3.0, 0.0], far, ratio=r)[0]) for r in (4.0, 1.0, 0.25)]
    assert slow[0] > slow[1] > slow[2]


def test_combine_without_obstacles_is_identity():
    v = np.array([[0.3, -0.2]])
    out = combine(v, np.zeros((1, 0, 2)), np.zeros((1, 0)), P)
    assert np.allclose(out, v)


def test_combine_single_obstacle_is_that_obstacle():
    each = np.array([[[0.2, 0.5]]])
    assert np.allclose(combine(np.array([[1.0, 0.0]]), each, np.array([[3.0]]), P), [[0.2, 0.5]])


def test_combine_is_dominated_by_the_closest():
    each = np.array([[[0.0, 1.0], [1.0, 0.0]]])
    out = combine(np.array([[1.0, 1.0]]), each, np.array([[1.01, 5.0]]), P)
    assert out[0, 1] > 0.99 and abs(out[0, 0]) < 1e-3


coords = st.floats(-8, 8, allow_nan=False)
speed = st.floats(-2, 2, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi), speed, speed, speed, speed,
       st.sampled_from([1e-3, 0.5, 1.0, 2.0, 1e3]), coords, coords, st.floats(-np.pi, np.pi))
def test_impenetrability_eq8(angle, yaw, vx, vy, ox, oy, ratio, x2, y2, yaw2):
    """At Gamma = 1 no modulated velocity enters the obstacle (relative to its motion), even with a
    second obstacle anywhere else, whatever the priorities."""
    pose = np.array([0.0, 0.0, yaw])
    # a point on the inflated boundary of the bed, found along a ray
    d = np.array([np.cos(angle), np.sin(angle)])
    s = np.linspace(0, 6, 60001)
    g = fields(s[:, None] * d, [(BED, pose)]).gamma[:, 0]
    k = np.searchsorted(g, 1.0)
    lo, hi = s[k - 1], s[k]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if fields([mid * d], [(BED, pose)]).gamma[0, 0] < 1.0:
            lo = mid
        else:
            hi = mid
    point = hi * d
    obstacles = [(BED, pose), (UNIT_CIRCLE, (x2, y2, yaw2))]
    f = fields([point], obstacles)
    if f.gamma[0, 1] <= 1.0 + 1e-6:  # the second obstacle touches the point too: ill-posed
        return
    twist = np.array([[ox, oy, 0.0], [-oy, ox, 0.3]])
    vo = obstacle_point_velocity(f, None, twist)
    ratios = np.array([[ratio, 1.0]])
    each = modulate_each(np.array([[vx, vy]]), f, vo, ratios, P)
    n = f.normal[0, 0]
    assert (each[0, 0] - twist[0, :2]) @ n >= -1e-9
    fused = combine(np.array([[vx, vy]]), each, f.gamma, P)[0]
    assert (fused - twist[0, :2]) @ n >= -1e-5 * (1 + np.abs(each).max())
