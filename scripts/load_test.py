#!/usr/bin/env python3
"""Load run (on demand, not CI): N agent processes in realtime for minutes; crashes, memory, drops, deadlines.

    source scripts/_env.sh && python scripts/load_test.py [--agents 30] [--duration 300] [--rate 20] [--json F]
    source scripts/_env.sh && python scripts/load_test.py --table [--sizes 10,30,50,100] [--per-process 1,10]
                                                          [--extra 100:10:10] [--markdown docs/scale.md]

``--table``: the scale table of docs/scale.md. For every size N and every number of agents per
process K (1: one agent_node process per agent; more: agent_container processes of K), the ward
of N beds (:mod:`furniture_sim.ward`, the recommended law, realtime at ``--rate``, the simulator
recording a bag as run_scenario.sh does) runs until every bed converged (or ``--run-timeout``),
and one row gives: realtime factor (simulated time / wall time of the run), missed deadlines
(steps without the agent's command for the current state, % of agent-steps), CPU and memory per
agent (CPU time over the run and mean RSS of the agent processes, divided by their agents), the
simulator's CPU, the whole run's CPU, converged beds, overlaps and the smallest clearance between
true footprints (from the simulator's trajectory), and the 1-minute load average before the run.
Every row is run ``--repeat`` times (default 3) and reported as the median run (by realtime factor),
with the range of the realtime factor and of the missed deadlines over the runs, and the start-up
time (from the start of the processes to the simulator's "every agent is up", median) and the start
hold (the clock held at state 0 until every agent answered it; counted in the realtime factor's wall time).
``--extra N:K:RATE`` adds rows at another rate. ``--markdown FILE`` writes the table into FILE
between the lines ``<!-- load_test table -->`` and ``<!-- /load_test table -->`` (appended if
absent). Progress goes to stderr.

Without ``--table``, the soak run:

Starts ``sim_node`` (realtime, recording a bag) and one ``agent_node`` process per bed in a
ROS_DOMAIN_ID of its own (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST). The beds stand in rows and
shuttle: every ``--shuttle-period`` seconds each bed is sent to the other end of its 2 m track
(``/<name>/goal``), the beds' phases staggered (one bed turns every period / N seconds) so that
some are always moving and the run never ends by convergence; it ends after ``--duration``. Measured:

- crashes: every process alive at the end; then the agents are stopped (SIGTERM: each commands
  zero and waits for the simulator to acknowledge it), then the simulator (SIGTERM: exit 0, the
  bag finalized);
- memory: RSS of every process sampled each second; the drift is the mean RSS of the last
  ``--window`` seconds over that of the first ``--window`` seconds after ``--warmup``
  (flat: within 10 %);
- dropped messages: what the simulator published (odometry, /clock, /markers) against what the bag
  holds, what the agents received against what was sent to them, and every agent's published
  cmd_vel count (its exit line) against the bag's (exactly equal: the simulator outlives them);
- deadlines: the simulator's missed deadlines (steps without the agent's command for the current
  state), late ticks (a period over 1.5 dt), reply latency.

Exit 0 when no process crashed, the memory was flat and nothing was dropped; 1 otherwise (the
deadlines are reported, not judged: on a 2-core machine 30 agents at 20 Hz can miss some).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Optional

import numpy as np
import yaml

from furniture_sim.doc_tables import write_between_markers
from furniture_sim.processes import cpu_seconds, rss_mib  # /proc sampling, shared with the scale table

REPO = Path(__file__).resolve().parents[1]
START_TIMEOUT_S = 300.0
FLAT_LIMIT = 0.10
#: The simulator outlives the agents by this much (s): stopped first, each agent's last command
#: (its shutdown stop, acknowledged) is still recorded, so published and recorded must be equal.
SIM_GRACE_S = 60.0


def shuttle_scenario(n: int, track_m: float = 2.0, dt: float = 0.05) -> dict:
    """``n`` beds in rows of six (5 m apart, rows 3.5 m apart), each on a ``track_m`` track along x."""
    agents = []
    for i in range(n):
        row, col = divmod(i, 6)
        x, y = 5.0 * col, 3.5 * row
        sign = 1.0 if row % 2 == 0 else -1.0
        agents.append(dict(name=f"bed{i + 1}", shape="rectangle", length=2.0, width=1.0, margin=0.9,
                           start=[x, y, 0.0], goal=[x + sign * track_m, y, 0.0]))
    return dict(dt=dt, max_steps=10_000_000, law="safe-hdsm", agents=agents)


class GoalShuttle(threading.Thread):
    """Sends each bed to the other end of its track every ``period_s``, phases staggered."""

    def __init__(self, scenario: dict, period_s: float, track_m: float, domain: int):
        super().__init__(daemon=True)
        self.scenario, self.period_s, self.track_m, self.domain = scenario, period_s, track_m, domain
        self.stop_event = threading.Event()
        self.sent = 0

    def run(self) -> None:
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.context import Context

        from furniture_dsm.ros import convert as rc
        from furniture_dsm.ros.qos import STATE_QOS

        ctx = Context()
        rclpy.init(context=ctx, domain_id=self.domain)
        node = rclpy.create_node("load_goals", context=ctx)
        agents = self.scenario["agents"]
        pubs = [node.create_publisher(PoseStamped, f"/{a['name']}/goal", STATE_QOS) for a in agents]
        t0 = time.monotonic()
        offset = [self.period_s * i / len(agents) for i in range(len(agents))]
        leg = [0] * len(agents)  # even: to the scenario's goal (the far end), odd: back to the start
        try:
            while not self.stop_event.wait(0.05):
                now = time.monotonic() - t0
                for i, a in enumerate(agents):
                    k = int((now + offset[i]) // self.period_s)
                    if k != leg[i]:
                        leg[i] = k
                        x = a["goal"][0] if k % 2 == 0 else a["start"][0]
                        pubs[i].publish(rc.pose_stamped_msg([x, a["start"][1], 0.0]))
                        self.sent += 1
        finally:
            node.destroy_node()
            ctx.try_shutdown()


def _agent_stats(log: Path) -> dict:
    text = log.read_text(errors="replace") if log.is_file() else ""
    m = re.findall(r"stats: (.*)", text)
    if not m:
        return {}
    return {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", m[-1])}


def main() -> int:
    if "--table" in sys.argv[1:]:
        return table_main()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=30)
    ap.add_argument("--duration", type=float, default=300.0, help="wall seconds of the run (default 300)")
    ap.add_argument("--rate", type=float, default=20.0, help="control and simulation rate, Hz (dt = 1/rate)")
    ap.add_argument("--shuttle-period", type=float, default=12.0, help="s between goal changes of a bed")
    ap.add_argument("--warmup", type=float, default=30.0, help="s after the start before memory counts")
    ap.add_argument("--window", type=float, default=60.0, help="s averaged at each end for the memory drift")
    ap.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID (default: 150 + pid %% 50)")
    ap.add_argument("--json", help="also write the measurements here")
    ap.add_argument("--keep", action="store_true", help="keep the bag and logs (printed)")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="furniture_load_"))
    try:
        return _run(args, work)
    finally:
        if args.keep:
            print(f"bag and logs kept in {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)


def _run(args, work: Path) -> int:
    domain = args.domain if args.domain is not None else 150 + os.getpid() % 50
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    scenario = shuttle_scenario(args.agents, dt=1.0 / args.rate)
    scenario_path = work / "shuttle.yaml"
    scenario_path.write_text(yaml.safe_dump(scenario, sort_keys=False))
    py = sys.executable
    params_file = work / "agents.yaml"
    plan = subprocess.run([py, "-m", "furniture_sim.run_support", "plan", str(scenario_path), "--params-out",
                           str(params_file), "--mode", "realtime"], capture_output=True, text=True, env=env)
    if plan.returncode != 0:
        sys.stderr.write(plan.stderr)
        return plan.returncode
    names = plan.stdout.split()
    stats_file, bag = work / "stats.json", work / "bag"
    logs = work / "logs"
    logs.mkdir()
    sim_log = (logs / "sim.log").open("w")
    sim = subprocess.Popen(
        [py, "-m", "furniture_sim.node.sim_node", "--ros-args", "-p", f"scenario:={scenario_path}",
         "-p", "mode:=realtime", "-p", f"timeout_s:={args.duration + SIM_GRACE_S}",
         "-p", f"stats_file:={stats_file}", "-p", f"bag:={bag}",
         "-p", f"startup_timeout_s:={START_TIMEOUT_S}"], stderr=sim_log, stdout=subprocess.DEVNULL, env=env)
    agents = {}
    for n in names:
        agents[n] = subprocess.Popen([py, "-m", "furniture_dsm.ros.agent_node", "--ros-args", "-p", f"name:={n}",
                                      "--params-file", str(params_file)], stdout=subprocess.DEVNULL,
                                     stderr=(logs / f"{n}.log").open("w"), env=env)
    procs = {"sim_node": sim, **agents}
    samples: dict[str, list] = {n: [] for n in procs}  # (t, cpu_s, rss_mib)
    shuttle = GoalShuttle(scenario, args.shuttle_period, 2.0, domain)
    t_start = time.monotonic()
    started = None
    crashed: dict[str, int] = {}
    try:
        while started is None:
            if time.monotonic() - t_start > START_TIMEOUT_S or sim.poll() is not None:
                print("error: the run did not start:\n" + (logs / "sim.log").read_text()[-2000:], file=sys.stderr)
                return 1
            if "run starts" in (logs / "sim.log").read_text(errors="replace"):
                started = time.monotonic()
            time.sleep(0.5)
        print(f"{len(names)} agents up in {started - t_start:.1f} s; running {args.duration:g} s", flush=True)
        shuttle.start()
        next_sample = started
        while sim.poll() is None and time.monotonic() - started < args.duration:
            now = time.monotonic()
            for name, p in procs.items():
                if p.poll() is not None:
                    crashed.setdefault(name, p.returncode)
                    continue
                c, r = cpu_seconds(p.pid), rss_mib(p.pid)
                if c is not None and r is not None:
                    samples[name].append((now - started, c, r))
            next_sample += 1.0
            time.sleep(max(0.0, next_sample - time.monotonic()))
        for name, p in procs.items():  # every process alive at the end?
            if p.poll() is not None:
                crashed.setdefault(name, p.returncode)
        # stop the agents first (each publishes a zero command and waits for the simulator's
        # acknowledgement), then the simulator (SIGTERM: the bag is finalized)
        shuttle.stop_event.set()
        for p in agents.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for name, p in agents.items():
            try:
                rc_ = p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                rc_ = "hung"
            if rc_ != 0:
                crashed.setdefault(name, rc_)
        if sim.poll() is None:
            sim.send_signal(signal.SIGTERM)
        sim_rc = sim.wait(timeout=60)
        if sim_rc != 0:
            crashed.setdefault("sim_node", sim_rc)
    finally:
        shuttle.stop_event.set()
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(timeout=20)
        sim_log.close()
    return _report(args, names, samples, crashed, stats_file, bag, logs, shuttle.sent, started, work)


def _report(args, names, samples, crashed, stats_file, bag, logs, goals_sent, started, work) -> int:
    from furniture_sim.bag import read_bag

    stats = json.loads(stats_file.read_text()) if stats_file.is_file() else {}
    it = read_bag(bag)
    recorded = Counter()
    odom_times: dict[str, list] = {}
    for m in it:
        recorded[m.topic] += 1
        if m.topic.endswith("/odom"):
            odom_times.setdefault(m.topic, []).append(m.log_time_ns)
    steps = stats.get("steps", 0)
    t_end = max((s[-1][0] for s in samples.values() if s), default=0.0)
    drifts, cpus = {}, {}
    for name, s in samples.items():
        if len(s) < 3:
            continue
        a = [x for x in s if args.warmup <= x[0] < args.warmup + args.window]
        b = [x for x in s if x[0] >= t_end - args.window]
        if a and b:
            first, last = sum(x[2] for x in a) / len(a), sum(x[2] for x in b) / len(b)
            drifts[name] = (first, last, (last - first) / first)
        cpus[name] = 100.0 * (s[-1][1] - s[0][1]) / max(s[-1][0] - s[0][0], 1e-9)
    drops = {}
    pub = stats.get("published", {})
    drops["odom (sim -> bag)"] = pub.get("odom", 0) - sum(recorded[f"/{n}/odom"] for n in names)
    drops["clock (sim -> bag)"] = pub.get("clock", 0) - recorded["/clock"]
    drops["markers (sim -> bag)"] = pub.get("markers", 0) - recorded["/markers"]
    agent_stats = {n: _agent_stats(logs / f"{n}.log") for n in names}
    cmd_drop = own_drop = peer_drop = 0
    missing_stats = [n for n, st in agent_stats.items() if "published" not in st]
    unrecorded = Counter()
    for n, st in agent_stats.items():
        if not st:
            continue
        diff = st["published"] - recorded[f"/{n}/cmd_vel"]
        unrecorded[diff] += 1
        cmd_drop += abs(diff)
        # states sent while the agent was up: stamps up to the last one it received
        sent = {m: sum(1 for t in odom_times.get(f"/{m}/odom", []) if t <= st.get("last_stamp_ns", -1)) for m in names}
        own_drop += sent[n] - st["odom"]
        # (a neighbour's state of the next stamp may arrive just before the agent stops: not a drop)
        peer_drop += max(0, sum(sent[m] for m in names if m != n) - st["peer_odom"])
    drops["cmd_vel (agents -> bag)"] = cmd_drop
    drops["own odom (sim -> agents)"] = own_drop
    drops["peer odom (sim -> agents)"] = peer_drop
    ag = stats.get("agents", {})
    missed = sum(a.get("missed_deadlines", 0) for a in ag.values())
    p95 = max((a.get("latency_ms_p95", float("nan")) for a in ag.values()), default=float("nan"))
    lmax = max((a.get("latency_ms_max", float("nan")) for a in ag.values()), default=float("nan"))
    agent_cpu = [cpus[n] for n in names if n in cpus]
    agent_drift = [drifts[n][2] for n in names if n in drifts]
    worst = max(drifts.items(), key=lambda kv: abs(kv[1][2]), default=(None, (0, 0, 0)))
    print(f"load run: {len(names)} agents, realtime at {1.0 / stats.get('dt_s', 0.05):g} Hz, {steps} steps "
          f"({stats.get('wall_s', 0.0):.0f} s wall), ended by {stats.get('ended_by')}, {goals_sent} goals sent, "
          f"{os.cpu_count()} cores")
    print(f"crashes: {crashed or 'none'}")
    print(f"CPU % of one core: sim_node {cpus.get('sim_node', float('nan')):.1f}, agents mean "
          f"{sum(agent_cpu) / max(len(agent_cpu), 1):.1f} (max {max(agent_cpu, default=float('nan')):.1f}), "
          f"total {sum(cpus.values()):.0f}")
    if 'sim_node' in drifts:
        f, l_, d = drifts["sim_node"]
        print(f"memory (RSS, MiB, first vs last {args.window:g} s): sim_node {f:.1f} -> {l_:.1f} ({100 * d:+.1f} %); "
              f"agents mean drift {100 * sum(agent_drift) / max(len(agent_drift), 1):+.1f} %, worst "
              f"{worst[0]} {100 * worst[1][2]:+.1f} %")
    print(f"cmd_vel published - recorded: number of agents per difference {dict(sorted(unrecorded.items()))}")
    print("dropped messages: " + ", ".join(f"{k} {v}" for k, v in drops.items())
          + (f"; bag finalized {it.report.finalized}" if it.report.exhausted else "")
          + (f"; no exit stats from {missing_stats}" if missing_stats else ""))
    print(f"deadlines: {missed} missed of {steps * len(names)} agent-steps; sim ticks mean "
          f"{stats.get('tick_period_ms_mean') or float('nan'):.2f} ms, "
          f"max {stats.get('tick_period_ms_max') or float('nan'):.1f} ms, "
          f"late (> 1.5 dt) {stats.get('late_ticks')}; reply latency p95 max over agents {p95:.1f} ms, "
          f"max {lmax:.1f} ms")
    flat = all(abs(d[2]) <= FLAT_LIMIT for d in drifts.values()) and len(drifts) == len(names) + 1
    no_drops = all(v == 0 for v in drops.values()) and not missing_stats
    ok = not crashed and flat and no_drops and stats.get("ended_by") == "shutdown"
    print(f"verdict: {'PASS' if ok else 'FAIL'} (no crash: {not crashed}, memory flat within "
          f"{100 * FLAT_LIMIT:g} %: {flat}, nothing dropped: {no_drops})")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "agents": len(names), "duration_s": args.duration, "crashed": crashed, "cpu_percent": cpus,
            "memory_mib_first_last_drift": drifts, "dropped": drops, "stats": stats, "agent_exit_stats": agent_stats,
            "recorded": dict(recorded), "verdict": ok}, indent=2, allow_nan=True))
    return 0 if ok else 1


# -- the scale table ----------------------------------------------------------------------------------

TABLE_BEGIN, TABLE_END = "<!-- load_test table -->", "<!-- /load_test table -->"
#: Wall time allowed for all processes to come up (s): 101 Python processes on two cores take minutes.
TABLE_START_TIMEOUT_S = 600.0
SAMPLE_PERIOD_S = 1.0


def _progress(text: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


def keep_overlapping(row: dict, run_dir: Path, keep_in: Optional[Path]) -> Optional[Path]:
    """A run whose footprints overlapped is a safety failure to analyse: its directory (bag, logs,
    trajectory) is moved out of the table's work directory into ``keep_in`` (None: the work directory
    is kept anyway, ``--keep``) so that it outlives the table; returns where it is (None: no overlap)."""
    if not row.get("overlap") or not run_dir.is_dir():
        return None
    if keep_in is None:
        return run_dir
    target = Path(tempfile.mkdtemp(prefix=f"furniture_overlap_n{row['n']}_k{row['per_process']}_", dir=keep_in))
    shutil.move(str(run_dir), str(target / run_dir.name))
    return target / run_dir.name


def table_row(n: int, per_process: int, rate: float, run_timeout_s: float, work: Path) -> dict:
    """One run of the ward of ``n`` beds with ``per_process`` agents per process at ``rate`` Hz."""
    from furniture_dsm.law import load_params
    from furniture_sim.metrics import compute_metrics
    from furniture_sim.processes import RunProcesses
    from furniture_sim.simulator import Trajectory, converged_mask
    from furniture_sim.ward import ward_scenario_dict

    work.mkdir(parents=True)
    domain = 150 + (os.getpid() + n + per_process) % 50
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    data = ward_scenario_dict(n, dt=1.0 / rate, law="recommended", max_steps=int(run_timeout_s * rate))
    scenario = work / "ward.yaml"
    scenario.write_text(yaml.safe_dump(data, sort_keys=False))
    plan = subprocess.run([sys.executable, "-m", "furniture_sim.run_support", "plan", str(scenario), "--params-out",
                           str(work / "agents.yaml"), "--mode", "realtime"], capture_output=True, text=True, env=env,
                          check=True)
    names = plan.stdout.split()
    load = os.getloadavg()[0]
    stats_file, traj_file = work / "stats.json", work / "trajectory.npz"
    run = RunProcesses(scenario, work / "agents.yaml", names, work / "logs", env, per_process=per_process,
                       sim_params={"timeout_s": run_timeout_s, "bag": work / "bag", "stats_file": stats_file,
                                   "trajectory_file": traj_file, "startup_timeout_s": TABLE_START_TIMEOUT_S})
    samples: dict[str, list] = {}
    t0 = time.monotonic()
    _progress(f"N={n} K={per_process} {rate:g} Hz: starting {len(run.agent_groups())} agent process(es) "
              f"and the simulator (load average {load:.2f})")
    with run:
        started = run.wait_started(TABLE_START_TIMEOUT_S + 30)
        if started is None:
            raise RuntimeError(f"N={n} K={per_process}: the run did not start:\n{run.sim_log()[-2000:]}")
        _progress(f"N={n} K={per_process}: every agent up after {started - t0:.0f} s; running")
        next_report = started + 10.0
        while run.sim.poll() is None:
            now = time.monotonic()
            for label, smp in run.sample(now - started).items():
                samples.setdefault(label, []).append(smp)
            if now >= next_report:
                cpu = sum(100.0 * (s[-1].cpu_s - s[0].cpu_s) / max(s[-1].t - s[0].t, 1e-9)
                          for s in samples.values() if len(s) > 1)
                _progress(f"N={n} K={per_process}: {now - started:.0f} s of wall time, all processes {cpu:.0f} % "
                          f"of one core")
                next_report += 10.0
            time.sleep(SAMPLE_PERIOD_S)
        crashed = {k: v for k, v in run.exited().items() if k != "sim_node"}
        run.stop()
    stats = json.loads(stats_file.read_text())
    traj = Trajectory.load(traj_file)
    params = load_params()
    metrics = compute_metrics(traj, params)
    goals = np.array([a["goal"] for a in data["agents"]])
    converged = int(converged_mask(traj.pose[-1], goals, np.ones(n, bool), params).sum())
    steps, dt = stats["steps"], stats["dt_s"]
    missed = sum(a["missed_deadlines"] for a in stats["agents"].values())

    def cpu_pct(s):
        return 100.0 * (s[-1].cpu_s - s[0].cpu_s) / max(s[-1].t - s[0].t, 1e-9) if len(s) > 1 else float("nan")

    agent_labels = [k for k in samples if k != "sim_node"]
    agent_cpu = sum(cpu_pct(samples[k]) for k in agent_labels) / n
    agent_rss = sum(sum(x.rss_mib for x in samples[k]) / len(samples[k]) for k in agent_labels) / n
    row = dict(n=n, per_process=per_process, rate_hz=rate, load=load, startup_s=started - t0,
               hold_s=float(stats.get("start_hold_s", 0.0)), wall_s=stats["wall_s"], sim_s=steps * dt,
               realtime=steps * dt / max(stats["wall_s"], 1e-9),  # the start hold counts: the clock stood
               missed_pct=100.0 * missed / max(steps * n, 1), agent_cpu=agent_cpu, agent_rss_mib=agent_rss,
               sim_cpu=cpu_pct(samples.get("sim_node", [])), total_cpu=sum(cpu_pct(s) for s in samples.values()),
               converged=converged, overlap=bool(metrics.overlap), min_clearance=float(metrics.min_clearance),
               ended_by=stats["ended_by"], crashed=crashed, late_ticks=stats["late_ticks"])
    _progress(f"N={n} K={per_process}: {_row_text(row)}")
    return row


def median_row(runs: list) -> dict:
    """The median run of a row (by realtime factor; the lower middle one for an even count), with the
    range of the realtime factor and missed deadlines and the median start-up over ``runs``."""
    ordered = sorted(runs, key=lambda r: r["realtime"])
    row = dict(ordered[(len(ordered) - 1) // 2])
    row.update(runs=len(runs), realtime_range=(ordered[0]["realtime"], ordered[-1]["realtime"]),
               missed_range=(min(r["missed_pct"] for r in runs), max(r["missed_pct"] for r in runs)),
               startup_s=float(np.median([r["startup_s"] for r in runs])),
               hold_s=float(np.median([r["hold_s"] for r in runs])),
               overlap=any(r["overlap"] for r in runs), converged_min=min(r["converged"] for r in runs),
               crashed={k: v for r in runs for k, v in r["crashed"].items()})
    return row


def _row_text(r: dict) -> str:
    mode = "1 process per agent" if r["per_process"] == 1 else f"containers of {r['per_process']}"
    if "runs" in r and r["runs"] > 1:
        lo, hi = r["realtime_range"]
        mlo, mhi = r["missed_range"]
        return (f"| {r['n']} | {mode} | {r['rate_hz']:g} | "
                f"{100 * r['realtime']:.0f} % ({100 * lo:.0f}-{100 * hi:.0f}) | "
                f"{r['missed_pct']:.2f} % ({mlo:.2f}-{mhi:.2f}) | {r['startup_s']:.0f} + {r['hold_s']:.1f} | "
                f"{r['agent_cpu']:.1f} | {r['agent_rss_mib']:.0f} | {r['sim_cpu']:.0f} | {r['total_cpu']:.0f} | "
                f"{r['converged']}/{r['n']} (min {r['converged_min']}) | {'yes' if r['overlap'] else 'no'} | "
                f"{r['min_clearance']:.2f} | {r['load']:.2f} |" + (f" crashed: {r['crashed']}" if r["crashed"] else ""))
    return (f"| {r['n']} | {mode} | {r['rate_hz']:g} | {100 * r['realtime']:.0f} % | {r['missed_pct']:.2f} % | "
            f"{r['startup_s']:.0f} + {r['hold_s']:.1f} | "
            f"{r['agent_cpu']:.1f} | {r['agent_rss_mib']:.0f} | {r['sim_cpu']:.0f} | {r['total_cpu']:.0f} | "
            f"{r['converged']}/{r['n']} | {'yes' if r['overlap'] else 'no'} | {r['min_clearance']:.2f} | "
            f"{r['load']:.2f} |" + (f" crashed: {r['crashed']}" if r["crashed"] else ""))


TABLE_HEADER = ("| N | agents | Hz | realtime (sim / wall), median (range) | missed deadlines, median (range) | "
                "up + start hold (s) | "
                "CPU % per agent | RSS MB per agent | simulator CPU % | all CPU % | converged | overlap | "
                "min clearance (m) | load before |\n"
                "| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: | ---: |")


def table_markdown(rows: list) -> str:
    return "\n".join([TABLE_HEADER, *(_row_text(r) for r in rows)])


def write_table(path: Path, text: str) -> None:
    """Put ``text`` between the table markers of ``path`` (appended with the markers if absent)."""
    write_between_markers(path, TABLE_BEGIN, TABLE_END, text)


def table_main() -> int:
    ap = argparse.ArgumentParser(description="the scale table (see the module docstring)")
    ap.add_argument("--table", action="store_true")
    ap.add_argument("--sizes", default="10,30,50,100", help="numbers of beds, comma-separated")
    ap.add_argument("--per-process", default="1,10", help="agents per process, comma-separated (1: agent_node each)")
    ap.add_argument("--rate", type=float, default=20.0, help="Hz")
    ap.add_argument("--extra", action="append", default=[], help="one more row N:K:RATE (repeatable)")
    ap.add_argument("--run-timeout", type=float, default=120.0, help="wall s after the start at which a run ends")
    ap.add_argument("--repeat", type=int, default=3, help="runs per row, reported as the median run (default 3)")
    ap.add_argument("--markdown", help="write the table into this file (between its markers)")
    ap.add_argument("--json", help="write the rows here")
    ap.add_argument("--keep", action="store_true", help="keep the runs' files (printed)")
    args = ap.parse_args()
    runs = [(int(n), int(k), args.rate) for k in args.per_process.split(",") for n in args.sizes.split(",")]
    for spec in args.extra:
        n, k, rate = spec.split(":")
        runs.append((int(n), int(k), float(rate)))
    work = Path(tempfile.mkdtemp(prefix="furniture_table_"))
    rows = []
    try:
        for i, (n, k, rate) in enumerate(runs):
            repeats = []
            for j in range(max(1, args.repeat)):
                run_dir = work / f"run{i}_n{n}_k{k}_{j}"
                repeats.append(table_row(n, k, rate, args.run_timeout, run_dir))
                kept = keep_overlapping(repeats[-1], run_dir, None if args.keep else Path(tempfile.gettempdir()))
                if kept is not None:
                    _progress(f"N={n} K={k}: footprints overlapped: the run's bag, logs and trajectory kept in {kept}")
            rows.append(median_row(repeats))
            _progress(f"N={n} K={k}: median of {len(repeats)}: {_row_text(rows[-1])}")
            if args.json:
                Path(args.json).write_text(json.dumps(rows, indent=2))
    finally:
        if args.keep:
            print(f"runs kept in {work}", file=sys.stderr)
        else:
            shutil.rmtree(work, ignore_errors=True)
    text = table_markdown(rows)
    print(text)
    if args.markdown:
        write_table(Path(args.markdown), text)
    return 0 if all(not r["crashed"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
