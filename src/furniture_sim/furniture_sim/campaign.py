"""The evaluation campaign of Fig 9: a job per (algorithm, N, scenario), run on every core, resumable.

A job is a pure function of ``(algorithm, n_agents, scenario, seed)`` and the campaign's
settings: the scenario comes from :func:`~furniture_sim.generator.random_scenario` and every
random stream (ORCA's perturbation) from the same key, so the results do not depend on the
worker count or the order of execution. Jobs run in worker processes; the parent appends
each row to ``results.csv`` and flushes it as soon as its simulation finishes, so an
interrupted campaign loses at most the simulations in flight, and ``resume`` skips every row
already present. When the campaign completes, the file is rewritten sorted (atomically), so
its row order does not depend on the workers either.

``campaign.json`` beside it records the settings that decide the results (seed, step budget,
parameters, generator, a hash of the code of the control law and the simulator): resuming
with other settings is refused rather than mixing two campaigns in one table.

Evaluation protocol (Sec VII-A/D, spec-notes):

- DSM runs (and ``orca-margin``) stop at the first virtual collision ("agents are stopped
  before a collision happens"); such a run counts as a failure. Overlap of the true
  footprints is then measured on what was simulated, i.e. up to that step.
- ``orca`` plans for enclosing circles and knows no margin; it is not stopped, its virtual
  collisions are reported, and a run counts as a failure when true footprints overlap.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import multiprocessing
import os
import platform
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable, NamedTuple, Optional, Sequence

import numpy as np

from furniture_dsm.law import params as dsm_params
from furniture_dsm.errors import ConfigError
from furniture_dsm.law import ALGORITHMS as DSM_ALGORITHMS
from furniture_dsm.law import Params, params_to_dict

from .generator import GeneratorConfig, random_scenario, scenario_rng
from .metrics import compute_metrics
from .orca import ORCA_DESCRIPTION, ORCA_MARGIN_DESCRIPTION, PERTURBATION_STREAM, OrcaParams, margin_padding, \
    simulate_orca
from .scenario import Scenario
from .simulator import SimResult, simulate

__all__ = [
    "Algorithm",
    "REGISTRY",
    "ALIASES",
    "DEFAULT_ALGORITHMS",
    "COLUMNS",
    "Job",
    "CampaignSettings",
    "resolve_algorithms",
    "parse_agents",
    "make_jobs",
    "run_job",
    "read_rows",
    "row_key",
    "fingerprint",
    "code_hash",
    "default_workers",
    "version_line",
    "machine_line",
    "Campaign",
    "trajectory_path",
]


# --------------------------------------------------------------------------------------------
# Algorithms
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Algorithm:
    """One entry of the registry.

    Attributes
    ----------
    name : the name used in the CLI, results.csv, plots and docs.
    description : one line, printed by ``furniture-eval --list-algorithms``.
    run : ``run(scenario, settings, job) -> SimResult``.
    failure : the results.csv column whose truth disqualifies a run (it then counts as not
        converged and is left out of D-bar): ``virtual_collision`` (the paper's protocol) or
        ``overlap`` (true footprints intersect; for planners that know no margin).
    """

    name: str
    description: str
    run: Callable[["Scenario", "CampaignSettings", "Job"], SimResult]
    failure: str = "virtual_collision"


def _run_dsm(scenario: Scenario, settings: "CampaignSettings", job: "Job") -> SimResult:
    return simulate(scenario, settings.params, job.algorithm, max_steps=settings.max_steps,
                    stop_on_collision=settings.stop_on_collision, stop_when_still=True)


def _orca_runner(pad_to_margin: bool, stop_on_collision: bool):
    def run(scenario: Scenario, settings: "CampaignSettings", job: "Job") -> SimResult:
        orca = settings.orca
        if pad_to_margin:
            orca = replace(orca, radius_padding_m=margin_padding(scenario.agents[0].footprint))
        rng = scenario_rng(job.seed, job.n_agents, job.scenario, PERTURBATION_STREAM)
        return simulate_orca(scenario, settings.params, orca, rng=rng, max_steps=settings.max_steps,
                             stop_on_collision=stop_on_collision and settings.stop_on_collision)
    return run


#: Every algorithm the campaign knows, in the order of tables and plots. Adding one is one line;
#: a new DSM law added to ``furniture_dsm.params.ALGORITHMS`` appears here by itself.
REGISTRY: dict[str, Algorithm] = {
    **{name: Algorithm(name, desc, _run_dsm) for name, desc in DSM_ALGORITHMS.items()},
    "orca": Algorithm("orca", ORCA_DESCRIPTION, _orca_runner(False, False), failure="overlap"),
    "orca-margin": Algorithm("orca-margin", ORCA_MARGIN_DESCRIPTION, _orca_runner(True, True)),
}

#: Names that stand for several algorithms in ``--algorithms`` (one line each).
ALIASES: dict[str, tuple[str, ...]] = {
    "all": tuple(REGISTRY),
    "dsm": tuple(DSM_ALGORITHMS),
    "paper": ("hdsm", "drag-hdsm", "safe-hdsm"),
}
if hasattr(dsm_params, "RECOMMENDED_ALGORITHM"):  # the control law's own pick, once it names one
    ALIASES["recommended"] = (dsm_params.RECOMMENDED_ALGORITHM,)

#: The algorithms of the issue's campaign (the paper's three and the peer baseline).
DEFAULT_ALGORITHMS = "hdsm,drag-hdsm,safe-hdsm,orca"
#: Largest N accepted by ``--agents``: beyond it the 11 m x 9 m area cannot hold the beds reliably.
MAX_AGENTS = 16


def resolve_algorithms(spec: str) -> tuple[str, ...]:
    """``"hdsm,orca"`` or aliases (``all``, ``dsm``, ...) to algorithm names, registry order kept per item.

    Raises :class:`ConfigError` (``--algorithms: ...``) on an unknown or empty name.
    """
    names: list[str] = []
    for item in (s.strip() for s in str(spec).split(",")):
        if not item:
            raise ConfigError("--algorithms", "", f"empty name in {spec!r}")
        if item in ALIASES:
            expanded = ALIASES[item]
        elif item in REGISTRY:
            expanded = (item,)
        else:
            known = ", ".join([*REGISTRY, *ALIASES])
            raise ConfigError("--algorithms", "", f"unknown algorithm {item!r} (expected one of {known})")
        names.extend(n for n in expanded if n not in names)
    return tuple(names)


def parse_agents(spec: str) -> tuple[int, ...]:
    """``"3-10"``, ``"3,6,10"``, ``"5"`` or a mix (``"3-5,8"``) to sorted distinct N in [1, MAX_AGENTS].

    Raises :class:`ConfigError` (``--agents: ...``) on anything else.
    """
    out: set[int] = set()
    for item in (s.strip() for s in str(spec).split(",")):
        try:
            if "-" in item:
                lo_s, hi_s = item.split("-", 1)
                lo, hi = int(lo_s), int(hi_s)
            else:
                lo = hi = int(item)
        except ValueError:
            raise ConfigError("--agents", "", f"{spec!r}: expected N, LO-HI or a comma-separated list") from None
        if lo > hi:
            raise ConfigError("--agents", "", f"{item!r}: empty range (low end above high end)")
        if lo < 1 or hi > MAX_AGENTS:
            raise ConfigError("--agents", "", f"{item!r}: N must be in 1..{MAX_AGENTS}")
        out.update(range(lo, hi + 1))
    return tuple(sorted(out))


# --------------------------------------------------------------------------------------------
# Jobs and rows
# --------------------------------------------------------------------------------------------

class Job(NamedTuple):
    """One simulation: algorithm, number of beds, scenario index, campaign seed."""

    algorithm: str
    n_agents: int
    scenario: int
    seed: int


#: results.csv columns: the issue's first, then diagnostics.
COLUMNS = (
    "algorithm", "n_agents", "scenario", "seed",
    "converged", "virtual_collision", "overlap", "relative_distance", "steps", "wall_time_s",
    "converged_position", "stopped_by", "min_clearance_m", "min_gamma",
)
_BOOL_COLUMNS = ("converged", "virtual_collision", "overlap", "converged_position")
_INT_COLUMNS = ("n_agents", "scenario", "seed", "steps")
_FLOAT_COLUMNS = ("relative_distance", "wall_time_s", "min_clearance_m", "min_gamma")


def row_key(row) -> tuple:
    """The identity of a row: (algorithm, n_agents, scenario, seed)."""
    return (str(row["algorithm"]), int(row["n_agents"]), int(row["scenario"]), int(row["seed"]))


@dataclass(frozen=True)
class CampaignSettings:
    """Everything that decides a job's result (and so goes into the fingerprint).

    Attributes
    ----------
    seed : int >= 0, base of every scenario's stream.
    params : control-law parameters (speed limits and tolerances also apply to ORCA).
    generator : random-scenario parameters.
    orca : ORCA parameters.
    max_steps : step budget per run (None: the scenario's, 1000).
    stop_on_collision : stop runs of algorithms judged by virtual collisions at the first one.
    """

    seed: int = 0
    params: Params = field(default_factory=Params)
    generator: GeneratorConfig = field(default_factory=GeneratorConfig)
    orca: OrcaParams = field(default_factory=OrcaParams)
    max_steps: Optional[int] = None
    stop_on_collision: bool = True


def make_jobs(algorithms: Sequence[str], agents: Sequence[int], scenarios: int, seed: int) -> list[Job]:
    """Every job, costliest first (large N first) so the pool's tail is short."""
    jobs = [Job(a, n, i, seed) for n in agents for i in range(scenarios) for a in algorithms]
    return sorted(jobs, key=lambda j: (-j.n_agents, j.scenario, list(REGISTRY).index(j.algorithm)))


def _fmt(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return str(value)


def run_job(job: Job, settings: CampaignSettings, trajectory_dir: Optional[Path] = None) -> dict:
    """Run one simulation and measure it; the results.csv row (values as strings).

    With ``trajectory_dir`` the trajectory is saved there (atomically) before the row is returned,
    so a row in results.csv implies its trajectory file.
    """
    algorithm = REGISTRY[job.algorithm]
    scenario = random_scenario(job.seed, job.n_agents, job.scenario, settings.generator, algorithm="safe-hdsm")
    start = time.perf_counter()
    result = algorithm.run(scenario, settings, job)
    wall = time.perf_counter() - start
    traj = result.trajectory
    m = compute_metrics(traj, settings.params)
    final_dist = np.hypot(traj.pose[-1, :, 0] - traj.goal[:, 0], traj.pose[-1, :, 1] - traj.goal[:, 1])
    converged_position = bool(np.all(final_dist[traj.controlled] <= settings.params.convergence.position_tolerance))
    if trajectory_dir is not None:
        traj.save(trajectory_path(trajectory_dir, job))
    row = dict(
        algorithm=job.algorithm, n_agents=job.n_agents, scenario=job.scenario, seed=job.seed,
        converged=m.converged, virtual_collision=m.virtual_collision, overlap=m.overlap,
        relative_distance=m.relative_distance, steps=result.steps, wall_time_s=wall,
        converged_position=converged_position, stopped_by=result.stopped_by,
        min_clearance_m=m.min_clearance, min_gamma=m.min_gamma,
    )
    return {k: _fmt(row[k]) for k in COLUMNS}


def trajectory_path(directory: Path, job: Job) -> Path:
    """``{directory}/{algorithm}-{n_agents}-{scenario}.npz``."""
    return Path(directory) / f"{job.algorithm}-{job.n_agents}-{job.scenario}.npz"


def read_rows(path: Path) -> list[dict]:
    """Rows of a results.csv, typed (bools, ints, floats; NaN for empty floats).

    A last line cut short by an interruption (too few fields, or unparsable) is dropped, as is
    any row repeated (the first one is kept). A missing file gives no rows.
    """
    path = Path(path)
    if not path.exists():
        return []
    rows, seen = [], set()
    with path.open(newline="") as fh:
        text = fh.read()
    complete = text if text.endswith("\n") else text[: text.rfind("\n") + 1]
    reader = csv.DictReader(io.StringIO(complete))
    if reader.fieldnames is None:
        return []
    missing = [c for c in COLUMNS if c not in reader.fieldnames]
    if missing:
        raise ConfigError(str(path), missing[0], "column missing: not a furniture-eval results.csv")
    for raw in reader:
        try:
            row = {k: raw[k] for k in COLUMNS}
            for k in _BOOL_COLUMNS:
                if row[k] not in ("0", "1"):
                    raise ValueError(k)
                row[k] = row[k] == "1"
            for k in _INT_COLUMNS:
                row[k] = int(row[k])
            for k in _FLOAT_COLUMNS:
                row[k] = float(row[k]) if row[k] != "" else float("nan")
        except (ValueError, TypeError, KeyError):
            continue
        key = row_key(row)
        if key not in seen:
            seen.add(key)
            rows.append(row)
    return rows


# --------------------------------------------------------------------------------------------
# Fingerprint
# --------------------------------------------------------------------------------------------

#: Source files whose code decides a job's result (control law, simulator, generator, metrics, ORCA).
_RESULT_SOURCES = (
    ("furniture_sim", ("scenario.py", "simulator.py", "metrics.py", "generator.py", "orca.py", "campaign.py")),
)


def code_hash() -> str:
    """SHA-256 (first 16 hex digits) of the sources that decide results (see ``_RESULT_SOURCES``)."""
    import importlib

    from furniture_dsm.law.jit import source_hash

    h = hashlib.sha256(f"furniture_dsm.law {source_hash()}\n".encode())  # every file of the control law
    for package, files in _RESULT_SOURCES:
        root = Path(importlib.import_module(package).__file__).parent
        for name in files:
            h.update(f"{package}/{name}\n".encode())
            h.update((root / name).read_bytes())
    return h.hexdigest()[:16]


def fingerprint(settings: CampaignSettings) -> dict:
    """The settings and code that decide results, as a JSON-ready mapping."""
    return {
        "seed": settings.seed,
        "max_steps": settings.max_steps,
        "stop_on_collision": settings.stop_on_collision,
        "params": params_to_dict(settings.params),
        "generator": asdict(settings.generator),
        "orca": asdict(settings.orca),
        "code": code_hash(),
    }


# --------------------------------------------------------------------------------------------
# Running a campaign
# --------------------------------------------------------------------------------------------

_WORKER: dict = {}


def _worker_init(settings: CampaignSettings, trajectory_dir: Optional[Path]) -> None:
    # Ctrl-C is the parent's to handle: it stops the pool and reports what was written.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER["settings"] = settings
    _WORKER["trajectory_dir"] = trajectory_dir


def _worker_run(task: tuple[Job, bool]) -> tuple[Job, bool, dict]:
    job, save = task
    return job, save, run_job(job, _WORKER["settings"], _WORKER["trajectory_dir"] if save else None)


class Progress:
    """A progress bar with ETA on a stream; ETA weighs jobs by N (cost grows with the number of beds).

    On a terminal the bar is redrawn in place; otherwise a line is printed every ``LINE_EVERY``
    of the work, so logs stay short.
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
        frac = min(self.done_weight / self.total, 1.0)
        elapsed = time.perf_counter() - self.start
        eta = elapsed * (1.0 - frac) / frac if frac > 0 else float("nan")
        bar = "#" * int(round(frac * self.WIDTH))
        text = (f"[{bar:<{self.WIDTH}}] {self.done}/{self.count} {100 * frac:3.0f}% "
                f"elapsed {self._clock(elapsed)} ETA {self._clock(eta) if math.isfinite(eta) else '?'}")
        if self.tty:
            self.stream.write("\r" + text)
            if self.done == self.count:
                self.stream.write("\n")
        elif frac >= self._next_line or self.done == self.count:
            self.stream.write(text + "\n")
            self._next_line = frac + self.LINE_EVERY
        self.stream.flush()


def default_workers() -> int:
    """Cores available to this process."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def version_line() -> str:
    """Package versions and the git revision of the working tree (``-dirty`` if modified)."""
    import furniture_dsm
    import furniture_sim

    try:
        rev = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True,
                             cwd=Path(furniture_sim.__file__).parent, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        rev = ""
    return (f"furniture_dsm {furniture_dsm.__version__}, furniture_sim {furniture_sim.__version__}"
            + (f", git {rev}" if rev else ""))


def machine_line() -> str:
    """CPU model, cores, OS, Python and numpy versions."""
    model = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{model or 'unknown CPU'}, {default_workers()} cores, {platform.system()} {platform.release()}, "
            f"Python {platform.python_version()}, numpy {np.__version__}")


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    tmp.replace(path)


@dataclass
class Campaign:
    """A campaign directory: ``results.csv``, ``campaign.json``, optional ``trajectories/``.

    Parameters
    ----------
    out : the directory (created by :meth:`prepare`).
    settings : CampaignSettings.
    """

    out: Path
    settings: CampaignSettings

    @property
    def results_path(self) -> Path:
        return self.out / "results.csv"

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
        fingerprint must equal this campaign's (same seed, budget, parameters and code).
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
        read_rows(self.results_path)  # a foreign CSV is refused before anything is written

    def prepare(self, overwrite: bool) -> None:
        """Create the directory; with ``overwrite`` remove this campaign's previous files."""
        self.out.mkdir(parents=True, exist_ok=True)
        if overwrite:
            for p in (self.results_path, self.meta_path):
                p.unlink(missing_ok=True)
            if self.trajectory_dir.is_dir():
                for p in self.trajectory_dir.glob("*.npz"):
                    p.unlink()

    def _rewrite(self, rows: Iterable[dict]) -> None:
        """results.csv holding exactly ``rows`` (sorted), replaced atomically."""
        order = {name: i for i, name in enumerate(REGISTRY)}
        rows = sorted(rows, key=lambda r: (order.get(r["algorithm"], len(order)), *row_key(r)[1:]))
        buf = io.StringIO()
        writer = csv.DictWriter(buf, COLUMNS, lineterminator="\n")
        writer.writeheader()
        for r in rows:
            writer.writerow({k: _fmt(r[k]) for k in COLUMNS})
        _atomic_write(self.results_path, buf.getvalue())

    def run(self, jobs: Sequence[Job], workers: int = 1, save_trajectories: bool = False,
            progress: bool = True, command: str = "") -> dict:
        """Run the jobs not yet in results.csv and append their rows as they finish.

        Returns a summary: ``ran`` (jobs run), ``skipped`` (already present), ``wall_s``.
        Raises ``KeyboardInterrupt`` after stopping the workers (every finished row is kept).
        """
        rows = read_rows(self.results_path)
        self._rewrite(rows)  # drop a line cut short by an earlier interruption, before appending
        done = {row_key(r) for r in rows}
        tasks = []
        for j in jobs:
            if j not in done:
                tasks.append((j, save_trajectories))
            elif save_trajectories and not trajectory_path(self.trajectory_dir, j).exists():
                tasks.append((j, True))  # row kept; only its trajectory is made again
        if save_trajectories:
            self.trajectory_dir.mkdir(exist_ok=True)
        meta = self.load_meta()
        meta["fingerprint"] = fingerprint(self.settings)
        session = {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "command": command, "workers": workers,
                   "jobs": len(tasks), "algorithms": ",".join(a for a in REGISTRY if any(j.algorithm == a for j, _ in tasks)),
                   "version": version_line(), "machine": machine_line(), "wall_s": 0.0, "complete": False}
        if tasks:  # a resume with nothing left to run adds no session (and no wall time)
            meta.setdefault("sessions", []).append(session)
        _atomic_write(self.meta_path, json.dumps(meta, indent=1))
        bar = Progress(sum(j.n_agents for j, _ in tasks), len(tasks)) if progress and tasks else None
        start = time.perf_counter()
        traj_dir = self.trajectory_dir if save_trajectories else None
        try:
            with self.results_path.open("a", newline="") as fh:
                writer = csv.DictWriter(fh, COLUMNS, lineterminator="\n")
                for job, save, row in self._execute(tasks, workers, traj_dir):
                    if job not in done:
                        writer.writerow(row)
                        fh.flush()
                        done.add(job)
                    if bar is not None:
                        bar.update(job.n_agents)
        finally:
            session["wall_s"] = round(time.perf_counter() - start, 3)
            session["complete"] = all(j in done for j in jobs)
            _atomic_write(self.meta_path, json.dumps(meta, indent=1))
        self._rewrite(read_rows(self.results_path))
        return {"ran": len(tasks), "skipped": len(jobs) - len(tasks), "wall_s": session["wall_s"]}

    def _execute(self, tasks, workers: int, traj_dir: Optional[Path]):
        """Yield (job, save, row) as jobs finish: in-process for one worker, else a process pool."""
        if workers <= 1 or len(tasks) <= 1:
            for job, save in tasks:
                yield job, save, run_job(job, self.settings, traj_dir if save else None)
            return
        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        ctx = multiprocessing.get_context(method)
        pool = ctx.Pool(min(workers, len(tasks)), initializer=_worker_init, initargs=(self.settings, traj_dir))
        try:
            yield from pool.imap_unordered(_worker_run, tasks, chunksize=1)
            pool.close()
        except BaseException:
            pool.terminate()
            raise
        finally:
            pool.join()

    def last_command(self) -> str:
        """The command line of the last session that ran simulations ('' if none)."""
        sessions = self.load_meta().get("sessions", [])
        return str(sessions[-1].get("command", "")) if sessions else ""
