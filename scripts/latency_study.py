"""Late answers on families of scenes, with and without latency compensation (on demand, not CI).

Runs :func:`furniture_sim.latency.delayed_run` (the realtime simulator's logic with every answer
``delay`` steps late and one state in ``every`` answered, the agents' real decision code) on
random scenes of the paper's family and of ours, and on the ward, for a grid of delays, and
writes the table of docs/latency.md ("Families"): scenes with overlapping beds, converged scenes
and the smallest clearance, without and with compensation.

    source scripts/_env.sh && python scripts/latency_study.py [--delays 0,3,5] [--every 1,3,5]
        [--scenes 12] [--markdown docs/latency.md]

The defaults reproduce the table (a few minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from furniture_dsm.law import load_params
from furniture_sim.doc_tables import write_between_markers
from furniture_sim.generator import random_scenario, scene_config
from furniture_sim.latency import delayed_run
from furniture_sim.ward import ward_scenario

BEGIN, END = "<!-- latency-study:begin -->", "<!-- latency-study:end -->"


def scenes(n_random: int):
    """The study's scenes: ``n_random`` of 8 beds from each random family, and the ward of 20."""
    out = []
    for family, seed in (("paper", 21), ("ours", 22)):
        config = scene_config(family)
        out += [random_scenario(seed, 8, i, config, law="recommended") for i in range(n_random)]
    return out + [ward_scenario(20, law="recommended", max_steps=700)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delays", default="0,3,5", help="steps of delay (20 Hz: 0.05 s each)")
    ap.add_argument("--every", default="1,3,5", help="one state in this many answered")
    ap.add_argument("--scenes", type=int, default=12, help="random scenes per family")
    ap.add_argument("--markdown", type=Path,
                    help="write the table into this file, between its markers (appended if absent)")
    args = ap.parse_args(argv)
    params = load_params()
    cases = scenes(args.scenes)
    rows = ["| delay | one state in | overlapping scenes (off / on) | converged (off / on) | "
            "smallest clearance, m (off / on) |", "| ---: | ---: | ---: | ---: | ---: |"]
    for delay in (int(d) for d in args.delays.split(",")):
        for every in (int(e) for e in args.every.split(",")):
            out = {}
            for comp in (False, True):
                runs = [delayed_run(sc, params, delay_steps=delay, answer_every=every, compensate=comp)
                        for sc in cases]
                out[comp] = (sum(r.overlapping_pairs > 0 for r in runs), sum(r.converged for r in runs),
                             min(r.min_clearance for r in runs))
            off, on = out[False], out[True]
            row = (f"| {delay * cases[0].dt:.2f} s | {every} | {off[0]} / {on[0]} | {off[1]} / {on[1]} | "
                   f"{off[2]:.2f} / {on[2]:.2f} |")
            rows.append(row)
            print(row, flush=True)
    table = "\n".join(rows) + f"\n\n{len(cases)} scenes per row."
    print(table)
    if args.markdown:
        write_between_markers(args.markdown, BEGIN, END, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
