"""Output files of the command-line tools: checked before any work, written atomically.

The tools (``furniture-simulate``, ``furniture-replay``, ``furniture-eval``) check every output
path with :func:`check_output_file` (or, for a directory of outputs, :func:`check_output_dir`)
before they read a bag or start a run, so a bad ``--plot`` never costs a run, nor leaves the
``--out`` file of a run behind. A bad path raises :class:`~furniture_dsm.errors.ConfigError`,
which each tool prints as one line ``error: OPTION: PATH: PROBLEM`` and exits 2.

Every file is written through :func:`atomic_output`: into a hidden temporary file beside it,
renamed into place when complete. The temporary file is removed on every path, a failed or
interrupted write included, so a reader sees the complete old file, the complete new one, or
none, and no ``.NAME.*.tmp*`` file is left behind. :func:`writing` turns the ``OSError`` of a
write (a full disk, a directory removed meanwhile) into the same one-line ``ConfigError``, and
:func:`error_line` makes one line of any ``OSError`` or ``UnicodeDecodeError`` that still
reaches a tool's ``main``.
"""

from __future__ import annotations

import os
import secrets
import stat
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, Optional, Union

from furniture_dsm.errors import ConfigError, bounded

__all__ = ["check_output_file", "check_output_dir", "atomic_output", "atomic_write", "writing", "error_line",
           "run_tool", "TOOL_ERRORS"]

PathLike = Union[str, "os.PathLike[str]"]

#: Characters of the output's name kept in its temporary file's name (the rest of the name is
#: cut, so that the temporary name stays within the file system's 255-byte limit).
_TMP_NAME_CHARS = 64


def _stat(path: Path, option: str, shown: str) -> Optional[os.stat_result]:
    """``os.stat`` of ``path`` (following links), None if nothing is there; ConfigError if it cannot be
    looked at (a component is a file, a loop of links, no permission)."""
    try:
        return path.stat()
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        return None  # a component is a file: the caller names it
    except OSError as exc:
        raise ConfigError(option, "", f"{shown}: cannot check ({exc.strerror or exc})") from None


def _check_parent(parent: Path, option: str, shown: str) -> None:
    """``parent`` exists, is a directory (no component of it a file) and a file can be created in it."""
    st = _stat(parent, option, shown)
    if st is None:
        probe = parent
        while True:  # the deepest part of the path that exists: a file there, or a missing directory
            probe = probe.parent
            st_probe = _stat(probe, option, shown)
            if st_probe is not None or probe == probe.parent:
                break
        if st_probe is not None and not stat.S_ISDIR(st_probe.st_mode):
            raise ConfigError(option, "", f"{shown}: {probe} is not a directory")
        raise ConfigError(option, "", f"{shown}: directory {parent} does not exist")
    if not stat.S_ISDIR(st.st_mode):
        raise ConfigError(option, "", f"{shown}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(option, "", f"{shown}: directory {parent} is not writable")
    try:  # os.access says yes to root everywhere: create a file for real (unnamed, or removed at once)
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as exc:
        raise ConfigError(option, "", f"{shown}: cannot create a file in {parent} ({exc.strerror or exc})") from None


def check_output_file(path: Optional[PathLike], option: str, suffix: Optional[str] = None) -> Optional[Path]:
    """``path`` as a :class:`~pathlib.Path` if a file can be written there, else :class:`ConfigError`.

    Checked, in this order: the name ends in ``suffix`` (when given, e.g. ``.npz``); the parent
    directory exists, is a directory (no component of it is a file) and a file can be created in
    it (tried for real: an unnamed temporary file, so nothing is left); the path is not an
    existing directory, nor anything else but a regular file (a device, a socket, a FIFO); its
    name fits the file system. Nothing is written. ``None`` stays ``None`` (an option not given).

    Parameters
    ----------
    path : the output path as given on the command line (relative to the working directory).
    option : the command-line option it came from, e.g. ``--out``: the error names it.
    suffix : the required ending, with its dot (compared exactly: ``.NPZ`` is not ``.npz``).

    Raises
    ------
    ConfigError
        ``OPTION: PATH: PROBLEM``, e.g. ``--out: d.npz: is a directory``.
    """
    if path is None:
        return None
    shown = bounded(os.fspath(path))
    p = Path(path)
    if os.fspath(path) == "" or p.name in ("", ".", ".."):
        raise ConfigError(option, "", f"{shown or repr(shown)}: not a file name")
    if suffix is not None and p.suffix != suffix:
        raise ConfigError(option, "", f"{shown}: must end in {suffix}")
    _check_parent(p.parent, option, shown)
    st = _stat(p, option, shown)
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise ConfigError(option, "", f"{shown}: is a directory")
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise ConfigError(option, "", f"{shown}: exists and is not a regular file")
    try:
        name_max = os.pathconf(p.parent, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    if len(os.fsencode(p.name)) > name_max:
        raise ConfigError(option, "", f"{shown}: file name longer than {name_max} bytes")
    return p


def check_output_dir(path: PathLike, option: str) -> Path:
    """``path`` as a Path if it is, or can be created as, a directory a file can be written in.

    An existing ``path`` must be a directory a file can be created in; a missing one needs its
    deepest existing ancestor to be such a directory (no component a file). Nothing is created.

    Raises
    ------
    ConfigError
        ``OPTION: PATH: PROBLEM``, e.g. ``--out: results: not a directory``.
    """
    shown = bounded(os.fspath(path))
    p = Path(path)
    if os.fspath(path) == "":
        raise ConfigError(option, "", "'': not a directory name")
    st = _stat(p, option, shown)
    if st is not None and not stat.S_ISDIR(st.st_mode):
        raise ConfigError(option, "", f"{shown}: not a directory")
    probe = p
    while _stat(probe, option, shown) is None and probe != probe.parent:
        probe = probe.parent
    st_probe = _stat(probe, option, shown)
    if st_probe is not None and not stat.S_ISDIR(st_probe.st_mode):
        raise ConfigError(option, "", f"{shown}: {probe} is not a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ConfigError(option, "", f"{shown}: not writable ({probe} is not a writable directory)")
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        raise ConfigError(option, "", f"{shown}: not writable (cannot create a file in {probe}: "
                                      f"{exc.strerror or exc})") from None
    return p


def _temporary_name(path: Path) -> Path:
    """A new, empty, hidden file beside ``path`` ending in its suffix (writers that pick the format by
    the suffix, and numpy, which appends ``.npz`` to a name without it, see the real one). Created
    exclusively, with the permissions of any new file (0666 less the umask), so a concurrent writer
    of the same output, or a planted link, is never written through."""
    base = path.name[:_TMP_NAME_CHARS]
    for _ in range(100):
        tmp = path.with_name(f".{base}.{secrets.token_hex(4)}.tmp{path.suffix}")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp
    raise FileExistsError(f"{path.parent}: no free temporary name for {path.name}")  # pragma: no cover


@contextmanager
def atomic_output(path: PathLike) -> Iterator[Path]:
    """Write a file atomically: ``with atomic_output(p) as tmp: write(tmp)``.

    Yields the path of a new hidden file beside ``path`` (``.NAME.XXXXXXXX.tmpSUFFIX``); when the
    block ends without an exception it is renamed onto ``path`` (``os.replace``: a reader sees the
    old file or the new one, never half of one). On every path out, the block raising (a full
    disk, Ctrl-C) or the rename failing included, the temporary file is removed.
    """
    path = Path(path)
    tmp = _temporary_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass  # renamed into place
        except OSError:  # pragma: no cover - nothing more can be done; the write's own error matters
            pass


def atomic_write(path: PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through :func:`atomic_output`; returns ``path`` as a Path."""
    path = Path(path)
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


@contextmanager
def writing(option: str, path: PathLike) -> Iterator[None]:
    """Turn an ``OSError`` of the block (writing the output of ``option`` at ``path``) into
    :class:`ConfigError` ``OPTION: PATH: cannot write (REASON)``."""
    try:
        yield
    except OSError as exc:
        raise ConfigError(option, "", f"{bounded(os.fspath(path))}: cannot write ({exc.strerror or exc})") from None


def error_line(exc: BaseException) -> str:
    """One line (at most 400 characters) for an error reaching a tool's ``main``: a ConfigError's own
    text, ``FILE: REASON`` for an OSError, what could not be decoded for a UnicodeDecodeError."""
    if isinstance(exc, ConfigError):
        text = str(exc)
    elif isinstance(exc, OSError):
        where = ": ".join(os.fsdecode(f) for f in (exc.filename, exc.filename2) if f is not None)
        reason = exc.strerror or str(exc) or type(exc).__name__
        text = f"{where}: {reason}" if where else reason
    elif isinstance(exc, UnicodeDecodeError):
        text = f"not {exc.encoding} text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start})"
    else:
        text = f"{type(exc).__name__}: {exc}"
    return bounded(" ".join(text.split()), 400)


#: What a tool's ``main`` reports as one line: bad input, and whatever else the file system says.
TOOL_ERRORS = (ConfigError, OSError, UnicodeDecodeError)


def run_tool(body: Callable[[Any], int], args) -> int:
    """``body(args)``, a tool's work: its exit status, or bad input as one line ``error: ...`` on stderr and
    exit status 2 (never a traceback; the tools' outputs are written atomically, so nothing half-written)."""
    try:
        return body(args)
    except TOOL_ERRORS as exc:
        print(f"error: {error_line(exc)}", file=sys.stderr)
        return 2
