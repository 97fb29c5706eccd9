"""law.safety: Eq 13-16, the priority-aware module and the stops, one kernel at a time."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from furniture_dsm.law import Params
from furniture_dsm.law.safety import critical_gamma, one_sided_stop, priority_factor, safety_push

P = Params()
S = P.safety
M = P.modulation


def test_critical_gamma_eq13():
    values = [critical_gamma(d, S.gamma_min, S.gamma_max, S.d_c) for d in (5.0, 1.0, 0.5, 0.0)]
    assert values == pytest.approx([2.0, 2.0, 1.6, 1.2])


@pytest.mark.parametrize("p_self, p_other, factor", [
    (1.0, 1.0, 1.0),        # equal: the paper's Eq 13-16 exactly
    (1.0, 100.0, 2.0),      # an urgent bed (x100)
    (1e-3, 1e3, 4.0),       # a person in Sec VII-B (x10^6): capped at priority_gain_max
    (100.0, 1.0, 0.5),      # a less important neighbour: 1 / (1 + 0.5 * 2)
    (1e6, 1.0, 0.25),       # capped at 1 / priority_gain_max
])
def test_priority_factor(p_self, p_other, factor):
    assert priority_factor(p_self, p_other, S.priority_gain_per_decade, S.priority_gain_max) == pytest.approx(factor)
    assert priority_factor(p_self, p_other, S.priority_gain_per_decade, 1.0) == 1.0  # priority-blind


def _push(gamma, normals, gamma_c, factor=None, arm=((0.4, 0.0), (-0.4, 0.0)), weights=(0.5, 0.5)):
    gamma = np.asarray(gamma, float)  # (P, M)
    normal = np.asarray(normals, float)  # (P, M, 2)
    m = gamma.shape[1]
    f = np.ones(m) if factor is None else np.asarray(factor, float)
    return safety_push(gamma, normal, f, m, gamma.shape[0], gamma_c, np.asarray(arm, float),
                       np.asarray(weights, float), M.gamma_floor, M.weight_epsilon)


def test_safety_push_eq14_eq15_strength_and_direction():
    n = [[[1.0, 0.0]]] * 3
    dvx, dvy, dw, active = _push([[1.5], [3.0], [3.0]], n, 2.0)  # only the centre is critical
    # b = 1/(Gamma - 1) - 1/(Gamma_c - 1) = 2 - 1: zero at the edge of the critical region, growing at contact
    assert active and (dvx, dvy) == pytest.approx((1.0, 0.0)) and dw == 0.0
    assert not _push([[2.5], [3.0], [3.0]], n, 2.0)[3]  # nothing critical: no push
    near = _push([[1.01], [3.0], [3.0]], n, 2.0)[0]
    assert near == pytest.approx(100.0 - 1.0)  # unbounded at contact (the text's b -> inf)


def test_safety_push_eq14_weights_each_obstacle_by_its_own_normal():
    # two critical obstacles at the centre, Gamma 1.5 (normal +x) and 1.5 (normal +y): the mean direction
    gamma = [[1.5, 1.5], [3.0, 3.0], [3.0, 3.0]]
    normal = [[[1.0, 0.0], [0.0, 1.0]]] * 3
    dvx, dvy, _, _ = _push(gamma, normal, 2.0)
    assert dvx == pytest.approx(dvy) and dvx == pytest.approx(0.5)


def test_safety_push_eq16_turns_with_the_signed_cross_product():
    # the front control point (arm +x) has a critical obstacle pushing along +y: turn counter-clockwise
    gamma = [[3.0], [1.5], [3.0]]
    normal = [[[0.0, 1.0]]] * 3
    _, _, dw, active = _push(gamma, normal, 2.0)
    assert active and dw == pytest.approx(1.0 * 0.5 * 0.4)  # b * w_front * (arm x n)
    _, _, dw_back, _ = _push([[3.0], [3.0], [1.5]], normal, 2.0)
    assert dw_back == pytest.approx(-dw)  # the back point the other way


def test_priority_widens_the_critical_region_and_strengthens_the_push():
    n = [[[1.0, 0.0]]] * 3
    assert not _push([[2.5], [3.0], [3.0]], n, 2.0, factor=[1.0])[3]
    dvx, _, _, active = _push([[2.5], [3.0], [3.0]], n, 2.0, factor=[4.0])  # Gamma_c,o = 1 + 4 (2 - 1) = 5
    assert active and dvx == pytest.approx(4.0 * (1 / 1.5 - 1 / 4.0))


def _row(a, arm=(0.0, 0.0), allowed=0.0):
    """A constraint row of one_sided_stop for a point at ``arm`` whose neighbour's normal is ``a``."""
    return [a[0], a[1], arm[0] * a[1] - arm[1] * a[0], allowed]


def test_one_sided_stop_removes_only_the_approach():
    rows = np.array([_row((1.0, 0.0))])  # a point at the centre, neighbour's normal +x: no motion along -x
    assert one_sided_stop(-0.5, 0.3, 0.7, rows, 1, 4, 1.0) == pytest.approx((0.0, 0.3, 0.7, False))
    assert one_sided_stop(0.5, 0.3, 0.7, rows, 1, 4, 1.0) == pytest.approx((0.5, 0.3, 0.7, False))
    assert one_sided_stop(0.5, 0.3, 0.7, rows, 0, 4, 1.0) == pytest.approx((0.5, 0.3, 0.7, False))


def test_one_sided_stop_keeps_the_rotation_that_does_not_approach():
    # the front control point (arm +0.4 m along x) is at a neighbour whose normal there is +y
    rows = np.array([_row((0.0, 1.0), arm=(0.4, 0.0))])
    # turning counter-clockwise moves the front point along +y (away): kept
    assert one_sided_stop(0.0, 0.0, 0.5, rows, 1, 4, 1.0) == pytest.approx((0.0, 0.0, 0.5, False))
    # turning clockwise moves it along -y (onto the neighbour): removed, in the metric |v|^2 + (reach w)^2
    vx, vy, w, stopped = one_sided_stop(0.0, 0.0, -0.5, rows, 1, 4, 1.0)
    assert not stopped and vy * 1.0 + 0.4 * w == pytest.approx(0.0, abs=1e-12)
    assert vy > 0.0 and w > -0.5  # shared between translating away and turning less


def test_one_sided_stop_limits_the_approach_of_the_stop_zone():
    rows = np.array([_row((1.0, 0.0), allowed=0.3)])  # outside the zone: approach up to 0.3 (its Gamma rate)
    assert one_sided_stop(-0.2, 0.0, 0.0, rows, 1, 4, 1.0) == pytest.approx((-0.2, 0.0, 0.0, False))
    assert one_sided_stop(-0.9, 0.0, 0.0, rows, 1, 4, 1.0)[0] == pytest.approx(-0.3)


def test_one_sided_stop_stops_when_constraints_conflict():
    rows = np.array([_row((1.0, 0.0)), _row((-1.0, 0.0)), _row((0.0, 1.0))])  # only v = (0, >= 0) allowed
    vx, vy, w, stopped = one_sided_stop(0.3, -0.4, 0.2, rows, 3, 4, 1.0)
    assert vx == pytest.approx(0.0, abs=1e-12) and vy >= -1e-12 and not stopped
    rows = np.array([_row((1.0, 0.0)), _row((-0.6, 0.8)), _row((-0.6, -0.8))])  # only v = 0 satisfies all
    vx, vy, w, stopped = one_sided_stop(-1.0, 0.2, 0.2, rows, 3, 4, 1.0)
    # (it read `... and stopped or |v| < 1e-9`: true for any non-stopped answer with v = 0, whatever w)
    assert stopped and (vx, vy, w) == (0.0, 0.0, 0.0)


def test_one_sided_stop_scales_back_where_the_projection_has_not_converged():
    """yield-hdsm (``scale_back``, docs/interpretation.md #44): where the projections leave a row violated
    and every violated row still allows some approach (h > 0), the projected motion is scaled back to the
    largest fraction every row allows, instead of a full stop; a violated row that allows none (h = 0,
    in the stop zone) still stops it. Measured in a 1.84 m door: a bed whose rear point had two jambs'
    rows stopped for good (the rooms family's door #58 and #85)."""
    # two rows at 100 degrees, the second's allowance small: 4 projections from far outside do not meet both
    rows = np.array([_row((1.0, 0.0), allowed=0.5), _row((-0.17, 0.98), allowed=0.05),
                     _row((-0.9, -0.44), allowed=0.2)])
    stopped = one_sided_stop(-8.0, -6.0, 3.0, rows, 3, 1, 1.0)
    assert stopped == (0.0, 0.0, 0.0, True)  # as the paper's stop
    vx, vy, w, flag = one_sided_stop(-8.0, -6.0, 3.0, rows, 3, 1, 1.0, True)
    assert not flag and math.hypot(vx, vy) > 0.0
    assert (rows[:, :3] @ [vx, vy, w] + rows[:, 3] >= -1e-9).all()  # every row met
    in_zone = rows.copy()
    in_zone[1, 3] = 0.0
    assert one_sided_stop(-8.0, -6.0, 3.0, in_zone, 3, 1, 1.0, True) == (0.0, 0.0, 0.0, True)


@given(st.lists(st.tuples(st.floats(-math.pi, math.pi), st.floats(-0.8, 0.8), st.floats(-0.8, 0.8),
                          st.floats(0.0, 2.0)), min_size=1, max_size=6),
       st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), st.floats(-3.0, 3.0), st.integers(1, 6))
@settings(max_examples=400)
def test_one_sided_stop_never_leaves_a_row_violated(raw, vx, vy, w, iterations):
    """Whatever the rows (h >= 0: zero motion meets them) and the motion, the answer meets every row, with
    the full stop's fallback and with the scale-back; the scale-back never stops where the full stop moves,
    and moves along the projected motion where the full stop stops for conflict."""
    rows = np.array([_row((math.cos(a), math.sin(a)), arm=(px, py), allowed=h) for a, px, py, h in raw])
    for scale_back in (False, True):
        ax, ay, aw, flag = one_sided_stop(vx, vy, w, rows, len(rows), iterations, 1.0, scale_back)
        assert (rows[:, :3] @ [ax, ay, aw] + rows[:, 3] >= -1e-7).all()
        if flag:
            assert (ax, ay, aw) == (0.0, 0.0, 0.0)
    plain = one_sided_stop(vx, vy, w, rows, len(rows), iterations, 1.0)
    scaled = one_sided_stop(vx, vy, w, rows, len(rows), iterations, 1.0, True)
    if not plain[3]:
        assert scaled == pytest.approx(plain)
