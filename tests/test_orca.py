"""The ORCA baseline (furniture_sim.evaluation.orca): discs, heading control, determinism, the shared trajectory
format."""

import math

import numpy as np
import pytest

pytest.importorskip("pyrvo")

from furniture_dsm.law import Circle, Rectangle  # noqa: E402
from furniture_dsm.law import Params  # noqa: E402
from furniture_sim.metrics import compute_metrics  # noqa: E402
from furniture_sim.evaluation.orca import (OrcaParams, enclosing_radius, heading_rate, margin_padding,  # noqa: E402
                                           simulate_orca)
from furniture_dsm.scenario import scenario_from_dict  # noqa: E402

PARAMS = Params()
BED = Rectangle(2.0, 1.0, 0.9)


def _bed(name, start, goal, **extra):
    return dict(name=name, shape="rectangle", length=2.0, width=1.0, margin=0.9, start=list(start), goal=list(goal),
                **extra)


def _swap(max_steps=400, offset=0.0):
    """Two beds swapping places head-on along x (``offset``: lateral offset of the second)."""
    return scenario_from_dict({"max_steps": max_steps, "agents": [
        _bed("a", (-4, 0, 0.3), (4, 0, 0.0)),
        _bed("b", (4, offset, 1.2), (-4, offset, math.pi / 2)),
    ]})


def test_enclosing_and_margin_radii():
    assert enclosing_radius(BED) == pytest.approx(math.hypot(1.0, 0.5))
    assert enclosing_radius(Circle(0.3, 0.5)) == pytest.approx(0.3)
    # (rho + R + margin) / 2 with rho = 0.4: 1.209 m in all
    assert enclosing_radius(BED) + margin_padding(BED) == pytest.approx(0.5 * (0.4 + math.hypot(1, 0.5) + 0.9))


@pytest.mark.parametrize("yaw, goal, symmetric, expected", [
    (0.0, 0.02, False, 0.4),            # small error: closed in one step, no overshoot
    (0.0, 1.0, False, 1.0),             # large error: the angular limit
    (0.0, -2.0, False, -1.0),
    (0.0, math.pi - 0.02, True, -0.4),  # pi-symmetric: the nearer heading is -0.02
    (3.1, -3.1, False, 1.0),            # across +-pi the short way
])
def test_heading_rate(yaw, goal, symmetric, expected):
    assert float(heading_rate(np.array([yaw]), np.array([goal]), np.array([symmetric]), 1.0, 0.05)[0]) \
        == pytest.approx(expected, abs=1e-6)


def test_swap_converges_without_overlap_in_the_shared_format():
    res = simulate_orca(_swap(), PARAMS, OrcaParams(), rng=np.random.default_rng(1))
    traj = res.trajectory
    assert res.stopped_by == "converged" and res.converged
    assert traj.pose.shape == (res.steps + 1, 2, 3) and traj.twist.shape == traj.pose.shape
    assert np.all(np.hypot(traj.twist[..., 0], traj.twist[..., 1]) <= PARAMS.limits.max_linear_speed + 1e-5)
    assert np.all(np.abs(traj.twist[..., 2]) <= PARAMS.limits.max_angular_speed + 1e-12)
    # Euler integration of the recorded twist reproduces the recorded poses (row k's twist acts over dt)
    np.testing.assert_allclose(traj.pose[1:, :, :2], traj.pose[:-1, :, :2] + traj.twist[:-1, :, :2] * 0.05,
                               atol=1e-5)
    m = compute_metrics(traj, PARAMS)
    assert m.converged and not m.overlap
    assert m.min_clearance > 0.0


def test_same_stream_same_run_other_stream_other_run():
    runs = [simulate_orca(_swap(), PARAMS, rng=np.random.default_rng(s)).trajectory.pose for s in (5, 5, 6)]
    np.testing.assert_array_equal(runs[0], runs[1])
    assert runs[0].shape != runs[2].shape or not np.array_equal(runs[0], runs[2])


def test_no_perturbation_is_deterministic_without_a_stream():
    op = OrcaParams(perturbation_mps=0.0)
    a = simulate_orca(_swap(offset=0.3), PARAMS, op, rng=np.random.default_rng(1)).trajectory.pose
    b = simulate_orca(_swap(offset=0.3), PARAMS, op, rng=np.random.default_rng(2)).trajectory.pose
    np.testing.assert_array_equal(a, b)


def test_margin_padded_discs_keep_control_points_out_of_margins():
    plain = compute_metrics(simulate_orca(_swap(), PARAMS, rng=np.random.default_rng(1)).trajectory, PARAMS)
    padded = simulate_orca(_swap(), PARAMS, OrcaParams(radius_padding_m=margin_padding(BED)),
                           rng=np.random.default_rng(1))
    m = compute_metrics(padded.trajectory, PARAMS)
    assert plain.virtual_collision  # enclosing circles alone let a control point into the margin
    assert not m.virtual_collision and padded.first_virtual_collision_step is None
    assert m.min_gamma >= 1.0 - 1e-3


def test_stop_on_collision_ends_at_the_first_virtual_collision():
    res = simulate_orca(_swap(), PARAMS, rng=np.random.default_rng(1), stop_on_collision=True)
    assert res.stopped_by == "collision"
    assert res.steps == res.first_virtual_collision_step
    m = compute_metrics(res.trajectory, PARAMS)
    assert m.virtual_collision and m.virtual_collision_steps == 1


def test_max_steps_budget():
    res = simulate_orca(_swap(), PARAMS, rng=np.random.default_rng(1), max_steps=20)
    assert res.stopped_by == "max_steps" and res.steps == 20 and len(res.trajectory.t) == 21


def test_uncontrolled_agents_are_refused():
    sc = scenario_from_dict({"agents": [_bed("a", (-4, 0, 0), (4, 0, 0)),
                                        _bed("b", (0, 5, 0), (0, 5, 0), controlled=False)]})
    with pytest.raises(ValueError, match="controlled"):
        simulate_orca(sc, PARAMS)


@pytest.mark.parametrize("kwargs", [dict(time_horizon_s=0.0), dict(radius_padding_m=-1.0),
                                    dict(perturbation_mps=float("inf")), dict(max_neighbors=0)])
def test_params_preconditions(kwargs):
    with pytest.raises(ValueError):
        OrcaParams(**kwargs)
