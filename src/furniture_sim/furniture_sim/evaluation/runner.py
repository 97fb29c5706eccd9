"""Running a campaign in its directory: resumable, on any executor, with a progress bar.

A campaign directory holds ``results.csv`` and ``timings.csv`` (:mod:`.store`), ``campaign.json``
(the fingerprint of what decides the results and a record of each session, :mod:`.provenance`),
and optionally ``trajectories/*.npz``. :meth:`Campaign.run` runs the jobs not yet in results.csv,
appends each row as its simulation finishes, and rewrites the files sorted when the session ends;
resuming with another fingerprint is refused rather than mixing two campaigns in one table.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

from furniture_dsm.errors import ConfigError

from .laws import REGISTRY
from .executors import Executor, ProcessExecutor
from .jobs import CampaignSettings, Job, trajectory_path
from .provenance import fingerprint, machine_line, version_line
from .store import ResultStore, atomic_write, row_key

__all__ = ["Campaign", "Progress"]


class Progress:
    """A progress bar with ETA on a stream: the bar and the percentage count runs (``71/120 runs, 59 %``);
    the ETA weighs each run by its N (``weight``: the cost grows with the number of beds, so the last,
    largest scenes would otherwise come as a surprise).

    On a terminal the bar is redrawn in place; otherwise a line is printed every ``LINE_EVERY``
    of the runs, so logs stay short.
    """

    WIDTH = 30
    LINE_EVERY = 0.05

    def __init__(self, total_weight: float, count: int, stream=None):
        self.stream = sys.stderr if stream is None else stream
        self.total = max(total_weight, 1e-9)
        self.count = count
        self.done_weight = 0.0
        self.done = 0
        self.start = time.perf_counter()
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._next_line = 0.0

    @staticmethod
    def _clock(seconds: float) -> str:
        s = int(round(seconds))
        return f"{s // 3600:d}:{s // 60 % 60:02d}:{s % 60:02d}"

    def update(self, weight: float) -> None:
        self.done += 1
        self.done_weight += weight
        frac = min(self.done / max(self.count, 1), 1.0)
        work = min(self.done_weight / self.total, 1.0)
        elapsed = time.perf_counter() - self.start
        eta = elapsed * (1.0 - work) / work if work > 0 else float("nan")
        bar = "#" * int(round(frac * self.WIDTH))
        text = (f"[{bar:<{self.WIDTH}}] {self.done}/{self.count} runs {100 * frac:3.0f}% "
                f"elapsed {self._clock(elapsed)} ETA {self._clock(eta) if math.isfinite(eta) else '?'}")
        if self.tty:
            self.stream.write("\r" + text)
            if self.done == self.count:
                self.stream.write("\n")
        elif frac >= self._next_line or self.done == self.count:
            self.stream.write(text + "\n")
            self._next_line = frac + self.LINE_EVERY
        self.stream.flush()


@dataclass
class Campaign:
    """A campaign directory (see the module).

    Parameters
    ----------
    out : the directory (created by :meth:`prepare`).
    settings : CampaignSettings.
    """

    out: Path
    settings: CampaignSettings

    def __post_init__(self):
        self.out = Path(self.out)
        self.store = ResultStore(self.out, order=tuple(REGISTRY))

    @property
    def results_path(self) -> Path:
        return self.store.results_path

    @property
    def meta_path(self) -> Path:
        return self.out / "campaign.json"

    @property
    def trajectory_dir(self) -> Path:
        return self.out / "trajectories"

    def load_meta(self) -> dict:
        if not self.meta_path.exists():
            return {}
        try:
            return json.loads(self.meta_path.read_text())
        except (OSError, ValueError):
            raise ConfigError(str(self.meta_path), "", "unreadable campaign record") from None

    def check(self, resume: bool, overwrite: bool) -> None:
        """Refuse to mix campaigns: raise :class:`ConfigError` unless the directory fits the request.

        Without ``resume``/``overwrite`` an existing results.csv is an error; with ``resume`` its
        fingerprint must equal this campaign's (same seed, budget, parameters, scenes and code).
        """
        exists = self.results_path.exists()
        if exists and not (resume or overwrite):
            raise ConfigError("--out", "", f"{self.results_path} exists (continue it with --resume, "
                                           "or start again with --overwrite)")
        if resume and exists and not overwrite:
            old = self.load_meta().get("fingerprint")
            new = fingerprint(self.settings)
            if old != new:
                diff = sorted(k for k in set(new) | set(old or {}) if (old or {}).get(k) != new.get(k))
                what = ", ".join(diff) if old else "no campaign.json"
                raise ConfigError("--resume", "", f"{self.out} holds another campaign (differs in: {what}); "
                                                  "use --overwrite to start again")
        self.store.rows()  # a foreign CSV is refused before anything is written

    def prepare(self, overwrite: bool) -> None:
        """Create the directory; with ``overwrite`` remove this campaign's previous files."""
        self.out.mkdir(parents=True, exist_ok=True)
        if overwrite:
            self.store.remove()
            self.meta_path.unlink(missing_ok=True)
            if self.trajectory_dir.is_dir():
                for p in self.trajectory_dir.glob("*.npz"):
                    p.unlink()

    def run(self, jobs: Sequence[Job], executor: Optional[Executor] = None, save_trajectories: bool = False,
            progress: bool = True, command: str = "") -> dict:
        """Run the jobs not yet in results.csv on ``executor`` (default: in-process) and append their
        rows as they finish.

        Returns a summary: ``ran`` (jobs run), ``skipped`` (already present), ``wall_s``.
        Raises ``KeyboardInterrupt`` after stopping the workers (every finished row is kept), and a
        failed job's exception likewise.
        """
        executor = executor or ProcessExecutor(1)
        done = {row_key(r) for r in self.store.rewrite()}  # drop a line cut short by an interruption first
        tasks = []
        for j in jobs:
            if tuple(j) not in done:
                tasks.append((j, save_trajectories))
            elif save_trajectories and not trajectory_path(self.trajectory_dir, j).exists():
                tasks.append((j, True))  # row kept; only its trajectory is made again
        if save_trajectories:
            self.trajectory_dir.mkdir(exist_ok=True)
        meta = self.load_meta()
        meta["fingerprint"] = fingerprint(self.settings)
        meta["scenes"] = {s.name: s.describe() for s in self.settings.scenes}
        ran_laws = {j.law for j, _ in tasks}
        session = {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "command": command,
                   "executor": executor.describe(), "jobs": len(tasks),
                   "scenes": ",".join(dict.fromkeys(j.scenes for j, _ in tasks)),
                   "laws": ",".join(a for a in REGISTRY if a in ran_laws),
                   "version": version_line(), "machine": machine_line(), "wall_s": 0.0, "complete": False}
        if tasks:  # a resume with nothing left to run adds no session (and no wall time)
            meta.setdefault("sessions", []).append(session)
        atomic_write(self.meta_path, json.dumps(meta, indent=1))
        bar = Progress(sum(j.n_agents for j, _ in tasks), len(tasks)) if progress and tasks else None
        start = time.perf_counter()
        try:
            with self.store.appender() as out:
                for outcome in executor.run(tasks, self.settings):
                    job = outcome.job
                    if outcome.trajectory is not None:  # before the row: a row implies its trajectory
                        outcome.trajectory.save(trajectory_path(self.trajectory_dir, job))
                    if tuple(job) not in done:
                        out.add(outcome.row, outcome.wall_s)
                        done.add(tuple(job))
                    if bar is not None:
                        bar.update(job.n_agents)
        finally:
            session["wall_s"] = round(time.perf_counter() - start, 3)
            session["complete"] = all(tuple(j) in done for j in jobs)
            atomic_write(self.meta_path, json.dumps(meta, indent=1))
        self.store.rewrite()
        return {"ran": len(tasks), "skipped": len(jobs) - len(tasks), "wall_s": session["wall_s"]}

    def last_command(self) -> str:
        """The command line of the last session that ran simulations ('' if none)."""
        sessions = self.load_meta().get("sessions", [])
        return str(sessions[-1].get("command", "")) if sessions else ""
