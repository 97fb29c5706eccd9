"""The evaluation campaign of Fig 9 (``furniture-eval``): many simulations, their results, the report.

Modules, in the order data flows through them:

- :mod:`.scenes`: where scenes come from (a generated family, ``paper`` or ``ours``, or a directory);
- :mod:`.laws`: the registry of compared laws (the DSM laws, :mod:`.orca`);
- :mod:`.jobs`: a job per (scenes, law, N, scenario, seed), the settings, running one job;
- :mod:`.executors`: where jobs run (in-process, a process pool, a Dask cluster);
- :mod:`.store`: results.csv and timings.csv (appended as jobs finish, rewritten sorted);
- :mod:`.provenance`: the fingerprint and session record of campaign.json;
- :mod:`.runner`: a campaign directory, resumable;
- :mod:`.fig9`: fig9.png and summary.md per scene family;
- :mod:`.cli`: the command line.
"""

from .laws import ALIASES, DEFAULT_LAWS, REGISTRY, Contender, resolve_laws
from .executors import DaskExecutor, Executor, ProcessExecutor, parse_executor
from .jobs import CampaignSettings, Job, make_jobs, parse_agents, run_job, trajectory_path
from .provenance import code_hash, fingerprint, machine_line, version_line
from .runner import Campaign
from .scenes import DirectoryScenes, GeneratedScenes, SceneSource, parse_scenes
from .store import COLUMNS, ResultStore, read_rows, row_key

__all__ = ["ALIASES", "DEFAULT_LAWS", "REGISTRY", "Contender", "resolve_laws", "DaskExecutor", "Executor",
           "ProcessExecutor", "parse_executor", "CampaignSettings", "Job", "make_jobs", "parse_agents", "run_job",
           "trajectory_path", "code_hash", "fingerprint", "machine_line", "version_line", "Campaign",
           "DirectoryScenes", "GeneratedScenes", "SceneSource", "parse_scenes", "COLUMNS", "ResultStore", "read_rows",
           "row_key"]
