"""Every test the documentation names exists (issue 24: interpretation.md cited four that did not)."""

from __future__ import annotations

import ast
import fnmatch
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = sorted([*(REPO / "docs").rglob("*.md"), REPO / "README.md"])
#: A test named in backticks: ``test_x``, ``test_file.py::test_x``, a glob ``test_x_*`` or a prefix ``test_x_``.
NAMED = re.compile(r"(?:(test_\w+\.py)::)?(test_[\w*]*)")


def _tests() -> dict[str, set[str]]:
    """Test function name -> the test files defining it."""
    out: dict[str, set[str]] = {}
    for f in (REPO / "tests").glob("test_*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.name.startswith("test"):
                out.setdefault(node.name, set()).add(f.name)
    return out


def _named(doc: Path) -> list[tuple[str | None, str]]:
    found = []
    for quoted in re.findall(r"`([^`\n]*test_[^`\n]*)`", doc.read_text()):
        found += [(f, n) for f, n in NAMED.findall(quoted) if not n.endswith(".py")]
    return found


@pytest.mark.parametrize("doc", DOCS, ids=[str(d.relative_to(REPO)) for d in DOCS])
def test_every_test_a_document_names_exists(doc):
    tests, files = _tests(), {f.name for f in (REPO / "tests").glob("*.py")}
    missing = []
    for file, name in _named(doc):
        if f"{name}.py" in files:
            continue  # a test module named without its suffix
        pattern = name if "*" in name else f"{name}*" if name.endswith("_") else name
        where = {f for t, fs in tests.items() if fnmatch.fnmatchcase(t, pattern) for f in fs}
        if not where or (file and file not in where):
            missing.append(f"{file}::{name}" if file else name)
    assert not missing, f"{doc.name} names tests that do not exist: {missing}"


def test_the_check_finds_a_missing_test(tmp_path):
    doc = tmp_path / "x.md"
    doc.write_text("pinned by `test_no_such_thing` and `test_shapes.py::test_gamma_hand_values`")
    assert _named(doc) == [("", "test_no_such_thing"), ("test_shapes.py", "test_gamma_hand_values")]
    assert "test_no_such_thing" not in _tests() and "test_shapes.py" in _tests()["test_gamma_hand_values"]


def test_the_published_campaign_was_run_by_this_code():
    """Issue 24: docs/campaign's result-code hash no longer matched the code (``--resume`` would refuse it).
    It is the hash of every source that decides results: change one and re-run the campaign
    (``furniture-eval --scenes paper,ours --out docs/campaign --overwrite --no-progress``, about 3 minutes)."""
    import json

    from furniture_sim.evaluation import code_hash

    meta = json.loads((REPO / "docs" / "campaign" / "campaign.json").read_text())
    assert meta["fingerprint"]["code"] == code_hash(), "re-run the campaign: the code that decides results changed"
