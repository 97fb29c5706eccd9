"""The result store of a campaign: ``results.csv`` (a row per simulation) and ``timings.csv``.

Rows are appended and flushed as each simulation finishes, so an interruption loses at most the
simulations in flight; a last line cut short is dropped when the file is read. When a session ends
the files are rewritten sorted (atomically), so their content does not depend on the workers, the
executor or the order of execution: ``results.csv`` holds only what the simulations decide (the
same seed gives the same file, byte for byte, on a process pool or a Dask cluster) and the wall
time of each simulation, which varies from run to run, goes to ``timings.csv``.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from furniture_dsm.errors import ConfigError

from ..outputs import atomic_write

__all__ = ["COLUMNS", "TIMING_COLUMNS", "KEY_COLUMNS", "row_key", "format_value", "read_rows", "read_timings",
           "atomic_write", "ResultStore"]

#: The identity of a row: which scenes, which law, how many beds, which scenario, which seed.
KEY_COLUMNS = ("scenes", "law", "n_agents", "scenario", "seed")
#: results.csv columns: the key, the issue's metrics, then diagnostics.
COLUMNS = (
    *KEY_COLUMNS,
    "converged", "virtual_collision", "overlap", "relative_distance", "steps",
    "converged_position", "stopped_by", "min_clearance_m", "min_gamma", "scene_file", "scene_inside_margin",
    "min_wall_clearance_m", "scene_kind",
)
#: timings.csv columns.
TIMING_COLUMNS = (*KEY_COLUMNS, "wall_time_s")
_BOOL_COLUMNS = ("converged", "virtual_collision", "overlap", "converged_position")
_INT_COLUMNS = ("n_agents", "scenario", "seed", "steps")
_FLOAT_COLUMNS = ("relative_distance", "min_clearance_m", "min_gamma", "wall_time_s", "min_wall_clearance_m")
#: Values of columns that results.csv files written before them lack (one family, ``ours``; no walls).
_LEGACY = {"scenes": "ours", "scene_file": "", "scene_inside_margin": "", "min_wall_clearance_m": "", "scene_kind": ""}
#: Old column name -> its name now (files written before the rename read as before).
_RENAMED = {"algorithm": "law"}


def row_key(row: Mapping) -> tuple:
    """The identity of a row: (scenes, law, n_agents, scenario, seed)."""
    return (str(row["scenes"]), str(row["law"]), int(row["n_agents"]), int(row["scenario"]), int(row["seed"]))


def format_value(value) -> str:
    """A value as results.csv writes it: bools 1/0, floats to 6 significant digits ('' for NaN)."""
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, (float, np.floating)):
        return "" if math.isnan(value) else f"{float(value):.6g}"
    return str(value)




def _typed(raw: Mapping, columns: Sequence[str]) -> dict:
    row = {k: raw[k] if raw.get(k) is not None else _LEGACY[k] for k in columns}
    for k in columns:
        if k in _BOOL_COLUMNS:
            if row[k] not in ("0", "1"):
                raise ValueError(k)
            row[k] = row[k] == "1"
        elif k in _INT_COLUMNS:
            row[k] = int(row[k])
        elif k in _FLOAT_COLUMNS:
            row[k] = float(row[k]) if row[k] != "" else float("nan")
    return row


def _read(path: Path, columns: Sequence[str]) -> list[dict]:
    path = Path(path)
    if not path.exists():
        return []
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(str(path), "", f"cannot read file ({exc.strerror or exc})") from None
    complete = data if data.endswith(b"\n") else data[: data.rfind(b"\n") + 1]  # a last line cut short: dropped
    try:
        text = complete.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(str(path), "", f"not UTF-8 text (byte 0x{complete[exc.start]:02x} at offset {exc.start}): "
                                         "not a furniture-eval results file") from None
    reader = csv.DictReader(io.StringIO(text))
    try:
        return _rows(reader, columns, path)
    except csv.Error as exc:  # a NUL byte, a field beyond csv's limit
        raise ConfigError(str(path), "", f"unreadable CSV ({exc}): not a furniture-eval results file") from None


def _rows(reader: csv.DictReader, columns: Sequence[str], path: Path) -> list[dict]:
    if reader.fieldnames is None:
        return []
    if "law" not in reader.fieldnames:  # written when the column had its old name
        reader.fieldnames = [_RENAMED.get(c, c) for c in reader.fieldnames]
    missing = [c for c in columns if c not in reader.fieldnames and c not in _LEGACY]
    if missing:
        raise ConfigError(str(path), missing[0], "column missing: not a furniture-eval results file")
    rows, seen = [], set()
    for raw in reader:
        try:
            row = _typed(raw, columns)
        except (ValueError, TypeError, KeyError):
            continue  # a line cut short by an interruption
        key = row_key(row)
        if key not in seen:
            seen.add(key)
            rows.append(row)
    return rows


def read_rows(path) -> list[dict]:
    """Rows of a results.csv, typed (bools, ints, floats; NaN for empty floats).

    A last line cut short by an interruption (too few fields, or unparsable) is dropped, as is any
    row repeated (the first one is kept). A missing file gives no rows. A file written before the
    ``scenes`` column existed reads as family ``ours``, one with the column ``algorithm`` as ``law``. A
    file that is not a results.csv raises
    :class:`ConfigError`.
    """
    return _read(path, COLUMNS)


def read_timings(path) -> dict[tuple, float]:
    """Row key -> wall time (s) from a timings.csv (empty if missing)."""
    return {row_key(r): r["wall_time_s"] for r in _read(path, TIMING_COLUMNS)}


def _csv_text(rows: Iterable[Mapping], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, columns, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: format_value(r[k]) for k in columns})
    return buf.getvalue()


@dataclass
class ResultStore:
    """``results.csv`` and ``timings.csv`` of a campaign directory.

    Parameters
    ----------
    directory : the campaign directory.
    order : law names in table order (rows are sorted by scenes, this order, N, scenario, seed).
    """

    directory: Path
    order: Sequence[str] = ()

    @property
    def results_path(self) -> Path:
        return Path(self.directory) / "results.csv"

    @property
    def timings_path(self) -> Path:
        return Path(self.directory) / "timings.csv"

    def rows(self) -> list[dict]:
        """The typed rows of results.csv (see :func:`read_rows`)."""
        return read_rows(self.results_path)

    def timings(self) -> dict[tuple, float]:
        """Row key -> wall time (s)."""
        return read_timings(self.timings_path)

    def _sort_key(self, row: Mapping) -> tuple:
        rank = {name: i for i, name in enumerate(self.order)}
        scenes, law, *rest = row_key(row)
        return (scenes, rank.get(law, len(rank)), law, *rest)

    def rewrite(self) -> list[dict]:
        """Both files holding exactly their complete rows, sorted, replaced atomically; the rows."""
        rows = sorted(self.rows(), key=self._sort_key)
        atomic_write(self.results_path, _csv_text(rows, COLUMNS))
        timings = self.timings()
        keyed = sorted(({**dict(zip(KEY_COLUMNS, k)), "wall_time_s": v} for k, v in timings.items()),
                       key=self._sort_key)
        atomic_write(self.timings_path, _csv_text(keyed, TIMING_COLUMNS))
        return rows

    def remove(self) -> None:
        """Delete both files (``--overwrite``)."""
        for p in (self.results_path, self.timings_path):
            p.unlink(missing_ok=True)

    def appender(self) -> "Appender":
        """A context manager appending rows to both files, flushed one by one."""
        return Appender(self)


class Appender:
    """Appends a row and its wall time as each simulation finishes (see :meth:`ResultStore.appender`)."""

    def __init__(self, store: ResultStore):
        self.store = store

    def __enter__(self) -> "Appender":
        self._results = self.store.results_path.open("a", newline="", encoding="utf-8")
        self._timings = self.store.timings_path.open("a", newline="", encoding="utf-8")
        for fh, columns in ((self._results, COLUMNS), (self._timings, TIMING_COLUMNS)):
            if fh.tell() == 0:
                csv.writer(fh, lineterminator="\n").writerow(columns)
        self._rw = csv.DictWriter(self._results, COLUMNS, lineterminator="\n")
        self._tw = csv.DictWriter(self._timings, TIMING_COLUMNS, lineterminator="\n", extrasaction="ignore")
        return self

    def add(self, row: Mapping[str, str], wall_time_s: float) -> None:
        """Append one row (values already formatted) and its wall time, and flush both."""
        self._tw.writerow({**{k: row[k] for k in KEY_COLUMNS}, "wall_time_s": format_value(float(wall_time_s))})
        self._timings.flush()
        self._rw.writerow(row)
        self._results.flush()

    def __exit__(self, *exc) -> None:
        self._results.close()
        self._timings.close()
