#!/usr/bin/env python3
"""Generate ``controller_regression.npz``: inputs and outputs of ``compute_twists`` on random scenes.

Run from the repository root when the law's behaviour changes on purpose (and say so in the commit)::

    .venv/bin/python tests/data/make_controller_regression.py

``tests/test_controller_regression.py`` then checks that ``compute_twists`` still gives the
same outputs (to 1e-12) for all three laws. The file stores the scene arrays (both
``Bodies`` packed by :func:`pack_bodies`, the goals, the visibility mask, the parameters as
JSON) next to the expected outputs, so the test does not depend on how the scenes were drawn
(nor on ``config/params.yaml``).

Scenes (seeded): beds (rectangles 2 x 1 m, margin 0.9 m), round tables (circles r 0.3 m,
margin 0.6 m) and mixes of both (the circles' single control point NaN-padded), n in
{1, 3, 10}; the whole swarm at once and one agent against its neighbours; random
visibility masks (invisible obstacles); crowded scenes where footprints overlap (Gamma < 1);
no obstacles at all (m = 0); an agent centred on an obstacle centre; goals reached;
extreme priorities; three control points; non-symmetric headings; the tail effect on.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from furniture_dsm.law import Bodies, Circle, Params, Rectangle, compute_twists, params_to_dict

OUT = Path(__file__).resolve().with_name("controller_regression.npz")
LAW_NAMES = ("hdsm", "drag-hdsm", "safe-hdsm", "yield-hdsm")

BED = Rectangle(2.0, 1.0, 0.9)
TABLE = Circle(0.3, 0.6)
BED3 = Rectangle(2.0, 1.0, 0.9, control_points=((0.6, 0.0), (-0.6, 0.0), (0.0, 0.3)))


def _params(tail_effect: bool = False) -> Params:
    p = Params()
    if tail_effect:
        p = dataclasses.replace(p, modulation=dataclasses.replace(p.modulation, tail_effect=True))
    return p


def _footprints(kind: str, n: int, rng: np.random.Generator):
    if kind == "rect":
        return [BED] * n
    if kind == "circle":
        return [TABLE] * n
    if kind == "mixed":
        fps = [BED if rng.random() < 0.5 else TABLE for _ in range(n)]
        if n > 1:  # make sure both kinds are present (and padding happens)
            fps[0], fps[1] = BED, TABLE
        return fps
    if kind == "mixed3":
        return [(BED3, BED, TABLE)[i % 3] for i in range(n)]
    raise ValueError(kind)


def _bodies(fps, rng, box, priority=None, symmetric=True, twist_scale=0.6):
    n = len(fps)
    pose = np.column_stack((rng.uniform(-box, box, (n, 2)), rng.uniform(-np.pi, np.pi, n)))
    twist = rng.uniform(-twist_scale, twist_scale, (n, 3))
    if priority is None:
        priority = rng.choice([0.5, 1.0, 1.0, 2.0], n)
    return Bodies.from_shapes(fps, pose, twist, priority, symmetric_rectangles=symmetric)


def _goals(bodies, rng, box):
    n = len(bodies)
    return np.column_stack((rng.uniform(-box, box, (n, 2)), rng.uniform(-np.pi, np.pi, n)))


def scenes():
    """Yield (name, agents, goals, obstacles, visible, params)."""
    for seed, (kind, n, box, crowd) in enumerate(
        [(k, n, box, crowd) for k in ("rect", "circle", "mixed") for n in (1, 3, 10)
         for box, crowd in ((2.4 * np.sqrt(n) + 1.0, "spread"), (1.4 * np.sqrt(n) + 0.5, "medium"),
                           (0.45 * np.sqrt(n) + 0.2, "crowded"))]
    ):
        rng = np.random.default_rng(1000 + seed)
        fps = _footprints(kind, n, rng)
        swarm = _bodies(fps, rng, box)
        goals = _goals(swarm, rng, box + 1.0)
        # the whole swarm at once, everyone seeing everyone else
        yield f"swarm_{kind}_n{n}_{crowd}", swarm, goals, swarm, ~np.eye(n, dtype=bool), _params()
        # random neighbourhoods (invisible obstacles)
        vis = (rng.random((n, n)) < 0.6) & ~np.eye(n, dtype=bool)
        yield f"swarm_{kind}_n{n}_{crowd}_masked", swarm, goals, swarm, vis, _params()
        if n > 1:
            # one agent against its neighbours (the ROS node's case)
            me, others = swarm.take(np.array([0])), swarm.take(np.arange(1, n))
            yield f"single_{kind}_n{n}_{crowd}", me, goals[:1], others, np.ones((1, n - 1), bool), _params()
            yield f"single_{kind}_n{n}_{crowd}_masked", me, goals[:1], others, vis[:1, 1:], _params()
        # no obstacles at all (m = 0)
        empty = Bodies.from_shapes([], np.zeros((0, 3)))
        yield f"empty_{kind}_n{n}_{crowd}", swarm, goals, empty, np.zeros((n, 0), bool), _params()

    rng = np.random.default_rng(7)
    # three control points on some beds, padded for the others
    fps = _footprints("mixed3", 10, rng)
    swarm = _bodies(fps, rng, 3.0)
    goals = _goals(swarm, rng, 4.0)
    yield "swarm_mixed3_n10", swarm, goals, swarm, ~np.eye(10, dtype=bool), _params()
    crowded = swarm.replace_state(pose=swarm.pose * [0.4, 0.4, 1.0])
    yield "swarm_mixed3_n10_crowded", crowded, goals, crowded, ~np.eye(10, dtype=bool), _params()

    # the tail effect on
    rng = np.random.default_rng(8)
    fps = _footprints("mixed", 10, rng)
    swarm = _bodies(fps, rng, 2.5)
    goals = _goals(swarm, rng, 3.5)
    yield "swarm_mixed_n10_tail", swarm, goals, swarm, ~np.eye(10, dtype=bool), _params(tail_effect=True)

    # non-symmetric rectangle headings, extreme priorities (ratio beyond the cap)
    rng = np.random.default_rng(9)
    fps = _footprints("mixed", 10, rng)
    swarm = _bodies(fps, rng, 2.5, priority=rng.choice([0.01, 1.0, 100.0], 10), symmetric=False)
    goals = _goals(swarm, rng, 3.5)
    yield "swarm_mixed_n10_asym_priorities", swarm, goals, swarm, ~np.eye(10, dtype=bool), _params()

    # goals reached or close (distance 0 and < d_c), agents at rest
    rng = np.random.default_rng(10)
    fps = _footprints("mixed", 10, rng)
    swarm = _bodies(fps, rng, 3.0, twist_scale=0.0)
    goals = swarm.pose.copy()
    goals[1::2, :2] += rng.uniform(-0.5, 0.5, (5, 2))
    goals[2::3, 2] += np.pi
    yield "swarm_mixed_n10_at_goal", swarm, goals, swarm, ~np.eye(10, dtype=bool), _params()

    # an agent whose centre is exactly on an obstacle's centre, and its control points on others'
    rng = np.random.default_rng(11)
    agents = _bodies([BED, TABLE, BED], rng, 2.0)
    cp_world = agents.pose[0, :2] + np.array([np.cos(agents.pose[0, 2]), np.sin(agents.pose[0, 2])]) * 0.4
    obs_pose = np.array([[*agents.pose[0, :2], 0.3], [*agents.pose[1, :2], -1.0], [*cp_world, 2.0],
                         [*agents.pose[2, :2], agents.pose[2, 2]]])
    obstacles = Bodies.from_shapes([BED, TABLE, TABLE, BED], obs_pose, rng.uniform(-0.5, 0.5, (4, 3)))
    goals = _goals(agents, rng, 3.0)
    yield "coincident", agents, goals, obstacles, np.ones((3, 4), bool), _params()


def pack_bodies(bodies: Bodies) -> np.ndarray:
    """(N, 15 + 2K): pose, twist, shape_params (the rounded box: hx, hy, body rounding), margin, priority,
    control_points (K, 2 flattened), drag_factor, long_axis_yaw, symmetric (0/1), drag_symmetry: the inverse of the
    test's ``unpack_bodies`` (every footprint here is a rounded box, kernel 0)."""
    n = len(bodies)
    cols = [bodies.pose, bodies.twist, bodies.shape_params, bodies.margin[:, None],
            bodies.priority[:, None], bodies.control_points.reshape(n, 2 * bodies.control_points.shape[1]),
            bodies.drag_factor[:, None], bodies.long_axis_yaw[:, None], bodies.symmetric[:, None].astype(float),
            bodies.drag_symmetry[:, None]]
    return np.concatenate([np.asarray(c, float) for c in cols], axis=1)


def main() -> int:
    data = {}
    names = []
    params_json = []
    for name, agents, goals, obstacles, visible, params in scenes():
        assert name not in names, name
        names.append(name)
        pj = json.dumps(params_to_dict(params), sort_keys=True)
        if pj not in params_json:
            params_json.append(pj)
        data[f"{name}__agents"] = pack_bodies(agents)
        data[f"{name}__obstacles"] = pack_bodies(obstacles)
        data[f"{name}__goals"] = np.asarray(goals, float)
        data[f"{name}__visible"] = np.asarray(visible, bool)
        data[f"{name}__params"] = np.array(params_json.index(pj))
        out = []
        for law in LAW_NAMES:
            with np.errstate(divide="ignore", invalid="ignore"):  # "coincident": Gamma = 0 at a centre
                cmd = compute_twists(agents, goals, obstacles, visible, params, law)
            out.append(np.column_stack((cmd.twist, cmd.emergency_stop, cmd.safety_active, cmd.min_gamma)))
        data[f"{name}__expected"] = np.stack(out)  # (law, n, 6): twist, stop, safety, min_gamma
    data["scenes"] = np.array(names)
    data["algorithms"] = np.array(list(LAW_NAMES))
    data["params"] = np.array(params_json)
    np.savez_compressed(OUT, **data)
    print(f"wrote {OUT} ({len(names)} scenes x {len(LAW_NAMES)} laws)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
