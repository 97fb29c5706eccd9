"""Random scenarios of Sec VII-D (furniture_sim.generator): placement, clearance, reproducibility."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from furniture_dsm.law import footprint_distance
from furniture_dsm.law import Params
from furniture_sim.generator import (DEFAULT_CLEARANCE_M, GeneratorConfig, random_scenario, random_scenario_dict,
                                     sample_poses, scenario_rng)
from furniture_sim.metrics import control_point_gamma
from furniture_sim.simulator import Trajectory

CONFIG = GeneratorConfig()


def _gaps(poses, config=CONFIG):
    """Pairwise distances (m) between the true footprints of beds at ``poses``."""
    n = len(poses)
    i, j = np.triu_indices(n, 1)
    he = np.tile(config.footprint.half_extents, (len(i), 1))
    z = np.zeros(len(i))
    return footprint_distance(poses[i], he, z, poses[j], he, z)


def _poses(scenario, which):
    return np.array([getattr(a, which) for a in scenario.agents], float)


@pytest.mark.parametrize("n", [3, 10])
def test_shapes_names_and_bed_geometry(n):
    sc = random_scenario(0, n, 0)
    assert len(sc.agents) == n
    assert sc.names == [f"bed{i}" for i in range(n)]
    assert sc.dt == pytest.approx(0.05) and sc.max_steps == 1000
    for a in sc.agents:
        f = a.footprint
        assert (f.kind, f.length, f.width, f.margin) == ("rectangle", 2.0, 1.0, 0.9)
        np.testing.assert_allclose(f.control_points_array, [[0.4, 0.0], [-0.4, 0.0]])
        assert a.controlled and a.priority == 1.0


def test_same_key_same_scenario_and_order_independent():
    first = random_scenario_dict(7, 6, 3)
    for other in (random_scenario_dict(7, 6, 2), random_scenario_dict(7, 5, 3)):
        assert other != first
    assert random_scenario_dict(7, 6, 3) == first  # after other draws: no shared state


def test_seed_n_and_index_all_matter():
    base = random_scenario_dict(0, 4, 0)["agents"]
    for key in ((1, 4, 0), (0, 4, 1)):
        assert random_scenario_dict(*key)["agents"] != base
    # N changes the stream too, not just the count
    assert random_scenario_dict(0, 5, 0)["agents"][0]["start"] != base[0]["start"]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31), n=st.integers(2, 10), index=st.integers(0, 10_000))
def test_no_two_starts_and_no_two_goals_closer_than_clearance(seed, n, index):
    sc = random_scenario(seed, n, index)
    for which in ("start", "goal"):
        poses = _poses(sc, which)
        assert _gaps(poses).min() >= DEFAULT_CLEARANCE_M - 1e-9
        assert np.all(np.abs(poses[:, 0]) <= CONFIG.area_x_m / 2)
        assert np.all(np.abs(poses[:, 1]) <= CONFIG.area_y_m / 2)
        assert np.all((poses[:, 2] > -math.pi) & (poses[:, 2] <= math.pi))


@pytest.mark.parametrize("index", range(5))
def test_clearance_keeps_control_points_out_of_the_critical_region(index):
    """The docstring's derivation: a 0.8 m gap gives Gamma >= Gamma_c(0.25 m) = 1.4 at every control point."""
    sc = random_scenario(3, 10, index)
    params = Params()
    for which in ("start", "goal"):
        pose = _poses(sc, which)[None]
        traj = Trajectory.from_arrays(sc, [0.0], pose, np.zeros_like(pose))
        gamma_c_at_quarter_metre = params.safety.gamma_min + 0.25 / params.safety.d_c * (
            params.safety.gamma_max - params.safety.gamma_min)
        assert control_point_gamma(traj).min() >= gamma_c_at_quarter_metre - 1e-9


def test_yaw_is_roughly_uniform():
    yaws = np.concatenate([_poses(random_scenario(0, 10, i), "start")[:, 2] for i in range(30)])
    hist, _ = np.histogram(yaws, bins=4, range=(-math.pi, math.pi))
    assert hist.min() > 0.15 * len(yaws)  # 25 % expected in each quarter


def test_smaller_clearance_is_honoured():
    cfg = GeneratorConfig(clearance_m=0.05)
    poses = sample_poses(scenario_rng(0, 8, 0), 8, cfg)
    assert _gaps(poses, cfg).min() >= 0.05


def test_impossible_density_raises():
    cfg = GeneratorConfig(area_x_m=3.0, area_y_m=3.0, max_attempts=32, max_restarts=2)
    with pytest.raises(RuntimeError, match="cannot place"):
        sample_poses(scenario_rng(0, 6, 0), 6, cfg)


@pytest.mark.parametrize("kwargs", [dict(area_x_m=0.0), dict(clearance_m=-0.1), dict(margin_m=float("nan")),
                                    dict(max_attempts=0)])
def test_config_preconditions_are_checked(kwargs):
    with pytest.raises(ValueError):
        GeneratorConfig(**kwargs)


@pytest.mark.parametrize("key", [(-1, 3, 0), (0, 3, -2), (0.5, 3, 0)])
def test_rng_key_must_be_natural_numbers(key):
    with pytest.raises(ValueError):
        scenario_rng(*key)
