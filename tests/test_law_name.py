"""One name for the control law: ``law`` in code, files, options and parameters; the old spelling
``algorithm`` still works wherever users type it (YAML keys, command-line options, the agent's ROS
parameter, results.csv files written before), and giving both is one clear error."""

import pytest
import yaml

from furniture_dsm.agent.config import agent_config
from furniture_dsm.errors import ConfigError
from furniture_dsm.law import params_from_dict
from furniture_dsm.scenario import scenario_from_dict

AGENTS = [dict(name="bed1", shape="rectangle", length=2.0, width=1.0, margin=0.9, start=[0, 0, 0], goal=[5, 0, 0])]


@pytest.mark.parametrize("key", ["law", "algorithm"])
def test_params_and_scenarios_take_law_and_its_old_spelling(key):
    assert params_from_dict({key: "yield-hdsm"}).law == "yield-hdsm"
    assert scenario_from_dict({key: "drag-hdsm", "agents": AGENTS}).law == "drag-hdsm"


def test_both_spellings_in_one_file_is_one_error_naming_the_old_key():
    with pytest.raises(ConfigError, match=r"^params\.yaml: algorithm: give either 'law' or its old spelling"):
        params_from_dict({"law": "hdsm", "algorithm": "hdsm"}, "params.yaml")
    with pytest.raises(ConfigError, match=r"^s\.yaml: algorithm: give either"):
        scenario_from_dict({"law": "hdsm", "algorithm": "hdsm", "agents": AGENTS}, "s.yaml")


def test_an_unknown_law_under_the_old_key_names_the_law():
    with pytest.raises(ConfigError, match=r"law: unknown law 'fast'"):
        params_from_dict({"algorithm": "fast"}, "params.yaml")


def test_the_agent_parameter_law_and_its_old_spelling():
    assert agent_config({"name": "bed1", "law": "hdsm"}).law == "hdsm"
    assert agent_config({"name": "bed1", "algorithm": "drag-hdsm"}).law == "drag-hdsm"
    assert agent_config({"name": "bed1", "law": "hdsm", "algorithm": "hdsm"}).law == "hdsm"
    assert agent_config({"name": "bed1"}).law == params_from_dict({}).law
    with pytest.raises(ConfigError, match=r"algorithm: 'drag-hdsm' contradicts law 'hdsm'"):
        agent_config({"name": "bed1", "law": "hdsm", "algorithm": "drag-hdsm"})
    with pytest.raises(ConfigError, match=r"algorithm: unknown law 'fast'"):
        agent_config({"name": "bed1", "algorithm": "fast"})


@pytest.mark.parametrize("option", ["--law", "--algorithm"])
def test_furniture_simulate_takes_law_and_its_old_spelling(tmp_path, capsys, option):
    from furniture_sim.cli import main

    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump({"law": "safe-hdsm", "max_steps": 5, "agents": AGENTS}))
    assert main([str(path), option, "hdsm"]) == 0
    assert "hdsm" in capsys.readouterr().out
    assert main([str(path), option, "fast"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --law") and "unknown law 'fast'" in err and "\n" not in err


@pytest.mark.parametrize("option", ["--list-laws", "--list-algorithms"])
def test_furniture_eval_lists_the_laws_under_both_spellings(capsys, option):
    from furniture_sim.evaluation.cli import main

    assert main([option]) == 0
    out = capsys.readouterr().out
    assert "yield-hdsm" in out and "orca" in out


def test_a_results_file_with_the_old_column_name_reads_as_law(tmp_path):
    from furniture_sim.evaluation.store import COLUMNS, read_rows

    old = ["algorithm" if c == "law" else c for c in COLUMNS]
    values = {"scenes": "paper", "algorithm": "safe-hdsm", "n_agents": "2", "scenario": "0", "seed": "0",
              "converged": "1", "virtual_collision": "0", "overlap": "0", "relative_distance": "1.1", "steps": "10",
              "converged_position": "1", "stopped_by": "converged", "min_clearance_m": "0.5", "min_gamma": "2",
              "scene_file": "", "scene_inside_margin": ""}
    path = tmp_path / "results.csv"
    path.write_text(",".join(old) + "\n" + ",".join(values.get(c, "") for c in old) + "\n")
    (row,) = read_rows(path)
    assert row["law"] == "safe-hdsm" and row["n_agents"] == 2 and "algorithm" not in row
