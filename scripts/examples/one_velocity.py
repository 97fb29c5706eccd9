"""One velocity: what the control law tells a bed to do with a person standing beside its path.

A 2 m x 1 m bed (margin 0.9 m) at the origin, heading +x, has its goal 5 m ahead; a person (a
circle of radius 0.3 m, margin 0.6 m, priority 1000 against the bed's 1: people get more) stands
1.5 m to the left of the bed's path, halfway. One call of ``compute_twists`` gives the bed's twist
(map frame) and says whether the safety module acted; the same call without the person is the
comparison. Run it from anywhere:

    python scripts/examples/one_velocity.py
"""

import numpy as np

from furniture_dsm.law import Bodies, Circle, Rectangle, compute_twists, load_params

params = load_params()  # the shipped config/params.yaml (safe-hdsm, limits 1 m/s and 1 rad/s)
bed = Rectangle(length=2.0, width=1.0, margin=0.9)
person = Circle(radius=0.3, margin=0.6)

# One snapshot of both bodies: pose [x, y, yaw] (m, m, rad, map frame), both at rest.
bodies = Bodies.from_shapes([bed, person], pose=[[0.0, 0.0, 0.0], [2.5, 1.5, 0.0]], priority=[1.0, 1000.0])
agent, neighbours = bodies.take([0]), bodies.take([1])
goal = [[5.0, 0.0, 0.0]]

# visible[i, j]: agent i sees neighbour j (a decentralised agent decides only from what it sees).
alone = compute_twists(agent, goal, neighbours, visible=[[False]], params=params)
cmd = compute_twists(agent, goal, neighbours, visible=[[True]], params=params)

for label, c in (("without the person", alone), ("beside the person", cmd)):
    vx, vy, omega = c.twist[0]
    print(f"{label}: vx = {vx:+.3f} m/s, vy = {vy:+.3f} m/s, omega = {omega:+.3f} rad/s (map frame), "
          f"speed {np.hypot(vx, vy):.3f} m/s of at most {params.limits.max_linear_speed:g} m/s")
print(f"safety module pushed: {'yes' if cmd.safety_active[0] else 'no'}, "
      f"emergency stop: {'yes' if cmd.emergency_stop[0] else 'no'}, "
      f"smallest Gamma at the bed's control points: {cmd.min_gamma[0]:.2f} (1: on the person's margin)")
