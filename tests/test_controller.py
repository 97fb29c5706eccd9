"""law.controller: the laws composed from their kernels, on small scenes and as invariants."""

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from furniture_dsm.errors import ConfigError
from furniture_dsm.law import (LAW_DESCRIPTIONS, LAWS, Bodies, Circle, Params, Rectangle, compute_twists, law_of,
                               resolve_law, wrap_angle)
from furniture_dsm.law.laws import INITIAL_POINTS, STOP_EMERGENCY, STOP_NONE, STOP_ONE_SIDED
from furniture_dsm.scenario import scenario_from_dict
from furniture_sim.simulator import simulate

P = Params()
BED = Rectangle(2.0, 1.0, 0.9)
PERSON = Circle(0.3, 0.6)


def alone(fp, pose):
    b = Bodies.from_shapes([fp], [pose])
    return b, b.take(np.array([], int)), np.zeros((1, 0), bool)


def bed_agent(name, start, goal, **kw):
    return dict(name=name, shape="rectangle", length=2.0, width=1.0, margin=0.9, start=list(start),
                goal=list(goal), **kw)


# --- the registry of laws ---------------------------------------------------------------------------------


def test_laws_name_their_stages():
    assert list(LAWS) == ["hdsm", "soft-hdsm", "drag-hdsm", "safe-hdsm", "yield-hdsm"] == list(LAW_DESCRIPTIONS)
    assert law_of("hdsm").initial == INITIAL_POINTS and not law_of("hdsm").drag and not law_of("hdsm").safety
    assert law_of("drag-hdsm").drag and not law_of("drag-hdsm").safety and law_of("drag-hdsm").stop == STOP_NONE
    assert law_of("safe-hdsm").safety and law_of("safe-hdsm").stop == STOP_EMERGENCY and not law_of("safe-hdsm").urgency
    assert law_of("recommended") is law_of("yield-hdsm")
    assert law_of("yield-hdsm").stop == STOP_ONE_SIDED and law_of("yield-hdsm").urgency
    with pytest.raises(ConfigError, match="x.yaml: law: unknown law 'orca'"):
        resolve_law("orca", "x.yaml")


def test_free_space_command_is_the_initial_dynamics_eq9_to_eq12():
    bodies, none, vis = alone(BED, (0.0, 0.0, 0.0))
    goal = np.array([[10.0, 0.0, np.pi / 2]])
    cmd = compute_twists(bodies, goal, none, vis, P, "drag-hdsm")
    a1 = 0.5 * 10 / (10 + 0.01) * (1 + np.tanh(2.0 * (10 - 1.5)))
    phi_target = np.pi / 2 + a1 * wrap_angle(0.0 - np.pi / 2)  # phi_d = 0: already aligned with +x
    # symmetric bed: the goal heading pi/2 and -pi/2 are equivalent; the nearer one is -pi/2 or pi/2 (tie)
    assert np.allclose(cmd.twist[0, :2], [1.0, 0.0])
    assert abs(cmd.twist[0, 2]) == pytest.approx(abs(3.0 * phi_target), rel=1e-6)
    assert not cmd.emergency_stop[0] and not cmd.safety_active[0] and not cmd.bad_input[0]
    assert cmd.min_gamma[0] == np.inf


def test_output_shapes_and_no_agents():
    b = Bodies.from_shapes([BED, PERSON], [[0, 0, 0], [3, 0, 0]])
    cmd = compute_twists(b.take(np.array([], int)), np.zeros((0, 3)), b, np.zeros((0, 2), bool), P)
    assert cmd.twist.shape == (0, 3) and cmd.emergency_stop.shape == (0,)
    cmd = compute_twists(b, [[1, 0, 0], [3, 1, 0]], b, ~np.eye(2, dtype=bool), P)
    assert cmd.twist.shape == (2, 3) and cmd.twist.dtype == float and cmd.min_gamma.shape == (2,)
    assert cmd.emergency_stop.dtype == bool and cmd.safety_active.dtype == bool and cmd.bad_input.dtype == bool


# --- behaviour -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("law", list(LAW_DESCRIPTIONS))
def test_lone_bed_reaches_a_goal_6m_away_with_a_90_degree_turn(law):
    sc = scenario_from_dict({"agents": [bed_agent("bed", (0, 0, 0), (6, 0, np.pi / 2))]})
    r = simulate(sc, P, law)
    assert r.converged, r.stopped_by
    assert r.trajectory.t[-1] < 20.0
    end = r.trajectory.pose[-1, 0]
    assert np.hypot(end[0] - 6, end[1]) <= 0.1
    assert abs(wrap_angle(end[2] - np.pi / 2)) <= 0.1 or abs(wrap_angle(end[2] + np.pi / 2)) <= 0.1


def _passage_yaw(law):
    """Heading of a bed when its centre crosses a 4.4 m passage between two chairs."""
    chair = dict(shape="rectangle", length=0.6, width=0.6, margin=0.6, controlled=False)
    sc = scenario_from_dict({"agents": [
        bed_agent("bed", (-6, 0, np.pi / 2), (6, 0, np.pi / 2)),
        dict(name="left", start=[0, 2.2, 0], **chair),
        dict(name="right", start=[0, -2.2, 0], **chair),
    ]})
    r = simulate(sc, P, law)
    x = r.trajectory.pose[:, 0, 0]
    k = int(np.argmax(x >= 0.0))
    assert x[k] >= 0.0, "the bed never reached the passage"
    return r.trajectory.pose[k, 0, 2], r


def test_drag_hdsm_turns_the_long_axis_into_the_motion_before_a_narrow_passage():
    yaw, r = _passage_yaw("drag-hdsm")
    assert abs(np.sin(yaw)) < np.sin(np.radians(20))  # long axis within 20 deg of the motion (+x)
    base_yaw, _ = _passage_yaw("hdsm")
    assert abs(np.sin(base_yaw)) > abs(np.sin(yaw))  # the baseline crosses more broadside


def _head_on(d_centres):
    pose = np.array([[0.0, 0.0, 0.0], [d_centres, 0.0, np.pi]])
    bodies = Bodies.from_shapes([BED, BED], pose, twist=[[0.5, 0, 0], [-0.5, 0, 0]])
    goals = np.array([[10.0, 0.0, 0.0], [-10.0, 0.0, np.pi]])
    return bodies, goals


def test_safety_module_pushes_two_beds_on_a_head_on_course_apart():
    bodies, goals = _head_on(2.8)  # centre Gamma 1.9 < Gamma_c = 2; control points at Gamma 1.5 > Gamma_stop
    vis = ~np.eye(2, dtype=bool)
    safe = compute_twists(bodies, goals, bodies, vis, P, "safe-hdsm")
    drag = compute_twists(bodies, goals, bodies, vis, P, "drag-hdsm")
    assert safe.safety_active.all() and not safe.emergency_stop.any()
    assert safe.twist[0, 0] < 0.0 < safe.twist[1, 0]  # moving apart
    assert drag.twist[0, 0] > safe.twist[0, 0] and drag.twist[1, 0] < safe.twist[1, 0]


def test_head_on_beds_pass_without_virtual_collision_under_safe_hdsm():
    sc = scenario_from_dict({"agents": [bed_agent("a", (0, 0, 0), (10, 0, 0)),
                                        bed_agent("b", (10, 0.2, np.pi), (0, 0.2, np.pi))]})
    from furniture_sim.metrics import compute_metrics

    r = simulate(sc, P, "safe-hdsm")
    m = compute_metrics(r.trajectory, P)
    assert r.converged, r.stopped_by  # they pass each other: a deadlock would not be a pass
    assert not m.virtual_collision and not m.overlap
    assert m.min_gamma >= 1.0


def _cp_gamma(bodies):
    """Smallest Gamma of each bed's margin at the other's control points."""
    from furniture_dsm.law import points_to_map

    cps = points_to_map(bodies.pose, bodies.control_points)
    return [min(BED.gamma(cps[1 - i], tuple(bodies.pose[i]))) for i in range(2)]


def test_emergency_stop():
    bodies, goals = _head_on(2.35)
    assert np.allclose(_cp_gamma(bodies), 1.05)  # control points in the stop band 1 < Gamma <= 1.1
    vis = ~np.eye(2, dtype=bool)
    cmd = compute_twists(bodies, goals, bodies, vis, P, "safe-hdsm")
    assert cmd.emergency_stop.all()
    assert np.all(cmd.twist == 0.0)
    clear, goals = _head_on(2.5)  # Gamma 1.2: outside the band, no stop
    assert not compute_twists(clear, goals, clear, vis, P, "safe-hdsm").emergency_stop.any()


def test_invisible_neighbours_are_ignored():
    bodies, goals = _head_on(2.8)
    seen = compute_twists(bodies, goals, bodies, ~np.eye(2, dtype=bool), P, "safe-hdsm")
    blind = compute_twists(bodies, goals, bodies, np.zeros((2, 2), bool), P, "safe-hdsm")
    assert not np.allclose(seen.twist, blind.twist)
    assert np.allclose(blind.twist[:, :2], [[1.0, 0.0], [-1.0, 0.0]])


# --- invariants ------------------------------------------------------------------------------------------

scene = st.lists(
    st.tuples(st.floats(-6, 6), st.floats(-5, 5), st.floats(-np.pi, np.pi), st.floats(-6, 6), st.floats(-5, 5),
              st.floats(-np.pi, np.pi), st.floats(-1, 1), st.floats(-1, 1), st.booleans(),
              st.sampled_from([0.01, 1.0, 100.0])),
    min_size=1, max_size=6,
)


def _bodies(rows):
    xy = np.array([r[:2] for r in rows])
    # bodies deeper inside each other than this are outside the law's domain (and frame-dependent)
    assume(len(rows) < 2 or np.min(np.linalg.norm(xy[:, None] - xy[None], axis=-1)[np.triu_indices(len(rows), 1)])
           > 0.3)
    fps = [BED if r[8] else PERSON for r in rows]
    pose = np.array([r[:3] for r in rows])
    twist = np.array([[r[6], r[7], 0.2] for r in rows])
    goals = np.array([r[3:6] for r in rows])
    return Bodies.from_shapes(fps, pose, twist, priority=[r[9] for r in rows]), goals


@settings(max_examples=150, deadline=None)
@given(scene, st.sampled_from(list(LAW_DESCRIPTIONS)))
def test_commands_are_finite_and_within_limits(rows, law):
    bodies, goals = _bodies(rows)
    n = len(rows)
    cmd = compute_twists(bodies, goals, bodies, ~np.eye(n, dtype=bool), P, law)
    assert cmd.twist.shape == (n, 3)
    assert np.all(np.isfinite(cmd.twist))
    assert np.all(np.hypot(cmd.twist[:, 0], cmd.twist[:, 1]) <= P.limits.max_linear_speed + 1e-12)
    assert np.all(np.abs(cmd.twist[:, 2]) <= P.limits.max_angular_speed + 1e-12)


@settings(max_examples=100, deadline=None)
@given(scene, st.sampled_from(list(LAW_DESCRIPTIONS)), st.floats(-np.pi, np.pi), st.floats(-5, 5), st.floats(-5, 5))
# a fresh clone's failure:
@example([(0.0, 1.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, False, 0.01)], "drag-hdsm", -3.0, 1.0, 0.0)
def test_rigid_motion_of_the_scene_rotates_the_commands(rows, law, theta, tx, ty):
    """Symmetry: rotating and translating the whole scene rotates v and leaves omega unchanged, for every agent.

    The law's discontinuities (a rectangle moving exactly across its long axis has two drag headings, a
    speed exactly at a limit) have measure zero, but hypothesis favours exact values (0, 1, axis-aligned)
    that sit on them; a fixed 1e-6 jitter of the poses moves the scene off them and keeps it exact.
    """
    jitter = np.random.default_rng(len(rows)).uniform(-1e-6, 1e-6, (len(rows), 3))
    rows = [tuple(np.add(r[:3], jitter[i])) + tuple(r[3:]) for i, r in enumerate(rows)]
    bodies, goals = _bodies(rows)
    n = len(rows)
    vis = ~np.eye(n, dtype=bool)
    c, s = np.cos(theta), np.sin(theta)

    def move(p):
        q = p.copy()
        q[:, 0] = c * p[:, 0] - s * p[:, 1] + tx
        q[:, 1] = s * p[:, 0] + c * p[:, 1] + ty
        q[:, 2] = wrap_angle(p[:, 2] + theta)
        return q

    tw = bodies.twist.copy()
    tw[:, 0], tw[:, 1] = (c * bodies.twist[:, 0] - s * bodies.twist[:, 1],
                          s * bodies.twist[:, 0] + c * bodies.twist[:, 1])
    moved = bodies.replace_state(pose=move(bodies.pose), twist=tw)
    a = compute_twists(bodies, goals, bodies, vis, P, law).twist
    b = compute_twists(moved, move(goals), moved, vis, P, law).twist
    expect = np.column_stack((c * a[:, 0] - s * a[:, 1], s * a[:, 0] + c * a[:, 1], a[:, 2]))
    # the law is equivariant for every agent: a circle has no drag heading to break a tie with (#34)
    np.testing.assert_allclose(b, expect, rtol=0, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(scene, st.sampled_from(list(LAW_DESCRIPTIONS)), st.randoms(use_true_random=False))
def test_swarm_order_independence_and_single_agent_path(rows, law, rnd):
    """Permuting agents permutes commands; one agent computed alone (the ROS node) equals the swarm path."""
    bodies, goals = _bodies(rows)
    n = len(rows)
    vis = ~np.eye(n, dtype=bool)
    full = compute_twists(bodies, goals, bodies, vis, P, law).twist
    perm = np.array(rnd.sample(range(n), n))
    pb = bodies.take(perm)
    permuted = compute_twists(pb, goals[perm], pb, vis, P, law).twist
    np.testing.assert_array_equal(permuted, full[perm])  # to the last bit: neighbours in a canonical order
    i = 0
    others = np.arange(n) != i
    single = compute_twists(bodies.take(np.array([i])), goals[:1], bodies.take(others), np.ones((1, n - 1), bool), P,
                            law).twist
    np.testing.assert_array_equal(single[0], full[0])


# --- bad input (issue 13) -----------------------------------------------------------------------------------

BAD_VALUES = st.sampled_from([np.nan, np.inf, -np.inf, 1e300, -1e300, 1e12, -1e12])
FIELDS = ("x", "y", "yaw", "vx", "vy", "omega", "a", "b", "c", "margin", "priority", "cp")


def _with_bad(bodies: Bodies, j: int, field: str, value: float) -> Bodies:
    """``bodies`` with one field of body ``j`` replaced by ``value``."""
    pose, twist = bodies.pose.copy(), bodies.twist.copy()
    shape, margin = bodies.shape_params.copy(), bodies.margin.copy()
    prio, cps = bodies.priority.copy(), bodies.control_points.copy()
    target = {"x": (pose, 0), "y": (pose, 1), "yaw": (pose, 2), "vx": (twist, 0), "vy": (twist, 1),
              "omega": (twist, 2), "a": (shape, 0), "b": (shape, 1), "c": (shape, 2)}
    if field in target:
        arr, col = target[field]
        arr[j, col] = value
    elif field == "margin":
        margin[j] = value
    elif field == "priority":
        prio[j] = value
    else:
        cps[j, 0, 0] = value
    return bodies.replace(pose=pose, twist=twist, shape_params=shape, margin=margin, priority=prio,
                          control_points=cps)


def test_one_nan_obstacle_no_longer_disables_avoidance():
    """Regression (issue 13): a bed 3.2 m ahead plus one body with a NaN pose gave 1.0 m/s, unavoided."""
    me = Bodies.from_shapes([BED], [[0.0, 0.0, 0.0]])
    others = Bodies.from_shapes([BED, PERSON], [[3.2, 0.0, 0.0], [np.nan, 0.0, 0.0]])
    goal = np.array([[10.0, 0.0, 0.0]])
    for law in LAW_DESCRIPTIONS:
        cmd = compute_twists(me, goal, others, np.ones((1, 2), bool), P, law)
        assert cmd.bad_input[0] and np.all(cmd.twist == 0.0), law
        ok = compute_twists(me, goal, others.take(np.array([0])), np.ones((1, 1), bool), P, law)
        assert not ok.bad_input[0] and ok.twist[0, 0] < 0.6, law  # the valid bed alone is avoided
    hidden = compute_twists(me, goal, others, np.array([[True, False]]), P, "safe-hdsm")
    assert not hidden.bad_input[0]  # an invisible body does not matter


@settings(max_examples=150, deadline=None)
@given(scene, st.sampled_from(list(LAW_DESCRIPTIONS)), st.sampled_from(FIELDS), BAD_VALUES, st.integers(0, 5))
def test_any_bad_obstacle_field_gives_a_finite_command_that_approaches_nothing_faster(rows, law, field,
                                                                                      value, pick):
    """Any NaN, infinite or absurd value in any field of one obstacle: the command is finite, within the
    limits, and approaches no valid obstacle faster than the command computed without the bad one."""
    bodies, goals = _bodies(rows)
    n = len(rows)
    assume(n >= 2)
    j = 1 + pick % (n - 1)
    bad = _with_bad(bodies, j, field, value)
    me = bodies.take(np.array([0]))
    valid = np.array([k for k in range(1, n) if k != j], int)
    cmd = compute_twists(me, goals[:1], bad.take(np.arange(1, n)), np.ones((1, n - 1), bool), P, law)
    assert np.all(np.isfinite(cmd.twist))
    v = cmd.twist[0]
    assert np.hypot(v[0], v[1]) <= P.limits.max_linear_speed + 1e-12 and abs(v[2]) <= P.limits.max_angular_speed
    assert cmd.bad_input[0], (field, value)  # never ignored: a half-NaN control point was taken as padding
    ref = compute_twists(me, goals[:1], bodies.take(valid), np.ones((1, len(valid)), bool), P, law).twist[0]
    for k in valid:  # approach speed toward each valid obstacle's centre
        d = bodies.pose[k, :2] - bodies.pose[0, :2]
        d = d / max(np.linalg.norm(d), 1e-12)
        assert max(v[:2] @ d, 0.0) <= max(ref[:2] @ d, 0.0) + 1e-12


def test_the_moving_frame_keeps_only_the_approaching_part_of_a_neighbours_velocity():
    """#5 (commit 312e737): a passive agent yields to a neighbour coming at it, but neither follows one
    that slides past nor one that leaves."""
    me = Bodies.from_shapes([PERSON], [[0.0, 0.0, 0.0]])
    goal = np.array([[0.0, 0.0, 0.0]])  # passive: holds its place
    vis = np.ones((1, 1), bool)
    def cmd(v):
        other = Bodies.from_shapes([PERSON], [[1.6, 0.0, 0.0]], twist=[[v[0], v[1], 0.0]])
        return compute_twists(me, goal, other, vis, P, "hdsm").twist[0]
    assert cmd((-0.5, 0.0))[0] < -0.05  # approaching along the normal: yields
    assert np.allclose(cmd((0.0, 0.8)), 0.0, atol=1e-12)  # sliding past: not dragged along
    assert np.allclose(cmd((0.5, 0.0)), 0.0, atol=1e-12)  # leaving: not pulled
    assert np.allclose(cmd((-0.5, 0.8))[:2], cmd((-0.5, 0.0))[:2])  # only the approach counts


def test_every_packed_parameter_unpacks_by_name():
    """Issue 24: the 26 packed law parameters were a positional array and a separate positional tuple of
    index names (its tail out of group order), which no test checked. One declaration now: each index
    constant, looked up by name, reads back the Params field it names, for non-default values too."""
    from furniture_dsm.law import layout, params_from_dict, params_to_dict

    d = params_to_dict(Params())
    rng = np.random.default_rng(5)
    for group, fields in d.items():  # every float field a distinct value, to catch a swapped pair
        if isinstance(fields, dict):
            for k, v in fields.items():
                if isinstance(v, float) and not isinstance(v, bool):
                    fields[k] = v * (1.0 + rng.uniform(0.01, 0.5))
    p = params_from_dict(d, "test")
    packed = layout.pack_params(p)
    assert len(packed) == len(layout.PACKED_PARAMS) and len(set(layout.PACKED_PARAMS)) == len(packed)
    for i, (name, path) in enumerate(layout.PACKED_PARAMS):
        group, field = path.split(".")
        assert getattr(layout, name) == i, name
        assert packed[getattr(layout, name)] == float(getattr(getattr(p, group), field)), name
