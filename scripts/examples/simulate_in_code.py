"""A scenario built in code and simulated in-process (no ROS, no files).

Two beds (2 m x 1 m, margin 0.9 m) swap places head-on, slightly offset, while a person (priority
1000, nobody controls it) walks across the room on a scripted path. The scenario is a dict in the
schema of a scenario file (README, "Scenario files"), validated by ``scenario_from_dict``, run by
``simulate`` and summarised by ``compute_metrics``. Run it from anywhere:

    python scripts/examples/simulate_in_code.py          # prints the summary
    python scripts/examples/simulate_in_code.py --png    # also draws out/simulate_in_code.png
"""

import argparse
from pathlib import Path

from furniture_dsm.law import load_params
from furniture_dsm.scenario import scenario_from_dict
from furniture_sim.metrics import compute_metrics
from furniture_sim.plotting import plot_trajectory
from furniture_sim.simulator import simulate

BED = {"shape": "rectangle", "length": 2.0, "width": 1.0, "margin": 0.9}
SCENE = {
    "dt": 0.05, "max_steps": 800, "law": "yield-hdsm",  # the recommended law
    "agents": [
        {"name": "bed1", **BED, "start": [-3.0, 0.5, 0.0], "goal": [3.0, 0.5, 0.0]},
        {"name": "bed2", **BED, "start": [3.0, -0.5, 3.14159], "goal": [-3.0, -0.5, 3.14159]},
        # [x, y, t] waypoints (m, m, s): the person crosses the room between the beds in 12 s
        {"name": "person", "shape": "circle", "radius": 0.3, "margin": 0.6, "priority": 1000.0,
         "controlled": False, "start": [0.0, -4.0, 0.0], "path": [[0.0, -4.0, 0.0], [0.0, 4.0, 12.0]]},
    ],
}

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--png", action="store_true", help="draw the run into out/simulate_in_code.png")
args = parser.parse_args()

params = load_params()
scenario = scenario_from_dict(SCENE, source="simulate_in_code")  # raises ConfigError naming a bad field
result = simulate(scenario, params)
m = compute_metrics(result.trajectory, params)
print(f"{scenario.law}: converged {'yes' if result.converged else 'no'} after {result.steps} steps "
      f"({result.steps * scenario.dt:.2f} s simulated), ended by {result.stopped_by}")
print(f"min clearance {m.min_clearance:.3f} m between footprints, relative distance {m.relative_distance:.3f} "
      f"(path / straight line, Eq 17), virtual collisions {m.virtual_collision_steps} steps")
for name, path, straight in zip(scenario.names, m.path_length, m.straight_distance):
    print(f"  {name}: path {path:.2f} m, straight {straight:.2f} m")
if args.png:
    Path("out").mkdir(exist_ok=True)
    print(f"plot: {plot_trajectory(result.trajectory, Path('out/simulate_in_code.png'), title='simulate_in_code')}")
