"""Urgency (yield-hdsm): a stalled agent's published priority rises; progress or arrival resets it."""

import numpy as np
import pytest

from furniture_dsm.law.params import UrgencyParams
from furniture_dsm.law.urgency import effective_priority, initial_progress, update_progress, urgency_level

U = UrgencyParams()


def run(distances, converged=None, dt=0.05):
    s = initial_progress(1)
    out = []
    for k, d in enumerate(distances):
        c = False if converged is None else converged[k]
        s = update_progress(s, np.array([d]), np.array([c]), dt, U)
        out.append(effective_priority(np.array([1.0]), s, U)[0])
    return s, np.array(out)


def test_progressing_agent_keeps_its_priority():
    _, p = run(np.linspace(8.0, 0.0, 400))
    assert np.all(p == 1.0)


def test_stalled_agent_ramps_to_the_maximum():
    dt = 0.05
    n = int((U.stall_delay_s + U.ramp_s + 1.0) / dt)
    s, p = run(np.full(n, 5.0), dt=dt)
    k_delay = int(U.stall_delay_s / dt)
    assert np.all(p[:k_delay] == 1.0)
    assert np.all(np.diff(p) >= 0)
    assert p[-1] == pytest.approx(U.max_priority_factor)
    assert urgency_level(s, U)[0] == 1.0


def test_small_wiggles_are_not_progress_and_progress_resets():
    wiggle = 5.0 + 0.02 * np.sin(np.arange(200))
    s, p = run(wiggle)
    assert p[-1] > 1.0
    s2 = update_progress(s, np.array([4.0]), np.array([False]), 0.05, U)
    assert effective_priority(np.array([2.0]), s2, U)[0] == 2.0


def test_arrival_resets():
    s, p = run(np.full(200, 0.05), converged=[True] * 200)
    assert np.all(p == 1.0)


def test_vectorised_over_agents():
    s = initial_progress(3)
    for _ in range(200):
        s = update_progress(s, np.array([1.0, 2.0, 3.0]), np.array([False, True, False]), 0.05, U)
    p = effective_priority(np.array([1.0, 1.0, 0.5]), s, U)
    assert p.shape == (3,)
    assert p[1] == 1.0 and p[0] == pytest.approx(U.max_priority_factor) and p[2] == pytest.approx(50.0)


def test_an_agent_creeping_forward_in_oscillations_is_stalled():
    """The Sec VIII block seen on the paper's scenes: pushed back and forth, the agent sets a new best
    distance now and then (1 cm/s on average), which a 'new best resets' rule would count as progress."""
    t = np.arange(0, 12.0, 0.05)
    creep = 9.0 - 0.01 * t + 0.25 * np.abs(np.sin(0.4 * t))
    _, p = run(creep)
    assert p[-1] == pytest.approx(U.max_priority_factor)


def test_slow_steady_progress_is_progress():
    t = np.arange(0, 20.0, 0.05)
    _, p = run(9.0 - 1.5 * U.progress_speed * t)  # 1.5 x the progress speed, e.g. squeezing past a neighbour
    assert np.all(p == 1.0)


def test_the_simulator_and_the_agent_apply_one_rule_to_the_same_states():
    """observe (the one rule) for three agents at once equals the agent node's tracker applied to each
    agent alone over the same states, and restart gives one agent a fresh state."""
    from furniture_dsm.agent.progress import UrgencyTracker
    from furniture_dsm.law import load_params
    from furniture_dsm.law.urgency import observe, restart

    params = load_params()
    rng = np.random.default_rng(3)
    goal = rng.uniform(-5, 5, (3, 3))
    trackers = [UrgencyTracker(1.0, params, symmetric=False, enabled=True) for _ in range(3)]
    state = initial_progress(3)
    dt = 0.05
    for k in range(200):
        pose = goal + rng.normal(0.0, 1.0, (3, 3)) * (1.0 if k < 120 else 0.0)  # jitter, then at the goal
        arrived = np.array([t.converged(p, g) for t, p, g in zip(trackers, pose, goal)])
        state = observe(state, pose, goal, arrived, dt, params.urgency)
        for t, p, g in zip(trackers, pose, goal):
            t.update(int(round(k * dt * 1e9)), p, g)
        for i, t in enumerate(trackers):
            assert t.state.best_distance[0] == state.best_distance[i]
            assert t.state.stalled_s[0] == pytest.approx(state.stalled_s[i], abs=1e-12)
    fresh = restart(state, 1)
    assert fresh.best_distance[1] == np.inf and fresh.stalled_s[1] == 0.0
    assert fresh.best_distance[0] == state.best_distance[0] and state.best_distance[1] < np.inf
