"""Tables that scripts write into the docs, between markers (load_test.py, the latency and culling studies)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["write_between_markers"]


def write_between_markers(path: Path, begin: str, end: str, text: str) -> None:
    """Put ``text`` between the lines ``begin`` and ``end`` of ``path`` (appended with the markers
    if they are absent; the file is created if missing)."""
    path = Path(path)
    old = path.read_text() if path.is_file() else ""
    block = f"{begin}\n{text}\n{end}"
    if begin in old and end in old:
        head, rest = old.split(begin, 1)
        new = head + block + rest.split(end, 1)[1]
    else:
        new = old.rstrip("\n") + "\n\n" + block + "\n"
    path.write_text(new)
