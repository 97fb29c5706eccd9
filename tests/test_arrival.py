"""law.arrival: one definition of "arrived" (Sec VII-A), used by the simulator, the agents, the metrics,
ORCA's loop and the evaluation (issue 24: it was written five times)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from furniture_dsm.law import Params
from furniture_dsm.law.arrival import arrived, arrived_kernel

C = Params().convergence  # 0.1 m, 0.1 rad


@pytest.mark.parametrize("pose, goal, symmetric, expect", [
    ([0.0, 0.0, 0.0], [0.09, 0.0, 0.0], False, True),
    ([0.0, 0.0, 0.0], [0.11, 0.0, 0.0], False, False),  # too far
    ([0.0, 0.0, 0.0], [0.0, 0.0, 0.12], False, False),  # heading off
    ([0.0, 0.0, 0.0], [0.0, 0.0, math.pi], False, False),  # facing backwards...
    ([0.0, 0.0, 0.0], [0.0, 0.0, math.pi], True, True),  # ...is fine for a pi-symmetric bed
    ([0.0, 0.0, 3.1], [0.0, 0.0, -3.1], False, True),  # across +-pi
])
def test_arrived_by_hand(pose, goal, symmetric, expect):
    c = C
    assert arrived(pose, goal, symmetric, c) is expect
    assert arrived_kernel(*pose, *goal, symmetric, c.position_tolerance, c.yaw_tolerance, False) is expect


def test_position_only_ignores_the_heading():
    assert arrived([0.0, 0.0, 0.0], [0.05, 0.0, 2.0], False, C, position_only=True) is True
    assert arrived([0.0, 0.0, 0.0], [0.15, 0.0, 0.0], False, C, position_only=True) is False


angles = st.floats(-4.0, 4.0)
coords = st.floats(-0.3, 0.3)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(coords, coords, angles, angles, st.booleans()), min_size=1, max_size=6))
def test_every_caller_decides_alike(rows):
    """The ufunc over a trajectory, the kernel per body, the simulator's mask, the agents' urgency
    tracker, ORCA's loop and the metrics give the same answer for the same bodies."""
    from furniture_dsm.agent.progress import UrgencyTracker
    from furniture_sim.evaluation.orca import _at_goals
    from furniture_sim.simulator import converged_mask

    pose = np.array([[x, y, yaw] for x, y, yaw, _, _ in rows])
    goal = np.array([[0.0, 0.0, g] for _, _, _, g, _ in rows])
    sym = np.array([s for *_, s in rows])
    mask = arrived(pose, goal, sym, C)
    assert mask.shape == (len(rows),) and mask.dtype == bool
    assert np.array_equal(mask, converged_mask(pose, goal, sym, Params()))
    assert np.array_equal(arrived(pose[None].repeat(3, 0), goal[None], sym[None], C), np.tile(mask, (3, 1)))
    for i in range(len(rows)):
        tracker = UrgencyTracker(1.0, Params(), bool(sym[i]), True)
        assert tracker.converged(pose[i], goal[i]) == mask[i]
    assert _at_goals(pose, goal, sym, C.position_tolerance, C.yaw_tolerance) == bool(mask.all())
