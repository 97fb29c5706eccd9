"""Helpers of ``scripts/run_scenario.sh``: plan the agent processes, summarise the recorded run.

    python -m furniture_sim.run_support plan SCENARIO --params-out FILE [--mode realtime|lockstep]
    python -m furniture_sim.run_support summary BAG [--png FILE] [--stats FILE]

``plan`` finds the scenario (a file, or a name such as ``ward``:
:func:`furniture_sim.node.config.resolve_scenario`), validates it (exit 2, one line
``error: FILE: FIELD: PROBLEM``), writes a ROS 2 parameters file with one section per controlled
agent (``/<name>/agent``: footprint, priority, goal, algorithm, lockstep) and prints the controlled
agents' names, one per line.

``summary`` rebuilds the trajectory from the bag (:func:`furniture_sim.replay.trajectory_from_bag`),
measures it with :func:`furniture_sim.metrics.compute_metrics` (the parameters recorded in the bag),
prints a table per agent (converged, path length, minimum clearance, and with ``--stats`` the reply
latency) and the collisions of the run, and draws the trajectories to ``--png``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Optional, Sequence

import yaml

from furniture_dsm.errors import ConfigError

__all__ = ["agent_parameters", "plan", "summary", "diagnostics_lines", "main"]


def agent_parameters(scenario, *, lockstep: bool, params_file: str = "") -> dict:
    """The ROS 2 parameters file (as a dict) of the scenario's controlled agents."""
    out = {}
    for a in scenario.agents:
        if not a.controlled:
            continue
        f = a.footprint
        d = f.to_dict()
        p = {"name": a.name, **{k: v for k, v in d.items() if k != "control_points"}, "priority": float(a.priority),
             "control_points": [float(v) for xy in f.control_points for v in xy],
             "goal": [float(v) for v in a.goal], "algorithm": scenario.algorithm, "lockstep": bool(lockstep),
             "rate": 1.0 / scenario.dt}
        if params_file:
            p["params_file"] = str(Path(params_file).resolve())
        out[f"/{a.name}/agent"] = {"ros__parameters": p}
    return out


def plan(scenario_path: str, params_out: str, mode: str, params_file: str = "") -> list[str]:
    """Validate the scenario, write the agents' parameters file, return the controlled names."""
    from .node.config import resolve_scenario
    from .scenario import load_scenario

    if mode not in ("realtime", "lockstep"):
        raise ConfigError("--mode", "", f"must be realtime or lockstep, got {mode!r}")
    scenario_path = str(resolve_scenario(scenario_path, "SCENARIO", ""))
    scenario = load_scenario(scenario_path)
    if params_file:
        from furniture_dsm.law import load_params

        load_params(params_file)
    names = [a.name for a in scenario.agents if a.controlled]
    if not names:
        raise ConfigError(scenario_path, "agents", "no controlled agent to run")
    data = agent_parameters(scenario, lockstep=mode == "lockstep", params_file=params_file)
    Path(params_out).write_text(yaml.safe_dump(data, sort_keys=False))
    return names


def diagnostics_lines(bag: str) -> list[str]:
    """What every node reported on ``/diagnostics`` during the run: per status, the worst level seen,
    for how many reports, and the first message at that level."""
    from furniture_dsm.health import LEVEL_NAMES, OK
    from furniture_dsm.ros.diagnostics import DIAGNOSTICS_TOPIC, health_from_status

    from .bag import deserialize, read_bag

    worst: dict[str, tuple[int, str]] = {}
    counts: dict[str, dict[int, int]] = {}
    for m in read_bag(bag):
        if m.topic != DIAGNOSTICS_TOPIC:
            continue
        for raw in deserialize(m.msgtype, m.cdr).status:
            s = health_from_status(raw)
            counts.setdefault(s.name, {}).setdefault(s.level, 0)
            counts[s.name][s.level] += 1
            if s.name not in worst or s.level > worst[s.name][0]:
                worst[s.name] = (s.level, s.message)
    if not worst:
        return []
    lines = [f"diagnostics ({DIAGNOSTICS_TOPIC}, 1 Hz; the worst level each node reported, in how many of its "
             "reports, and why; docs/ros.md):"]
    for name in sorted(worst):
        level, message = worst[name]
        n, total = counts[name][level], sum(counts[name].values())
        why = "" if level == OK else f": {message}"
        lines.append(f"  {name}: {LEVEL_NAMES.get(level, level)} ({n}/{total}){why}")
    return lines


def _fmt(v: float, digits: int = 3) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def summary(bag: str, png: Optional[str] = None, stats: Optional[str] = None) -> str:
    """The run's summary table (and its PNG); see the module docstring."""
    from furniture_dsm.law import load_params

    from .metrics import compute_metrics
    from .replay import params_from_bag, trajectory_from_bag

    traj = trajectory_from_bag(bag)
    params = params_from_bag(bag) or load_params()
    m = compute_metrics(traj, params)
    timing = {}
    if stats and Path(stats).is_file():
        timing = json.loads(Path(stats).read_text())
    per_agent = timing.get("agents", {})
    lines = []
    head = f"run: {Path(bag).name}: {len(traj.t) - 1} steps, {traj.t[-1]:.2f} s simulated"
    if timing:
        head += f", {timing.get('mode')}, wall {timing.get('wall_s', 0.0):.2f} s, ended by {timing.get('ended_by')}"
    lines.append(head)
    cols = f"{'agent':<12} {'converged':>9} {'path_m':>8} {'straight_m':>10} {'min_clear_m':>11}"
    if per_agent:
        cols += f" {'lat_p50_ms':>10} {'lat_p95_ms':>10} {'lat_max_ms':>10} {'missed':>6}"
    lines.append(cols)
    for i, name in enumerate(traj.names):
        if not traj.controlled[i]:
            conv = "(static)"
        else:
            conv = "yes" if m.agent_converged[i] else "no"
        row = (f"{str(name):<12} {conv:>9} {m.path_length[i]:>8.2f} {m.straight_distance[i]:>10.2f} "
               f"{m.agent_min_clearance[i]:>11.3f}")
        st = per_agent.get(str(name))
        if st:
            row += (f" {_fmt(st['latency_ms_p50'], 1):>10} {_fmt(st['latency_ms_p95'], 1):>10} "
                    f"{_fmt(st['latency_ms_max'], 1):>10} {st['missed_deadlines']:>6}")
        lines.append(row)
    n_ctrl = int(traj.controlled.sum())
    n_conv = int((m.agent_converged & traj.controlled).sum())
    lines.append(f"all: converged {n_conv}/{n_ctrl}, collisions: overlap {'yes' if m.overlap else 'no'}, "
                 f"virtual (control point inside a margin) {m.virtual_collision_steps} steps, "
                 f"min clearance {m.min_clearance:.3f} m, relative distance {_fmt(m.relative_distance, 2)}")
    if per_agent:
        tot = {k: sum(int(st.get(k, 0)) for st in per_agent.values())
               for k in ("commands", "clipped_speed", "clipped_acceleration", "non_finite", "timed_out")}
        foreign = sorted({n for v in timing.get("foreign_publishers", {}).values() for n in v})
        lines.append(f"commands: {tot['commands']} received, {tot['clipped_speed']} beyond the speed limits "
                     f"(clipped), {tot['non_finite']} non-finite (zero); {tot['clipped_acceleration']} steps "
                     f"reduced by the acceleration limits, {tot['timed_out']} steps held still (command timed "
                     f"out); bad input dropped {sum(timing.get('rejected', {}).values())}; foreign publishers: "
                     f"{', '.join(foreign) if foreign else 'none'}")
    lines += diagnostics_lines(bag)
    if png:
        from .plotting import plot_trajectory

        plot_trajectory(traj, png, title=Path(bag).name)
        lines.append(f"plot: {png}")
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m furniture_sim.run_support", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    pl = sub.add_parser("plan", help="validate a scenario and write the agents' ROS parameters file")
    pl.add_argument("scenario")
    pl.add_argument("--params-out", required=True)
    pl.add_argument("--mode", default="realtime")
    pl.add_argument("--params", default="", help="control-law parameter YAML for every agent")
    su = sub.add_parser("summary", help="summarise a recorded run")
    su.add_argument("bag")
    su.add_argument("--png")
    su.add_argument("--stats")
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "plan":
            print("\n".join(plan(args.scenario, args.params_out, args.mode, args.params)))
        else:
            print(summary(args.bag, args.png, args.stats))
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
