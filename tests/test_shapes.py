"""law.shapes: the footprint kinds, their registry, the rounded-box kernel (Gamma, n, r) and true distances."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from furniture_dsm.errors import ConfigError
from furniture_dsm.law import SHAPES, Circle, Rectangle, Shape, footprint_distance, obstacle_field, shape_from_dict
from furniture_dsm.law.shapes import KERNELS, shape_class, shape_field
from furniture_dsm.law.shapes.rounded_box import ROUNDED_BOX, rounded_box_field

BED = Rectangle(2.0, 1.0, 0.9)
PERSON = Circle(0.3, 0.6)


# --- kinds and the registry -----------------------------------------------------------------------------


def test_registry_holds_rectangles_and_circles():
    assert SHAPES == ("rectangle", "circle")
    assert shape_class("rectangle") is Rectangle and shape_class("circle") is Circle
    assert KERNELS == {"rounded_box": ROUNDED_BOX}
    with pytest.raises(ConfigError, match="f.yaml: agents\\[2\\].shape: unknown shape 'triangle'"):
        shape_class("triangle", "f.yaml", "agents[2].shape")


def test_default_control_points():
    assert np.allclose(BED.control_points_array, [[0.4, 0.0], [-0.4, 0.0]])
    assert np.allclose(PERSON.control_points_array, [[0.0, 0.0]])
    # on the long axis, also when it is body y
    assert np.allclose(Rectangle(1.0, 3.0, 0.1).control_points_array, [[0.0, 0.6], [0.0, -0.6]])


def test_drag_factor_eq11_and_long_axis():
    assert BED.drag_factor == pytest.approx(2.0) and BED.long_axis_yaw == 0.0
    assert PERSON.drag_factor == pytest.approx(1.0)
    assert Rectangle(1.0, 3.0, 0.1).drag_factor == pytest.approx(3.0)
    assert Rectangle(1.0, 3.0, 0.1).long_axis_yaw == pytest.approx(np.pi / 2)
    assert BED.pi_symmetric and not PERSON.pi_symmetric


def test_rounded_box_parameters_and_radii():
    assert np.allclose(BED.kernel_params, [1.0, 0.5, 0.0]) and BED.rounding == 0.9
    assert np.allclose(PERSON.kernel_params, [0.0, 0.0, 0.3]) and PERSON.rounding == pytest.approx(0.9)
    assert BED.enclosing_radius == pytest.approx(math.hypot(1.0, 0.5))
    assert PERSON.enclosing_radius == pytest.approx(0.3)
    assert np.allclose(BED.extents, [2.0, 1.0]) and np.allclose(PERSON.extents, [0.6, 0.6])


@pytest.mark.parametrize("make, message", [
    (lambda: Rectangle(-1.0, 1.0, 0.1), "length: must be > 0"),
    (lambda: Rectangle(1.0, np.nan, 0.1), "width: must be finite"),
    (lambda: Circle(0.5, -0.1), "margin: must be >= 0"),
    (lambda: Circle(0.5, 0.1, ((0.0, np.inf),)), r"control_points\[0\]\[1\]: must be finite"),
    (lambda: Circle("0.5", 0.1), "radius: must be a number"),
])
def test_bad_footprints(make, message):
    with pytest.raises(ValueError, match=message):
        make()


@pytest.mark.parametrize("shape", [BED, PERSON, Rectangle(0.6, 0.6, 0.6, ((0.1, 0.0),)), Circle(1.2, 0.0)])
def test_dict_form_round_trips(shape):
    assert shape_from_dict(shape.to_dict()) == shape
    assert Shape.from_dict(shape.to_dict()) == shape


@pytest.mark.parametrize("data, message", [
    ({"shape": "circle", "radius": 0.3, "length": 1.0, "margin": 0.1}, "x.length: not allowed for a circle"),
    ({"shape": "rectangle", "length": 2.0, "margin": 0.1}, "x.width: missing"),
    ({"shape": "rectangle", "length": 2.0, "width": 1.0}, "x.margin: missing"),
    ({"radius": 0.3, "margin": 0.1}, "x.shape: missing"),
    ({"shape": "circle", "radius": 0.3, "margin": 0.1, "control_points": []}, "x.control_points: must be a non-empty"),
    ({"shape": "circle", "radius": 0.3, "margin": 0.1, "control_points": [[1.0]]}, r"x.control_points\[0\]: must be"),
])
def test_dict_form_errors_name_the_field(data, message):
    with pytest.raises(ConfigError, match=message):
        shape_from_dict(data, "f.yaml", "x")


def test_outline_of_true_and_inflated_footprints():
    o = BED.outline()
    assert o.shape == (4, 2) and np.allclose(np.abs(o), [1.0, 0.5])
    m = BED.outline(inflated=True, n_arc=8)
    assert np.allclose(BED.gamma(m), 1.0)  # the margin's outline is Gamma = 1
    c = PERSON.outline((1.0, 2.0, 0.3))
    assert np.allclose(np.hypot(c[:, 0] - 1.0, c[:, 1] - 2.0), 0.3)


# --- Gamma, n, r: the rounded-box kernel ----------------------------------------------------------------


@pytest.mark.parametrize("point, gamma", [
    ((1.0 + 0.9, 0.0), 1.0),          # on the inflated boundary, end of the bed
    ((0.0, 0.5 + 0.9), 1.0),          # on the inflated boundary, side
    ((1.0 + 0.9 + 2.0, 0.0), 3.0),    # 2 m outside: 1 + distance
    ((0.0, 0.5 + 0.9 + 0.5), 1.5),
    ((1.0 + 0.9 * np.cos(np.pi / 4), 0.5 + 0.9 * np.sin(np.pi / 4)), 1.0),  # rounded corner
    ((1.0 + 1.9 * np.cos(np.pi / 4), 0.5 + 1.9 * np.sin(np.pi / 4)), 2.0),  # 1 m off the corner
    ((0.0, 0.0), 0.0),                # centre: 0
    ((0.0, 0.5 + 0.45), 1.0 - 0.45 / 1.4),  # inside: 1 + sd / (rounding + min half extent)
])
def test_gamma_hand_values(point, gamma):
    g, sd, *_ = rounded_box_field(point[0], point[1], 0.0, 0.0, 1.0, 0.0, 1.0, 0.5, 0.9)
    assert g == pytest.approx(gamma, abs=1e-12)
    assert BED.gamma(np.array([point])) == pytest.approx([gamma], abs=1e-12)
    assert abs(gamma - 1.0) < 1e-12 or (sd < 0) == (gamma < 1)


def test_gamma_circle():
    assert np.allclose(PERSON.gamma(np.array([[0.9, 0.0], [0.0, 1.9], [0.45, 0.0], [0.0, 0.0]])), [1.0, 2.0, 0.5, 0.0])


def test_unknown_kernel_gives_nan():
    out = shape_field(99, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 1.0)
    assert all(math.isnan(v) for v in out)


@pytest.mark.parametrize("direction", [0.0, 0.3, np.pi / 2, 2.0, -2.7])
def test_gamma_is_continuous_and_monotone_along_rays(direction):
    s = np.linspace(0.0, 4.0, 4001)
    g = BED.gamma(np.stack((s * np.cos(direction), s * np.sin(direction)), -1))
    assert g[0] == 0.0 and g.min() >= 0.0
    assert np.all(np.diff(g) >= 0)  # non-decreasing from the centre outward
    assert np.all(np.diff(g[g >= 1.0]) > 0)  # strictly increasing outside
    assert np.max(np.abs(np.diff(g))) < 2e-3  # continuous, also across Gamma = 1
    assert (g < 1.0).any() and (g > 1.0).any()


def test_gamma_moves_with_the_pose():
    pose = (3.0, -2.0, np.pi / 2)  # long axis along +y
    assert np.allclose(BED.gamma(np.array([[3.0, -2.0 + 1.9], [3.0 + 1.4, -2.0]]), pose), [1.0, 1.0])


def test_normal_and_reference_directions():
    f = BED.field(np.array([[3.0, 0.0], [0.0, 3.0], [3.0, 3.0]]))
    assert np.allclose(f.normal[0], [1, 0])
    assert np.allclose(f.normal[1], [0, 1])
    assert np.allclose(f.normal[2], np.array([2.0, 2.5]) / np.hypot(2.0, 2.5))  # from the box corner (1, 0.5)
    assert np.allclose(f.reference[2], [np.sqrt(0.5), np.sqrt(0.5)])
    centre = BED.field(np.zeros((1, 2)))
    assert np.allclose(centre.reference, centre.normal)  # at the centre r falls back to n


@settings(max_examples=200, deadline=None)
@given(st.floats(-6, 6), st.floats(-6, 6), st.floats(-np.pi, np.pi))
def test_normal_is_unit_and_outward(x, y, yaw):
    pose = (0.5, -0.2, yaw)
    f = BED.field(np.array([[x, y]]), pose)
    n = f.normal[0]
    assert np.linalg.norm(n) == pytest.approx(1.0)
    g2 = BED.gamma(np.array([[x + 1e-4 * n[0], y + 1e-4 * n[1]]]), pose)[0]
    assert g2 > f.gamma[0]  # moving a little along the normal increases Gamma
    assert f.reference[0] @ n > 0  # r . n > 0: the basis E = [r, t] is invertible (Eq 4)


def test_field_shapes_broadcast():
    pts = np.zeros((4, 3, 2))
    m = 5
    f = obstacle_field(pts, np.ones((m, 2)), np.zeros(m), np.ones((m, 3)))
    assert f.gamma.shape == (4, 3, m)
    assert f.normal.shape == (4, 3, m, 2) and f.reference.shape == (4, 3, m, 2)
    # one footprint per leading step: centre (T, 1, 1, 2) against points (T, K, 2)
    t = obstacle_field(np.zeros((6, 2, 2)), np.arange(12.0).reshape(6, 1, 1, 2), np.zeros((6, 1, 1)),
                       [[0.0, 0.0, 1.0]])
    assert t.gamma.shape == (6, 2, 1)
    assert np.allclose(t.gamma[:, 0, 0], np.hypot(np.arange(0, 12, 2.0), np.arange(1, 12, 2.0)))  # radius 1: d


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
    stick = Rectangle(4.0, 0.2, 0.0)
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
        pa, pb = BED.outline(a), BED.outline(b)
        sampled = np.min(np.linalg.norm(pa[:, None] - pb[None], axis=-1))
        assert sampled >= d - 1e-9


# -- Eq 4's basis on thin footprints (issue 24) ---------------------------------------------------------


def test_a_footprint_too_thin_for_its_length_is_refused_with_the_margin_it_needs():
    """A 10 x 0.2 m plank without margin has r . n = 0.02 at the end of its long side, below the 0.05
    floor of det E: the floor would shrink there a velocity the field should leave unchanged (by 60 %).
    Refused, naming the margin that makes it acceptable; that margin is accepted."""
    from furniture_dsm.errors import ConfigError
    from furniture_dsm.law import Params
    from furniture_dsm.law.inputs import check_body
    from furniture_dsm.scenario import scenario_from_dict

    plank = dict(name="plank", shape="rectangle", length=10, width=0.2, margin=0.0, start=[0, 5, 0],
                 controlled=False)
    bed = dict(name="bed", shape="rectangle", length=2, width=1, margin=0.9, start=[0, 0, 0], goal=[3, 0, 0])
    with pytest.raises(ConfigError) as err:
        scenario_from_dict({"agents": [bed, plank]}, "room.yaml")
    assert (err.value.source, err.value.field) == ("room.yaml", "agents[1].margin")
    assert "r . n falls to 0.020" in err.value.problem and "a margin of at least 0.151 m" in err.value.problem
    inputs = Params().inputs
    check_body(Rectangle(10.0, 0.2, 0.151), 1.0, inputs, "x")  # the margin it names is enough
    check_body(Rectangle(2.0, 1.0, 0.0), 1.0, inputs, "x")  # a bed without margin is fine (0.45)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.1, 12.0), st.floats(0.05, 3.0), st.floats(0.0, 1.5), st.floats(-np.pi, np.pi),
       st.floats(1.0, 3.0), st.floats(-2.0, 2.0), st.floats(-2.0, 2.0))
def test_on_and_outside_every_accepted_footprint_the_basis_is_exact(length, width, margin, angle, level, vx, vy):
    """For every footprint the loader accepts, det E = r . n >= the floor on its inflated boundary and
    outside it, so the modulation's inversion is exact there: with delta = 0 it returns the velocity it
    was given (before, a plank's boundary shrank it by up to 60 %)."""
    from furniture_dsm.errors import ConfigError
    from furniture_dsm.law.modulation import MIN_BASIS_DETERMINANT, modulate

    from furniture_dsm.law import Params
    from furniture_dsm.law.inputs import check_body

    shape = Rectangle(length, width, margin)
    try:
        check_body(shape, 1.0, Params().inputs, "x")
    except ConfigError:
        return  # refused: covered above
    d = np.array([np.cos(angle), np.sin(angle)])
    lo, hi = 0.0, 50.0  # the point along the ray where Gamma = level
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if shape.gamma(np.array([mid * d]), (0.0, 0.0, 0.0))[0] < level else (lo, mid)
    f = shape.field(np.array([hi * d]), (0.0, 0.0, 0.0))
    r, n = f.reference[0], f.normal[0]
    assert r @ n >= MIN_BASIS_DETERMINANT - 1e-9
    out = modulate(vx, vy, 0.0, 0.0, n[0], n[1], r[0], r[1], 0.0, False)
    np.testing.assert_allclose(out, (vx, vy), rtol=0, atol=1e-12)
