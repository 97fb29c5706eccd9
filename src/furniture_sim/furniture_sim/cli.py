"""``furniture-simulate SCENARIO.yaml``: run a scenario in-process (no ROS) and summarise it.

Exit status: 0 on a completed run (converged or not), 2 on bad input (one line
``error: FILE: FIELD: PROBLEM``, no traceback, no output file left behind). Both outputs
(``--out``, ``--plot``) are checked before the run (:func:`furniture_sim.outputs.check_output_file`:
a bad ``--plot`` leaves no ``--out`` file); a write that fails after the run (a full disk) is one
line ``error: OPTION: PATH: cannot write (REASON)`` and exit 2, with no temporary file left behind.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

from furniture_dsm.errors import ConfigError
from furniture_dsm.law import LAW_DESCRIPTIONS, check_law, load_params

from .metrics import compute_metrics, inside_margin
from .outputs import check_output_file, run_tool, writing
from furniture_dsm.scenario import load_scenario
from .simulator import simulate

__all__ = ["main", "summary_line"]


#: What the summary adds when the scene itself puts a control point inside a margin (``inside_margin``).
_INSIDE_MARGIN_NOTE = {
    "start": "the scene starts inside a margin: virtual collisions from its first step are the scene's, not the law's",
    "goal": "the scene's goals lie inside a margin: no law converges to them without a virtual collision",
    "start+goal": "the scene starts and ends inside a margin: its virtual collisions are the scene's, not the law's",
}


def summary_line(name: str, result, metrics) -> str:
    """The one-line summary printed after a run (a ``note:`` line follows it when the scene starts or
    ends inside a margin, :data:`_INSIDE_MARGIN_NOTE`). Convergence counts the controlled agents only (a
    scripted person or a table has no goal of its own to reach)."""
    controlled = result.trajectory.controlled
    arrived = metrics.agent_converged[controlled]
    return (
        f"{name}: steps={result.steps} converged={'yes' if metrics.converged else 'no'} "
        f"({int(arrived.sum())}/{len(arrived)} agents"
        + (f"; {int((~controlled).sum())} uncontrolled bodies" if not controlled.all() else "") + ") "
        f"min_clearance={metrics.min_clearance:.3f} m virtual_collisions={metrics.virtual_collision_steps} "
        + (f"wall_clearance={metrics.wall_clearance:.3f} m " if result.trajectory.walls else "")
        + f"overlap={'yes' if metrics.overlap else 'no'} ended_by={result.stopped_by}"
    )


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="furniture-simulate", description=__doc__.splitlines()[0])
    p.add_argument("scenario", help="scenario YAML file (schema in README)")
    p.add_argument("--law", "--algorithm", dest="law",
                   help=f"one of {', '.join(LAW_DESCRIPTIONS)} (default: the scenario's; --algorithm: old spelling)")
    p.add_argument("--params", help="parameter YAML (default: config/params.yaml)")
    p.add_argument("--out", help="write the trajectory here (.npz)")
    p.add_argument("--plot", help="draw the trajectories here (.png)")
    p.add_argument("--max-steps", type=int, help="override the scenario's max_steps")
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = _parser().parse_args(argv)
    return run_tool(_main, args)


def _main(args) -> int:
    params = load_params(args.params)
    scenario = load_scenario(args.scenario, params.inputs)
    law = check_law(args.law, "--law", "") if args.law else scenario.law
    if args.max_steps is not None and args.max_steps < 1:
        raise ConfigError("--max-steps", "", "must be >= 1")
    # every output checked before the run: a bad --plot costs no run and leaves no --out file
    out = check_output_file(args.out, "--out", ".npz")
    plot = check_output_file(args.plot, "--plot", ".png")
    start = time.perf_counter()
    result = simulate(scenario, params, law, max_steps=args.max_steps)
    wall = time.perf_counter() - start
    metrics = compute_metrics(result.trajectory, params)
    inside = inside_margin(result.trajectory, params)
    if out is not None:
        with writing("--out", out):
            result.trajectory.save(out)
    if plot is not None:
        from .plotting import plot_trajectory

        with writing("--plot", plot):
            plot_trajectory(result.trajectory, plot, title=f"{Path(args.scenario).name} - {law}")
    print(summary_line(f"{Path(args.scenario).name} [{law}]", result, metrics) + f" wall={wall:.2f} s")
    if inside:
        print(f"note: {_INSIDE_MARGIN_NOTE[inside]}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
