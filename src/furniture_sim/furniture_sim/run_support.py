"""Helpers of ``scripts/run_scenario.sh``: plan the agent processes, summarise the recorded run.

    python -m furniture_sim.run_support plan SCENARIO --params-out FILE [--mode realtime|lockstep] [--namespace NS]
    python -m furniture_sim.run_support summary BAG [--png FILE] [--stats FILE]
    python -m furniture_sim.run_support secure KEYSTORE NAME ...
    python -m furniture_sim.run_support port HOST PORT

``plan`` finds the scenario (a file, or a name such as ``ward``:
:func:`furniture_dsm.scenario.resolve_scenario`), validates it (exit 2, one line
``error: FILE: FIELD: PROBLEM``), writes a ROS 2 parameters file with one section per controlled
agent (``/<name>/agent``, ``NS/<name>/agent`` with ``--namespace NS``: footprint, priority, goal,
law, lockstep) and prints the controlled
agents' names, one per line.

``secure`` checks that DDS security (SROS2) can run the simulator and the agents NAME with the
keystore (exit 2 with one line saying why not: :func:`check_security`).

``port`` checks that the live view (``--foxglove PORT``) can serve on HOST:PORT before anything is
started or written (exit 2 with one line when the port is in use: :func:`check_port`).

``summary`` rebuilds the trajectory from the bag (:func:`furniture_sim.replay.trajectory_from_bag`),
measures it with :func:`furniture_sim.metrics.compute_metrics` (the parameters recorded in the bag),
prints a table per agent (converged, path length, minimum clearance, and with ``--stats`` the reply
latency) and the collisions of the run, and draws the trajectories to ``--png``.
"""

from __future__ import annotations

import argparse
import json
import re
import math
import sys
from pathlib import Path
from typing import Optional, Sequence

import yaml

from furniture_dsm.errors import ConfigError

__all__ = ["agent_parameters", "plan", "summary", "diagnostics_lines", "integrity_lines", "check_security",
           "agent_enclave", "SIM_ENCLAVE", "check_port", "main"]


def agent_parameters(scenario, *, lockstep: bool, params_file: str = "", namespace: str = "/") -> dict:
    """The ROS 2 parameters file (as a dict) of the scenario's controlled agents: a section per agent node,
    ``<namespace>/<name>/agent`` (``/<name>/agent`` in the default namespace; :mod:`furniture_dsm.ros.names`)."""
    from furniture_dsm.ros.names import WardNames
    from furniture_dsm.scenario import agent_node_parameters

    names = WardNames(namespace)

    out = {}
    for a in scenario.agents:
        if not a.controlled:
            continue
        p = {"name": a.name, **agent_node_parameters(scenario, a.name), "lockstep": bool(lockstep)}
        if params_file:
            p["params_file"] = str(Path(params_file).resolve())
        out[names.agent_node(a.name)] = {"ros__parameters": p}
    return out


def plan(scenario_path: str, params_out: str, mode: str, params_file: str = "", namespace: str = "/") -> list[str]:
    """Validate the scenario, write the agents' parameters file (for a ward in ``namespace``), return the
    controlled names."""
    from furniture_dsm.scenario import resolve_scenario
    from furniture_dsm.scenario import load_scenario

    if mode not in ("realtime", "lockstep"):
        raise ConfigError("--mode", "", f"must be realtime or lockstep, got {mode!r}")
    if not re.fullmatch(r"/|(/[A-Za-z_][A-Za-z0-9_]*)+", namespace):
        raise ConfigError("--namespace", "", f"must be an absolute ROS namespace such as /ward2, got {namespace!r}")
    scenario_path = str(resolve_scenario(scenario_path, "SCENARIO", ""))
    scenario = load_scenario(scenario_path)
    if params_file:
        from furniture_dsm.law import load_params

        load_params(params_file)
    names = [a.name for a in scenario.agents if a.controlled]
    if not names:
        raise ConfigError(scenario_path, "agents", "no controlled agent to run")
    data = agent_parameters(scenario, lockstep=mode == "lockstep", params_file=params_file, namespace=namespace)
    Path(params_out).write_text(yaml.safe_dump(data, sort_keys=False))
    return names


#: The enclave of the simulator, and of agent ``<name>``: ``/furniture/<name>`` (docs/security.md).
SIM_ENCLAVE = "/furniture/sim"
#: The node the security check creates, in a process of its own, with security enforced.
_SECURITY_PROBE = """
import sys, rclpy
rclpy.init(args=["security_probe", "--ros-args", "--enclave", sys.argv[1]])
rclpy.create_node("security_probe").destroy_node()
rclpy.shutdown()
"""


def agent_enclave(name: str) -> str:
    return f"/furniture/{name}"


def check_security(keystore: str, names: Sequence[str], timeout_s: float = 60.0) -> None:
    """That DDS security can run a scenario here: ``keystore`` has an enclave for the simulator and for
    every agent (``names``), and a node with ``ROS_SECURITY_ENABLE=true``, ``ROS_SECURITY_STRATEGY=Enforce``
    can be created with the simulator's. Creating one is the only real test: the rmw of the PyPI wheels
    is built without DDS security, and node creation is where that shows.

    Raises
    ------
    ConfigError
        ``--secure: ...``, one line saying why not.
    """
    import os
    import subprocess

    root = Path(keystore)
    if not (root / "enclaves").is_dir():
        raise ConfigError("--secure", "", f"{keystore}: not an SROS2 keystore (no enclaves/); make one with "
                          f"python scripts/make_keystore.py {keystore} {SIM_ENCLAVE} "
                          + " ".join(agent_enclave(n) for n in names))
    missing = [e for e in (SIM_ENCLAVE, *map(agent_enclave, names)) if not (root / "enclaves" / e.strip("/")).is_dir()]
    if missing:
        raise ConfigError("--secure", "", f"{keystore}: no enclave {', '.join(missing)}")
    env = {**os.environ, "ROS_SECURITY_KEYSTORE": str(root.resolve()), "ROS_SECURITY_ENABLE": "true",
           "ROS_SECURITY_STRATEGY": "Enforce"}
    res = subprocess.run([sys.executable, "-c", _SECURITY_PROBE, SIM_ENCLAVE], env=env, capture_output=True,
                         text=True, timeout=timeout_s)
    if res.returncode == 0:
        return
    err = res.stderr
    if "doesn't have the security libraries" in err:
        from rclpy import get_rmw_implementation_identifier

        raise ConfigError("--secure", "", f"DDS security is not available here: {get_rmw_implementation_identifier()} "
                          "(Fast DDS of the ROS 2 PyPI wheels) is built without the security libraries, and "
                          "creating a node with ROS_SECURITY_ENABLE=true fails: \"This Fast DDS version doesn't "
                          "have the security libraries\" (docs/security.md)")
    last = [line for line in err.splitlines() if "Error" in line or "error" in line] or err.splitlines() or ["?"]
    raise ConfigError("--secure", "", f"a node cannot be created with security enforced: {last[-1].strip()[:300]}")


def diagnostics_lines(bag: str) -> list[str]:
    """What every node reported on ``/diagnostics`` during the run (:func:`diagnostics_summary` of the bag's)."""
    from furniture_dsm.ros.diagnostics import DIAGNOSTICS_TOPIC, health_from_status

    from .bag import deserialize, read_bag

    return diagnostics_summary(health_from_status(raw) for m in read_bag(bag) if m.topic == DIAGNOSTICS_TOPIC
                               for raw in deserialize(m.msgtype, m.cdr).status)


def diagnostics_summary(statuses) -> list[str]:
    """Per status name of ``statuses`` (HealthStatus, in the order reported): the worst level seen, for how
    many reports, and its main cause: the problem at that level reported most often (numbers aside), as
    last reported, with in how many of those reports it was the main one when not in all of them."""
    from furniture_dsm.health import LEVEL_NAMES, OK
    from furniture_dsm.ros.diagnostics import DIAGNOSTICS_TOPIC

    counts: dict[str, dict[int, int]] = {}
    causes: dict[str, dict[int, dict[str, list]]] = {}  # name -> level -> cause -> [count, last text]
    for s in statuses:
        counts.setdefault(s.name, {}).setdefault(s.level, 0)
        counts[s.name][s.level] += 1
        first = s.message.split("; ")[0]  # the worst problem of a report comes first (health.summarize)
        entry = causes.setdefault(s.name, {}).setdefault(s.level, {}).setdefault(re.sub(r"\d+(\.\d+)?", "#", first),
                                                                               [0, first])
        entry[0] += 1
        entry[1] = first
    if not counts:
        return []
    lines = [f"diagnostics ({DIAGNOSTICS_TOPIC}, 1 Hz; the worst level each node reported, in how many of its "
             "reports, and its main cause; docs/ros.md):"]
    for name in sorted(counts, key=_natural):
        level = max(counts[name])
        n, total = counts[name][level], sum(counts[name].values())
        why = ""
        if level != OK:
            k, text = max(causes[name][level].values(), key=lambda e: e[0])
            why = f": {text}" + (f" (the main cause in {k} of them)" if k < n else "")
        lines.append(f"  {name}: {LEVEL_NAMES.get(level, level)} ({n}/{total}){why}")
    return lines


def _agent_reports(bag: str) -> dict[str, dict]:
    """Per agent, from its ``/diagnostics`` in the bag: the largest ``rejected_total`` and
    ``foreign_total`` it reported (they only grow), its ``restarts_total``, and every neighbour it
    avoided in some decision."""
    from furniture_dsm.ros.diagnostics import DIAGNOSTICS_TOPIC, health_from_status

    from .bag import deserialize, read_bag

    out: dict[str, dict] = {}
    for m in read_bag(bag):
        if m.topic != DIAGNOSTICS_TOPIC:
            continue
        for raw in deserialize(m.msgtype, m.cdr).status:
            s = health_from_status(raw)
            if not s.name.endswith("/agent: health"):
                continue
            a = out.setdefault(s.hardware_id, {"rejected": 0, "foreign": 0, "restarts": 0, "neighbours": set()})
            values = dict(s.values)
            for key in ("rejected", "foreign", "restarts"):
                if f"{key}_total" in values:
                    a[key] = max(a[key], int(values[f"{key}_total"]))
            a["neighbours"] |= {n.strip() for n in values.get("neighbours", "").split(",") if n.strip()}
    return out


def integrity_lines(bag: str, timing: dict) -> list[str]:
    """What the run saw of bad input and misuse: bad messages dropped (the simulator's and each agent's),
    messages of foreign publishers ignored, commands ignored and whose, outside descriptions, bodies
    not in the scenario, and whether every body an agent avoided is in the bag."""
    from .bag import recorded_topics

    agents = _agent_reports(bag)
    sim_rejected = sum(timing.get("rejected", {}).values())
    agent_rejected = sum(a["rejected"] for a in agents.values())
    per_agent = ", ".join(f"{n} {agents[n]['rejected']}" for n in sorted(agents, key=_natural)) or "none reported"
    lines = [f"bad input dropped: {sim_rejected + agent_rejected} in all: simulator {sim_rejected}, agents "
             f"{agent_rejected} ({per_agent})"]
    foreign = sum(a["foreign"] for a in agents.values())
    restarts = {n: agents[n]["restarts"] for n in sorted(agents, key=_natural) if agents[n]["restarts"]}
    per_agent = ", ".join(f"{n} {agents[n]['foreign']}" for n in sorted(agents, key=_natural)) or "none reported"
    line = f"foreign messages ignored by the agents: {foreign} ({per_agent})"
    if restarts:
        line += "; restarts (a new run seen): " + ", ".join(f"{n} {c}" for n, c in restarts.items())
    lines.append(line)
    ignored = timing.get("ignored_commands", {})
    if timing:
        who = "; ".join(f"{t}: " + ", ".join(f"{n} x{c}" for n, c in sorted(per.items()))
                        for t, per in sorted(ignored.items()))
        lines.append(f"commands ignored (neither the bed's agent nor an allowed operator): "
                     f"{sum(sum(v.values()) for v in ignored.values())}" + (f" ({who})" if who else "")
                     + f"; operators allowed: {', '.join(timing.get('allow_teleop', [])) or 'none'}")
    outside = timing.get("outside_descriptions", {})
    if outside:
        who = "; ".join(f"{t}: " + ", ".join(f"{n} x{c}" for n, c in sorted(per.items()))
                        for t, per in sorted(outside.items()))
        lines.append(f"outside descriptions of running agents (flagged, ignored): {who}")
    ghosts = timing.get("ghosts", {})
    for name, g in sorted(ghosts.items()):
        avoided = sorted(n for n, a in agents.items() if name in a["neighbours"])
        lines.append(f"body not in the scenario: {name}, "
                     f"announced by {', '.join(g['publishers']) or 'a node the graph never named'}; recorded "
                     f"{g['description']} descriptions, {g['footprint']} footprints, {g['odom']} odometries; "
                     f"avoided by {', '.join(avoided) or 'no agent'}")
    recorded = {t.name for t in recorded_topics(bag)}
    avoided_all = set().union(*(a["neighbours"] for a in agents.values())) if agents else set()
    missing = sorted((n for n in avoided_all if f"/{n}/odom" not in recorded), key=_natural)
    lines.append(f"bodies avoided by the agents: {', '.join(sorted(avoided_all, key=_natural)) or 'none'}; "
                 + (f"NOT in the bag: {', '.join(missing)}" if missing else "every one is in the bag"))
    return lines


def _natural(name: str) -> tuple:
    """Sort key for names with numbers: bed2 before bed10."""
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", str(name)))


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
    walls = bool(traj.walls)  # a room: each agent's clearance to the walls as a column of its own
    if walls:
        cols += f" {'wall_clear_m':>12}"
    if per_agent:
        cols += f" {'lat_p50_ms':>10} {'lat_p95_ms':>10} {'lat_max_ms':>10} {'missed':>6}"
    lines.append(cols)
    for i, name in enumerate(traj.names):
        if not traj.controlled[i]:  # not an agent: no goal of its own, not in the convergence count
            conv = "scripted" if m.path_length[i] > 0.0 else "static"
        else:
            conv = "yes" if m.agent_converged[i] else "no"
        row = (f"{str(name):<12} {conv:>9} {m.path_length[i]:>8.2f} {m.straight_distance[i]:>10.2f} "
               f"{m.agent_min_clearance[i]:>11.3f}")
        if walls:
            row += f" {m.agent_wall_clearance[i]:>12.3f}" if traj.controlled[i] else f" {'-':>12}"
        st = per_agent.get(str(name))
        if st:
            row += (f" {_fmt(st['latency_ms_p50'], 1):>10} {_fmt(st['latency_ms_p95'], 1):>10} "
                    f"{_fmt(st['latency_ms_max'], 1):>10} {st['missed_deadlines']:>6}")
        lines.append(row)
    n_ctrl = int(traj.controlled.sum())
    n_conv = int((m.agent_converged & traj.controlled).sum())
    lines.append(f"all: converged {n_conv}/{n_ctrl}, collisions: overlap {'yes' if m.overlap else 'no'}, "
                 f"virtual (control point inside a margin) {m.virtual_collision_steps} steps, "
                 f"min clearance {m.min_clearance:.3f} m, "
                 + (f"min wall clearance {m.wall_clearance:.3f} m, " if walls else "")
                 + f"relative distance {_fmt(m.relative_distance, 2)}")
    if per_agent:
        tot = {k: sum(int(st.get(k, 0)) for st in per_agent.values())
               for k in ("commands", "clipped_speed", "clipped_acceleration", "non_finite", "timed_out")}
        foreign = sorted({n for v in timing.get("foreign_publishers", {}).values() for n in v})
        lines.append(f"commands: {tot['commands']} received, {tot['clipped_speed']} beyond the speed limits "
                     f"(clipped), {tot['non_finite']} non-finite (zero); {tot['clipped_acceleration']} steps "
                     f"reduced by the acceleration limits, {tot['timed_out']} steps held still (command timed "
                     f"out); foreign publishers: {', '.join(foreign) if foreign else 'none'}")
    lines += integrity_lines(bag, timing)
    lines += diagnostics_lines(bag)
    if png:
        from .plotting import plot_trajectory

        plot_trajectory(traj, png, title=Path(bag).name)
        lines.append(f"plot: {png}")
    return "\n".join(lines)


def check_port(host: str, port: int) -> None:
    """That a server can listen on ``host:port`` (TCP) now: bound and released at once, with
    SO_REUSEADDR as the Foxglove server binds (a port in TIME_WAIT is free). Port 0 (any) always can.

    Raises
    ------
    ConfigError
        ``--foxglove: PORT: ...``, one line: in use, or the address cannot be bound.
    """
    import errno
    import socket

    if not 0 <= int(port) <= 65535:
        raise ConfigError("--foxglove", str(port), "must be a TCP port in 0..65535")
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, int(port)))
            sock.listen(1)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise ConfigError("--foxglove", str(port), f"in use on {host} (another live view or server?); "
                                  "choose another port: --foxglove PORT") from None
            raise ConfigError("--foxglove", str(port), f"cannot listen on {host}: {exc.strerror}") from None


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m furniture_sim.run_support", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    pl = sub.add_parser("plan", help="validate a scenario and write the agents' ROS parameters file")
    pl.add_argument("scenario")
    pl.add_argument("--params-out", required=True)
    pl.add_argument("--mode", default="realtime")
    pl.add_argument("--params", default="", help="control-law parameter YAML for every agent")
    pl.add_argument("--namespace", default="/", help="the ward's namespace (its agents' nodes: NS/<name>/agent)")
    se = sub.add_parser("secure", help="check that DDS security can run the agents NAMES with KEYSTORE")
    se.add_argument("keystore")
    se.add_argument("names", nargs="*")
    po = sub.add_parser("port", help="check that the live view can serve on HOST:PORT (not in use)")
    po.add_argument("host")
    po.add_argument("port", type=int)
    su = sub.add_parser("summary", help="summarise a recorded run")
    su.add_argument("bag")
    su.add_argument("--png")
    su.add_argument("--stats")
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "plan":
            print("\n".join(plan(args.scenario, args.params_out, args.mode, args.params, args.namespace)))
        elif args.command == "secure":
            check_security(args.keystore, args.names)
        elif args.command == "port":
            check_port(args.host, args.port)
        else:
            print(summary(args.bag, args.png, args.stats))
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
