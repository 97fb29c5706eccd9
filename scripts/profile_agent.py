#!/usr/bin/env python3
"""Where an agent process's CPU goes: a real ward run over ROS, one agent process timed.

    source scripts/_env.sh && python scripts/profile_agent.py [--agents 10] [--per-process 1] [--window 10]

Runs the ward of ``--agents`` beds (:mod:`furniture_sim.ward`, the recommended law, realtime at
20 Hz, the simulator recording a bag as run_scenario.sh does) with one process per agent (or
containers of ``--per-process``), in a ROS_DOMAIN_ID of its own (localhost discovery). One
agent process (the middle one) runs under ``scripts/timed_agent.py``: CPU timers of the calling
thread around its callbacks, the control law, the odometry parsing and every publish. Over ``--window`` s,
from ``--settle`` s after the start:

- CPU of every process (``/proc/<pid>/stat``) and of every thread of the timed one (the Python
  main thread runs the executor and every callback; Fast DDS's own threads are named ``dds.*``);
- the timed categories (exclusive CPU, calls); the main thread's CPU outside all of them is the
  executor (rclpy's C++ EventsExecutor: waiting, taking each message, calling into Python);
- the agent's answers in the window (calls of its decision), to give CPU per answer.

Printed as a markdown table (``--markdown`` appends it to a file).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from furniture_sim.processes import RunProcesses
from furniture_sim.ward import ward_scenario_dict

HERE = Path(__file__).resolve().parent
START_TIMEOUT_S = 300.0
#: Wait for a snapshot written on SIGUSR1 (the main thread looks at signals every 0.1 s).
SNAPSHOT_TIMEOUT_S = 5.0
DECISION = "snapshot and limits (decide)"


def snapshot(pid: int, path: Path, count: int) -> dict:
    """Ask the timed process for a snapshot (SIGUSR1) and return it (the ``count``-th line)."""
    os.kill(pid, signal.SIGUSR1)
    deadline = time.monotonic() + SNAPSHOT_TIMEOUT_S
    while time.monotonic() < deadline:
        lines = path.read_text().splitlines() if path.is_file() else []
        if len(lines) >= count:
            return json.loads(lines[count - 1])
        time.sleep(0.05)
    raise RuntimeError(f"no snapshot from process {pid}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=10)
    ap.add_argument("--per-process", type=int, default=1, help="agents per process (1: agent_node each)")
    ap.add_argument("--settle", type=float, default=2.0, help="s after the start before measuring")
    ap.add_argument("--window", type=float, default=10.0, help="s measured")
    ap.add_argument("--rate", type=float, default=20.0, help="Hz")
    ap.add_argument("--label", default="", help="a name for this configuration in the table's title")
    ap.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID (default: 150 + pid %% 50)")
    ap.add_argument("--markdown", help="append the table to this file")
    ap.add_argument("--json", help="write the numbers here")
    ap.add_argument("--keep", action="store_true", help="keep the run's files (printed)")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="furniture_profile_"))
    try:
        return _profile(args, work)
    finally:
        if args.keep:
            print(f"files kept in {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)


def _profile(args, work: Path) -> int:
    domain = args.domain if args.domain is not None else 150 + os.getpid() % 50
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    scenario = work / "ward.yaml"
    scenario.write_text(yaml.safe_dump(ward_scenario_dict(args.agents, dt=1.0 / args.rate, law="recommended"),
                                       sort_keys=False))
    plan = subprocess.run([sys.executable, "-m", "furniture_sim.run_support", "plan", str(scenario), "--params-out",
                           str(work / "agents.yaml"), "--mode", "realtime"], capture_output=True, text=True, env=env)
    if plan.returncode != 0:
        sys.stderr.write(plan.stderr)
        return plan.returncode
    names = plan.stdout.split()
    k = max(1, args.per_process)
    groups = [names[i:i + k] for i in range(0, len(names), k)]
    target = RunProcesses.label(groups[len(groups) // 2])
    timers = work / "timers.jsonl"
    load = os.getloadavg()
    rp = RunProcesses(scenario, work / "agents.yaml", names, work / "logs", env, per_process=k,
                      sim_params={"timeout_s": args.window + args.settle + 30, "bag": work / "bag",
                                  "startup_timeout_s": START_TIMEOUT_S},
                      wrap={target: [str(HERE / "timed_agent.py"), str(timers)]})
    with rp:
        if rp.wait_started(START_TIMEOUT_S) is None:
            print("error: the run did not start:\n" + rp.sim_log()[-2000:], file=sys.stderr)
            return 1
        pid = rp.procs[target].pid
        time.sleep(args.settle)
        a, s0 = snapshot(pid, timers, 1), rp.sample(0.0)
        time.sleep(args.window)
        b, s1 = snapshot(pid, timers, 2), rp.sample(args.window)
        rp.stop()
    wall = b["t"] - a["t"]
    pct = lambda sec: 100.0 * sec / wall  # noqa: E731 - % of one core over the window
    threads = {n: pct(v - a["threads"].get(n, 0.0)) for n, v in b["threads"].items()}
    main_thread = threads.pop("python", 0.0)
    dds = sum(v for n, v in threads.items() if n.startswith("dds."))
    other_threads = sum(v for n, v in threads.items() if not n.startswith("dds."))
    cats = {}
    for name, (ns, calls) in b["timers"].items():
        ns0, calls0 = a["timers"].get(name, [0, 0])
        cats[name] = (pct((ns - ns0) * 1e-9), calls - calls0)
    timed = sum(v for v, _ in cats.values())
    executor = max(0.0, main_thread - timed)
    total = main_thread + dds + other_threads
    answers = cats.get(DECISION, (0.0, 0))[1]
    agents_cpu = {lbl: pct(s1[lbl].cpu_s - s0[lbl].cpu_s) for lbl in s1 if lbl in s0 and lbl != "sim_node"}
    sim_cpu = (pct(s1["sim_node"].cpu_s - s0["sim_node"].cpu_s) if "sim_node" in s1 and "sim_node" in s0
               else float("nan"))
    per = len(rp.groups[target])
    title = (f"{args.label + ': ' if args.label else ''}ward of {args.agents} beds, {k} agent(s) per process, realtime "
             f"{args.rate:g} Hz; timed process {target} ({per} agent(s), {answers} answers in {wall:.1f} s); "
             f"load average {load[0]:.2f} before the run; simulator {sim_cpu:.1f} %, agent processes mean "
             f"{sum(agents_cpu.values()) / max(len(agents_cpu), 1):.1f} % of one core, all processes "
             f"{sim_cpu + sum(agents_cpu.values()):.0f} %")
    lines = [title, "", "| where (timed process) | CPU % of one core | share | calls | us per call |",
             "| --- | ---: | ---: | ---: | ---: |"]

    def row(name, v, calls=None):
        per_call = f"{1e4 * v * wall / calls:.1f}" if calls else ""
        lines.append(f"| {name} | {v:.2f} | {100 * v / total:.0f} % | {calls if calls is not None else ''} "
                     f"| {per_call} |")

    for name, (v, calls) in sorted(cats.items(), key=lambda kv: -kv[1][0]):
        if calls:
            row(name, v, calls)
    row("executor (C++ EventsExecutor: wait, take, call into Python)", executor)
    row("Fast DDS threads (receive, events, shared memory)", dds)
    if other_threads > 0.005:
        row("other threads", other_threads)
    lines.append(f"| **total** | **{total:.2f}** | | | {1e4 * total * wall / answers:.0f} per answer |"
                 if answers else f"| **total** | **{total:.2f}** | | | |")
    text = "\n".join(lines)
    print(text)
    if args.markdown:
        with open(args.markdown, "a") as f:
            f.write(text + "\n\n")
    if args.json:
        Path(args.json).write_text(json.dumps({"title": title, "categories": cats, "executor": executor, "dds": dds,
                                               "other_threads": other_threads, "total": total, "answers": answers,
                                               "wall_s": wall, "agents_cpu": agents_cpu, "sim_cpu": sim_cpu,
                                               "load": load}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
