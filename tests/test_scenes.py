"""Scene sources of the campaign (furniture_sim.evaluation.scenes): families, a directory of the user's own
scenario files (any N, any shapes), and one-line errors for bad files."""

import shutil
from pathlib import Path

import pytest

from furniture_dsm.errors import ConfigError
from furniture_dsm.law import config_dir
from furniture_sim.evaluation import (CampaignSettings, DirectoryScenes, GeneratedScenes, cli, make_jobs, parse_scenes,
                                      read_rows)
from furniture_sim.evaluation.scenes import SceneFileErrors
from furniture_sim.generator import GeneratorConfig, PaperGeneratorConfig

pytest.importorskip("pyrvo")

SCENARIOS = Path(config_dir()) / "scenarios"
CIRCLES = """\
dt: 0.05
max_steps: 300
agents:
  - {name: a, shape: circle, radius: 0.3, margin: 0.3, start: [-2, 0, 0], goal: [2, 0, 0]}
  - {name: b, shape: circle, radius: 0.4, margin: 0.3, start: [2, 0.1, 0], goal: [-2, 0.1, 0]}
"""


@pytest.fixture
def scene_dir(tmp_path):
    """Three of the shipped scenarios (3 beds; 7 agents with a scripted person; a Fig 7 passage) and two circles."""
    d = tmp_path / "my_scenes"
    d.mkdir()
    for name in ("three_beds.yaml", "assistive_room.yaml", "fig7_passage.yaml"):
        shutil.copy(SCENARIOS / name, d / name)
    (d / "circles.yml").write_text(CIRCLES)
    (d / "notes.txt").write_text("not a scenario: ignored")
    return d


def test_families_by_name_and_in_order():
    paper, ours = parse_scenes("paper,ours")
    assert (paper.name, ours.name) == ("paper", "ours")
    assert paper == GeneratedScenes(PaperGeneratorConfig()) and ours == GeneratedScenes(GeneratorConfig())
    assert paper.fingerprint()["family"] == "paper" and "grid_points" in paper.fingerprint()


def test_a_directory_is_every_scenario_file_in_it(scene_dir):
    (source,) = parse_scenes(str(scene_dir))
    assert isinstance(source, DirectoryScenes) and source.name == "my_scenes"
    assert source.files == ("assistive_room.yaml", "circles.yml", "fig7_passage.yaml", "three_beds.yaml")
    sizes = [source.size(i) for i in range(4)]
    assert sizes[1] == 2 and sizes[3] == 3 and sizes[0] == 7
    sc = source.scenario(0, sizes[0], 0)
    assert {a.footprint.kind for a in sc.agents} == {"rectangle", "circle"}
    assert not all(a.controlled for a in sc.agents)
    assert set(source.fingerprint()["files"]) == set(source.files)


def test_directory_jobs_skip_what_orca_cannot_run(scene_dir):
    settings = CampaignSettings(scenes=parse_scenes(str(scene_dir)))
    jobs, left_out = make_jobs(settings, ("safe-hdsm", "orca"), (3,), 100)
    safe = [j for j in jobs if j.law == "safe-hdsm"]
    assert len(safe) == 4 and {j.scenes for j in jobs} == {"my_scenes"}  # --agents and --scenarios do not apply
    skipped = {line.split("/")[1].split(" ")[0] for line in left_out}
    assert "assistive_room.yaml" in skipped and all(line.startswith("orca: my_scenes/") for line in left_out)
    assert len([j for j in jobs if j.law == "orca"]) == 4 - len(left_out)


def test_cli_evaluates_a_directory(scene_dir, tmp_path, capsys):
    out = tmp_path / "camp"
    code = cli.main(["--scenes", f"ours,{scene_dir}", "--agents", "3", "--scenarios", "1", "--laws",
                     "safe-hdsm,orca", "--max-steps", "40", "--workers", "1", "--out", str(out), "--no-progress"])
    _, err = capsys.readouterr()
    assert code == 0, err
    assert "note: orca: my_scenes/assistive_room.yaml left out: agents not controlled (person)" in err
    rows = read_rows(out / "results.csv")
    mine = [r for r in rows if r["scenes"] == "my_scenes"]
    assert ({r["scene_file"] for r in mine if r["law"] == "safe-hdsm"}
            == set(DirectoryScenes.load(scene_dir).files))
    assert {(r["scene_file"], r["n_agents"]) for r in mine} >= {("circles.yml", 2), ("assistive_room.yaml", 7)}
    assert {r["scenes"] for r in rows} == {"ours", "my_scenes"}
    summary = (out / "summary.md").read_text()
    assert "## Scenes 'my_scenes'" in summary and "## Scenes 'ours'" in summary
    assert "4 scenario files from" in summary and "(97)" not in summary  # the paper's numbers only beside 'paper'
    assert (out / "fig9.png").stat().st_size > 10_000


def test_bad_files_one_line_each_nothing_written(tmp_path, capsys):
    d = tmp_path / "bad"
    d.mkdir()
    (d / "good.yaml").write_text(CIRCLES)
    (d / "broken.yaml").write_text("agents: [ {name: a\n")
    (d / "no_agents.yaml").write_text("dt: 0.05\n")
    (d / "shape.yaml").write_text(CIRCLES.replace("circle, radius: 0.3", "hexagon, radius: 0.3"))
    (d / "binary.yaml").write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(SceneFileErrors) as info:
        DirectoryScenes.load(d)
    assert len(info.value.errors) == 4
    out = tmp_path / "out"
    code = cli.main(["--scenes", str(d), "--out", str(out)])
    _, err = capsys.readouterr()
    lines = err.splitlines()
    assert code == 2 and len(lines) == 4 and all(line.startswith("error: ") for line in lines)
    for name, problem in (("broken.yaml", "invalid YAML"), ("no_agents.yaml", "agents"),
                          ("shape.yaml", "unknown shape 'hexagon'"), ("binary.yaml", "UTF-8")):
        assert any(name in line and problem in line for line in lines), (name, lines)
    assert "Traceback" not in err and not out.exists()


@pytest.mark.parametrize("spec, message", [
    ("paper,paper", "taken"), ("nowhere", r"not a scene family \(ours, paper, rooms\) nor a directory"),
    ("", "empty item"), ("paper,,ours", "empty item"),
])
def test_bad_scene_specs(spec, message):
    with pytest.raises(ConfigError, match=message):
        parse_scenes(spec)


def test_empty_or_clashing_directory(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ConfigError, match="no scenario files"):
        parse_scenes(str(empty))
    named = tmp_path / "paper"
    named.mkdir()
    (named / "a.yaml").write_text(CIRCLES)
    with pytest.raises(ConfigError, match="taken"):
        parse_scenes(str(named))  # a directory named like a family would mix with it
