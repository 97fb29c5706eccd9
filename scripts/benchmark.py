#!/usr/bin/env python3
"""Benchmark of the control law against ORCA, timed in the same run (a benchmark, not a test).

Microseconds per agent-step for N = 3, 10, 30, 100 agents, each agent seeing all others:

- ``orca``: one control step of RVO2's ORCA (pyrvo) for N agents from a snapshot, / N: the peer. As
  for our law, the state goes in (each agent's position, velocity and preferred velocity) and the
  velocities come out; ``(core)`` is RVO2's share of it (the same step less the Python calls that set
  the state and read the velocities, timed alone), for reference.
  ORCA's settings are the campaign's (furniture_sim.evaluation.orca.OrcaParams: 15 m, 16 neighbours, 2 s);
- ``swarm``: every agent's command at once (the in-process simulator and the evaluation), / N;
- ``single``: one agent computed alone from its N - 1 neighbours (the ROS agent node's case);
- each of ours also as a multiple of RVO2's core (``x core``: the stricter comparison; the issue's
  targets are 10x for swarm and 25x for single at N = 10).

Usage: ``python scripts/benchmark.py [--law safe-hdsm] [--json]``. With ``--json`` the last
line is ``{"per_agent_step_us": {"orca": {...}, "orca_core": {...}, "swarm": {...}, "single": {...}},
"ratio": {"swarm": {...}, "single": {...}}}`` (ratios to ``orca_core``).
The best of many short batches is reported: on a shared machine a few long batches are all hit by
other processes, many short ones leave some untouched.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import numpy as np

from furniture_dsm.law import LAW_DESCRIPTIONS, Bodies, Rectangle, compute_twists, load_params
from furniture_dsm.law.controller import warm_up

SIZES = (3, 10, 30, 100)
#: Beds spread on a grid this far apart (m) so that some are close and some far, as in a ward.
SPACING_M = 2.6
#: Timing batches (the best is reported) and the wall time each batch aims at (s).
BATCHES = 30
BATCH_S = 0.005


def _swarm(n: int, rng: np.random.Generator) -> tuple[Bodies, np.ndarray]:
    side = int(np.ceil(np.sqrt(n)))
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * SPACING_M
    pose = np.column_stack((grid + rng.uniform(-0.2, 0.2, (n, 2)), rng.uniform(-np.pi, np.pi, n)))
    twist = rng.uniform(-0.5, 0.5, (n, 3))
    bodies = Bodies.from_shapes([Rectangle(2.0, 1.0, 0.9)] * n, pose, twist)
    goals = np.column_stack((rng.permutation(grid) + 0.5, rng.uniform(-np.pi, np.pi, n)))
    return bodies, goals


def _time(fn) -> float:
    """Seconds per call of ``fn``: the best of ``BATCHES`` batches of about ``BATCH_S`` each."""
    fn()  # warm-up
    t0 = time.perf_counter()
    fn()
    one = max(time.perf_counter() - t0, 1e-7)
    calls = max(1, int(BATCH_S / one))
    best = np.inf
    for _ in range(BATCHES):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def _orca(bodies: Bodies, goals: np.ndarray):
    """ORCA (pyrvo) on the same scene (enclosing circles): ``(step from the snapshot, do_step alone)``."""
    import pyrvo

    from furniture_sim.evaluation.orca import OrcaParams

    o = OrcaParams()
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(0.05)
    n = len(bodies)
    radius = float(np.hypot(1.0, 0.5))
    pos = [tuple(map(float, p)) for p in bodies.pose[:, :2]]
    vel = [tuple(map(float, v)) for v in bodies.twist[:, :2]]
    d = goals[:, :2] - bodies.pose[:, :2]
    pref = [tuple(map(float, v)) for v in d / np.maximum(1.0, np.hypot(d[:, 0], d[:, 1]))[:, None]]
    for i in range(n):
        sim.add_agent(pos[i], o.neighbor_dist_m, o.max_neighbors, o.time_horizon_s, o.time_horizon_s, radius, 1.0)

    def step():
        for i in range(n):
            sim.set_agent_position(i, pos[i])
            sim.set_agent_velocity(i, vel[i])
            sim.set_agent_pref_velocity(i, pref[i])
        sim.do_step()
        return [sim.get_agent_velocity(i) for i in range(n)]

    def io():
        for i in range(n):
            sim.set_agent_position(i, pos[i])
            sim.set_agent_velocity(i, vel[i])
            sim.set_agent_pref_velocity(i, pref[i])
        return [sim.get_agent_velocity(i) for i in range(n)]
    return step, io


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--law", "--algorithm", dest="law", default="safe-hdsm", choices=list(LAW_DESCRIPTIONS))
    ap.add_argument("--json", action="store_true", help="print the JSON line last")
    args = ap.parse_args(argv)
    params = load_params()
    warm_up()
    rng = np.random.default_rng(0)
    out = {"orca": {}, "orca_core": {}, "swarm": {}, "single": {}}
    print(f"control law {args.law} vs ORCA (pyrvo): microseconds per agent-step (best of {BATCHES} "
          f"batches), python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    print(f"{'N':>5} {'orca':>9} {'(core)':>9} {'swarm':>9} {'x core':>7} {'single':>9} {'x core':>7}")
    for n in SIZES:
        bodies, goals = _swarm(n, rng)
        visible = ~np.eye(n, dtype=bool)
        me, others = bodies.take(np.array([0])), bodies.take(np.arange(1, n))
        vis1 = np.ones((1, n - 1), bool)
        orca_step, orca_io = _orca(bodies, goals)
        t_orca = _time(orca_step) / n * 1e6
        t_do = max(t_orca - _time(orca_io) / n * 1e6, 0.0)  # RVO2's own share
        t_swarm = _time(lambda: compute_twists(bodies, goals, bodies, visible, params, args.law)) / n * 1e6
        t_single = _time(lambda: compute_twists(me, goals[:1], others, vis1, params, args.law)) * 1e6
        for key, value in (("orca", t_orca), ("orca_core", t_do), ("swarm", t_swarm), ("single", t_single)):
            out[key][str(n)] = round(value, 2)
        core = max(t_do, 1e-3)
        print(f"{n:>5} {t_orca:>9.2f} {t_do:>9.2f} {t_swarm:>9.2f} {t_swarm / core:>6.1f}x {t_single:>9.2f} "
              f"{t_single / core:>6.1f}x", flush=True)
    if args.json:
        ratio = {k: {n: round(out[k][n] / max(out["orca_core"][n], 1e-3), 2) for n in out[k]}
                 for k in ("swarm", "single")}
        print(json.dumps({"per_agent_step_us": out, "ratio": ratio}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
