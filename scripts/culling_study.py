"""What a sensing range (``perception.range_m``) does to the law (on demand, not CI; docs/scale.md, "Sensing range").

Culling (an agent ignoring neighbours whose centre is farther than R) is the cut that would divide
the N x N odometry traffic of a large ward; it departs from the paper, whose fusion gives every
neighbour a weight. Before anyone builds it over ROS, this study measures what it does in-process:
the in-process simulator's two-phase step with each agent seeing only the neighbours within R
(``compute_twists``'s visibility mask, recomputed every step), against seeing everyone, on

- the paper's scene family (random scenes of N beds, the campaign's distribution), and
- the ward of N beds (furniture_sim.ward),

under the recommended law. Columns: converged scenes, the mean time to converge of the scenes
converged both ways (relative), the mean relative path length (Eq 17), virtual collisions,
overlaps, and the fraction of neighbours an agent sees on average (what the traffic would be).

    source scripts/_env.sh && python scripts/culling_study.py [--radii 4,6,8,12] [--scenes 30]
        [--families paper10,paper6,ward30,ward100] [--markdown docs/scale.md]

The defaults reproduce the table in docs/scale.md (about a minute on 2 cores).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

from furniture_dsm.law import load_params
from furniture_dsm.law.params import PerceptionParams
from furniture_dsm.law.perception import in_range
from furniture_sim.doc_tables import write_between_markers
from furniture_sim.generator import random_scenario, scene_config
from furniture_sim.metrics import compute_metrics
from furniture_sim.simulator import Simulation, Trajectory
from furniture_sim.ward import ward_scenario

BEGIN, END = "<!-- culling-study:begin -->", "<!-- culling-study:end -->"


def run(scenario, params, radius: float):
    """The scenario with neighbours beyond ``radius`` (m, centre to centre; inf: none culled) left out,
    as ``perception.range_m`` does: ``(metrics, mean fraction of neighbours seen)``."""
    culled = dataclasses.replace(params, perception=PerceptionParams(range_m=0.0 if math.isinf(radius) else radius))
    sim = Simulation(scenario, culled)
    ctrl = sim._ctrl_idx
    times, poses, twists, seen = [], [], [], []
    step = 0
    while True:
        visible = sim._visible & in_range(sim.pose[ctrl], sim.pose, culled.perception.range_m)
        seen.append(visible.sum() / max(sim._visible.sum(), 1))
        cmd = sim.commands()
        twist = sim.full_twist(cmd)
        times.append(sim.t)
        poses.append(sim.pose.copy())
        twists.append(twist)
        if sim.converged() or step >= scenario.max_steps or sim.at_fixed_point(twist):
            break
        sim.advance(twist)
        step += 1
    traj = Trajectory.from_arrays(scenario, times, poses, twists)
    return compute_metrics(traj, params), float(np.mean(seen))


def family(name: str, scenes: int):
    if name.startswith("ward"):
        return [ward_scenario(int(name[4:]), law="recommended")]
    n = int(name[5:])
    paper = scene_config("paper")
    return [random_scenario(7, n, i, paper, law="recommended") for i in range(scenes)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--radii", default="4,6,8,12", help="culling radii (m), comma-separated")
    ap.add_argument("--families", default="paper10,paper6,ward30,ward100", help="paperN (random scenes) or wardN")
    ap.add_argument("--scenes", type=int, default=30, help="scenes per paper family")
    ap.add_argument("--markdown", type=Path,
                    help="write the table into this file, between its markers (appended if absent)")
    args = ap.parse_args(argv)
    params = load_params()
    radii = [float(r) for r in args.radii.split(",")]
    rows = ["| scenes | R (m) | seen | converged | time to converge | relative path | virtual collisions | "
            "overlaps |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for fam in args.families.split(","):
        scenes = family(fam, args.scenes)
        full = [run(sc, params, np.inf)[0] for sc in scenes]
        print(f"{fam}: {sum(m.converged for m in full)}/{len(full)} converged without culling", flush=True)
        rows.append(f"| {fam} ({len(scenes)}) | all | 100 % | {sum(m.converged for m in full)} | 1 | "
                    f"{np.nanmean([m.relative_distance for m in full]):.3f} | "
                    f"{sum(m.virtual_collision for m in full)} | {sum(m.overlap for m in full)} |")
        for r in radii:
            got = [run(sc, params, r) for sc in scenes]
            culled = [m for m, _ in got]
            both = [(a, b) for a, b in zip(full, culled) if a.converged and b.converged]
            ratio = (np.mean([b.convergence_step.max() / max(a.convergence_step.max(), 1) for a, b in both])
                     if both else float("nan"))
            row = (f"| {fam} ({len(scenes)}) | {r:g} | {100 * np.mean([s for _, s in got]):.0f} % | "
                   f"{sum(m.converged for m in culled)} | {ratio:.3f} | "
                   f"{np.nanmean([m.relative_distance for m in culled]):.3f} | "
                   f"{sum(m.virtual_collision for m in culled)} | {sum(m.overlap for m in culled)} |")
            rows.append(row)
            print(row, flush=True)
    table = "\n".join(rows)
    print(table)
    if args.markdown:
        write_between_markers(args.markdown, BEGIN, END, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
