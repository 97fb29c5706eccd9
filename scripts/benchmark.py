#!/usr/bin/env python3
"""Benchmark of the control law: microseconds per agent-step (a benchmark, not a test).

Two paths, N = 3, 10, 30, 100 agents, each agent seeing all others:
- ``swarm``: every agent's command computed at once (the in-process simulator and the
  evaluation), time / N;
- ``single``: one agent computed alone from its N - 1 neighbours (the ROS agent node's case).

Usage: ``python scripts/benchmark.py [--algorithm safe-hdsm] [--repeat R] [--json]``.
With ``--json`` the last line is ``{"per_agent_step_us": {"swarm": {...}, "single": {...}}}``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import numpy as np

from furniture_dsm.law import Bodies, Rectangle, compute_twists
from furniture_dsm.law import ALGORITHMS, load_params

SIZES = (3, 10, 30, 100)
#: Beds spread on a grid this far apart (m) so that some are close and some far, as in a ward.
SPACING_M = 2.6


def _swarm(n: int, rng: np.random.Generator) -> tuple[Bodies, np.ndarray]:
    side = int(np.ceil(np.sqrt(n)))
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * SPACING_M
    pose = np.column_stack((grid + rng.uniform(-0.2, 0.2, (n, 2)), rng.uniform(-np.pi, np.pi, n)))
    twist = rng.uniform(-0.5, 0.5, (n, 3))
    bed = Rectangle(2.0, 1.0, 0.9)
    bodies = Bodies.from_shapes([bed] * n, pose, twist)
    goals = np.column_stack((rng.permutation(grid) + 0.5, rng.uniform(-np.pi, np.pi, n)))
    return bodies, goals


#: Timing batches. The best batch is reported: on a shared machine a few long batches are all hit
#: by other processes, many short ones (about 5 ms each here) leave some untouched.
BATCHES = 30


def _time(fn, repeat: int) -> float:
    """Seconds per call of ``fn``: the best of ``BATCHES`` batches, ``3 repeat`` calls in all."""
    fn()  # warm-up
    calls = max(1, 3 * repeat // BATCHES)
    best = np.inf
    for _ in range(BATCHES):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algorithm", default="safe-hdsm", choices=list(ALGORITHMS))
    ap.add_argument("--repeat", type=int, default=0, help="3 R calls per timing, in batches (default: adaptive)")
    ap.add_argument("--json", action="store_true", help="print the JSON line last")
    args = ap.parse_args(argv)
    params = load_params()
    rng = np.random.default_rng(0)
    out = {"swarm": {}, "single": {}}
    print(f"control law {args.algorithm}: microseconds per agent-step (best of {BATCHES} batches), "
          f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    print(f"{'N':>5} {'swarm':>12} {'single':>12}")
    for n in SIZES:
        bodies, goals = _swarm(n, rng)
        visible = ~np.eye(n, dtype=bool)
        rep = args.repeat or max(3, int(2000 / n))

        def swarm():
            compute_twists(bodies, goals, bodies, visible, params, args.algorithm)

        me = bodies.take(np.array([0]))
        others = bodies.take(np.arange(1, n))
        vis1 = np.ones((1, n - 1), bool)

        def single():
            compute_twists(me, goals[:1], others, vis1, params, args.algorithm)

        t_swarm = _time(swarm, rep) / n * 1e6
        t_single = _time(single, max(rep, 50)) * 1e6
        out["swarm"][str(n)] = round(t_swarm, 2)
        out["single"][str(n)] = round(t_single, 2)
        print(f"{n:>5} {t_swarm:>12.1f} {t_single:>12.1f}", flush=True)
    if args.json:
        print(json.dumps({"per_agent_step_us": out}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
