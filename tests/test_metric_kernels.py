"""The compiled metric kernels (furniture_sim.metric_kernels) against the law's numpy geometry they replace."""

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from furniture_dsm.law import Circle, Params, Rectangle, footprint_distance, obstacle_field, points_to_map
from furniture_sim.metric_kernels import clearance_series, cross_clearance, gamma_series, run_extremes
from furniture_sim.metrics import GammaProbe, compute_metrics, control_point_gamma, pair_clearance, point_inputs
from furniture_dsm.scenario import scenario_from_dict
from furniture_sim.simulator import Trajectory

SHAPES = [Rectangle(2.0, 1.0, 0.9), Circle(0.3, 0.5), Rectangle(1.2, 0.6, 0.4, control_points=((0.3, 0.1),)),
          Rectangle(0.8, 0.8, 0.2, control_points=((0.0, 0.0), (0.2, 0.2), (-0.2, 0.2)))]


def _trajectory(seed: int, steps: int, kinds) -> Trajectory:
    """Random poses of mixed footprints in a small room (overlaps and margin entries included)."""
    rng = np.random.default_rng(seed)
    shapes = [SHAPES[k] for k in kinds]
    n = len(shapes)
    pose = np.empty((steps, n, 3))
    pose[..., :2] = rng.uniform(-2.5, 2.5, (steps, n, 2))
    pose[..., 2] = rng.uniform(-np.pi, np.pi, (steps, n))
    return Trajectory.from_footprints(shapes, [f"a{i}" for i in range(n)], np.zeros((n, 3)), np.ones(n),
                                      np.ones(n, bool), np.arange(steps) * 0.05, pose, np.zeros_like(pose))


def _numpy_gamma(traj: Trajectory) -> np.ndarray:
    """The metrics' former numpy computation of control_point_gamma (obstacle_field over T x N x K x N)."""
    t, n = traj.pose.shape[:2]
    out = np.full((t, n, n), np.inf)
    b = traj.bodies()
    params = b.shape_params.copy()
    params[:, 2] += b.margin
    valid = b.point_valid
    cps = np.where(valid[..., None], b.control_points, 0.0)
    cp_map = points_to_map(traj.pose.reshape(-1, 3), np.tile(cps, (t, 1, 1))).reshape(t, n, -1, 2)
    for j in range(n):
        f = obstacle_field(cp_map, traj.pose[:, None, None, j:j + 1, :2], traj.pose[:, None, None, j:j + 1, 2],
                           params[j:j + 1], b.kernel[j:j + 1])
        g = np.where(valid[None], f.gamma[..., 0], np.inf).min(axis=-1)
        g[:, j] = np.inf
        out[:, :, j] = g
    return out


KINDS = st.lists(st.integers(0, len(SHAPES) - 1), min_size=2, max_size=6)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), kinds=KINDS)
def test_clearance_equals_the_laws_footprint_distance(seed, kinds):
    traj = _trajectory(seed, 5, kinds)
    b = traj.bodies()
    got = pair_clearance(traj)
    n = traj.n_agents
    i, j = np.triu_indices(n, 1)
    for t in range(len(traj.t)):
        want = footprint_distance(traj.pose[t, i], b.half_extents[i], b.body_rounding[i], traj.pose[t, j],
                                  b.half_extents[j], b.body_rounding[j])
        np.testing.assert_allclose(got[t, i, j], want, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(got[t, i, j], got[t, j, i])
    assert np.all(np.isinf(got[:, range(n), range(n)]))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), kinds=KINDS)
def test_gamma_equals_the_laws_obstacle_field(seed, kinds):
    traj = _trajectory(seed, 5, kinds)
    np.testing.assert_allclose(control_point_gamma(traj), _numpy_gamma(traj), rtol=0, atol=1e-12)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), kinds=KINDS, steps=st.integers(1, 30))
@example(seed=0, kinds=[1, 1, 1], steps=1)  # circles: bound and kernel one rounding apart (found on a fresh clone)
def test_pruned_extremes_equal_the_full_arrays(seed, kinds, steps):
    """run_extremes skips pairs by bounds: its numbers must be exactly those of the full computation."""
    traj = _trajectory(seed, steps, kinds)
    b = traj.bodies()
    radius = np.hypot(b.half_extents[:, 0], b.half_extents[:, 1]) + b.body_rounding
    agent = np.empty(traj.n_agents)
    vc = np.empty(steps, bool)
    g = run_extremes(traj.pose, np.ascontiguousarray(b.half_extents), np.ascontiguousarray(b.body_rounding), radius,
                     *point_inputs(b), radius + b.margin, agent, vc)
    full_gamma = control_point_gamma(traj)
    np.testing.assert_array_equal(agent, pair_clearance(traj).min(axis=(0, 2)))
    np.testing.assert_array_equal(vc, (full_gamma < 1.0).any(axis=(1, 2)))
    assert g == full_gamma.min()


def test_compute_metrics_on_a_crowded_run_matches_the_arrays():
    traj = _trajectory(3, 50, [0, 0, 1, 2, 3])
    m = compute_metrics(traj, Params())
    clear, gamma = pair_clearance(traj), control_point_gamma(traj)
    assert m.overlap and m.virtual_collision  # random poses in a small room: both happen
    assert m.min_clearance == clear.min() and m.min_gamma == gamma.min()
    assert m.virtual_collision_steps == int((gamma < 1.0).any(axis=(1, 2)).sum())


def test_probe_is_the_per_step_minimum():
    traj = _trajectory(5, 6, [0, 1, 3])
    probe = GammaProbe(traj.bodies())
    full = control_point_gamma(traj)
    assert [probe(traj.pose[t]) for t in range(6)] == [full[t].min() for t in range(6)]
    alone = scenario_from_dict({"agents": [dict(name="a", shape="circle", radius=0.3, margin=0.2, start=[0, 0, 0])]})
    assert GammaProbe(Trajectory.from_arrays(alone, [0.0], np.zeros((1, 1, 3)), np.zeros((1, 1, 3))).bodies())(
        np.zeros((1, 3))) == np.inf


def test_cross_clearance_between_two_sets():
    rng = np.random.default_rng(0)
    a, b = rng.uniform(-3, 3, (4, 3)), rng.uniform(-3, 3, (3, 3))
    he_a, he_b = np.tile([1.0, 0.5], (4, 1)), np.tile([0.4, 0.2], (3, 1))
    ra, rb = np.zeros(4), np.full(3, 0.1)
    out = np.empty((4, 3))
    cross_clearance(a, he_a, ra, b, he_b, rb, out)
    for p in range(4):
        want = footprint_distance(np.repeat(a[p:p + 1], 3, 0), np.repeat(he_a[p:p + 1], 3, 0), np.repeat(ra[p], 3), b,
                                  he_b, rb)
        np.testing.assert_allclose(out[p], want, atol=1e-12)


def test_series_kernels_write_the_diagonal_and_accept_one_step():
    pose = np.array([[[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]]])
    out = np.zeros((1, 2, 2))
    clearance_series(pose, np.array([[1.0, 0.5], [1.0, 0.5]]), np.zeros(2), out)
    assert out[0, 0, 1] == pytest.approx(3.0) and np.isinf(out[0, 0, 0])
    gamma_series(pose, np.zeros((2, 1, 2)), np.ones(2, np.int64), np.zeros(2, np.int64),
                 np.array([[1.0, 0.5, 0.9], [1.0, 0.5, 0.9]]), out)
    assert out[0, 0, 1] == pytest.approx(1.0 + 5.0 - 1.0 - 0.9) and np.isinf(out[0, 1, 1])
