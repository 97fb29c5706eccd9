"""Scenario and parameter files: the schema, defaults, and one-line errors for every kind of bad input."""

import math

import numpy as np
import re
import pytest
import yaml

from furniture_dsm.errors import ConfigError
from furniture_dsm.law import Params, load_params, params_from_dict, params_to_dict
from furniture_dsm.scenario import load_scenario, scenario_from_dict, scenario_to_dict

BED = dict(name="bed1", shape="rectangle", length=2.0, width=1.0, margin=0.9, start=[0, 0, 0], goal=[5, 0, 1.0])
PERSON = dict(name="person", shape="circle", radius=0.3, margin=0.6, start=[0, 3, 0])


def test_shipped_params_equal_the_dataclass_defaults(repo_root):
    assert load_params(repo_root / "config" / "params.yaml") == Params()
    assert load_params() == Params()


def test_params_roundtrip():
    assert params_from_dict(params_to_dict(Params())) == Params()


@pytest.mark.parametrize("data, field, problem", [
    ({"safety": {"gamma_stop": -1}}, "safety.gamma_stop", "must be > 1"),
    ({"safety": {"gamma_min": 1.05}}, "safety.gamma_min", "must be > safety.gamma_stop"),
    ({"safety": {"gamma_max": 1.15}}, "safety.gamma_max", "must be > safety.gamma_min"),
    ({"limits": {"max_linear_speed": float("nan")}}, "limits.max_linear_speed", "must be finite"),
    ({"limits": {"max_linear_speed": "fast"}}, "limits.max_linear_speed", "must be a number"),
    ({"drag": {"alpha": 0}}, "drag.alpha", "must be > 0"),
    ({"drag": {"beta": 1}}, "drag.beta", "unknown field"),
    ({"law": "rrt"}, "law", "unknown law"),
    ({"modulation": {"tail_effect": "no"}}, "modulation.tail_effect", "must be true or false"),
    ({"modulation": 3}, "modulation", "must be a mapping"),
])
def test_bad_params(data, field, problem):
    with pytest.raises(ConfigError) as e:
        params_from_dict(data, "p.yaml")
    assert str(e.value).startswith(f"p.yaml: {field}: ")
    assert problem in str(e.value)
    assert "\n" not in str(e.value)


def test_bad_params_file(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("limits: [1, 2\n")
    with pytest.raises(ConfigError, match="p.yaml: line 1: invalid YAML|p.yaml: line 2: invalid YAML"):
        load_params(f)
    with pytest.raises(ConfigError, match="cannot read file"):
        load_params(tmp_path / "missing.yaml")


def test_scenario_defaults():
    sc = scenario_from_dict({"agents": [BED, PERSON]})
    assert sc.dt == 0.05 and sc.max_steps == 1000 and sc.law == "safe-hdsm"
    person = sc.agent("person")
    assert person.goal == person.start  # passive: holds its place
    assert person.priority == 1.0 and person.controlled
    assert person.footprint.radius == pytest.approx(0.3) and person.footprint.kind == "circle"
    assert np.allclose(sc.agent("bed1").footprint.control_points_array, [[0.4, 0], [-0.4, 0]])


def test_scenario_roundtrip():
    sc = scenario_from_dict({"agents": [BED, dict(PERSON, controlled=False, path=[[0, 3, 0], [2, 3, 4]])]})
    again = scenario_from_dict(scenario_to_dict(sc))
    assert again == sc


def test_scene_built_in_code_takes_numpy_scalars():
    """A family generated with numpy passes np.float64 / np.int64; arrays and numpy booleans are refused."""
    sc = scenario_from_dict({"dt": np.float32(0.05), "max_steps": np.int64(200),
                             "agents": [dict(BED, start=list(np.array([0.0, 0.0, np.pi / 2]))), PERSON]})
    assert sc.max_steps == 200 and isinstance(sc.max_steps, int)
    assert sc.agent("bed1").start[2] == pytest.approx(np.pi / 2) and type(sc.agent("bed1").start[2]) is float
    for bad, problem in ((np.array([0.1]), "must be a number"), (np.bool_(True), "must be a number")):
        with pytest.raises(ConfigError, match=problem):
            scenario_from_dict({"dt": bad, "agents": [BED]}, "code")


def test_scripted_path():
    sc = scenario_from_dict({"agents": [dict(PERSON, controlled=False, path=[[0, 3, 0], [2, 3, 4], [2, 5, 6]])]})
    a = sc.agents[0]
    assert np.allclose(a.scripted_pose(2.0), [1.0, 3.0, 0.0])
    assert np.allclose(a.scripted_pose(10.0), [2.0, 5.0, 0.0])
    assert np.allclose(a.scripted_velocity(1.0), [0.5, 0.0, 0.0])
    assert np.allclose(a.scripted_velocity(5.0), [0.0, 1.0, 0.0])
    assert np.allclose(a.scripted_velocity(7.0), [0.0, 0.0, 0.0])


def _with(i, **changes):
    agents = [dict(BED), dict(PERSON)]
    for k, v in changes.items():
        if v is None:
            agents[i].pop(k, None)
        else:
            agents[i][k] = v
    return {"agents": agents}


@pytest.mark.parametrize("data, field, problem", [
    (_with(0, length=-2.0), "agents[0].length", "must be > 0"),
    (_with(0, length=None), "agents[0].length", "missing"),
    (_with(1, radius=float("nan")), "agents[1].radius", "must be finite"),
    (_with(1, radius=0), "agents[1].radius", "must be > 0"),
    (_with(0, shape="hexagon"), "agents[0].shape", "unknown shape"),
    (_with(0, margin=-0.1), "agents[0].margin", "must be >= 0"),
    (_with(0, priority=0), "agents[0].priority", "must be > 0"),
    (_with(0, start=[0, 0]), "agents[0].start", "list of 3 numbers"),
    (_with(0, goal=[0, "x", 0]), "agents[0].goal[1]", "must be a number"),
    (_with(0, name="bed 1"), "agents[0].name", "ROS name"),
    (_with(1, name="bed1"), "agents[1].name", "duplicate name"),
    (_with(0, colour="red"), "agents[0].colour", "unknown field"),
    (_with(0, controlled="yes"), "agents[0].controlled", "must be true or false"),
    (_with(0, control_points=[]), "agents[0].control_points", "non-empty"),
    (_with(0, control_points=[[0, 0, 0]]), "agents[0].control_points[0]", "list of 2 numbers"),
    (_with(1, path=[[0, 3, 0], [1, 3, 1]]), "agents[1].path", "only allowed with controlled: false"),
    (_with(1, controlled=False, path=[[0, 3, 0], [1, 3, 0]]), "agents[1].path[1]", "increase strictly"),
    (_with(1, controlled=False, path=[[1, 3, 0], [1, 4, 1]]), "agents[1].path[0]", "must start at"),
    (_with(1, start=[0.5, 0.4, 0]), "agents[1].start", "overlaps agents[0]"),
    ({"agents": []}, "agents", "non-empty list"),
    ({"agents": [BED], "dt": 0}, "dt", "must be > 0"),
    ({"agents": [BED], "dt": 1e6}, "dt", "must be <= 1, got 1000000.0"),
    ({"agents": [BED], "dt": 1.0001}, "dt", "must be <= 1"),
    ({"agents": [BED], "dt": -0.05}, "dt", "must be > 0"),
    (_with(1, goal=[5.0, 0.9, 0.0]), "agents[1].goal",
     "footprint of person at its goal overlaps agents[0] (bed1) at its goal"),
    ({"agents": [BED, dict(BED, name="bed2", start=[0, 3, 0], goal=[5.0, 0.5, 1.0])]}, "agents[1].goal",
     "footprint of bed2 at its goal overlaps agents[0] (bed1) at its goal"),
    ({"agents": [BED, dict(PERSON, controlled=False, start=[5.0, 0.4, 0.0])]}, "agents[0].goal",
     "footprint of bed1 at its goal overlaps agents[1] (person) (uncontrolled, it stays at its start)"),
    ({"agents": [dict(PERSON, controlled=False, path=[[0, 3, 0], [5.2, 0.3, 6]]), BED]}, "agents[1].goal",
     "footprint of bed1 at its goal overlaps agents[0] (person) at the end of its path"),
    ({"agents": [BED], "max_steps": 2.5}, "max_steps", "integer"),
    ({"agents": [BED], "law": "orca2"}, "law", "unknown law"),
    ({"agents": [BED], "floors": []}, "floors", "unknown field"),
    ([1, 2], "(top level)", "must be a mapping"),
])
def test_bad_scenarios(data, field, problem):
    with pytest.raises(ConfigError) as e:
        scenario_from_dict(data, "ward.yaml")
    msg = str(e.value)
    assert msg.startswith(f"ward.yaml: {field}: "), msg
    assert problem in msg and "\n" not in msg


WALL = dict(points=[[-3.0, -2.0], [8.0, -2.0]], thickness=0.2, margin=0.3)  # 1.5 m below BED's footprint


def _walls(*walls, agents=(BED,)):
    return {"agents": list(agents), "walls": list(walls)}


@pytest.mark.parametrize("data, field, problem", [
    ({"agents": [BED], "walls": {"points": [[0, 0], [1, 0]]}}, "walls", "must be a list of walls"),
    (_walls(3), "walls[0]", "must be a mapping"),
    (_walls(dict(WALL, points=[[0, -3]])), "walls[0].points", "needs at least 2 points, got 1"),
    (_walls(dict(WALL, points=[])), "walls[0].points", "needs at least 2 points, got 0"),
    (_walls(dict(WALL, points="0 0 1 1")), "walls[0].points", "must be a list of [x, y] points"),
    (_walls(WALL, dict(WALL, points=[[0, -3], [1, -3], [float("nan"), -3]])), "walls[1].points[2][0]",
     "must be finite"),
    (_walls(dict(WALL, points=[[0, -3], [1, -3, 0]])), "walls[0].points[1]", "must be a list of 2 numbers"),
    (_walls(dict(WALL, points=[[0, -3], ["a", -3]])), "walls[0].points[1][0]", "must be a number"),
    (_walls(dict(WALL, points=[[0, -3], [2, -3], [2, -3], [2, -5]])), "walls[0].points[2]",
     "equals walls[0].points[1]: a zero-length segment"),
    (_walls(dict(WALL, thickness=0)), "walls[0].thickness", "must be > 0"),
    (_walls(dict(WALL, thickness=-0.1)), "walls[0].thickness", "must be > 0"),
    (_walls(dict(WALL, margin=-0.01)), "walls[0].margin", "must be >= 0"),
    (_walls(dict(WALL, margin=float("inf"))), "walls[0].margin", "must be finite"),
    (_walls(dict(WALL, height=2.5)), "walls[0].height", "unknown field"),
    (_walls({"points": [[0, -3], [1, -3]], "thickness": 0.2}), "walls[0].margin", "missing"),
    (_walls(dict(WALL, points=[[0, -3], [2e4, -3]])), "walls[0].points[1]", "beyond params.inputs.max_abs_position"),
    (_walls(dict(WALL, margin=500.0)), "walls[0].margin", "beyond params.inputs.max_size"),
    (_walls(dict(WALL, margin=1.5)), "agents[0].start",
     "footprint of bed1 at its start is 1.4 m from walls[0], less than its margin 1.5 m"),
    (_walls(dict(WALL, points=[[1.35, -3.0], [1.35, 3.0]])), "agents[0].start", "footprint of bed1 at its start "
     "is 0.25 m from walls[0], less than its margin 0.3 m"),
    (_walls(dict(WALL, points=[[5.0, -3.0], [5.0, 3.0]])), "agents[0].goal",
     "footprint of bed1 at its goal overlaps walls[0]"),
    (_walls(WALL, dict(WALL, points=[[-9.0, 3.3], [9.0, 3.3]]), agents=(BED, dict(PERSON, controlled=False))),
     "agents[1].start", "footprint of person at its start overlaps walls[1]"),
    (_walls(dict(WALL, points=[[-9.0, 6.5], [9.0, 6.5]]), agents=(dict(
        PERSON, controlled=False, path=[[0, 3, 0], [0, 6.4, 4]]),)), "agents[0].path",
     "footprint of person at the end of its path overlaps walls[0]"),
])
def test_bad_walls(data, field, problem):
    with pytest.raises(ConfigError) as e:
        scenario_from_dict(data, "room.yaml")
    msg = str(e.value)
    assert msg.startswith(f"room.yaml: {field}: "), msg
    assert problem in msg and "\n" not in msg


def test_walls_are_optional_may_touch_and_cross_and_round_trip():
    assert scenario_from_dict({"agents": [BED]}).walls == ()
    assert scenario_from_dict({"agents": [BED], "walls": []}).walls == ()
    assert scenario_from_dict({"agents": [BED], "walls": None}).walls == ()
    assert "walls" not in scenario_to_dict(scenario_from_dict({"agents": [BED]}))  # the format before walls
    crossing = dict(WALL, points=[[2.0, -4.0], [2.0, -1.55], [-2.5, -1.55], [-2.5, -4.0], [2.0, -4.0]])  # closed
    table = dict(PERSON, controlled=False, start=[0.0, 1.7 + 0.3, 0.0])  # against the upper wall, touching it
    upper = dict(WALL, points=[[-3.0, 1.6], [8.0, 1.6]], thickness=0.2, margin=0.9)
    sc = scenario_from_dict({"agents": [dict(BED, goal=[5, 0, 0]), table], "walls": [WALL, crossing, upper]})
    assert len(sc.walls) == 3 and sc.walls[1].closed and sc.walls[1].points_array.shape == (5, 2)
    assert sc.walls[0].thickness == 0.2 and sc.walls[0].margin == 0.3
    assert scenario_from_dict(scenario_to_dict(sc)) == sc


def test_dt_bounds_are_inclusive_at_one_second():
    assert scenario_from_dict({"agents": [BED], "dt": 1.0}).dt == 1.0
    assert scenario_from_dict({"agents": [BED], "dt": 1e-4}).dt == 1e-4


def test_goals_may_overlap_starts_and_an_uncontrolled_goal_field_is_not_where_it_rests():
    """Only where agents end is compared: a goal on another agent's start (it moves away), a goal on the
    start of a scripted walker who leaves, and two beds whose goals are 1 mm apart, are all valid."""
    swap = {"agents": [BED, dict(BED, name="bed2", start=[5.0, 0.0, 1.0], goal=[0, 0, 0])]}
    assert scenario_from_dict(swap).agents[1].goal == (0, 0, 0)
    walker = dict(PERSON, controlled=False, start=[5.0, 0.0, 0.0], path=[[5.0, 0.0, 0.0], [5.0, 4.0, 4.0]])
    assert scenario_from_dict({"agents": [BED, walker]}).agents[1].path[-1] == (5.0, 4.0, 4.0)
    # a bed at goal yaw 1.0 rad: place the second beyond its footprint along its long axis, 1 mm clear
    c, s_ = math.cos(1.0), math.sin(1.0)
    beside = dict(BED, name="bed2", start=[0, 3, 0], goal=[5.0 + 2.001 * c, 2.001 * s_, 1.0])
    assert len(scenario_from_dict({"agents": [BED, beside]}).agents) == 2
    # an uncontrolled body's goal field is ignored (it never moves there): not compared
    static = dict(PERSON, controlled=False, goal=[5.0, 0.0, 0.0])
    assert scenario_from_dict({"agents": [BED, static]}).agents[1].controlled is False


def test_overlapping_goals_in_a_file_name_the_file(tmp_path):
    f = tmp_path / "ward.yaml"
    f.write_text(yaml.safe_dump({"agents": [BED, dict(BED, name="bed2", start=[0, 3, 0])]}))
    with pytest.raises(ConfigError) as e:
        load_scenario(f)
    assert str(e.value) == f"{f}: agents[1].goal: footprint of bed2 at its goal overlaps agents[0] (bed1) at its goal"
    f.write_text("dt: 1.0e+6\nagents:\n  - {name: a, shape: circle, radius: 0.3, margin: 0.3, start: [0, 0, 0]}\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(f)
    assert str(e.value) == f"{f}: dt: must be <= 1, got 1000000.0"


def test_shipped_scenarios_are_valid(repo_root):
    files = sorted((repo_root / "config" / "scenarios").glob("*.yaml"))
    assert files, "no scenarios shipped"
    for f in files:
        sc = load_scenario(f)
        assert sc.agents


def test_load_scenario_errors(tmp_path):
    with pytest.raises(ConfigError, match="cannot read file"):
        load_scenario(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("agents: [\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_scenario(bad)


@pytest.mark.parametrize("content, field, problem", [
    (b"\xff\xfegarbage", "", "not UTF-8 text (byte 0xff at offset 0)"),
    (b"agents:\n  - name: a\n    name: b\n", "line 3", "duplicate key 'name'"),
    (b"dt: 0.05\ndt: 0.1\nagents: []\n", "line 2", "duplicate key 'dt'"),
    (b"agents:\n  - !!python/object/apply:os.system ['echo pwned']\n", "line 2", "could not determine a constructor"),
    (b"[" * 5000 + b"]" * 5000, "", "nested too deeply"),
    (b"agents: [\n", "line 2", "invalid YAML (expected"),
])
def test_bad_yaml_files_give_one_line(tmp_path, content, field, problem):
    """Whatever the bytes of a scenario or params file, one line naming the file (and the line)."""
    path = tmp_path / "ward.yaml"
    path.write_bytes(content)
    for load in (load_scenario, load_params):
        with pytest.raises(ConfigError) as e:
            load(path)
        msg = str(e.value)
        assert msg.startswith(f"{path}: " + (f"{field}: " if field else "")) or msg.startswith("ward.yaml"), msg
        assert problem in msg and "\n" not in msg and len(msg) < 400, msg


def test_oversized_yaml_is_refused_before_parsing(tmp_path, monkeypatch):
    import furniture_dsm.errors as errors
    monkeypatch.setattr(errors, "MAX_YAML_BYTES", 100)
    path = tmp_path / "big.yaml"
    path.write_text("agents: []\n" + "# padding\n" * 20)
    with pytest.raises(ConfigError, match="file larger than"):
        load_scenario(path)


@pytest.mark.parametrize("change, field", [
    ({"priority": 1e-300}, "agents[0].priority"),
    ({"priority": 1e10}, "agents[0].priority"),
    ({"length": 300.0}, "agents[0].dimensions"),
    ({"start": [2e4, 0.0, 0.0]}, "agents[0].start.position"),
    ({"goal": [0.0, 0.0, 1e5]}, "agents[0].goal.yaw"),
])
def test_a_scenario_is_held_to_the_laws_input_bounds(change, field):
    """The bounds the law holds a neighbour to (params.inputs) hold at the scenario's door: priority 1e-300
    was accepted and ended converged=no with no message (issue 22)."""
    from furniture_dsm.scenario import scenario_from_dict

    agent = {"name": "bed1", "shape": "rectangle", "length": 2.0, "width": 1.0, "margin": 0.9,
             "start": [0.0, 0.0, 0.0], "goal": [6.0, 0.0, 0.0], **change}
    with pytest.raises(ConfigError, match=rf"^s.yaml: {re.escape(field)}: "):
        scenario_from_dict({"agents": [agent]}, "s.yaml")
