"""yield-hdsm (docs/recommended.md) and the priority-aware safety module (issue: priorities must
survive the safety module): targets on Fig 6, the assistive room, and safety invariants."""

import dataclasses
import numpy as np
import pytest

from furniture_dsm.law import Bodies, Rectangle, compute_twists
from furniture_dsm.law import RECOMMENDED_LAW, Params, check_law
from furniture_sim.experiments import run_fig6, run_room
from furniture_sim.generator import random_scenario
from furniture_sim.metrics import compute_metrics
from furniture_dsm.scenario import scenario_from_dict
from furniture_sim.simulator import Simulation, simulate

P = Params()
BED = Rectangle(2.0, 1.0, 0.9)


def test_recommended_resolves():
    assert RECOMMENDED_LAW == "yield-hdsm"
    assert check_law("recommended", "x", "law") == "yield-hdsm"


@pytest.fixture(scope="module")
def fig6():
    return run_fig6(P)


@pytest.mark.parametrize("law", ["safe-hdsm", RECOMMENDED_LAW])
def test_person_priority_widens_the_clearance_by_20_percent_under_the_safety_module(fig6, law):
    """Fig 6 with the person's priority high: >= 20 % more clearance than with equal priorities, and the
    bed still arrives without touching the chair (no control point in the chair's margin either)."""
    assert fig6.change(law) >= 20.0
    for label in ("equal priorities", "person priority 1e3"):
        key = (law, label)
        assert fig6.converged[key]
        assert fig6.min_chair(key) > 0.0
        m = compute_metrics(fig6.trajectories[key], P)
        assert not m.virtual_collision and not m.overlap


def test_priority_blind_safety_is_the_paper_with_equal_priorities():
    """With equal priorities the safety module is Eq 13-16 as printed (our b, #16): the push computed by
    hand from the field equals safe-hdsm minus drag-hdsm."""
    pose = np.array([[0.0, 0.0, 0.0], [0.3, 1.9, 0.0]])  # side by side: the centre and both points critical
    b = Bodies.from_shapes([BED, BED], pose)
    goals = np.array([[0.5, 0.0, 0.0], [10.0, 1.9, 0.0]])
    vis = ~np.eye(2, dtype=bool)
    # nothing clipped (a higher speed limit) and no stop constraint near (a late one): the push alone
    free = dataclasses.replace(P, limits=dataclasses.replace(P.limits, max_linear_speed=3.0),
                               safety=dataclasses.replace(P.safety, stop_approach_rate=100.0))
    safe = compute_twists(b, goals, b, vis, free, "safe-hdsm")
    drag = compute_twists(b, goals, b, vis, free, "drag-hdsm")
    assert safe.safety_active[0] and not safe.emergency_stop[0]
    # by hand, for agent 0: points (centre, front, back), the other's field there
    s = P.safety
    arms = np.array([[0.0, 0.0], [0.4, 0.0], [-0.4, 0.0]])
    f = BED.field(arms, tuple(pose[1]))
    d = 0.5 - P.convergence.position_tolerance  # to the goal region (#27)
    gc = s.gamma_max if d > s.d_c else s.gamma_min + d / s.d_c * (s.gamma_max - s.gamma_min)  # Eq 13
    crit = f.gamma < gc
    assert crit.any()
    bb = 1.0 / (f.gamma[crit].min() - 1.0) - 1.0 / (gc - 1.0)  # Eq 15's strength
    n_tot = np.where(crit[:, None], f.normal, 0.0)  # one obstacle: n_tot is its normal (Eq 14)
    w = 1.0 / np.maximum(f.gamma[1:] - 1.0, P.modulation.weight_epsilon)  # Eq 6 weights of the points
    w = w / w.sum()
    turn = np.sum(w * (arms[1:, 0] * n_tot[1:, 1] - arms[1:, 1] * n_tot[1:, 0]))  # Eq 16, signed
    np.testing.assert_allclose(safe.twist[0] - drag.twist[0], [bb * n_tot[0, 0], bb * n_tot[0, 1], bb * turn],
                               atol=1e-12)
    # and the priority-aware module changes nothing with equal priorities, for any gain
    blind = dataclasses.replace(free, safety=dataclasses.replace(free.safety, priority_gain_max=1.0))
    assert np.array_equal(compute_twists(b, goals, b, vis, blind, "safe-hdsm").twist, safe.twist)
    # a more important neighbour is critical from further away, and pushes: centres 3.8 m apart,
    # Gamma 2.5 at the nearer control point is outside Gamma_c = 2 but inside 1 + 4 (Gamma_c - 1) = 5
    goals = np.array([[10.0, 0.0, 0.0], [-10.0, 0.0, np.pi]])
    far = np.array([[0.0, 0.0, 0.0], [3.8, 0.0, np.pi]])
    equal = Bodies.from_shapes([BED, BED], far, twist=[[0.5, 0, 0], [-0.5, 0, 0]])
    vip = Bodies.from_shapes([BED, BED], far, twist=[[0.5, 0, 0], [-0.5, 0, 0]], priority=[1.0, 1e3])
    e = compute_twists(equal, goals, equal, vis, P, "safe-hdsm")
    v = compute_twists(vip, goals, vip, vis, P, "safe-hdsm")
    assert not e.safety_active[0] and v.safety_active[0]
    assert v.twist[0, 0] < e.twist[0, 0]


def _stop_zone_pair():
    # head on, control points at Gamma 1.05 <= Gamma_stop: both agents' stop zones active
    pose = np.array([[0.0, 0.0, 0.0], [2.35, 0.0, np.pi]])
    b = Bodies.from_shapes([BED, BED], pose)
    return b, ~np.eye(2, dtype=bool)


def test_one_sided_stop_allows_retreat_but_not_approach():
    b, vis = _stop_zone_pair()
    # goals behind each agent: retreating is allowed, and happens
    away = np.array([[-5.0, 0.0, 0.0], [7.0, 0.0, np.pi]])
    cmd = compute_twists(b, away, b, vis, P, "yield-hdsm")
    assert not cmd.emergency_stop.any()
    assert cmd.twist[0, 0] < -0.1 and cmd.twist[1, 0] > 0.1
    assert np.allclose(cmd.twist[:, 2], 0.0, atol=1e-12)  # head on, symmetric: no turn
    # goals through each other: the approaching motion is removed, what is left never approaches
    through = np.array([[5.0, 0.3, 0.0], [-3.0, -0.3, np.pi]])
    cmd = compute_twists(b, through, b, vis, P, "yield-hdsm")
    assert cmd.twist[0, 0] <= 1e-9 and cmd.twist[1, 0] >= -1e-9
    # safe-hdsm freezes in both cases (the paper's stop)
    for goals in (away, through):
        assert np.all(compute_twists(b, goals, b, vis, P, "safe-hdsm").twist == 0.0)


def test_urgency_raises_a_stalled_agents_published_priority():
    sc = scenario_from_dict({"agents": [
        dict(name="a", shape="rectangle", length=2, width=1, margin=0.9, start=[0, 0, 0], goal=[10, 0, 0]),
    ]})
    sim = Simulation(sc, P, "yield-hdsm")
    for _ in range(200):  # 10 s held in place: no progress (4 s delay + 3 s ramp)
        sim.advance(np.zeros((1, 3)))
    assert sim.priority[0] == pytest.approx(P.urgency.max_priority_factor)
    assert Simulation(sc, P, "safe-hdsm").priority[0] == 1.0


@pytest.mark.parametrize("n, index", [(6, 0), (6, 1), (8, 2), (10, 3)])
def test_yield_hdsm_keeps_every_guarantee_on_random_scenes(n, index):
    """No true overlap, no virtual collision, commands within the limits (random Fig 9 scenes)."""
    sc = random_scenario(0, n, index)
    r = simulate(sc, P, "yield-hdsm", max_steps=600)
    m = compute_metrics(r.trajectory, P)
    assert not m.overlap and not m.virtual_collision, (m.min_clearance, m.min_gamma)
    tw = r.trajectory.twist
    assert np.all(np.hypot(tw[..., 0], tw[..., 1]) <= P.limits.max_linear_speed + 1e-9)
    assert np.all(np.abs(tw[..., 2]) <= P.limits.max_angular_speed + 1e-9)


def test_the_walking_person_is_never_inside_any_margin():
    room = run_room(P)
    for law in room.converged:
        assert room.converged[law], law
        assert room.person_in_margins[law] >= 1.0 and room.margins_at_person[law] >= 1.0
        assert room.person_clearance[law] > 0.5
