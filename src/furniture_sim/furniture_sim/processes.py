"""A ROS run as OS processes: the simulator and the agents (one process each, or containers of K).

Used by ``scripts/load_test.py``, ``scripts/profile_agent.py`` and the tests that run real
processes. No rclpy here: processes are started with ``python -m`` and watched through ``/proc``.

- :class:`RunProcesses` starts ``sim_node`` and the agents of a planned scenario
  (``furniture_sim.run_support plan`` writes the agents' parameters file) in the environment
  given (ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), waits for the run to start,
  samples CPU and memory of every process, and stops everything (SIGTERM, then SIGKILL). The
  agent processes are forked by a preloaded server (:mod:`furniture_dsm.ros.preload`, each agent
  still a process of its own) unless ``preload=False``.
- :func:`cpu_seconds`, :func:`rss_mib`, :func:`thread_cpu`: what ``/proc`` says of a process.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Optional, Sequence

__all__ = ["CLK_TCK", "cpu_seconds", "rss_mib", "thread_cpu", "agent_groups", "RunProcesses", "Sample"]

CLK_TCK = os.sysconf("SC_CLK_TCK")
#: How long a stopped process may take before it is killed (s).
STOP_TIMEOUT_S = 20.0
#: The simulator's log line when the run starts.
STARTED_LINE = "run starts"
#: The simulator's log line when its node is up (then the agents start: on 2 cores, 30 agents starting
#: beside it would leave it a fifteenth of the CPU for its own start).
READY_LINE = "; waiting for "
#: How long the simulator may take to be up before the agents start anyway (s).
SIM_READY_TIMEOUT_S = 60.0
#: How long the preload server may take to be ready (s) before the agents start the ordinary way.
PRELOAD_READY_TIMEOUT_S = 60.0
# the names furniture_dsm.ros.spawn reads (not imported: no furniture_dsm import here)
_SOCKET_ENV, _PID_FILE_ENV = "FURNITURE_PRELOAD_SOCKET", "FURNITURE_AGENT_PID_FILE"


def _stat_fields(path: Path) -> Optional[list]:
    try:
        return path.read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def cpu_seconds(pid: int) -> Optional[float]:
    """utime + stime of a process (s, every thread), None once it is gone."""
    f = _stat_fields(Path(f"/proc/{pid}/stat"))
    return None if f is None else (int(f[11]) + int(f[12])) / CLK_TCK


def rss_mib(pid: int) -> Optional[float]:
    """Resident set size of a process (MiB), None once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def thread_cpu(pid: int) -> dict:
    """CPU seconds of every thread of a process, summed by thread name (``comm``): ``name -> s``."""
    out: dict[str, float] = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        base = Path(f"/proc/{pid}/task/{tid}")
        f = _stat_fields(base / "stat")
        try:
            name = (base / "comm").read_text().strip()
        except OSError:
            continue
        if f is not None:
            out[name] = out.get(name, 0.0) + (int(f[11]) + int(f[12])) / CLK_TCK
    return out


def agent_groups(names: Sequence[str], per_process: int) -> list[list[str]]:
    """The agents split into consecutive groups of at most ``per_process`` (one process each)."""
    k = max(1, int(per_process))
    return [list(names[i:i + k]) for i in range(0, len(names), k)]


@dataclass
class Sample:
    """One reading of a process: wall time since the start of sampling (s), CPU time (s), RSS (MiB)."""

    t: float
    cpu_s: float
    rss_mib: float


@dataclass
class RunProcesses:
    """``sim_node`` and the agent processes of a planned run (a context manager: leaving it stops them).

    Parameters
    ----------
    scenario : the scenario file. agents_file : the agents' parameters (``run_support plan``).
    names : the controlled agents. logs : directory for ``sim.log`` and one log per agent process.
    env : the processes' environment (ROS_DOMAIN_ID etc.).
    per_process : agents per process: 1 runs ``agent_node`` per agent, more runs
        ``furniture_dsm.ros.agent_container`` with that many agents each.
    sim_params : more ``-p key:=value`` of the simulator (e.g. ``timeout_s``, ``bag``).
    wrap : process label -> words that replace ``-m`` in its command line (e.g. a timing wrapper
        script and its output: ``python SCRIPT OUT MODULE ARGS...``); a wrapped process starts the
        ordinary way.
    preload : fork the agent processes from a preloaded server (furniture_dsm.ros.preload): the same
        processes, up in a fraction of the time; False: each starts the ordinary way.
    """

    scenario: Path
    agents_file: Path
    names: Sequence[str]
    logs: Path
    env: Mapping[str, str]
    per_process: int = 1
    sim_params: Mapping[str, object] = field(default_factory=dict)
    wrap: Mapping[str, Sequence[str]] = field(default_factory=dict)
    python: str = sys.executable
    preload: bool = True

    def __post_init__(self):
        self.logs = Path(self.logs)
        self.logs.mkdir(parents=True, exist_ok=True)
        self.sim: Optional[subprocess.Popen] = None
        #: process label (``sim_node``, an agent name, or ``first..last`` of a container) -> Popen
        self.procs: dict[str, subprocess.Popen] = {}
        #: process label -> the agents it runs
        self.groups: dict[str, list[str]] = {}
        self._files: list = []
        #: the preload server, and the private directory of its socket
        self.preloader: Optional[subprocess.Popen] = None
        self._socket_dir: Optional[str] = None

    # -- start --------------------------------------------------------------------------------

    def _open_log(self, label: str):
        f = (self.logs / f"{label}.log").open("w")
        self._files.append(f)
        return f

    @staticmethod
    def label(group: Sequence[str]) -> str:
        """The label of the process running ``group``: the agent's name, or ``first..last``."""
        return group[0] if len(group) == 1 else f"{group[0]}..{group[-1]}"

    def agent_command(self, group: Sequence[str]) -> list[str]:
        """The command line of the process running ``group``."""
        if self.per_process <= 1 and len(group) == 1:
            return [self.python, "-m", "furniture_dsm.ros.agent_node", "--ros-args", "-p", f"name:={group[0]}",
                    "--params-file", str(self.agents_file)]
        return [self.python, "-m", "furniture_dsm.ros.agent_container", *group, "--ros-args",
                "--params-file", str(self.agents_file)]

    def _start_preloader(self) -> Optional[str]:
        """Start the preload server and wait until it is ready; its socket, or None (agents start the
        ordinary way; said in ``preload.log``)."""
        self._socket_dir = tempfile.mkdtemp(prefix="fdsm-")  # private (0700), and short: a socket path has 108 bytes
        path = os.path.join(self._socket_dir, "preload.sock")
        log = self._open_log("preload")
        self.preloader = subprocess.Popen([self.python, "-m", "furniture_dsm.ros.preload", path],
                                          stdout=subprocess.DEVNULL, stderr=log, env=dict(self.env))
        deadline = time.monotonic() + PRELOAD_READY_TIMEOUT_S
        while time.monotonic() < deadline and self.preloader.poll() is None:
            if os.path.exists(path):
                return path
            time.sleep(0.05)
        log.write(f"processes: the preload server was not ready after {PRELOAD_READY_TIMEOUT_S:g} s: agents start "
                  "the ordinary way\n")
        log.flush()
        return None

    def agent_pid(self, label: str) -> Optional[int]:
        """The pid of the agent process ``label`` (forked by the preload server: not its stand-in's)."""
        p = self.procs.get(label)
        if p is None:
            return None
        try:
            return int((self.logs / f"{label}.pid").read_text())
        except (OSError, ValueError):
            return p.pid

    def agent_groups(self) -> list[list[str]]:
        """The agents of each agent process, in start order."""
        return agent_groups(self.names, self.per_process)

    def start(self) -> None:
        """Start the simulator (and the preload server), then the agent processes once it is up."""
        args = [self.python, "-m", "furniture_sim.node.sim_node", "--ros-args", "-p", f"scenario:={self.scenario}",
                "-p", "mode:=realtime"]
        for k, v in self.sim_params.items():
            args += ["-p", f"{k}:={v}"]
        self.sim = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=self._open_log("sim"), env=dict(self.env))
        self.procs["sim_node"] = self.sim
        socket_path = self._start_preloader() if self.preload else None
        deadline = time.monotonic() + SIM_READY_TIMEOUT_S
        while READY_LINE not in self.sim_log() and self.sim.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        for group in self.agent_groups():
            label = self.label(group)
            cmd = self.agent_command(group)
            env = dict(self.env)
            if label in self.wrap:
                cmd = [cmd[0], *self.wrap[label], *cmd[2:]]
            elif socket_path is not None:  # python -m spawn MODULE ARGS: forked by the server
                cmd = [cmd[0], "-m", "furniture_dsm.ros.spawn", *cmd[2:]]
                env.update({_SOCKET_ENV: socket_path, _PID_FILE_ENV: str(self.logs / f"{label}.pid")})
            self.procs[label] = subprocess.Popen(cmd, stdout=subprocess.DEVNULL,
                                                 stderr=self._open_log(label), env=env)
            self.groups[label] = list(group)

    def sim_log(self) -> str:
        path = self.logs / "sim.log"
        return path.read_text(errors="replace") if path.is_file() else ""

    def wait_started(self, timeout_s: float) -> Optional[float]:
        """Wait until the simulator logs the start of the run; its monotonic time, or None (timed
        out, or the simulator ended)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if STARTED_LINE in self.sim_log():
                return time.monotonic()
            if self.sim is None or self.sim.poll() is not None:
                return None
            time.sleep(0.2)
        return None

    # -- watch --------------------------------------------------------------------------------

    def sample(self, t: float) -> dict[str, Sample]:
        """CPU time and RSS of every live process."""
        out = {}
        for label, p in self.procs.items():
            if p.poll() is not None:
                continue
            pid = self.agent_pid(label)
            c, r = cpu_seconds(pid), rss_mib(pid)
            if c is not None and r is not None:
                out[label] = Sample(t, c, r)
        return out

    def exited(self) -> dict[str, int]:
        """Processes that have ended: label -> exit status."""
        return {label: p.returncode for label, p in self.procs.items() if p.poll() is not None}

    # -- stop ---------------------------------------------------------------------------------

    def stop(self, labels: Optional[Sequence[str]] = None, sig: int = signal.SIGTERM) -> dict[str, object]:
        """Signal the processes ``labels`` at once and wait for them; returns label -> exit status
        (``"killed"`` if it had to be killed). Default: the agents first (each commands zero and
        waits for the simulator's acknowledgement), then the simulator (its bag is finalized)."""
        if labels is None:
            status = self.stop([k for k in self.procs if k != "sim_node"], sig)
            status.update(self.stop(["sim_node"], sig))
            self._stop_preloader()
            return status
        status: dict[str, object] = {}
        for label in labels:
            p = self.procs.get(label)
            if p is not None and p.poll() is None:
                p.send_signal(sig)
        for label in labels:
            p = self.procs.get(label)
            if p is None:
                continue
            try:
                status[label] = p.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=STOP_TIMEOUT_S)
                status[label] = "killed"
        return status

    def _stop_preloader(self) -> None:
        p = self.preloader
        if p is not None and p.poll() is None:
            p.terminate()
            try:
                p.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=STOP_TIMEOUT_S)

    def close(self) -> None:
        """Kill what is left and close the logs."""
        for p in [*self.procs.values(), *([self.preloader] if self.preloader is not None else [])]:
            if p.poll() is None:
                p.kill()
                try:
                    p.wait(timeout=STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    pass
        for f in self._files:
            f.close()
        self._files.clear()
        if self._socket_dir is not None:
            shutil.rmtree(self._socket_dir, ignore_errors=True)
            self._socket_dir = None

    def __enter__(self) -> "RunProcesses":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
