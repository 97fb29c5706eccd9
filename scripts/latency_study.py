"""Late answers on families of scenes, with and without latency compensation (on demand, not CI).

Runs :func:`furniture_sim.latency.delayed_run` (the realtime simulator's logic with every answer
``delay`` steps late and one state in ``every`` answered, the agents' real decision code) on
random scenes of the paper's family and of ours, and on the ward, for a grid of delays, and
writes the table of docs/latency.md ("Families"): scenes with overlapping beds, converged scenes
and the smallest clearance, without and with compensation.

    source scripts/_env.sh && python scripts/latency_study.py [--delays 0,1,2,3,5] [--every 1,3,5]
        [--scenes 12] [--wards 100:20,200:10] [--ward-delays 0,1,2] [--markdown docs/latency.md]

``--wards``: a second table (docs/latency.md, "Large wards"), the ward of N beds at a control rate,
answered every state and one in two, ``--ward-delays`` periods late: what an overloaded ROS run
of that size meets (docs/scale.md). The defaults reproduce both tables (about 20 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from furniture_dsm.law import load_params
from furniture_dsm.scenario import scenario_from_dict
from furniture_sim.doc_tables import write_between_markers
from furniture_sim.generator import random_scenario, scene_config
from furniture_sim.latency import delayed_run
from furniture_sim.ward import ward_scenario, ward_scenario_dict

BEGIN, END = "<!-- latency-study:begin -->", "<!-- latency-study:end -->"
WARD_BEGIN, WARD_END = "<!-- latency-wards:begin -->", "<!-- latency-wards:end -->"
#: s of simulated time a large ward runs at most (it converges in about 20).
WARD_SECONDS = 40.0


def scenes(n_random: int):
    """The study's scenes: ``n_random`` of 8 beds from each random family, and the ward of 20."""
    out = []
    for family, seed in (("paper", 21), ("ours", 22)):
        config = scene_config(family)
        out += [random_scenario(seed, 8, i, config, law="recommended") for i in range(n_random)]
    return out + [ward_scenario(20, law="recommended", max_steps=700)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delays", default="0,1,2,3,5", help="steps of delay (20 Hz: 0.05 s each)")
    ap.add_argument("--every", default="1,3,5", help="one state in this many answered")
    ap.add_argument("--scenes", type=int, default=12, help="random scenes per family")
    ap.add_argument("--wards", default="100:20,200:10",
                    help="large wards, N:rate_hz, comma-separated (empty: none)")
    ap.add_argument("--ward-delays", default="0,1,2", help="periods of delay for the large wards")
    ap.add_argument("--markdown", type=Path,
                    help="write the table into this file, between its markers (appended if absent)")
    args = ap.parse_args(argv)
    params = load_params()
    if args.wards:
        wards = ward_table(params, args.wards, [int(d) for d in args.ward_delays.split(",")])
        if args.markdown:
            write_between_markers(args.markdown, WARD_BEGIN, WARD_END, wards)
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


def ward_table(params, wards: str, delays) -> str:
    """The large wards' table: per ward, rate, delay and hold, the smallest clearance and the time to
    converge, without and with compensation (the agents' defaults)."""
    rows = ["| beds | rate | delay | one state in | smallest clearance, m (off / on) | converged at, s (off / on) |",
            "| ---: | ---: | ---: | ---: | ---: | ---: |"]
    for item in wards.split(","):
        n, rate = (float(v) for v in item.split(":"))
        dt = 1.0 / rate
        scenario = scenario_from_dict(ward_scenario_dict(int(n), dt=dt, law="recommended",
                                                         max_steps=int(WARD_SECONDS / dt)))
        for delay in delays:
            for every in (1, 2):
                out = [delayed_run(scenario, params, delay_steps=delay, answer_every=every, compensate=comp)
                       for comp in (False, True)]
                at = [f"{r.steps * dt:.1f}" if r.converged else f"no ({r.stopped_by})" for r in out]
                row = (f"| {int(n)} | {rate:g} Hz | {delay * dt:.2f} s | {every} | "
                       f"{out[0].min_clearance:.3f} / {out[1].min_clearance:.3f} | {at[0]} / {at[1]} |")
                rows.append(row)
                print(row, flush=True)
    return "\n".join(rows)


if __name__ == "__main__":
    sys.exit(main())
