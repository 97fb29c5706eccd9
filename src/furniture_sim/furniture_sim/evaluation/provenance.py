"""What a campaign's results depend on, recorded in ``campaign.json``: settings, code, versions, machine.

The *fingerprint* holds what decides the results (seed, step budget, parameters, scene sources,
ORCA settings and a hash of the code that computes them): resuming with another fingerprint is
refused rather than mixing two campaigns in one table. The version and machine lines are recorded
per session, for the reader of summary.md.
"""

from __future__ import annotations

import hashlib
import importlib
import os
import platform
import subprocess
from dataclasses import asdict
from pathlib import Path

import numpy as np

from furniture_dsm.law import params_to_dict

from .jobs import CampaignSettings

__all__ = ["RESULT_SOURCES", "code_hash", "fingerprint", "version_line", "machine_line", "default_workers"]

#: Source files whose code decides a job's result, per package (the whole control law is hashed too).
RESULT_SOURCES = (
    ("furniture_dsm", ("scenario.py",)),
    ("furniture_sim", ("simulator.py", "metrics.py", "metric_kernels.py", "generator.py")),
    ("furniture_sim.evaluation", ("laws.py", "jobs.py", "orca.py", "scenes.py", "store.py")),
)


def code_hash() -> str:
    """SHA-256 (first 16 hex digits) of the sources that decide results (see :data:`RESULT_SOURCES`)."""
    from furniture_dsm.law.jit import source_hash

    h = hashlib.sha256(f"furniture_dsm.law {source_hash()}\n".encode())  # every file of the control law
    for package, files in RESULT_SOURCES:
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
        "scenes": {s.name: s.fingerprint() for s in settings.scenes},
        "orca": asdict(settings.orca),
        "code": code_hash(),
    }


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
