#!/usr/bin/env python3
"""Load run (on demand, not CI): N agent processes in realtime for minutes; crashes, memory, drops, deadlines.

    source scripts/_env.sh && python scripts/load_test.py [--agents 30] [--duration 300] [--rate 20] [--json F]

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
import math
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

import yaml

REPO = Path(__file__).resolve().parents[1]
CLK_TCK = os.sysconf("SC_CLK_TCK")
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
    return dict(dt=dt, max_steps=10_000_000, algorithm="safe-hdsm", agents=agents)


def cpu_seconds(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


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
        [py, "-m", "furniture_sim.node.sim_node", "--ros-args", "-p", f"scenario:={scenario_path}", "-p", "mode:=realtime",
         "-p", f"timeout_s:={args.duration + SIM_GRACE_S}", "-p", f"stats_file:={stats_file}", "-p", f"bag:={bag}",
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
    rows, drifts, cpus = [], {}, {}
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
          f"{stats.get('tick_period_ms_mean') or float('nan'):.2f} ms, max {stats.get('tick_period_ms_max') or float('nan'):.1f} ms, "
          f"late (> 1.5 dt) {stats.get('late_ticks')}; reply latency p95 max over agents {p95:.1f} ms, max {lmax:.1f} ms")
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


if __name__ == "__main__":
    sys.exit(main())
