"""Where a campaign's jobs run: this process, a pool of worker processes, or a Dask cluster.

Every executor runs the same :func:`~furniture_sim.evaluation.jobs.run_job` on the same settings and
yields each outcome as it finishes; since a job's result depends only on its key and the settings,
the executor decides the speed, never the results (results.csv is the same, byte for byte).

- ``process`` (default): ``--workers`` processes forked from this one after the compiled kernels
  are loaded (so no worker loads or compiles them again); one worker runs in-process.
- ``dask``: a ``distributed.LocalCluster`` of ``--workers`` single-threaded worker processes on
  this machine; ``dask://HOST:PORT``: the scheduler of an existing cluster (``dask scheduler`` and
  ``dask worker tcp://HOST:PORT`` on each machine, every one with this project installed; workers
  whose result-code hash differs from this process's are refused). The settings are sent to each
  worker once; trajectories come back to this process, which writes them (docs/scale.md).
"""

from __future__ import annotations

import logging
import multiprocessing
import signal
from abc import ABC, abstractmethod
from typing import Iterator, NamedTuple, Optional, Sequence

from furniture_dsm.errors import ConfigError

from .jobs import CampaignSettings, Job, run_job
from . import provenance
from .provenance import default_workers

__all__ = ["Outcome", "Executor", "ProcessExecutor", "DaskExecutor", "parse_executor", "warm_up", "EXECUTORS"]

#: ``--executor`` values besides ``dask://HOST:PORT``.
EXECUTORS = ("process", "dask")
#: Seconds to wait for a Dask scheduler or for a LocalCluster's workers to come up.
DASK_TIMEOUT_S = 30


class Outcome(NamedTuple):
    """One finished job: its key, its results.csv row (strings), wall time (s) and, if asked, the trajectory."""

    job: Job
    row: dict
    wall_s: float
    trajectory: Optional[object]


def warm_up() -> None:
    """Load (or compile) every compiled kernel a job calls: the control law's and the metrics'."""
    from furniture_dsm.law.jit import warm

    from ..metric_kernels import warm_up as warm_metrics

    warm(stream=None)
    warm_metrics()


def execute(job: Job, settings: CampaignSettings, keep_trajectory: bool) -> Outcome:
    """Run one job; the outcome (with the trajectory only if ``keep_trajectory``)."""
    row, wall, traj = run_job(job, settings)
    return Outcome(job, row, wall, traj if keep_trajectory else None)


class Executor(ABC):
    """Runs jobs and yields their :class:`Outcome` as each finishes (in any order)."""

    @abstractmethod
    def run(self, tasks: Sequence[tuple[Job, bool]], settings: CampaignSettings) -> Iterator[Outcome]:
        """``tasks``: (job, keep its trajectory). A failed job raises its exception here; an
        interruption (KeyboardInterrupt) stops every worker before it propagates."""

    @abstractmethod
    def describe(self) -> str:
        """One line for campaign.json (e.g. ``process pool, 2 workers``)."""

    def check(self) -> None:
        """Raise :class:`ConfigError` if the executor cannot start (checked before anything is written)."""


_WORKER: dict = {}


def _pool_init(settings: CampaignSettings) -> None:
    # Ctrl-C is the parent's to handle: it stops the pool and reports what was written.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER["settings"] = settings


def _pool_run(task: tuple[Job, bool]) -> Outcome:
    return execute(task[0], _WORKER["settings"], task[1])


class ProcessExecutor(Executor):
    """In-process for one worker, else a pool of ``workers`` processes (forked where the OS can)."""

    def __init__(self, workers: int):
        self.workers = max(1, int(workers))

    def describe(self) -> str:
        return f"process pool, {self.workers} worker{'s' if self.workers > 1 else ''}"

    def run(self, tasks, settings) -> Iterator[Outcome]:
        warm_up()  # before forking: the workers inherit the loaded kernels
        if self.workers <= 1 or len(tasks) <= 1:
            for job, keep in tasks:
                yield execute(job, settings, keep)
            return
        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        ctx = multiprocessing.get_context(method)
        pool = ctx.Pool(min(self.workers, len(tasks)), initializer=_pool_init, initargs=(settings,))
        try:
            yield from pool.imap_unordered(_pool_run, tasks, chunksize=1)
            pool.close()
        except BaseException:
            pool.terminate()
            raise
        finally:
            pool.join()


def _dask_run(batch: Sequence[tuple[Job, bool]], settings: CampaignSettings) -> list[Outcome]:
    return [execute(job, settings, keep) for job, keep in batch]


def _worker_code_hash() -> str:
    """The result-code hash of the process it runs in (sent to Dask workers by reference)."""
    return provenance.code_hash()


class DaskExecutor(Executor):
    """Jobs on a Dask cluster: a LocalCluster of ``workers`` processes, or the scheduler at ``address``.

    Jobs go to Dask ``batch`` at a time (consecutive jobs: a scene's laws), which keeps Dask's
    own cost per task (scheduling, messages) small beside the simulations' (on this 2-core machine,
    shared: one job per task cost 45 % more CPU than the process pool, 6 jobs 30 %); the rows of a
    batch are written when it finishes.
    """

    #: Jobs per Dask task.
    BATCH = 6

    def __init__(self, address: Optional[str] = None, workers: int = 1, batch: int = BATCH):
        self.address = address
        self.workers = max(1, int(workers))
        self.batch = max(1, int(batch))

    def describe(self) -> str:
        if self.address:
            return f"dask, scheduler {self.address}"
        return f"dask LocalCluster, {self.workers} worker{'s' if self.workers > 1 else ''}"

    def check(self) -> None:
        """With a scheduler address: connect once, so that an unreachable scheduler, or workers running
        other code than this process (their results would not be this campaign's), is a one-line error."""
        if not self.address:
            return
        client, _ = self._connect()
        try:
            here = provenance.code_hash()
            for worker, theirs in sorted(client.run(_worker_code_hash).items()):
                if theirs != here:
                    raise ConfigError("--executor", "", f"Dask worker {worker} runs other code (result-code hash "
                                                        f"{theirs}, here {here}): install the same version there")
        finally:
            client.close()

    def _connect(self):
        from distributed import Client, LocalCluster

        if self.address:
            try:
                return Client(self.address, timeout=DASK_TIMEOUT_S), None
            except (OSError, TimeoutError) as exc:
                reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise ConfigError("--executor", "", f"cannot reach the Dask scheduler at {self.address} ({reason})") \
                    from None
        cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
        return Client(cluster, timeout=DASK_TIMEOUT_S), cluster

    def run(self, tasks, settings) -> Iterator[Outcome]:
        if not tasks:
            return
        from distributed import as_completed

        client, cluster = self._connect()
        futures = []
        try:
            try:
                client.wait_for_workers(1, timeout=DASK_TIMEOUT_S)
            except TimeoutError:
                raise ConfigError("--executor", "", f"no Dask worker joined within {DASK_TIMEOUT_S} s") from None
            client.run(warm_up)  # every worker loads the kernels before the first job
            shared = client.scatter(settings, broadcast=True)
            tasks = list(tasks)
            batches = [tasks[k:k + self.batch] for k in range(0, len(tasks), self.batch)]
            futures = client.map(_dask_run, batches, settings=shared, pure=False)
            for future in as_completed(futures):
                yield from future.result()
        except BaseException:
            client.cancel(futures)
            raise
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def parse_executor(spec: str, workers: Optional[int] = None) -> Executor:
    """``--executor``: ``process``, ``dask`` (a LocalCluster) or ``dask://HOST:PORT``.

    ``workers`` (default: every core) sizes the process pool or the LocalCluster; a remote
    cluster has its own. Raises :class:`ConfigError` on anything else.
    """
    workers = default_workers() if workers is None else workers
    if spec == "process":
        return ProcessExecutor(workers)
    if spec == "dask":
        return DaskExecutor(None, workers)
    if spec.startswith("dask://"):
        where = spec[len("dask://"):]
        host, _, port = where.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ConfigError("--executor", "", f"{spec!r}: expected dask://HOST:PORT")
        return DaskExecutor(f"tcp://{where}", workers)
    raise ConfigError("--executor", "", f"unknown executor {spec!r} (expected process, dask or dask://HOST:PORT)")
