"""furniture_dsm.law.perception: the optional sensing range (perception.range_m, not in the paper;
docs/interpretation.md #36): which neighbours the law leaves out, and that it leaves them out everywhere
(compute_twists, the agent's decision, the simulator) and nothing else."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from furniture_dsm.agent.config import agent_config
from furniture_dsm.agent.decision import decide, own_bodies
from furniture_dsm.agent.neighbours import PeerTable
from furniture_dsm.errors import ConfigError
from furniture_dsm.law import Bodies, Rectangle, compute_twists, load_params, params_from_dict
from furniture_dsm.law.params import PerceptionParams
from furniture_dsm.law.perception import bounding_radius, in_range
from furniture_sim.metrics import compute_metrics
from furniture_sim.simulator import Simulation, simulate
from furniture_sim.ward import ward_scenario

BED = Rectangle(2.0, 1.0, 0.9)
coord = st.floats(-30.0, 30.0, allow_nan=False)


def _with_range(params, range_m):
    return dataclasses.replace(params, perception=PerceptionParams(range_m=range_m))


@settings(max_examples=100)
@given(st.lists(st.tuples(coord, coord), min_size=1, max_size=4), st.lists(st.tuples(coord, coord), max_size=8),
       st.floats(0.0, 40.0))
def test_in_range_is_the_centre_distance(agents, obstacles, range_m):
    a = np.array([(x, y, 0.0) for x, y in agents])
    b = np.array([(x, y, 0.0) for x, y in obstacles]).reshape(-1, 3)
    got = in_range(a, b, range_m)
    d = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    np.testing.assert_array_equal(got, d <= range_m if range_m > 0 else np.ones_like(d, bool))


def test_a_broken_neighbour_is_never_left_out():
    far_nan = np.array([[np.nan, 1e9, 0.0], [1e9, 0.0, 0.0]])
    assert in_range(np.zeros((1, 3)), far_nan, 5.0).tolist() == [[True, False]]


def test_default_is_unlimited_as_in_the_paper():
    assert load_params().perception.range_m == 0.0
    assert params_from_dict({}).perception == PerceptionParams()


@pytest.mark.parametrize("value, problem", [(-1.0, "must be >= 0"), (float("nan"), "must be finite"),
                                            ("far", "must be a number")])
def test_bad_range_is_refused_with_its_field(value, problem):
    with pytest.raises(ConfigError) as err:
        params_from_dict({"perception": {"range_m": value}}, "p.yaml")
    assert "p.yaml: perception.range_m:" in str(err.value) and problem in str(err.value)


def _scene(rng, m):
    shapes = [BED] + [Rectangle(rng.uniform(0.5, 2.0), rng.uniform(0.4, 1.0), rng.uniform(0.0, 0.5)) for _ in range(m)]
    pose = np.column_stack((rng.uniform(-12, 12, m + 1), rng.uniform(-12, 12, m + 1), rng.uniform(-3, 3, m + 1)))
    twist = np.column_stack((rng.uniform(-0.5, 0.5, (m + 1, 2)), np.zeros(m + 1)))
    return Bodies.from_shapes(shapes, pose, twist)


@settings(max_examples=60)
@given(st.integers(0, 2**31 - 1), st.integers(1, 8), st.floats(3.0, 20.0),
       st.sampled_from(["hdsm", "drag-hdsm", "safe-hdsm", "yield-hdsm"]))
def test_the_law_with_a_range_is_the_law_without_the_far_neighbours(seed, m, range_m, law):
    rng = np.random.default_rng(seed)
    bodies = _scene(rng, m)
    agent, others = bodies.take([0]), bodies.take(np.arange(1, m + 1))
    goal = np.array([[5.0, 1.0, 0.3]])
    params = load_params()
    near = np.hypot(*(others.pose[:, :2] - agent.pose[0, :2]).T) <= range_m
    culled = compute_twists(agent, goal, others, np.ones((1, m), bool), _with_range(params, range_m), law)
    masked = compute_twists(agent, goal, others, near[None, :], params, law)
    removed = compute_twists(agent, goal, others.take(np.flatnonzero(near)), np.ones((1, int(near.sum())), bool),
                             params, law)
    np.testing.assert_array_equal(culled.twist, masked.twist)
    np.testing.assert_allclose(culled.twist, removed.twist, rtol=0, atol=1e-12)
    assert culled.emergency_stop[0] == removed.emergency_stop[0]


def test_a_far_neighbour_changes_the_paper_s_command_and_not_the_ranged_one():
    params = load_params()
    agent = Bodies.from_shapes([BED], [[0.0, 0.0, 0.0]])
    far = Bodies.from_shapes([BED], [[9.0, 0.0, 0.0]])
    goal = np.array([[0.8, 0.0, 0.0]])  # below the speed limit, towards the far neighbour
    alone = compute_twists(agent, goal, far, np.zeros((1, 1), bool), params).twist
    paper = compute_twists(agent, goal, far, np.ones((1, 1), bool), params).twist
    ranged = compute_twists(agent, goal, far, np.ones((1, 1), bool), _with_range(params, 8.0)).twist
    assert not np.allclose(paper, alone)  # the paper's fusion weighs every neighbour (Eq 5-6)
    np.testing.assert_array_equal(ranged, alone)


def test_the_agent_s_decision_leaves_out_the_far_neighbours():
    params = _with_range(load_params(), 6.0)
    cfg = agent_config({"name": "me", "goal": [6.0, 0.0, 0.0]}, params)
    with_far, without = PeerTable(), PeerTable()
    for table, names in ((with_far, ("near", "far")), (without, ("near",))):
        for name, y in (("near", 3.0), ("far", 7.0)):
            if name in names:
                table.describe(name, BED, 1.0)
                table.observe(name, 0, [1.0, y, 0.0], [0.0, -0.2, 0.0])
    own = own_bodies(cfg, np.zeros(3))
    a = decide(cfg, np.zeros(3), cfg.goal, with_far, own, 0)
    b = decide(cfg, np.zeros(3), cfg.goal, without, own, 0)
    np.testing.assert_array_equal(a.twist_body, b.twist_body)


def test_the_simulator_refuses_a_range_shorter_than_contact():
    scenario = ward_scenario(8)
    touch = float(np.sort(bounding_radius(Simulation(scenario, load_params()).bodies.shape_params))[-2:].sum())
    assert touch == pytest.approx(2 * (np.hypot(1.0, 0.5)), abs=0.3)
    with pytest.raises(ConfigError) as err:
        Simulation(scenario, _with_range(load_params(), touch - 0.01))
    assert "params: perception.range_m:" in str(err.value) and "can touch" in str(err.value)
    Simulation(scenario, _with_range(load_params(), touch))  # enough


def test_a_ward_with_a_range_converges_without_overlap():
    result = simulate(ward_scenario(10, law="recommended"), _with_range(load_params(), 6.0))
    m = compute_metrics(result.trajectory, load_params())
    assert result.stopped_by == "converged" and not m.overlap
