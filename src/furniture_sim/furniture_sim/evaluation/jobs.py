"""The jobs of a campaign: one simulation per (scenes, law, N, scenario, seed), and how one is run.

A job is a pure function of its key and the campaign's settings: the scene comes from its source
(:mod:`.scenes`) and every random stream (ORCA's perturbation) from the same key, so the results do
not depend on the worker count, the executor or the order of execution.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple, Optional, Sequence

import numpy as np

from furniture_dsm.errors import ConfigError
from furniture_dsm.law import Params
from furniture_dsm.law.arrival import arrived

from ..generator import GeneratorConfig
from ..metrics import compute_metrics, inside_margin
from ..simulator import Trajectory
from .laws import REGISTRY
from .orca import OrcaParams
from .scenes import GeneratedScenes, SceneSource, scenario_of
from .store import COLUMNS, format_value

__all__ = ["Job", "CampaignSettings", "MAX_AGENTS", "parse_agents", "make_jobs", "run_job", "trajectory_path"]

#: Largest N accepted by ``--agents``: beyond it the 11 m x 9 m area cannot hold the beds reliably.
MAX_AGENTS = 16


class Job(NamedTuple):
    """One simulation: scene source (its name), law, number of beds, scenario index, campaign seed."""

    scenes: str
    law: str
    n_agents: int
    scenario: int
    seed: int


@dataclass(frozen=True)
class CampaignSettings:
    """Everything that decides a job's result (and so goes into the fingerprint).

    Attributes
    ----------
    seed : int >= 0, base of every scenario's stream.
    params : control-law parameters (speed limits and tolerances also apply to ORCA).
    scenes : the scene sources, by name in :attr:`sources` (default: the ``ours`` family).
    orca : ORCA parameters.
    max_steps : step budget per run (None: the scenario's, 1000).
    stop_on_collision : stop runs of laws judged by virtual collisions at the first one.
    """

    seed: int = 0
    params: Params = field(default_factory=Params)
    scenes: tuple[SceneSource, ...] = (GeneratedScenes(GeneratorConfig()),)
    orca: OrcaParams = field(default_factory=OrcaParams)
    max_steps: Optional[int] = None
    stop_on_collision: bool = True

    def source(self, name: str) -> SceneSource:
        """The scene source called ``name``."""
        for s in self.scenes:
            if s.name == name:
                return s
        raise KeyError(name)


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


def make_jobs(settings: CampaignSettings, laws: Sequence[str], agents: Sequence[int],
              scenarios: int) -> tuple[list[Job], list[str]]:
    """Every job, costliest first (large N first) so the pool's tail is short, and a scene's
    laws one after another (a worker then generates the scene once).

    Returns the jobs and the lines saying which scenes a law was left out of because it cannot run
    them (``Contender.unsupported``; only sources that are not :attr:`~.scenes.SceneSource.plain`
    are asked): one per (law, file) of a directory, one per (law, reason) of a generated family
    (``orca: 30 scenes of rooms left out: ...``).
    """
    rank = {name: i for i, name in enumerate(REGISTRY)}
    jobs, skipped = [], []
    for source in settings.scenes:
        counts: dict[tuple[str, str], int] = {}
        for n, i in source.keys(agents, scenarios):
            scene = None if source.plain else scenario_of(source, settings.seed, n, i)
            for a in laws:
                reason = None if scene is None else REGISTRY[a].unsupported(scene)
                if not reason:
                    jobs.append(Job(source.name, a, n, i, settings.seed))
                elif isinstance(source, GeneratedScenes):
                    counts[(a, reason)] = counts.get((a, reason), 0) + 1
                else:
                    skipped.append(f"{a}: {source.name}/{source.scene_file(i)} left out: {reason}")
        skipped += [f"{a}: {c} scene{'s' if c > 1 else ''} of {source.name} left out: {reason}"
                    for (a, reason), c in counts.items()]
    jobs.sort(key=lambda j: (-j.n_agents, j.scenario, j.scenes, rank[j.law]))
    return jobs, skipped


def run_job(job: Job, settings: CampaignSettings) -> tuple[dict, float, Trajectory]:
    """Run one simulation and measure it: the results.csv row (values as strings), the wall time of
    the simulation (s) and its trajectory."""
    law = REGISTRY[job.law]
    source = settings.source(job.scenes)
    scenario = scenario_of(source, job.seed, job.n_agents, job.scenario)
    start = time.perf_counter()
    result = law.run(scenario, settings, job)
    wall = time.perf_counter() - start
    traj = result.trajectory
    m = compute_metrics(traj, settings.params)
    c = traj.controlled
    converged_position = bool(np.all(arrived(traj.pose[-1][c], traj.goal[c], False, settings.params.convergence,
                                             position_only=True)))
    row = dict(
        scenes=job.scenes, law=job.law, n_agents=job.n_agents, scenario=job.scenario, seed=job.seed,
        converged=m.converged, virtual_collision=m.virtual_collision, overlap=m.overlap,
        relative_distance=m.relative_distance, steps=result.steps, converged_position=converged_position,
        stopped_by=result.stopped_by, min_clearance_m=m.min_clearance, min_gamma=m.min_gamma,
        scene_file=source.scene_file(job.scenario), scene_inside_margin=inside_margin(traj, settings.params),
        min_wall_clearance_m=m.wall_clearance if traj.walls else float("nan"),
        scene_kind=source.scene_kind(job.scenario),
    )
    return {k: format_value(row[k]) for k in COLUMNS}, wall, traj


def trajectory_path(directory: Path, job: Job) -> Path:
    """``{directory}/{scenes}-{law}-{n_agents}-{scenario}.npz``."""
    return Path(directory) / f"{job.scenes}-{job.law}-{job.n_agents}-{job.scenario}.npz"
