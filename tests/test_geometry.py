"""Footprints, Gamma, normals, reference directions, angles and true-footprint distances."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from furniture_dsm.geometry import (
    Footprint,
    footprint_distance,
    heading_error,
    obstacle_field,
    points_to_map,
    wrap_angle,
)

BED = Footprint.rectangle(2.0, 1.0, 0.9)
PERSON = Footprint.circle(0.3, 0.6)


def field_of(fp: Footprint, points, pose=(0.0, 0.0, 0.0)):
    pose = np.asarray(pose, float)
    return obstacle_field(np.asarray(points, float), pose[None, :2], pose[None, 2], fp.half_extents[None],
                          np.array([fp.rounding]))


# --- footprints ---------------------------------------------------------------------------------------


def test_default_control_points():
    assert np.allclose(BED.control_points_array, [[0.4, 0.0], [-0.4, 0.0]])
    assert np.allclose(PERSON.control_points_array, [[0.0, 0.0]])


def test_drag_factor_eq11():
    assert BED.drag_factor == pytest.approx(2.0)
    assert PERSON.drag_factor == pytest.approx(1.0)
    assert Footprint.rectangle(1.0, 3.0, 0.1).drag_factor == pytest.approx(3.0)
    assert Footprint.rectangle(1.0, 3.0, 0.1).long_axis_yaw == pytest.approx(np.pi / 2)


@pytest.mark.parametrize("kwargs, message", [
    (dict(kind="triangle", length=1.0, width=1.0, margin=0.1), "unknown shape"),
    (dict(kind="rectangle", length=-1.0, width=1.0, margin=0.1), "length: must be > 0"),
    (dict(kind="rectangle", length=1.0, width=np.nan, margin=0.1), "width: must be > 0"),
    (dict(kind="circle", length=1.0, width=1.0, margin=-0.1), "margin: must be >= 0"),
])
def test_bad_footprints(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Footprint(**kwargs)


# --- Gamma ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("point, gamma", [
    ((1.0 + 0.9, 0.0), 1.0),          # on the inflated boundary, end of the bed
    ((0.0, 0.5 + 0.9), 1.0),          # on the inflated boundary, side
    ((1.0 + 0.9 + 2.0, 0.0), 3.0),    # 2 m outside: 1 + distance
    ((0.0, 0.5 + 0.9 + 0.5), 1.5),
    ((1.0 + 0.9 * np.cos(np.pi / 4), 0.5 + 0.9 * np.sin(np.pi / 4)), 1.0),  # rounded corner
    ((1.0 + 1.9 * np.cos(np.pi / 4), 0.5 + 1.9 * np.sin(np.pi / 4)), 2.0),  # 1 m off the corner
    ((0.0, 0.0), 0.0),                # centre: 0
])
def test_gamma_hand_values(point, gamma):
    f = field_of(BED, [point])
    assert f.gamma[0, 0] == pytest.approx(gamma, abs=1e-12)


def test_gamma_circle():
    f = field_of(PERSON, [[0.9, 0.0], [0.0, 1.9], [0.45, 0.0], [0.0, 0.0]])
    assert np.allclose(f.gamma[:, 0], [1.0, 2.0, 0.5, 0.0])


@pytest.mark.parametrize("direction", [0.0, 0.3, np.pi / 2, 2.0, -2.7])
def test_gamma_is_continuous_and_monotone_along_rays(direction):
    s = np.linspace(0.0, 4.0, 4001)
    g = field_of(BED, np.stack((s * np.cos(direction), s * np.sin(direction)), -1)).gamma[:, 0]
    assert g[0] == 0.0 and g.min() >= 0.0
    assert np.all(np.diff(g) >= 0)  # non-decreasing from the centre outward
    assert np.all(np.diff(g[g >= 1.0]) > 0)  # strictly increasing outside
    assert np.max(np.abs(np.diff(g))) < 2e-3  # continuous, also across Gamma = 1
    assert (g < 1.0).any() and (g > 1.0).any()


def test_gamma_moves_with_the_pose():
    pose = (3.0, -2.0, np.pi / 2)  # long axis along +y
    f = field_of(BED, [[3.0, -2.0 + 1.9], [3.0 + 1.4, -2.0]], pose)
    assert np.allclose(f.gamma[:, 0], [1.0, 1.0])


def test_normal_and_reference_directions():
    f = field_of(BED, [[3.0, 0.0], [0.0, 3.0], [3.0, 3.0]])
    assert np.allclose(f.normal[0, 0], [1, 0])
    assert np.allclose(f.normal[1, 0], [0, 1])
    corner_dir = np.array([2.0, 2.5]) / np.hypot(2.0, 2.5)  # from the box corner (1, 0.5)
    assert np.allclose(f.normal[2, 0], corner_dir)
    assert np.allclose(f.reference[2, 0], [np.sqrt(0.5), np.sqrt(0.5)])


@settings(max_examples=200, deadline=None)
@given(st.floats(-6, 6), st.floats(-6, 6), st.floats(-np.pi, np.pi))
def test_normal_is_unit_and_outward(x, y, yaw):
    f = field_of(BED, [[x, y]], (0.5, -0.2, yaw))
    n = f.normal[0, 0]
    assert np.linalg.norm(n) == pytest.approx(1.0)
    # moving a little along the normal increases Gamma
    g2 = field_of(BED, [[x + 1e-4 * n[0], y + 1e-4 * n[1]]], (0.5, -0.2, yaw)).gamma[0, 0]
    assert g2 > f.gamma[0, 0]
    # r . n > 0: the basis E = [r, t] is invertible (Eq 4)
    assert f.reference[0, 0] @ n > 0


def test_field_shapes():
    pts = np.zeros((4, 3, 2))
    m = 5
    f = obstacle_field(pts, np.ones((m, 2)), np.zeros(m), np.ones((m, 2)), np.ones(m))
    assert f.gamma.shape == (4, 3, m)
    assert f.normal.shape == (4, 3, m, 2)
    assert f.reference.shape == (4, 3, m, 2)


# --- angles -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("angle, wrapped", [
    (0.0, 0.0), (np.pi, np.pi), (-np.pi, np.pi), (3 * np.pi, np.pi), (-3 * np.pi / 2, np.pi / 2),
    (-np.pi - 0.1, np.pi - 0.1), (np.pi + 0.1, -np.pi + 0.1), (-7.0, -7.0 + 2 * np.pi),
])
def test_wrap_angle(angle, wrapped):
    assert wrap_angle(angle) == pytest.approx(wrapped)


def test_heading_error_across_pi():
    # 3.1 rad to -3.1 rad is a 0.083 rad turn counter-clockwise, not 6.2 rad
    assert heading_error(3.1, -3.1) == pytest.approx(2 * np.pi - 6.2)
    assert heading_error(-3.1, 3.1) == pytest.approx(-(2 * np.pi - 6.2))
    # pi-symmetric: a bed at yaw 0 is already at goal yaw pi
    assert heading_error(0.0, np.pi, symmetric=True) == pytest.approx(0.0)
    assert heading_error(0.0, 2.0, symmetric=True) == pytest.approx(2.0 - np.pi)


@given(st.floats(-50, 50), st.floats(-50, 50))
def test_heading_error_range(a, b):
    e = heading_error(a, b)
    assert -np.pi < e <= np.pi + 1e-12
    assert np.cos(e) == pytest.approx(np.cos(b - a), abs=1e-9)
    s = heading_error(a, b, symmetric=True)
    assert -np.pi / 2 - 1e-12 <= s <= np.pi / 2 + 1e-12


def test_points_to_map():
    out = points_to_map(np.array([[1.0, 2.0, np.pi / 2]]), np.array([[[0.4, 0.0], [np.nan, np.nan]]]))
    assert np.allclose(out[0, 0], [1.0, 2.4])
    assert np.all(np.isnan(out[0, 1]))


# --- true footprint distance --------------------------------------------------------------------------------


def _dist(fa, pa, fb, pb):
    return footprint_distance(np.array([pa], float), fa.half_extents[None], np.array([fa.body_rounding]),
                              np.array([pb], float), fb.half_extents[None], np.array([fb.body_rounding]))[0]


@pytest.mark.parametrize("pb, d", [
    ((3.0, 0.0, 0.0), 1.0),            # end to end
    ((0.0, 1.5, 0.0), 0.5),            # side by side
    ((2.0, 0.0, 0.0), 0.0),            # touching
    ((1.5, 0.0, 0.0), -0.5),           # overlapping by 0.5
    ((3.0, 1.5, 0.0), np.hypot(1.0, 0.5)),  # corner to corner
    ((0.0, 0.0, np.pi / 2), -1.0),     # crossed: penetration depth along the best axis
])
def test_rectangle_distance(pb, d):
    assert _dist(BED, (0, 0, 0), BED, pb) == pytest.approx(d)


def test_crossed_thin_rectangles_overlap_without_a_vertex_inside():
    stick = Footprint.rectangle(4.0, 0.2, 0.0)
    assert _dist(stick, (0, 0, 0), stick, (0, 0, np.pi / 2)) < 0


def test_circle_distances():
    assert _dist(PERSON, (0, 0, 0), PERSON, (1.0, 0, 0)) == pytest.approx(0.4)
    assert _dist(BED, (0, 0, 0), PERSON, (0, 1.0, 0)) == pytest.approx(0.2)
    assert _dist(BED, (0, 0, 0), PERSON, (1.3, 0.8, 0)) == pytest.approx(np.hypot(0.3, 0.3) - 0.3)
    assert _dist(BED, (0, 0, 0), PERSON, (0.0, 0.0, 0)) < 0


@settings(max_examples=100, deadline=None)
@given(st.floats(-4, 4), st.floats(-4, 4), st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi))
def test_distance_is_symmetric_and_matches_sampling(x, y, ya, yb):
    a = (0.0, 0.0, ya)
    b = (x, y, yb)
    d = _dist(BED, a, BED, b)
    assert d == pytest.approx(_dist(BED, b, BED, a), abs=1e-9)
    if d > 0:  # sampled outlines are never closer than the exact distance
        pa, pb = BED.polygon(a), BED.polygon(b)
        sampled = np.min(np.linalg.norm(pa[:, None] - pb[None], axis=-1))
        assert sampled >= d - 1e-9
