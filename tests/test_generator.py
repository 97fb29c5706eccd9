"""Random scenarios of Sec VII-D (furniture_sim.generator): both scene families' placement, clearance,
reproducibility, and the distribution facts of the authors' generator (spec-notes, 'Evaluation')."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from furniture_dsm.law import footprint_distance
from furniture_dsm.law import Params
from furniture_sim.generator import (DEFAULT_CLEARANCE_M, FAMILIES, GeneratorConfig, PaperGeneratorConfig,
                                     random_scenario, random_scenario_dict, sample_poses, scene_config, scenario_rng)
from furniture_sim.metrics import control_point_gamma
from furniture_sim.simulator import Trajectory

CONFIG = GeneratorConfig()
PAPER = PaperGeneratorConfig()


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


# --- the paper family -------------------------------------------------------------------------

def _min_gap(scenario) -> float:
    """Smallest gap (m) between two start footprints or two goal footprints of a scenario."""
    return min(_gaps(_poses(scenario, which)).min() for which in ("start", "goal"))


@pytest.fixture(scope="module")
def paper_ten():
    """100 paper-family scenes of 10 beds (seed 0), as the campaign draws them."""
    return [random_scenario(0, 10, i, PAPER) for i in range(100)]


def test_families_are_registered_by_name():
    assert set(FAMILIES) == {"ours", "paper", "rooms"}
    assert isinstance(scene_config("paper"), PaperGeneratorConfig) and scene_config("ours") == CONFIG
    with pytest.raises(ValueError, match="unknown scene family 'mine'"):
        scene_config("mine")


def test_paper_family_is_keyed_like_ours_and_differs_from_it():
    first = random_scenario_dict(7, 6, 3, PAPER)
    assert random_scenario_dict(7, 6, 2, PAPER) != first
    assert random_scenario_dict(7, 6, 3, PAPER) == first
    assert random_scenario_dict(7, 6, 3) != first
    assert random_scenario(7, 6, 3, PAPER).source == "random(paper, seed=7, n=6, index=3)"


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31), n=st.integers(2, 10), index=st.integers(0, 10_000))
def test_paper_centres_on_the_grid_keep_1_5_m_from_earlier_footprints(seed, n, index):
    """Each centre is a grid point and at least 1.5 m from every footprint placed before it; so no
    two footprints overlap (but nothing more is promised)."""
    sc = random_scenario(seed, n, index, PAPER)
    gx, gy = PAPER.grid
    bed = PAPER.footprint
    for which in ("start", "goal"):
        poses = _poses(sc, which)
        assert np.all(np.min(np.abs(poses[:, 0, None] - gx[None]), axis=1) < 1e-9)
        assert np.all(np.min(np.abs(poses[:, 1, None] - gy[None]), axis=1) < 1e-9)
        assert np.all((poses[:, 2] > -math.pi) & (poses[:, 2] <= math.pi))
        for k in range(1, n):
            to_earlier = [bed.field(poses[k, :2], poses[m], inflated=False).sd for m in range(k)]
            assert min(to_earlier) >= PAPER.centre_clearance_m - 1e-9
        assert _gaps(poses).min() > 0.0


def test_paper_grid_is_40_by_40_edge_to_edge():
    gx, gy = PAPER.grid
    assert len(gx) == len(gy) == 40
    assert (gx[0], gx[-1], gy[0], gy[-1]) == (-5.5, 5.5, -4.5, 4.5)


def test_paper_gaps_go_down_to_about_0_4_m(paper_ten):
    """The smallest gap can be 1.5 m minus the bed's half diagonal (0.382 m), and 100 scenes reach near it."""
    floor = PAPER.centre_clearance_m - float(np.hypot(*PAPER.footprint.half_extents))
    gaps = [_min_gap(sc) for sc in paper_ten]
    assert min(gaps) >= floor - 1e-9
    assert min(gaps) < 0.45


def test_paper_tight_gaps_in_about_97_percent_of_ten_bed_scenes(paper_ten):
    """spec-notes: in 97 % of the authors' 10-bed scenes some start or goal gap is under 0.8 m."""
    tight = np.mean([_min_gap(sc) < 0.8 for sc in paper_ten])
    assert 0.90 <= tight <= 1.0
    # and our family never does (its placement clearance is that 0.8 m)
    assert min(_min_gap(random_scenario(0, 10, i)) for i in range(20)) >= DEFAULT_CLEARANCE_M - 1e-9


def test_paper_yaw_is_roughly_uniform(paper_ten):
    yaws = np.concatenate([_poses(sc, "goal")[:, 2] for sc in paper_ten[:30]])
    hist, _ = np.histogram(yaws, bins=4, range=(-math.pi, math.pi))
    assert hist.min() > 0.15 * len(yaws)


@pytest.mark.parametrize("kwargs", [dict(grid_points=1), dict(grid_points=2.5), dict(yaw_limit_rad=0.0),
                                    dict(centre_clearance_m=float("inf"))])
def test_paper_config_preconditions_are_checked(kwargs):
    with pytest.raises(ValueError):
        PaperGeneratorConfig(**kwargs)


def test_paper_family_draws_scenes_inside_a_margin_as_the_authors_do_and_says_so():
    """The authors' 1.5 m centre rule lets a control point sit inside a neighbour's margin (about 1 scene
    in 400): such draws are kept (the paper's distribution) and named by ``inside_margin``; ``ours``
    never draws one."""
    from furniture_sim.metrics import inside_margin

    def where(seed, n, i, config):
        sc = random_scenario(seed, n, i, config)
        poses = np.array([[a.start for a in sc.agents]])
        return inside_margin(Trajectory.from_arrays(sc, [0.0], poses, np.zeros_like(poses)), Params())
    assert where(1, 6, 36, PaperGeneratorConfig()) == "start"
    assert where(0, 10, 26, PaperGeneratorConfig()) == "goal"
    assert where(0, 10, 25, PaperGeneratorConfig()) == ""
    assert all(where(0, 10, i, GeneratorConfig()) == "" for i in range(40))
