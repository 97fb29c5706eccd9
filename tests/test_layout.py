"""The source layout stays readable (issue 24, "one home for each concept"): no module of ``src/`` is
longer than :data:`MAX_MODULE_LINES` lines and no function or method longer than
:data:`MAX_FUNCTION_LINES` (``end_lineno - lineno + 1`` of every ``def``, its decorators left out).

A module that outgrows the bound is split by concept (as ``ros/agent_node.py`` was into the agent's
trust, inputs, answering and reports); a function, into the steps it does one after the other.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src"
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80


def _modules() -> list[Path]:
    return sorted(p for p in SRC.rglob("*.py") if "build" not in p.relative_to(SRC).parts)


def long_functions(path: Path, limit: int = MAX_FUNCTION_LINES) -> list[str]:
    """``file:line name (N lines)`` of every function or method of ``path`` longer than ``limit`` lines."""
    tree = ast.parse(path.read_text(), str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            if n > limit:
                where = path.relative_to(REPO) if path.is_relative_to(REPO) else path
                out.append(f"{where}:{node.lineno} {node.name} ({n} lines)")
    return out


def test_the_sources_are_found():
    names = {p.name for p in _modules()}
    assert {"agent_node.py", "sim_node.py", "controller.py"} <= names


def test_no_module_is_longer_than_500_lines():
    long = [f"{p.relative_to(REPO)} ({n} lines)" for p in _modules()
            if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES]
    assert not long, f"modules over {MAX_MODULE_LINES} lines (split them by concept): {', '.join(long)}"


def test_no_function_is_longer_than_80_lines():
    long = [f for p in _modules() for f in long_functions(p)]
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: {'; '.join(long)}"


def test_the_check_counts_a_function_from_its_def_to_its_last_line(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def short():\n    return 1\n\n\nclass A:\n    def at_most(self):\n" + "        x = 1\n" * 79)
    assert long_functions(f, 80) == []  # 80 lines with its def: within
    f.write_text("class A:\n    @staticmethod\n    def long():\n" + "        x = 1\n" * 80)
    found = long_functions(f, 80)
    assert len(found) == 1 and found[0].endswith(":3 long (81 lines)")  # 81 with its def: over
