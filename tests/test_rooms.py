"""furniture_sim.rooms (issue 26): the ``rooms`` scene family and its campaign (walls to the workers,
results.csv's wall clearance, ORCA left out of walled scenes)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from furniture_dsm.law.walls import footprint_wall_distance
from furniture_dsm.scenario import scenario_from_dict, scenario_to_dict
from furniture_sim.evaluation import cli
from furniture_sim.evaluation.jobs import CampaignSettings, make_jobs
from furniture_sim.evaluation.scenes import parse_scenes
from furniture_sim.evaluation.store import read_rows
from furniture_sim.generator import FAMILIES, random_scenario, random_scenario_dict
from furniture_sim.rooms import ROOM_KINDS, RoomsConfig, min_gamma, room_kind, room_size

ROOMS = RoomsConfig()
SCENES = 30


@pytest.fixture(scope="module")
def scenes():
    return [random_scenario(0, room_size(i), i, ROOMS) for i in range(SCENES)]


def test_the_family_is_registered_and_deterministic():
    assert FAMILIES["rooms"] is RoomsConfig
    first = random_scenario_dict(3, room_size(7), 7, ROOMS)
    random_scenario_dict(3, room_size(6), 6, ROOMS)  # other draws in between: no shared state
    assert random_scenario_dict(3, room_size(7), 7, ROOMS) == first
    assert random_scenario_dict(4, room_size(7), 7, ROOMS) != first  # another seed, another scene


def test_a_key_of_another_size_is_refused():
    with pytest.raises(ValueError, match="rooms: scene 2 has 4 agents, not 5"):
        random_scenario_dict(0, 5, 2, ROOMS)


@pytest.mark.parametrize("index, kind, size", [(0, "corridor", 2), (3, "corridor", 3), (6, "corridor", 4),
                                               (9, "corridor", 2), (1, "door", 2), (2, "ward", 4),
                                               (5, "ward", 5), (20, "ward", 10), (23, "ward", 4)])
def test_kind_and_size_follow_from_the_index(index, kind, size):
    assert (room_kind(index), room_size(index)) == (kind, size)
    assert list(ROOMS.keys((3, 4, 5), 4)) == [(2, 0), (2, 1), (4, 2), (3, 3)]  # --agents does not apply


def test_every_scene_is_valid_and_the_three_kinds_are_there(scenes):
    assert {room_kind(i) for i in range(SCENES)} == set(ROOM_KINDS)
    for i, s in enumerate(scenes):
        assert s.walls and len(s.agents) == room_size(i)
        scenario_from_dict(scenario_to_dict(s))  # the validator (walls kept) passes its own output
        assert min_gamma(s) >= ROOMS.min_gamma  # no control point near another's margin, at starts or goals
        for a in s.agents:
            fp = a.footprint
            poses = np.array([a.start, a.goal], float)
            d = footprint_wall_distance(poses, np.tile(fp.half_extents, (2, 1)), np.full(2, fp.body_rounding), s.walls)
            need = np.array([w.margin for w in s.walls]) if a.controlled else np.zeros(len(s.walls))
            assert (d >= need - 1e-9).all(), (i, a.name)


def test_the_kinds_have_their_shapes(scenes):
    for i, s in enumerate(scenes):
        kind, beds = room_kind(i), [a for a in s.agents if a.controlled]
        if kind == "corridor":
            ys = [w.points[0][1] for w in s.walls]
            width = abs(ys[1] - ys[0]) - s.walls[0].thickness
            assert len(s.walls) == 2 and ROOMS.corridor_width_min_m <= width <= ROOMS.corridor_width_max_m
            assert {round(math.cos(a.start[2])) for a in beds} == {-1, 1}  # both directions: head-on
        elif kind == "door":
            (person,) = [a for a in s.agents if not a.controlled]
            assert person.kind == "circle" and person.footprint.radius == ROOMS.person_radius_m
            door = s.walls[2].points[0][0] - s.walls[1].points[-1][0] - s.walls[1].thickness
            assert ROOMS.door_width_min_m <= door <= ROOMS.door_width_max_m
            assert s.walls[1].margin == pytest.approx(min(ROOMS.door_margin_m, door / 2 - ROOMS.door_slack_m))
            (bed,) = beds
            assert bed.start[1] * bed.goal[1] < 0  # from one side of the wall to the other
        else:
            assert len(s.walls) == 1 and s.walls[0].closed and 4 <= len(beds) <= 10


def test_walls_travel_with_the_settings():
    """A worker gets the scene source, not files: the settings pickle with the family, and a walled
    scenario round-trips through its mapping (what a scene directory sends)."""
    import pickle

    settings = CampaignSettings(scenes=parse_scenes("rooms"))
    back = pickle.loads(pickle.dumps(settings))
    s = back.source("rooms").scenario(0, room_size(1), 1)
    assert s.walls == random_scenario(0, room_size(1), 1, ROOMS).walls
    assert scenario_from_dict(scenario_to_dict(s)).walls == s.walls


def test_orca_is_left_out_of_walled_scenes_with_one_note_per_reason():
    settings = CampaignSettings(scenes=parse_scenes("rooms"))
    jobs, notes = make_jobs(settings, ("yield-hdsm", "orca", "orca-margin"), (3,), 6)
    assert {j.law for j in jobs} == {"yield-hdsm"} and len(jobs) == 6
    assert notes == [f"{law}: 6 scenes of rooms left out: walls: this ORCA baseline is given the agents only, no "
                     "obstacles, and would drive through them" for law in ("orca", "orca-margin")]


def test_a_small_campaign_runs_end_to_end(tmp_path, capsys):
    out = tmp_path / "rooms"
    assert cli.main(["--scenes", "rooms,ours", "--scenarios", "3", "--agents", "3", "--laws", "yield-hdsm,orca",
                     "--max-steps", "200", "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "note: orca: 3 scenes of rooms left out: walls" in err
    rows = read_rows(out / "results.csv")
    rooms = [r for r in rows if r["scenes"] == "rooms"]
    assert [(r["law"], r["scenario"], r["scene_kind"]) for r in rooms] == [
        ("yield-hdsm", 0, "corridor"), ("yield-hdsm", 1, "door"), ("yield-hdsm", 2, "ward")]
    assert all(math.isfinite(r["min_wall_clearance_m"]) and r["min_wall_clearance_m"] > 0 for r in rooms)
    ours = [r for r in rows if r["scenes"] == "ours"]
    assert {r["law"] for r in ours} == {"yield-hdsm", "orca"}  # ORCA runs where there are no walls
    assert all(math.isnan(r["min_wall_clearance_m"]) and r["scene_kind"] == "" for r in ours)
    assert "nan" not in (out / "results.csv").read_text()
    assert "| yield-hdsm | ward | 1 |" in (out / "summary.md").read_text()


def test_a_results_file_without_the_wall_columns_still_reads(tmp_path):
    from furniture_sim.evaluation.store import COLUMNS

    old = [c for c in COLUMNS if c not in ("min_wall_clearance_m", "scene_kind")]
    values = {"scenes": "paper", "law": "safe-hdsm", "n_agents": "2", "scenario": "0", "seed": "0", "converged": "1",
              "virtual_collision": "0", "overlap": "0", "relative_distance": "1.1", "steps": "10",
              "converged_position": "1", "stopped_by": "converged", "min_clearance_m": "0.5", "min_gamma": "2"}
    path = tmp_path / "results.csv"
    path.write_text(",".join(old) + "\n" + ",".join(values.get(c, "") for c in old) + "\n")
    (row,) = read_rows(path)
    assert math.isnan(row["min_wall_clearance_m"]) and row["scene_kind"] == "" and row["converged"]
