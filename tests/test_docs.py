"""The README's parameter table is written from the one parameter specification (scripts/param_table.py)."""

import subprocess
import sys

from conftest import REPO_ROOT


def test_the_readme_parameter_table_is_the_specification():
    table = subprocess.run([sys.executable, str(REPO_ROOT / "scripts/param_table.py")], capture_output=True,
                           text=True, check=True).stdout.strip()
    readme = (REPO_ROOT / "README.md").read_text()
    assert table in readme, "README.md's parameter table differs from `python scripts/param_table.py`"
    assert table.count("\n") >= 30  # every parameter, one row each


def test_scripts_write_their_tables_between_markers(tmp_path):
    from furniture_sim.doc_tables import write_between_markers

    doc = tmp_path / "doc.md"
    write_between_markers(doc, "<!-- b -->", "<!-- e -->", "| a |")  # created, with the markers
    assert doc.read_text() == "\n\n<!-- b -->\n| a |\n<!-- e -->\n"
    doc.write_text("intro\n<!-- b -->\nold\n<!-- e -->\noutro\n")
    write_between_markers(doc, "<!-- b -->", "<!-- e -->", "| new |")  # replaced, the rest kept
    assert doc.read_text() == "intro\n<!-- b -->\n| new |\n<!-- e -->\noutro\n"
