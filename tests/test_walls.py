"""Walls (issue 26): law.walls' kernels, walls in the law (Eq 2-8, 13-16, the stops), the wall metrics,
and rooms, corridors and a doorway run end to end in the in-process simulator."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from furniture_dsm.law import Bodies, Circle, Params, Rectangle, compute_twists, load_params
from furniture_dsm.law.layout import pack_params
from furniture_dsm.law.stages import control_points, neighbour_fields, with_walls
from furniture_dsm.law.modulation import MIN_BASIS_DETERMINANT, modulate_point
from furniture_dsm.law.shapes.base import basis_problem
from furniture_dsm.law.walls import (NO_WALLS, PackedWalls, Wall, box_segment_distance, footprint_wall_distance,
                                     pack_walls, segment_field, wall_field)
from furniture_dsm.scenario import load_scenario, scenario_from_dict
from furniture_sim.metrics import compute_metrics
from furniture_sim.simulator import Trajectory, simulate

P = Params()
PRM = pack_params(P)
BED = Rectangle(2.1, 1.0, 0.9)
L_WALL = Wall(((0.0, 0.0), (4.0, 0.0), (4.0, 4.0)), 0.2, 0.9)  # an L: a joint at (4, 0)


def _field(wall: Wall, x, y):
    packed = pack_walls([wall])
    return wall_field(float(x), float(y), packed.segments, 0, len(packed.segments))


# -- the kernels --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("point, gamma, normal", [
    ((2.0, 3.0), 3.0, (0.0, 1.0)),  # beside the segment: 3 m from the centreline, radius 1
    ((2.0, -1.0), 1.0, (0.0, -1.0)),  # on the inflated boundary (Eq 8's Gamma = 1)
    ((6.0, 0.0), 2.0, (1.0, 0.0)),  # beyond its end: round cap
    ((-1.0, -1.0), math.sqrt(2.0), (-math.sqrt(0.5), -math.sqrt(0.5))),
    ((2.0, 0.5), 0.5, (0.0, 1.0)),  # inside: 1 + sd / radius
    ((2.0, 0.0), 0.0, (0.0, 1.0)),  # on the centreline: 0, and the segment's left normal
])
def test_segment_field_hand_values(point, gamma, normal):
    g, sd, nx, ny, rx, ry = segment_field(point[0], point[1], 0.0, 0.0, 4.0, 0.0, 1.0)
    assert g == pytest.approx(gamma, abs=1e-12)
    assert (nx, ny) == pytest.approx(normal, abs=1e-12)
    assert (rx, ry) == (nx, ny)  # r from the closest point of the centreline: r = n (Eq 4)
    assert sd == pytest.approx(g - 1.0, abs=1e-12)  # radius 1: 1 + sd outside, 1 + sd / radius inside


@pytest.mark.parametrize("point, gamma, normal", [
    ((5.0, -1.0), math.sqrt(2.0), (math.sqrt(0.5), -math.sqrt(0.5))),  # outside the joint: its round corner
    ((3.0, 2.0), 1.0, (-1.0, 0.0)),  # inside the L, nearer the second segment
    ((2.0, 1.5), 1.5, (0.0, 1.0)),  # inside the L, nearer the first
    ((2.0, 2.0), 2.0, (0.0, 1.0)),  # equidistant (the bisector): the first segment's
])
def test_wall_field_at_a_joint_is_the_nearest_segments(point, gamma, normal):
    g, _, nx, ny, rx, ry = _field(L_WALL, *point)
    assert g == pytest.approx(gamma, abs=1e-12)
    assert (nx, ny) == pytest.approx(normal, abs=1e-12) and (rx, ry) == (nx, ny)


walls_st = st.builds(
    lambda pts, t, m, closed: Wall(tuple(map(tuple, pts + ([pts[0]] if closed else []))), t, m),
    st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), min_size=2, max_size=5, unique=True).filter(
        lambda p: min(math.dist(a, b) for a, b in zip(p, p[1:])) > 0.05),
    st.floats(0.05, 0.5), st.floats(0.0, 1.0), st.booleans())
points_st = st.tuples(st.floats(-8, 8), st.floats(-8, 8))


@given(walls_st, points_st, st.floats(0, 2 * math.pi), st.floats(1e-6, 0.3))
@settings(max_examples=300)
def test_wall_distance_is_continuous_at_joints(wall, p, angle, step):
    """The distance is the smallest over the segments: 1-Lipschitz (hence continuous, at joints too),
    and Gamma with it."""
    q = (p[0] + step * math.cos(angle), p[1] + step * math.sin(angle))
    g1, sd1, *_ = _field(wall, *p)
    g2, sd2, *_ = _field(wall, *q)
    assert abs(sd1 - sd2) <= step * (1 + 1e-9) + 1e-12
    radius = 0.5 * wall.thickness + wall.margin
    assert abs(g1 - g2) <= step * max(1.0, 1.0 / radius) * (1 + 1e-9) + 1e-12


@given(walls_st, points_st)
@settings(max_examples=300)
def test_the_basis_determinant_never_hits_the_floor_outside_a_wall(wall, p):
    """Eq 4: det E = r . n = 1 on and outside every wall, however thin and long (a plank faked from a
    rectangle fell below the floor)."""
    g, _, nx, ny, rx, ry = _field(wall, *p)
    assume(g >= 1.0)
    assert rx * nx + ry * ny == pytest.approx(1.0, abs=1e-12)
    assert rx * nx + ry * ny > MIN_BASIS_DETERMINANT


def test_a_thin_long_wall_is_exact_where_a_rectangle_faking_it_was_refused():
    """The bug of issue 26: a 10 x 0.2 m plank with a 0.1 m margin is refused (its r . n falls to 0.04 at
    the end of its long side, below the floor); with 0.3 m it passes, r leaning 85 degrees from n there
    (r . n = 0.08). The same wall as a Wall has r . n = 1 at both."""
    assert basis_problem(Rectangle(10.0, 0.2, 0.1)) is not None
    plank = Rectangle(10.0, 0.2, 0.3)
    assert basis_problem(plank) is None
    f = plank.field(np.array([[5.0, 0.4]]), (0.0, 0.0, 0.0))  # the end of its long side, on its margin
    assert float(np.sum(f.reference * f.normal)) == pytest.approx(0.08, abs=1e-3)
    for margin in (0.1, 0.3):
        wall = Wall(((-5.0, 0.0), (5.0, 0.0)), 0.2, margin)
        g, _, nx, ny, rx, ry = _field(wall, 5.0, 0.1 + margin)
        assert g == pytest.approx(1.0) and rx * nx + ry * ny == pytest.approx(1.0)


def _boundary_point(wall, segment, t, side):
    """A point on the wall's inflated boundary over ``segment`` at parameter ``t``, or None where another
    segment covers it."""
    (ax, ay), (bx, by) = wall.segments[segment]
    length = math.hypot(bx - ax, by - ay)
    radius = 0.5 * wall.thickness + wall.margin
    n = (-(by - ay) / length * side, (bx - ax) / length * side)
    p = (ax + t * (bx - ax) + radius * n[0], ay + t * (by - ay) + radius * n[1])
    return p


def _modulated(wall, p, v):
    g, _, nx, ny, rx, ry = _field(wall, *p)
    return modulate_point(v[0], v[1], np.array([g]), np.array([[nx, ny]]), np.array([[rx, ry]]), np.zeros((1, 2)),
                          np.ones(1), 1, P.modulation.gamma_floor, P.modulation.priority_exponent_max,
                          P.modulation.weight_epsilon, False), (nx, ny), g


@given(walls_st, st.data(), st.floats(0.0, 1.0), st.sampled_from([-1.0, 1.0]), st.floats(0, 2 * math.pi),
       st.floats(0.01, 1.0))
@settings(max_examples=300)
def test_impenetrability_eq8_on_a_walls_margin(wall, data, t, side, angle, speed):
    """Eq 8: a control point on the margin's boundary keeps no velocity into the wall, whatever its
    velocity (the modulation with the wall's Gamma, normal and reference)."""
    segment = data.draw(st.integers(0, len(wall.segments) - 1))
    p = _boundary_point(wall, segment, t, side)
    _, sd, *_ = _field(wall, *p)
    assume(abs(sd) < 1e-9)  # not covered by another segment
    (mx, my), (nx, ny), _ = _modulated(wall, p, (speed * math.cos(angle), speed * math.sin(angle)))
    assert mx * nx + my * ny >= -1e-9


@given(st.floats(2.0, 30.0), st.floats(0.05, 0.5), st.floats(0.0, 1.5), st.floats(0.1, 0.9), st.floats(0.0, 5.0),
       st.floats(-math.pi / 2, math.pi / 2), st.floats(0.05, 1.0), st.floats(-math.pi, math.pi))
@settings(max_examples=300)
def test_a_velocity_along_or_away_from_a_wall_never_shrinks(length, thickness, margin, t, gap, angle, speed, yaw):
    """Far from its ends, a long thin wall leaves the velocity's normal part unchanged when it points away
    (no tail effect) and multiplies its tangent part by 1 + 1/Gamma (Eq 5): the speed never shrinks (a
    faked plank's floored determinant shrank it)."""
    c, s = math.cos(yaw), math.sin(yaw)
    wall = Wall(((0.0, 0.0), (length * c, length * s)), thickness, margin)
    radius = 0.5 * thickness + margin
    normal = (-s, c)
    p = (t * length * c + (radius + gap) * normal[0], t * length * s + (radius + gap) * normal[1])
    tangent = (c, s)
    v = (speed * (math.sin(angle) * tangent[0] + math.cos(angle) * normal[0]),
         speed * (math.sin(angle) * tangent[1] + math.cos(angle) * normal[1]))  # v . n >= 0
    (mx, my), (nx, ny), g = _modulated(wall, p, v)
    assert mx * nx + my * ny == pytest.approx(v[0] * nx + v[1] * ny, abs=1e-12)
    assert mx * tangent[0] + my * tangent[1] == pytest.approx((1 + 1 / g) * (v[0] * c + v[1] * s), abs=1e-12)
    assert math.hypot(mx, my) >= speed * (1 - 1e-12)


@pytest.mark.parametrize("pose, segment, distance", [
    ((0.0, 0.0, 0.0), (-5.0, 2.0, 5.0, 2.0), 1.5),  # a 2 x 1 box (core) 1.5 m below a wall's centreline
    ((0.0, 0.0, math.pi / 2), (-5.0, 2.0, 5.0, 2.0), 1.0),  # turned: its end 1 m from it
    ((0.0, 0.0, 0.0), (3.0, -1.0, 3.0, 1.0), 2.0),  # a segment ahead of its end face
    ((0.0, 0.0, 0.0), (2.0, 1.5, 3.0, 2.5), math.hypot(1.0, 1.0)),  # nearest its corner
    ((0.0, 0.0, 0.0), (-5.0, 0.3, 5.0, 0.3), -0.2),  # crossing it: minus the depth along its normal
    ((0.0, 0.0, 0.0), (-5.0, 0.5, 5.0, 0.5), 0.0),  # touching
])
def test_box_segment_distance_hand_values(pose, segment, distance):
    d = box_segment_distance(*pose, 1.0, 0.5, *segment)
    assert d == pytest.approx(distance, abs=1e-12)


def test_footprint_wall_distance_of_a_circle_and_a_bed():
    room = Wall(((-5.0, -3.0), (5.0, -3.0), (5.0, 3.0), (-5.0, 3.0), (-5.0, -3.0)), 0.2, 0.9)
    person, bed = Circle(0.3, 0.6), BED
    d = footprint_wall_distance([[4.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [person.half_extents, bed.half_extents],
                                [person.body_rounding, bed.body_rounding], [room])
    np.testing.assert_allclose(d[:, 0], [1.0 - 0.3 - 0.1, 2.0 - 0.5 - 0.1], atol=1e-12)


# -- walls in the law ---------------------------------------------------------------------------------------

def _bed_rows(pose, priority=1.0):
    return Bodies.from_shapes([BED], [pose], priority=[priority])


def test_with_walls_appends_one_column_per_wall_static_and_of_ratio_1():
    me = _bed_rows((0.0, 0.0, 0.3)).packed[0]
    arm, _, k = control_points(me, math.cos(0.3), math.sin(0.3))
    walls = pack_walls([L_WALL, Wall(((-9.0, 5.0), (9.0, 5.0)), 0.2, 0.3)])
    empty = neighbour_fields(me[0], me[1], arm, 1 + k, 1.0, np.empty((0, me.shape[0])), np.zeros(0, np.int64))
    bare = with_walls(empty, me[0], me[1], arm, 1 + k, NO_WALLS.segments, NO_WALLS.start)
    assert [a.shape for a in bare] == [a.shape for a in empty]  # no walls: no column
    gamma, normal, reference, velocity, ratio = with_walls(empty, me[0], me[1], arm, 1 + k, walls.segments,
                                                           walls.start)
    assert gamma.shape == (1 + k, 2) and normal.shape == reference.shape == (1 + k, 2, 2)
    assert np.all(velocity == 0.0) and np.all(ratio == 1.0)  # static; Eq 7 with p_self / p_wall = 1
    for p, (px, py) in enumerate(np.vstack([[0.0, 0.0], arm[:k]])):
        assert gamma[p, 0] == _field(L_WALL, px, py)[0]


def test_a_walls_reaction_does_not_depend_on_the_agents_priority():
    """Eq 7: a wall counts as p_self / p_wall = 1, so a person's or an urgent bed's own priority does not
    weaken its reaction to a wall (a wall of fixed priority would be ignored by a priority-1000 agent
    until contact, and stop every approach of a low-priority one)."""
    wall = [Wall(((-5.0, 1.6), (5.0, 1.6)), 0.2, 0.9)]
    cmds = [compute_twists(_bed_rows((0.0, 0.0, 0.0), p), [[4.0, 1.0, 0.0]], Bodies.from_shapes([], np.zeros((0, 3))),
                           np.zeros((1, 0), bool), P, law, walls=wall).twist
            for law in ("drag-hdsm", "yield-hdsm") for p in (1e-3, 1.0, 1e3)]
    for a in (0, 3):
        np.testing.assert_array_equal(cmds[a], cmds[a + 1])
        np.testing.assert_array_equal(cmds[a], cmds[a + 2])


def test_the_safety_module_pushes_from_a_wall_only_within_its_narrower_critical_region():
    """Eq 13-15 with a wall's factor safety.wall_factor (0.5): critical below Gamma 1 + 0.5 (Gamma_c - 1),
    1.5 far from the goal, where a neighbour is critical below 2."""
    none = Bodies.from_shapes([], np.zeros((0, 3)))
    for y, pushed in ((1.4, False), (1.8, True)):  # control points' Gamma 1.7 and 1.3 from the wall at 3.1
        wall = [Wall(((-9.0, 3.1), (9.0, 3.1)), 0.2, 0.9)]
        cmd = compute_twists(_bed_rows((0.0, y, 0.0)), [[8.0, y, 0.0]], none, np.zeros((1, 0), bool), P, "safe-hdsm",
                             walls=wall)
        assert bool(cmd.safety_active[0]) == pushed
        assert (cmd.twist[0, 1] < -1e-6) == pushed  # away from the wall above
        assert cmd.min_gamma[0] == pytest.approx(1.0 + 3.1 - y - 1.0)


def test_the_stops_hold_a_control_point_at_a_walls_stop_zone():
    """Sec VI: safe-hdsm stops (Gamma <= Gamma_stop at a control point, against a wall as against a
    neighbour); yield-hdsm removes only the approach (a one-sided row per control point)."""
    none = Bodies.from_shapes([], np.zeros((0, 3)))
    wall = [Wall(((-9.0, 1.15), (9.0, 1.15)), 0.2, 0.9)]  # the bed's axis at 0.1: Gamma 1.05 at its points
    goal = [[0.0, 6.0, 0.0]]  # behind the wall
    cmd = compute_twists(_bed_rows((0.0, 0.1, 0.0)), goal, none, np.zeros((1, 0), bool), P, "safe-hdsm", walls=wall)
    assert cmd.emergency_stop[0] and np.all(cmd.twist == 0.0)
    cmd = compute_twists(_bed_rows((0.0, 0.1, 0.0)), goal, none, np.zeros((1, 0), bool), P, "yield-hdsm", walls=wall)
    vx, vy, omega = cmd.twist[0]
    for arm_x in (0.42, -0.42):  # each control point's velocity toward the wall (normal (0, -1) out of it)
        assert vy + omega * arm_x <= 1e-9


@pytest.mark.parametrize("law", ["hdsm", "drag-hdsm", "safe-hdsm", "yield-hdsm"])
@given(st.floats(-4.0, 4.0), st.floats(0, 2 * math.pi), st.floats(-4.0, 4.0))
@settings(max_examples=40)
def test_a_person_on_a_walls_margin_is_never_commanded_into_it(law, x, angle, goal_x):
    """Eq 8 through the whole law: a circle (its one control point at its centre) on a wall's margin,
    with a goal anywhere behind the wall, gets no velocity into the wall."""
    wall = [Wall(((-6.0, 0.0), (6.0, 0.0)), 0.2, 0.9)]
    person = Bodies.from_shapes([Circle(0.3, 0.6)], [[x, 1.0, angle]])  # Gamma 1 at its centre
    none = Bodies.from_shapes([], np.zeros((0, 3)))
    cmd = compute_twists(person, [[goal_x, -3.0, 0.0]], none, np.zeros((1, 0), bool), P, law, walls=wall)
    assert cmd.twist[0, 1] >= -1e-9


def _scenes():
    rng = np.random.default_rng(26)
    for _ in range(20):
        n = int(rng.integers(1, 6))
        shapes = [BED if rng.random() < 0.7 else Circle(0.3, 0.6) for _ in range(n)]
        pose = np.column_stack([rng.uniform(-4, 4, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
        twist = rng.normal(0.0, 0.3, (n, 3))
        goals = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
        yield Bodies.from_shapes(shapes, pose, twist, priority=rng.choice([1.0, 2.0, 1e3], n)), goals


@pytest.mark.parametrize("law", ["hdsm", "soft-hdsm", "drag-hdsm", "safe-hdsm", "yield-hdsm"])
def test_without_walls_the_commands_are_bit_for_bit_the_same(law):
    """No walls (omitted, None, an empty tuple, the empty PackedWalls) is one compiled path with no wall
    column: the same commands, to the last bit, on random scenes (the law before walls is pinned by
    tests/test_controller_regression.py and by :func:`test_scenarios_run_bit_for_bit_as_before_walls`)."""
    for bodies, goals in _scenes():
        visible = ~np.eye(len(bodies), dtype=bool)
        ref = compute_twists(bodies, goals, bodies, visible, P, law)
        for walls in (None, (), [], NO_WALLS, PackedWalls(np.empty((0, 6)), np.zeros(1, np.int64))):
            cmd = compute_twists(bodies, goals, bodies, visible, P, law, walls=walls)
            for field in ("twist", "emergency_stop", "safety_active", "min_gamma", "bad_input"):
                assert np.array_equal(getattr(cmd, field), getattr(ref, field)), field


#: sha256 (first 16 hex digits) of the pose and twist arrays of 200 steps of each scenario file, computed
#: by the code before walls (commit fd66292) on this project's machine (numpy, numba, libm as installed).
BEFORE_WALLS = {
    ("assistive_room", "hdsm"): "e7dd18659ed66942",
    ("assistive_room", "yield-hdsm"): "e00924a3d4194a8b",
    ("fig6_equal", "drag-hdsm"): "bb118bc4efd1f328",
    ("fig6_equal", "hdsm"): "00926fe7559b9cbd",
    ("fig6_priority", "yield-hdsm"): "430dff97ab8b12eb",
    ("fig7_passage", "drag-hdsm"): "e545eb57dac080d8",
    ("three_beds", "safe-hdsm"): "2cdbbf61351b7fc2",
    ("three_beds", "yield-hdsm"): "cb99c169d5b76cc1",
    ("ward", "safe-hdsm"): "5f4ca6287da07a36",
    ("ward", "yield-hdsm"): "7d3a51464f079b52",
}


@pytest.mark.parametrize("name, law", sorted(BEFORE_WALLS))
def test_scenarios_run_bit_for_bit_as_before_walls(repo_root, name, law):
    scenario = load_scenario(repo_root / "config" / "scenarios" / f"{name}.yaml")
    assert scenario.walls == ()
    traj = simulate(scenario, P, law, max_steps=200).trajectory
    digest = hashlib.sha256(np.ascontiguousarray(traj.pose).tobytes() + np.ascontiguousarray(traj.twist).tobytes())
    assert digest.hexdigest()[:16] == BEFORE_WALLS[(name, law)]


# -- metrics and trajectories -------------------------------------------------------------------------------

def _parked(y, controlled=True, walls=None):
    walls = [Wall(((-5.0, 2.5), (5.0, 2.5)), 1.0, 0.9)] if walls is None else walls  # its surface at y = 2
    return Trajectory.from_footprints([BED], ["bed"], [[0.0, y, 0.0]], [1.0], [controlled], [0.0, 0.05],
                                      [[[0.0, y, 0.0]], [[0.0, y, 0.0]]], np.zeros((2, 1, 3)), walls=walls)


def test_the_wall_clearance_metric_is_the_footprints_distance_to_the_walls_surface():
    m = compute_metrics(_parked(0.5), P)  # its side at 1.0, the wall's surface at 2.0
    assert m.wall_clearance == pytest.approx(1.0, abs=1e-12) and not m.overlap
    assert m.wall_min_gamma == pytest.approx(1.0 + (2.5 - 0.5) - (0.5 + 0.9), abs=1e-12)
    touching = compute_metrics(_parked(1.5), P)
    assert touching.wall_clearance == 0.0 and touching.overlap  # contact counts
    assert compute_metrics(_parked(1.8), P).wall_clearance == pytest.approx(-0.3, abs=1e-12)
    table = compute_metrics(_parked(1.5, controlled=False), P)  # a body nobody controls may stand against it
    assert table.wall_clearance == math.inf and table.agent_wall_clearance[0] == 0.0
    bare = compute_metrics(_parked(0.5, walls=()), P)
    assert bare.wall_clearance == math.inf and bare.wall_min_gamma == math.inf and not bare.overlap


def test_a_trajectory_keeps_its_walls_through_the_npz(tmp_path):
    traj = _parked(0.5, walls=[L_WALL, Wall(((0.0, 5.0), (1.0, 5.0)), 0.3, 0.0)])
    assert Trajectory.load(traj.save(tmp_path / "t.npz")).walls == traj.walls
    bare = _parked(0.5, walls=())
    with np.load(bare.save(tmp_path / "b.npz")) as data:
        assert "walls" not in data  # the format without walls is the format before them
    assert Trajectory.load(tmp_path / "b.npz").walls == ()


# -- rooms, corridors and a doorway, end to end -------------------------------------------------------------

def _run(repo_root, name, law):
    scenario = load_scenario(repo_root / "config" / "scenarios" / f"{name}.yaml")
    params = load_params()
    result = simulate(scenario, params, law)
    return scenario, result, compute_metrics(result.trajectory, params)


@pytest.mark.parametrize("name, law", [("corridor", "yield-hdsm"), ("room", "yield-hdsm"),
                                             ("room", "safe-hdsm"), ("doorway", "yield-hdsm"),
                                             ("doorway", "safe-hdsm")])
def test_beds_reach_their_goals_between_walls_without_touching_them(repo_root, name, law):
    """The corridor (4 m wide: two beds meet head-on and swap ends), the room (10 x 6 m, closed by four
    walls: two beds swap ends) and the doorway (a bed turns into a 2 m door and through it)."""
    scenario, result, m = _run(repo_root, name, law)
    assert scenario.walls
    assert result.converged, result.stopped_by
    assert m.wall_clearance > 0.0 and not m.overlap and not m.virtual_collision
    assert m.wall_min_gamma >= 1.0  # no control point inside a wall's margin
    assert result.first_virtual_collision_step is None


def test_safe_hdsm_stalls_in_the_corridor_without_touching_a_wall(repo_root):
    """A known limit (docs/interpretation.md #41): safe-hdsm's printed emergency stop freezes the two beds
    where they meet in the corridor (a fixed point); the walls are kept clear all the same."""
    _, result, m = _run(repo_root, "corridor", "safe-hdsm")
    assert m.wall_clearance > 0.0 and not m.overlap and m.wall_min_gamma >= 1.0


def test_a_wall_across_a_beds_path_is_never_crossed(repo_root):
    """A bed sent to a goal behind a wall (6 m across it; the wall 8 m long) goes round it or not at all:
    every law keeps it off the wall; the laws with a stop keep its control points out of the margin."""
    data = {"agents": [dict(name="bed", shape="rectangle", length=2.1, width=1.0, margin=0.9, start=[0, -3, 0],
                            goal=[0.5, 3.0, 0.0])],
            "walls": [dict(points=[[-4.0, 0.0], [4.0, 0.0]], thickness=0.2, margin=0.9)]}
    scenario = scenario_from_dict(data)
    for law in ("hdsm", "drag-hdsm", "safe-hdsm", "yield-hdsm"):
        result = simulate(scenario, P, law, max_steps=400)
        m = compute_metrics(result.trajectory, P)
        assert m.wall_clearance > 0.0, law
        if law in ("safe-hdsm", "yield-hdsm"):
            assert m.wall_min_gamma >= 1.0, law


def test_the_field_tool_sees_the_walls(repo_root, tmp_path):
    """furniture-field on a scene with walls: the agent's command is the simulator's first one (walls
    included), and the point field keeps no velocity into a wall on its margin (Eq 8)."""
    from furniture_sim.field import compute_field, point_field, scene_at_start
    from furniture_sim.field_plot import draw_field
    from furniture_sim.simulator import Simulation

    scenario = load_scenario(repo_root / "config" / "scenarios" / "doorway.yaml")
    params = load_params()
    scene = scene_at_start(scenario, params, "bed")
    assert scene.walls == scenario.walls
    arrays = compute_field(scene, n=20)
    np.testing.assert_array_equal(arrays.command.twist, Simulation(scenario, params).commands().twist)
    assert arrays.wall_gamma.shape == (20, 20, 3)
    on_margin = np.array([[-3.0, -0.1 - 0.8], [3.0, 0.1 + 0.8]])  # below and above the door's wall
    v = point_field(scene, on_margin)
    assert v[0, 1] <= 1e-9 and v[1, 1] >= -1e-9
    assert draw_field(scene, arrays, tmp_path / "f.png", "doorway").stat().st_size > 10_000
