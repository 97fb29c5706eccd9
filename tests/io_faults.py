"""Shared helpers of the output-path tests: what a directory holds, and a write that fills the disk."""

from __future__ import annotations

import errno
from pathlib import Path

__all__ = ["listing", "full_disk"]


def listing(directory: Path) -> list[str]:
    """Every entry below ``directory``, hidden ones too (relative paths, sorted)."""
    return sorted(str(p.relative_to(directory)) for p in Path(directory).rglob("*"))


def full_disk(path, *args, **kwargs):
    """A writer that writes half its output, then fails with ENOSPC (monkeypatched over numpy's or
    matplotlib's save): ``path`` a file name or an open file."""
    if hasattr(path, "write"):  # a file object (Trajectory.save hands numpy one)
        path.write(b"half")
    else:
        Path(path).write_bytes(b"half")
    raise OSError(errno.ENOSPC, "No space left on device")
