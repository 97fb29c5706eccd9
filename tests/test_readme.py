"""The README's sample outputs are the real ones (issue 25): its in-process example is run and its
sample line compared (all but the wall time); its sample run summary has the shape of a real one."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

from furniture_sim.cli import main

README = Path(__file__).resolve().parents[1] / "README.md"
WALL = re.compile(r" wall=[0-9.]+ s$")


def _simulate_example() -> tuple[list[str], str]:
    """The README's ``furniture-simulate`` command (its arguments) and the sample line under it."""
    lines = README.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if "furniture-simulate config/" in line)
    command = lines[k].split("&&")[-1]
    return shlex.split(command)[1:], lines[k + 1].removeprefix("# ")


def test_the_in_process_example_prints_the_readme_line(repo_root, tmp_path, capsys, monkeypatch):
    argv, sample = _simulate_example()
    assert all(a.startswith("out/") for a in argv if a.endswith((".png", ".npz")))  # examples write under out/
    monkeypatch.chdir(tmp_path)
    (tmp_path / "out").mkdir()
    argv = [str(repo_root / a) if a.startswith("config/") else a for a in argv]
    assert main(argv) == 0
    printed = capsys.readouterr().out.strip()
    assert WALL.sub("", printed) == WALL.sub("", sample), (printed, sample)
    assert (tmp_path / "out" / "ward.png").stat().st_size > 10_000 and (tmp_path / "out" / "ward.npz").exists()


def readme_run_summary() -> list[str]:
    """The README's sample summary of ``run_scenario.sh`` (the block after "prints a per-agent summary")."""
    text = README.read_text()
    block = text.split("prints a per-agent summary read back from the bag:", 1)[1].split("```", 2)[1]
    return [line for line in block.strip("\n").splitlines() if line.strip() != "..."]


def summary_kinds(lines: list[str]) -> list[str]:
    """Each line's kind: its first word, with agent rows as ``<agent>`` and diagnostics rows as ``<node>``."""
    kinds = []
    for line in lines:
        word = line.split()[0] if line.split() else ""
        kind = ("<node>" if line.startswith("  /") else "<agent>" if re.fullmatch(r"[a-z][a-z0-9_]*\d", word)
                else word)
        if not kinds or kinds[-1] != kind:
            kinds.append(kind)
    return kinds
