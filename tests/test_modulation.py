"""law.modulation: Eq 2-5, 7, 8, one kernel at a time on hand-computed cases, and as invariants."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from furniture_dsm.law import Circle, Rectangle
from furniture_dsm.law.params import ModulationParams
from furniture_dsm.law.modulation import (approaching_velocity, eigenvalue_delta, fusion_weight, modulate,
                                          modulate_point)

P = ModulationParams()
UNIT_CIRCLE = Circle(0.5, 0.5)  # inflated radius 1: Gamma = distance from the centre
BED = Rectangle(2.0, 1.0, 0.9)


def delta(gamma, ratio=1.0):
    return eigenvalue_delta(gamma, ratio, P.gamma_floor, P.priority_exponent_max)


def mod(velocity, point, obstacles, obstacle_twist=None, ratio=1.0, tail=False):
    """The modulated velocity at ``point`` against obstacles [(shape, pose)], via modulate_point."""
    m = len(obstacles)
    gamma, normal, reference = np.empty(m), np.empty((m, 2)), np.empty((m, 2))
    for j, (shape, pose) in enumerate(obstacles):
        f = shape.field(np.asarray([point], float), pose)
        gamma[j], normal[j], reference[j] = f.gamma[0], f.normal[0], f.reference[0]
    twist = np.zeros((m, 3)) if obstacle_twist is None else np.asarray(obstacle_twist, float)
    ratios = np.full(m, ratio, float)
    return np.array(modulate_point(float(velocity[0]), float(velocity[1]), gamma, normal, reference,
                                   np.ascontiguousarray(twist[:, :2]), ratios, m, P.gamma_floor,
                                   P.priority_exponent_max, P.weight_epsilon, tail))


def test_eigenvalues_eq5_eq7_eq8():
    assert delta(2.0) == pytest.approx(0.5)  # Eq 5: lambda_r = 0.5, lambda_e = 1.5
    assert delta(2.0, 2.0) == pytest.approx(0.25)  # Eq 7: (1/2)^2
    assert delta(2.0, 0.5) == pytest.approx(np.sqrt(0.5))
    for ratio in (1e-3, 1.0, 1e3):
        assert delta(1.0, ratio) == pytest.approx(1.0)  # Eq 8: lambda_r = 0 at Gamma = 1
    assert delta(np.inf) == 0.0  # unseen: identity
    assert delta(0.0) == pytest.approx(1e3)  # inside: Gamma floored, a bounded repulsion
    assert delta(2.0, 1e6) == pytest.approx(0.5 ** 50)  # the ratio capped


def test_modulate_kernel_eq3_in_the_basis_of_eq4():
    # point at Gamma = 2 on +x of a unit circle: r = n = (1, 0), delta = 1/2
    assert np.allclose(modulate(-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.5, False), [-0.5, 0.0])
    # a_r = -1 along r, a_e = 1 along t: (1 - 1/2)(-1) r + (1 + 1/2)(1) t
    assert np.allclose(modulate(-1.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.5, False), [-0.5, 1.5])
    # r != n (a corner): the radial coordinate is along r, measured with n / (r . n)
    r = np.array([np.sqrt(0.5), np.sqrt(0.5)])
    out = np.array(modulate(-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, r[0], r[1], 1.0, False))  # delta = 1: lambda_r = 0
    assert out @ np.array([1.0, 0.0]) == pytest.approx(0.0, abs=1e-12)  # nothing enters along n


def test_no_tail_effect():
    assert np.allclose(mod([1.0, 0.0], [2.0, 0.0], [(UNIT_CIRCLE, (0, 0, 0))]), [1.0, 0.0])
    assert np.allclose(mod([1.0, 0.0], [2.0, 0.0], [(UNIT_CIRCLE, (0, 0, 0))], tail=True), [0.5, 0.0])


def test_approaching_velocity_keeps_only_the_approach_along_the_normal():
    assert approaching_velocity(-0.5, 0.3, 1.0, 0.0) == (0.0, 0.0)  # leaving: nothing
    assert np.allclose(approaching_velocity(0.5, 0.3, 1.0, 0.0), [0.5, 0.0])  # tangential part dropped


def test_moving_obstacle_eq2_passive_agent_yields():
    # an agent at rest (f = 0) 1 m outside an obstacle that approaches at 0.5 m/s:
    # M (0 - v_o) + v_o = (-0.25, 0) + (0.5, 0): it moves away at 0.25 m/s
    out = mod([0.0, 0.0], [2.0, 0.0], [(UNIT_CIRCLE, (0, 0, 0))], obstacle_twist=[[0.5, 0.0, 0.0]])
    assert np.allclose(out, [0.25, 0.0])


def test_moving_obstacle_rotation_is_not_an_obstacle_velocity():
    out = mod([0.0, 0.0], [2.0, 0.0], [(UNIT_CIRCLE, (0, 0, 0))], obstacle_twist=[[0.0, 0.0, 1.0]])
    assert np.allclose(out, [0.0, 0.0])


def test_priority_limits_eq7():
    v = mod([-1.0, 0.3], [1.5, 0.0], [(UNIT_CIRCLE, (0, 0, 0))], ratio=1e3)  # p_self >> p_other: D ~ I
    assert np.allclose(v, [-1.0, 0.3], atol=1e-9)
    v = mod([-1.0, 0.0], [6.0, 0.0], [(UNIT_CIRCLE, (0, 0, 0))], ratio=1e-3)  # p_self << p_other: delta ~ 1
    assert abs(v[0]) < 2e-3


def test_higher_priority_other_means_stronger_avoidance():
    far = [(UNIT_CIRCLE, (0, 0, 0))]
    slow = [abs(mod([-1.0, 0.0], [3.0, 0.0], far, ratio=r)[0]) for r in (4.0, 1.0, 0.25)]
    assert slow[0] > slow[1] > slow[2]


def test_fusion_weight_favours_the_closest():
    assert fusion_weight(2.0, P.weight_epsilon) == 1.0
    assert fusion_weight(1.5, P.weight_epsilon) == 4.0
    assert fusion_weight(0.5, P.weight_epsilon) == pytest.approx(1e12)  # Gamma - 1 floored


def test_combine_is_the_weighted_mean_vector_of_the_per_obstacle_velocities():
    """Interpretation #8, the fusion rule: the per-obstacle modulated velocities averaged as vectors with
    weights (Gamma - 1)^-2, normalised; not the direction of that mean with the weighted mean magnitude
    restored (tried and dropped: it amplified asymmetries into jitter at the goals)."""
    point, v = [0.0, 0.0], [1.0, 0.4]
    a, b = (UNIT_CIRCLE, (1.6, 0.3, 0.0)), (UNIT_CIRCLE, (-0.4, -2.2, 0.0))
    each = [mod(v, point, [o]) for o in (a, b)]
    gammas = [o[0].field(np.array([point]), o[1]).gamma[0] for o in (a, b)]
    w = np.array([fusion_weight(g, P.weight_epsilon) for g in gammas])
    expect = (w[0] * each[0] + w[1] * each[1]) / w.sum()
    fused = mod(v, point, [a, b])
    np.testing.assert_allclose(fused, expect, rtol=0, atol=1e-12)
    restored = expect / np.linalg.norm(expect) * (w @ [np.linalg.norm(e) for e in each]) / w.sum()
    assert np.linalg.norm(fused - restored) > 1e-3  # the case tells the two rules apart


def test_modulate_point_without_obstacles_is_identity():
    assert np.allclose(mod([0.3, -0.2], [0.0, 0.0], []), [0.3, -0.2])


def test_modulate_point_is_dominated_by_the_closest():
    out = mod([-1.0, 0.0], [2.01, 0.0], [(UNIT_CIRCLE, (0, 0, 0)), (UNIT_CIRCLE, (2.01, 5.0, 0))])
    alone = mod([-1.0, 0.0], [2.01, 0.0], [(UNIT_CIRCLE, (0, 0, 0))])
    assert np.allclose(out, alone, atol=0.06)


coords = st.floats(-8, 8, allow_nan=False)
speed = st.floats(-2, 2, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi), speed, speed, speed, speed,
       st.sampled_from([1e-3, 0.5, 1.0, 2.0, 1e3]), coords, coords, st.floats(-np.pi, np.pi))
def test_impenetrability_eq8(angle, yaw, vx, vy, ox, oy, ratio, x2, y2, yaw2):
    """At Gamma = 1 no modulated velocity enters the obstacle (relative to its motion), even with a
    second obstacle anywhere else, whatever the priorities."""
    pose = (0.0, 0.0, yaw)
    d = np.array([np.cos(angle), np.sin(angle)])
    lo, hi = 0.0, 6.0  # a point on the inflated boundary of the bed, along a ray
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if BED.gamma(np.array([mid * d]), pose)[0] < 1.0:
            lo = mid
        else:
            hi = mid
    point = hi * d
    second = (UNIT_CIRCLE, (x2, y2, yaw2))
    # both touch the point: ill-posed (not a silent pass: hypothesis discards the example, and fails the
    # test if it had to discard too many)
    assume(UNIT_CIRCLE.gamma(np.array([point]), second[1])[0] > 1.0 + 1e-6)
    f = BED.field(np.array([point]), pose)
    n = f.normal[0]
    twist = np.array([[ox, oy, 0.0], [-oy, ox, 0.3]])
    vo = np.array(approaching_velocity(ox, oy, n[0], n[1]))
    alone = np.array(modulate(vx, vy, vo[0], vo[1], n[0], n[1], f.reference[0, 0], f.reference[0, 1],
                              delta(f.gamma[0], ratio), False))
    assert (alone - vo) @ n >= -1e-9
    fused = mod([vx, vy], point, [(BED, pose), second], obstacle_twist=twist, ratio=ratio)
    assert (fused - vo) @ n >= -1e-5 * (1 + np.abs(fused).max())
