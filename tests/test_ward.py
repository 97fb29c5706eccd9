"""The ward of Fig 8 at any size (furniture_sim.ward)."""

import numpy as np
import pytest

from furniture_dsm.scenario import load_scenario
from furniture_sim.ward import BAY_SPACING_M, ward_scenario, ward_scenario_dict


def test_ten_beds_is_the_shipped_ward(repo_root):
    shipped = load_scenario(repo_root / "config" / "scenarios" / "ward.yaml")
    ward = ward_scenario(10)
    assert [a.name for a in ward.agents] == [a.name for a in shipped.agents]
    for a, b in zip(ward.agents, shipped.agents):
        np.testing.assert_allclose(a.start, b.start, atol=1e-4)
        np.testing.assert_allclose(a.goal, b.goal, atol=1e-4)
        assert a.footprint == b.footprint
    assert (ward.dt, ward.law) == (shipped.dt, shipped.law)


@pytest.mark.parametrize("n", [8, 30, 100])
def test_every_bay_is_taken_once_at_the_start_and_at_the_goal(n):
    ward = ward_scenario(n)
    starts = {tuple(np.round(a.start, 6)) for a in ward.agents}
    goals = {tuple(np.round(a.goal, 6)) for a in ward.agents}
    assert len(starts) == n and starts == goals
    xs = sorted({s[0] for s in starts})
    np.testing.assert_allclose(np.diff(xs), BAY_SPACING_M)
    assert all(a.start != a.goal for a in ward.agents)


@pytest.mark.parametrize("n", [7, 6, 0])
def test_an_impossible_ward_is_refused(n):
    with pytest.raises(ValueError, match="even number of beds"):
        ward_scenario_dict(n)
