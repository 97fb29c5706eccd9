"""Routes past walls (law.route, docs/interpretation.md #43; not in the paper): the roadmap's geometry, the
aim an agent's attractor heads for, and the rooms family's doors, with routing and without."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from furniture_dsm.law import Bodies, Params, Rectangle, load_params
from furniture_dsm.law.layout import pack_params
from furniture_dsm.law.route import clear_lines, roadmap, route_aims, segment_distances
from furniture_dsm.law.laws import INITIAL_CENTRE
from furniture_dsm.law.stages import control_points, initial_velocities, neighbour_fields
from furniture_dsm.law.walls import NO_WALLS, Wall, pack_walls
from furniture_sim.generator import random_scenario, scene_config
from furniture_sim.rooms import room_kind, room_size
from furniture_sim.simulator import simulate

P = Params()
T, M = 0.2, 0.8  # wall thickness and margin (m)


def _door_room(door_x: float = 0.0, width: float = 2.2) -> list[Wall]:
    """A 10 x 8 m room split at y = 0 by a wall with a door ``width`` wide (between its jambs' surfaces)."""
    box = Wall(((-5.1, -4.1), (5.1, -4.1), (5.1, 4.1), (-5.1, 4.1), (-5.1, -4.1)), T, 0.9)
    left = Wall(((-5.1, 0.0), (door_x - width / 2 - T / 2, 0.0)), T, M)
    right = Wall(((door_x + width / 2 + T / 2, 0.0), (5.1, 0.0)), T, M)
    return [box, left, right]


coords = st.floats(-10.0, 10.0, allow_nan=False)
points = st.tuples(coords, coords)


@given(points, points, points, points)
@settings(max_examples=300)
def test_segment_distance_is_the_least_distance_between_the_segments(p, q, a, b):
    """Against a dense sampling of p-q, each sample's exact distance to a-b: the kernel's distance is
    never above the samples' least, and below it by at most half the sampling step."""
    p, q, a, b = map(np.array, (p, q, a, b))
    t = np.linspace(0.0, 1.0, 4001)[:, None]
    samples = p + t * (q - p)
    ab = b - a
    u = np.clip(((samples - a) @ ab) / max(ab @ ab, 1e-300), 0.0, 1.0)[:, None]
    sampled = np.hypot(*(samples - (a + u * ab)).T).min()
    d = float(segment_distances(p, q, a, b))
    assert d <= sampled + 1e-9
    assert d >= sampled - 0.5 * np.hypot(*(q - p)) / 4000 - 1e-9


def test_segment_distance_hand_values():
    assert segment_distances([0, 0], [2, 2], [0, 2], [2, 0]) == 0.0  # crossing
    assert segment_distances([0, 0], [1, 0], [0, 1], [1, 1]) == pytest.approx(1.0)  # parallel
    assert segment_distances([0, 0], [1, 0], [3, 0], [4, 0]) == pytest.approx(2.0)  # collinear, apart
    assert segment_distances([0, 0], [0, 0], [1, -1], [1, 1]) == pytest.approx(1.0)  # a point


def test_a_line_is_clear_if_it_keeps_the_walls_margin_or_comes_no_nearer_than_its_ends():
    walls = pack_walls([Wall(((0.0, 0.0), (4.0, 0.0)), T, M)])
    radius = walls.segments[:, 4] + walls.segments[:, 5]  # 0.9
    assert clear_lines([0.0, 1.0], [4.0, 1.0], walls.segments, radius)  # 1 m from it all along
    assert clear_lines([0.0, 1.0], [4.0, 0.5], walls.segments, radius)  # its end is nearer: as near as that
    assert not clear_lines([-1.0, 0.5], [5.0, 0.5], walls.segments, radius)  # ends clear, its middle not
    assert clear_lines([0.0, 0.5], [4.0, 0.5], walls.segments, radius)  # a bed sliding along it: no nearer
    assert clear_lines([0.0, 0.5], [4.0, 2.0], walls.segments, radius)  # leaving it
    assert not clear_lines([2.0, 1.0], [2.0, -1.0], walls.segments, radius)  # through it
    assert clear_lines([2.0, 1.0], [2.0, -1.0], NO_WALLS.segments, np.empty(0))


def test_without_walls_or_with_routing_off_the_aims_are_the_goals():
    goals = np.array([[3.0, 4.0, 0.0]])
    assert route_aims(NO_WALLS, [[0.0, 0.0]], goals, P.routing) is None
    off = dataclasses.replace(P.routing, enabled=False)
    assert route_aims(pack_walls(_door_room()), [[0.0, 2.0]], goals, off) is None


def test_a_goal_behind_the_wall_is_reached_through_the_door():
    """The straight line from the start to the goal crosses the wall 2 m beside the door: the aim is on the
    door's side of the room, in the direction of a clear line, and as far as the route is long; once the
    bed is through the door, the goal is in sight and is the aim."""
    walls = pack_walls(_door_room(door_x=2.0))
    start, goal = np.array([0.0, 2.0]), np.array([0.0, -2.0])
    aim = route_aims(walls, [start], [goal], P.routing)[0]
    rm = roadmap(walls, P.routing.clearance_m, P.routing.directions)
    assert not clear_lines(start, goal, rm.segments, rm.radius)
    assert aim[0] > 0.5  # towards the door (x = 2), not straight at the goal
    # a route: down to the door and back, about 2 x hypot(2, 2) m; the aim is that far along the first leg
    assert 5.0 < np.hypot(*(aim - start)) < 7.0
    assert np.allclose(route_aims(walls, [[2.0, -1.2]], [goal], P.routing)[0], goal)  # through the door


@given(st.floats(-4.0, 4.0), st.floats(0.5, 3.5), st.floats(-4.0, 4.0), st.floats(-3.5, -0.5))
@settings(max_examples=200, deadline=None)
def test_an_aim_other_than_the_goal_lies_along_a_clear_line(sx, sy, gx, gy):
    """Wherever a bed stands above the wall and whatever its goal below, the aim is the goal in sight or a
    direction the bed can take without crossing a wall's margin (the line to a node, stretched)."""
    walls = pack_walls(_door_room(door_x=1.0))
    rm = roadmap(walls, P.routing.clearance_m, P.routing.directions)
    start, goal = np.array([sx, sy]), np.array([gx, gy])
    aim = rm.aims([start], [goal])[0]
    if np.allclose(aim, goal):
        return
    direction = (aim - start) / np.hypot(*(aim - start))
    off = rm.nodes - start  # the node the aim was stretched from: on the aim's ray
    across = np.abs(direction[0] * off[:, 1] - direction[1] * off[:, 0]) + np.where(off @ direction > 0, 0.0, 1e9)
    node = rm.nodes[np.argmin(across)]
    assert across.min() < 1e-6
    assert clear_lines(start, node, rm.segments, rm.radius)


def test_the_attractor_heads_for_the_aim_with_the_goals_yaw():
    """initial_velocities' aim moves the attractor (Eq 1, 9); the goal keeps the heading it turns to."""
    me = Bodies.from_shapes([Rectangle(2.0, 1.0, 0.9)], pose=[[0.0, 0.0, 0.0]]).packed[0]
    arm, body, k = control_points(me, 1.0, 0.0)
    empty = neighbour_fields(0.0, 0.0, arm, 1 + k, 1.0, np.empty((0, me.shape[0])), np.zeros(0, np.int64))
    goal, aim = np.array([5.0, 0.0, 0.5]), np.array([0.0, 0.5])
    u, omega0 = initial_velocities(me, goal, aim, arm, body, k, empty, pack_params(P), INITIAL_CENTRE, False, False)
    assert omega0 == pytest.approx(P.drag.angular_gain * 0.5)  # to the goal's yaw, not the aim's direction
    for i in range(k):  # Eq 9 at the aim (0.5 m ahead in +y), Eq 10 at the points
        np.testing.assert_allclose(u[i], [-omega0 * arm[i, 1], 0.5 + omega0 * arm[i, 0]], atol=1e-12)


def test_a_bed_whose_goal_is_behind_the_wall_goes_through_the_door_and_arrives():
    """End to end in the simulator: without routing the bed stalls on the wall's margin where its goal is
    straight behind it; with it, it goes through the door 2 m to the side, never nearer a wall than 0.1 m."""
    from furniture_dsm.scenario import scenario_from_dict
    from furniture_sim.metrics import compute_metrics

    walls = [{"points": [list(p) for p in w.points], "thickness": w.thickness, "margin": w.margin}
             for w in _door_room(door_x=2.0)]
    bed = {"name": "bed0", "shape": "rectangle", "length": 2.1, "width": 1.0, "margin": 0.9,
           "start": [-1.0, 2.2, 0.0], "goal": [-1.0, -2.2, 0.0]}
    scenario = scenario_from_dict({"dt": 0.05, "max_steps": 1000, "law": "yield-hdsm", "agents": [bed],
                                   "walls": walls}, "door")
    params = load_params()
    routed = simulate(scenario, params)
    assert routed.converged and compute_metrics(routed.trajectory, params).wall_clearance > 0.1
    off = dataclasses.replace(params, routing=dataclasses.replace(params.routing, enabled=False))
    assert not simulate(scenario, off).converged


@pytest.mark.long
def test_the_door_scenes_of_a_held_out_seed_converge_with_routing():
    """The rooms family's door kind at seed 1 (a seed the defaults were not chosen on): without routing 6 of
    the 33 stall (measured 2026-12-24), with it every one converges, and none touches a wall."""
    from furniture_sim.metrics import compute_metrics

    config, params = scene_config("rooms"), load_params()
    off = dataclasses.replace(params, routing=dataclasses.replace(params.routing, enabled=False))
    indices = [i for i in range(100) if room_kind(i) == "door"]
    routed = unrouted = 0
    for i in indices:
        scenario = random_scenario(1, room_size(i), i, config, law="yield-hdsm")
        result = simulate(scenario, params)
        routed += result.converged
        assert compute_metrics(result.trajectory, params).wall_clearance > 0.0, i
        unrouted += simulate(scenario, off).converged
    assert routed >= len(indices) - 1 and unrouted <= routed - 4, (routed, unrouted)


def test_the_route_lengths_are_shortest_paths_over_the_clear_lines():
    """Between any two nodes: symmetric, zero to itself, no longer than a clear straight line, and no
    shortcut through a third node (the triangle inequality); the two sides of the wall are joined only
    through the door."""
    walls = pack_walls(_door_room(door_x=1.0))
    rm = roadmap(walls, P.routing.clearance_m, P.routing.directions)
    d, nodes = rm.between, rm.nodes
    assert np.allclose(d, d.T) and np.all(np.diag(d) == 0.0)
    direct = np.hypot(*np.moveaxis(nodes[:, None] - nodes[None, :], -1, 0))
    seen = clear_lines(nodes[:, None], nodes[None, :], rm.segments, rm.radius)
    assert np.all(d[seen] <= direct[seen] + 1e-12) and np.all(d >= direct - 1e-9)
    assert np.all(d[:, :, None] <= d[:, None, :] + d.T[None, :, :] + 1e-9)
    inside = (np.abs(nodes[:, 0]) < 5.0) & (np.abs(nodes[:, 1]) < 4.0)
    above, below = inside & (nodes[:, 1] > 1.2), inside & (nodes[:, 1] < -1.2)
    route = d[np.ix_(above, below)]
    assert np.isfinite(route).all()
    # every route from above to below is at least as long as the one through the door's centre (1, 0)
    through = (np.hypot(*(nodes[above] - [1.0, 0.0]).T)[:, None] + np.hypot(*(nodes[below] - [1.0, 0.0]).T)[None, :])
    assert np.all(route >= through - 1e-9)
