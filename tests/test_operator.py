"""Shared control (furniture_dsm.agent.operator): the virtual goal that the law's attractors (Eq 1, 9) map
back to the operator's twist, and the law around it."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from furniture_dsm.agent.operator import MAX_YAW_OFFSET, OperatorInput, parse_operators, virtual_goal
from furniture_dsm.errors import ConfigError
from furniture_dsm.law import Bodies, Circle, Params, Rectangle, body_to_map_twist, compute_twists

P = Params()
BED = Rectangle(2.0, 1.0, 0.9)
PERSON = Circle(0.3, 0.5)


def _command(footprint, pose, goal, law, neighbours=(), neighbour_poses=()):
    me = Bodies.from_shapes([footprint], [pose])
    if neighbours:
        others = Bodies.from_shapes(list(neighbours), list(neighbour_poses))
        return compute_twists(me, [goal], others, np.ones((1, len(others)), bool), P, law)
    return compute_twists(me, [goal], me, np.zeros((1, 1), bool), P, law)


@given(x=st.floats(-50, 50), y=st.floats(-50, 50), yaw=st.floats(-math.pi, math.pi),
       vx=st.floats(-0.7, 0.7), vy=st.floats(-0.7, 0.7), omega=st.floats(-1.0, 1.0))
def test_the_virtual_goal_gives_back_the_operators_twist_in_free_space(x, y, yaw, vx, vy, omega):
    """Eq 1 and Eq 9 inverted: in free space the law without the drag heading (soft-hdsm: Eq 9-10 and the
    Eq 6 fit) commands exactly the operator's twist (map frame), within the speed limits."""
    pose = np.array([x, y, yaw])
    goal = virtual_goal(pose, [vx, vy, omega], P.modulation.linear_gain, P.drag.angular_gain)
    cmd = _command(BED, pose, goal, "soft-hdsm")
    want = body_to_map_twist(np.array([[vx, vy, omega]]), np.array([yaw]))[0]
    speed = math.hypot(vx, vy)
    if speed > P.limits.max_linear_speed:
        want[:2] *= P.limits.max_linear_speed / speed
    assert cmd.twist[0] == pytest.approx(want, abs=1e-6)


def test_the_virtual_goal_bounds_the_turn_below_a_half_turn():
    """A pi-symmetric bed aims at the nearer of goal and goal + pi: the heading offset stays below pi/2 so
    that the operator's turn is never read as the opposite one."""
    g = virtual_goal([0.0, 0.0, 0.0], [0.0, 0.0, 100.0], 1.0, 3.0)
    assert g[2] == MAX_YAW_OFFSET < math.pi / 2
    assert virtual_goal([0.0, 0.0, 0.0], [0.0, 0.0, -100.0], 1.0, 3.0)[2] == -MAX_YAW_OFFSET
    # body frame: 'ahead' for a bed facing +y is +y in the map
    assert virtual_goal([1.0, 2.0, math.pi / 2], [0.5, 0.0, 0.0], 1.0, 3.0)[:2] == pytest.approx([1.0, 2.5])


def _steered(law, person_xy, twist_body, steps=160, dt=0.05):
    """Roll a bed out for ``steps`` Euler steps, steered all along by the operator's ``twist_body`` at a
    person standing at ``person_xy``; returns the smallest Gamma of the person's margin at the bed's control
    points and of the bed's margin at the person's, and the bed's displacement (m, map)."""
    from furniture_sim.metrics import snapshot_gamma

    pose = np.zeros(3)
    person = np.array([*person_xy, 0.0])
    fps = [BED, PERSON]
    worst = np.inf
    for _ in range(steps):
        goal = virtual_goal(pose, twist_body, P.modulation.linear_gain, P.drag.angular_gain)
        cmd = _command(BED, pose, goal, law, [PERSON], [person])
        pose = pose + dt * cmd.twist[0]
        g = snapshot_gamma(np.array([pose, person]), Bodies.from_shapes(fps, [pose, person]))
        worst = min(worst, float(g[0, 1]), float(g[1, 0]))
    return worst, pose[:2]


@pytest.mark.parametrize("law", ["safe-hdsm", "yield-hdsm"])
@settings(max_examples=30)  # each example is an 8 s roll-out (160 law calls)
@given(bearing=st.floats(-0.6, 0.6), gap=st.floats(0.8, 3.0), speed=st.floats(0.2, 1.0),
       turn=st.floats(-0.3, 0.3))
def test_an_operator_steering_at_a_person_never_breaches_the_margin(law, bearing, gap, speed, turn):
    """Impenetrability under shared control: whatever the operator does (straight at a person standing
    0.8-3 m beyond the margins, off the line by up to 0.6 rad, 0.2-1 m/s, turning), the law keeps every
    control point out of the other's margin (no virtual collision) for 8 s of steering."""
    reach = 1.0 + BED.margin + PERSON.radius  # the bed's front + its margin + the person's radius
    person = (reach + gap) * np.array([math.cos(bearing), math.sin(bearing)])
    worst, _ = _steered(law, person, [speed * math.cos(bearing), speed * math.sin(bearing), turn])
    assert worst > 1.0


def test_the_operator_moves_the_bed_where_nothing_is_in_the_way():
    """The same roll-out with the person far off: the bed goes the operator's way (0.5 m/s for 8 s). (Nearer,
    the modulation speeds up motion past the person, Eq 5's tangential eigenvalue 1 + delta: 6 m to the side,
    the bed makes 5.1 m of the operator's 4; 60 m off, 4.13 m: delta ~ 1/Gamma never quite vanishes.)"""
    worst, moved = _steered("safe-hdsm", (0.0, 60.0), [0.5, 0.0, 0.0])
    assert 4.0 <= moved[0] <= 4.2 and abs(moved[1]) < 0.05 and worst > 1.0


def test_an_operator_steers_while_it_speaks_then_the_goal_is_back():
    op = OperatorInput(0.5)
    goal = np.array([5.0, 0.0, 0.0])
    pose = np.array([0.0, 0.0, 0.0])
    assert op.goal(pose, goal, P, 0.0) is goal and not op.steering(0.0)
    assert op.command([0.2, 0.0, 0.0], "/teleop", 10.0)  # starts a spell
    assert not op.command([0.3, 0.0, 0.0], "/teleop", 10.2)  # goes on
    assert op.goal(pose, goal, P, 10.6) == pytest.approx([0.3, 0.0, 0.0])
    assert op.goal(pose, goal, P, 10.7) is goal  # 0.5 s of silence
    assert op.command([0.1, 0.0, 0.0], "/teleop", 11.0)  # a new spell


@pytest.mark.parametrize("text, want", [("", ()), ("  ", ()), ("*", ("*",)), ("/teleop", ("/teleop",)),
                                        ("/teleop, /ward/joy", ("/teleop", "/ward/joy"))])
def test_operator_lists(text, want):
    assert parse_operators(text, "parameter", "operators") == want


@pytest.mark.parametrize("text", ["teleop", "/te-leop", "/teleop,", "*,/teleop", "/9x"])
def test_bad_operator_lists_are_one_line(text):
    with pytest.raises(ConfigError, match=r"^parameter: operators: must be empty, '\*' or fully qualified node "):
        parse_operators(text, "parameter", "operators")
