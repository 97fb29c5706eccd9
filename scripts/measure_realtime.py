#!/usr/bin/env python3
"""Measure a realtime ROS run: CPU per agent process and the command latency, printed as a table.

    source scripts/_env.sh && python scripts/measure_realtime.py [SCENARIO] [--duration S] [--rate HZ]

Starts ``sim_node`` (mode realtime) and one ``agent_node`` process per controlled agent, like
``scripts/run_scenario.sh``, in a ROS_DOMAIN_ID of its own (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
Once the simulator reports the start, it samples every process's CPU time from ``/proc/<pid>/stat``
each 0.5 s until the run ends (convergence, max_steps or ``--duration``), and reads the simulator's
statistics file:

- CPU per process = CPU time (user + system) over the measured wall time, in % of one core;
- latency = from the simulator publishing the odometry of a state to it receiving the agent's
  cmd_vel answering it (the first command after the state), wall clock, per agent;
- missed deadlines = steps taken without the agent's command for the current state;
- late ticks = simulator periods longer than 1.5 dt.

Default scenario: ``config/scenarios/ward.yaml`` if present, else ten beds in two facing rows that
swap sides (written to a temporary file). Exit 0 when the run was measured, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
CLK_TCK = os.sysconf("SC_CLK_TCK")
SAMPLE_S = 0.5
START_TIMEOUT_S = 90.0


def ten_beds() -> dict:
    """Ten 2 m x 1 m beds in two rows 9 m apart, each crossing to the other row."""
    agents = []
    for i in range(5):
        x = 3.0 * i
        agents.append(dict(name=f"bed{i + 1}", shape="rectangle", length=2.0, width=1.0, margin=0.9,
                           start=[x, 0.0, math.pi / 2], goal=[12.0 - x, 9.0, math.pi / 2]))
        agents.append(dict(name=f"bed{i + 6}", shape="rectangle", length=2.0, width=1.0, margin=0.9,
                           start=[x + 1.5, 9.0, -math.pi / 2], goal=[10.5 - x, 0.0, -math.pi / 2]))
    return dict(dt=0.05, max_steps=100000, law="safe-hdsm", agents=agents)


def cpu_seconds(pid: int) -> float | None:
    """utime + stime of a process (s), None once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", help="scenario YAML (default: ward.yaml, else ten beds)")
    ap.add_argument("--duration", type=float, default=30.0, help="wall seconds of the measured run (default 30)")
    ap.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID (default: 150 + pid %% 50)")
    ap.add_argument("--json", help="also write the measurements here")
    ap.add_argument("--keep", action="store_true",
                    help="keep the run's bag and logs (printed) instead of deleting them")
    args = ap.parse_args()

    work = Path(tempfile.mkdtemp(prefix="furniture_measure_"))
    try:
        return _measure(args, work)
    finally:
        if args.keep:
            print(f"bag and logs kept in {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)


def _measure(args, work: Path) -> int:
    scenario = args.scenario
    if scenario is None:
        ward = REPO / "config" / "scenarios" / "ward.yaml"
        scenario = str(ward)
        if not ward.is_file():
            scenario = str(work / "ten_beds.yaml")
            Path(scenario).write_text(yaml.safe_dump(ten_beds(), sort_keys=False))
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=str(args.domain if args.domain is not None else 150 + os.getpid() % 50))
    py = sys.executable
    params_file = work / "agents.yaml"
    plan = subprocess.run([py, "-m", "furniture_sim.run_support", "plan", scenario, "--params-out", str(params_file),
                           "--mode", "realtime"], capture_output=True, text=True, env=env)
    if plan.returncode != 0:
        sys.stderr.write(plan.stderr)
        return plan.returncode
    names = plan.stdout.split()
    stats_file = work / "stats.json"
    sim = subprocess.Popen(
        [py, "-m", "furniture_sim.node.sim_node", "--ros-args", "-p", f"scenario:={scenario}", "-p", "mode:=realtime",
         "-p", f"timeout_s:={args.duration}", "-p", f"stats_file:={stats_file}", "-p", f"bag:={work / 'bag'}"],
        stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
    agents = {n: subprocess.Popen([py, "-m", "furniture_dsm.ros.agent_node", "--ros-args", "-p", f"name:={n}",
                                   "--params-file", str(params_file)],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env) for n in names}
    started = threading.Event()
    log: list[str] = []

    def read_sim_log() -> None:
        for line in sim.stderr:
            log.append(line.rstrip())
            if "run starts" in line:
                started.set()

    threading.Thread(target=read_sim_log, daemon=True).start()
    procs = {"sim_node": sim.pid, **{n: p.pid for n, p in agents.items()}}
    first: dict[str, tuple[float, float]] = {}
    last: dict[str, tuple[float, float]] = {}
    try:
        if not started.wait(START_TIMEOUT_S):
            print("error: the run did not start:\n" + "\n".join(log[-10:]), file=sys.stderr)
            return 1
        time.sleep(1.0)  # let the first steps pass (imports, discovery)
        while sim.poll() is None:
            now = time.monotonic()
            for name, pid in procs.items():
                c = cpu_seconds(pid)
                if c is None:
                    continue
                first.setdefault(name, (now, c))
                last[name] = (now, c)
            time.sleep(SAMPLE_S)
        sim.wait()
    finally:
        for p in [sim, *agents.values()]:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in [sim, *agents.values()]:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
    if not stats_file.is_file():
        print("error: no statistics from sim_node:\n" + "\n".join(log[-10:]), file=sys.stderr)
        return 1
    stats = json.loads(stats_file.read_text())
    cpu = {n: 100.0 * (last[n][1] - first[n][1]) / max(last[n][0] - first[n][0], 1e-9)
           for n in procs if n in first and n in last}
    window = max((last[n][0] - first[n][0]) for n in cpu) if cpu else 0.0

    print(f"scenario {Path(scenario).name}: {len(names)} agents, realtime at {1.0 / stats['dt_s']:g} Hz, "
          f"{stats['steps']} steps, ended by {stats['ended_by']}, CPU measured over {window:.1f} s on "
          f"{os.cpu_count()} cores")
    print(f"{'process':<10} {'cpu_%':>6} {'lat_mean_ms':>11} {'lat_p50_ms':>10} {'lat_p95_ms':>10} "
          f"{'lat_p99_ms':>10} {'lat_max_ms':>10} {'replies':>7} {'missed':>6}")
    for name in procs:
        st = stats["agents"].get(name)
        row = f"{name:<10} {cpu.get(name, float('nan')):>6.1f}"
        if st:
            row += (f" {st['latency_ms_mean']:>11.2f} {st['latency_ms_p50']:>10.2f} {st['latency_ms_p95']:>10.2f} "
                    f"{st['latency_ms_p99']:>10.2f} {st['latency_ms_max']:>10.2f} {st['replies']:>7} "
                    f"{st['missed_deadlines']:>6}")
        print(row)
    agent_cpu = [cpu[n] for n in names if n in cpu]
    lat = [stats["agents"][n] for n in names]
    print(f"agents: cpu mean {sum(agent_cpu) / len(agent_cpu):.1f} % (max {max(agent_cpu):.1f} %), total with "
          f"sim {sum(cpu.values()):.1f} % of one core; latency p95 max over agents "
          f"{max(s['latency_ms_p95'] for s in lat):.2f} ms, max {max(s['latency_ms_max'] for s in lat):.2f} ms; "
          f"missed deadlines {sum(s['missed_deadlines'] for s in lat)}; sim ticks: mean "
          f"{stats['tick_period_ms_mean']:.2f} ms, max {stats['tick_period_ms_max']:.2f} ms, "
          f"late (> 1.5 dt) {stats['late_ticks']}")
    if args.json:
        Path(args.json).write_text(json.dumps({"cpu_percent": cpu, "stats": stats, "window_s": window}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
