"""``furniture-field SCENARIO --agent NAME --png FILE``: the field of the law around one agent at one instant.

    furniture-field three_beds --agent bed1 --png out/field.png                       # the scene at its start
    furniture-field three_beds --agent bed1 --png out/field.png --bag out/runs/three --time 3.5  # a recorded run
    furniture-field ward --agent bed4 --png out/ward_bed4.png --field agent --extent -2 8 -3 4 --grid 120

For the agent ``NAME`` and the instant (the scenario at its start poses, or a bag's state at time
T), the picture shows each neighbour's footprint, its Gamma level sets as the agent's law sees it
(the footprint inflated by the neighbour's margin, Sec II-B), the velocity field as streamlines,
the agent's footprint, control points and goal, the scene's walls (with their margins), and the twist
the law commands it.

Which field the streamlines show (``--field``), both on a grid of positions ``x`` (map frame, m):

- ``point`` (default): the modulated velocity of one point at ``x`` (Eq 2-5, 7 and the fusion of
  several obstacles, :func:`~furniture_dsm.law.modulation.modulate_point`): its initial velocity is
  the attractor toward the agent's goal position, ``f(x) = -k (x - x^a)`` bounded by the speed
  limit (Eq 1, 9, :func:`~furniture_dsm.law.kinematics.attractor_velocity`), modulated around the
  visible neighbours in their moving frame (their velocities at that instant), with the agent's
  priority ratios (Eq 7), and around the walls (static, ratio 1: law.controller.with_walls); the
  result is not bounded again (along a neighbour it reaches about twice the attractor's speed:
  lambda_e <= 2). It is the figure of the DSM papers, and exactly the linear
  command that hdsm gives an agent whose one control point is its centre (below the speed limit;
  tested). For other bodies the law modulates each control point's own initial velocity this way
  (the rigid-body velocity of Eq 10, or under hdsm its own attractor), then fits one rigid motion
  (Eq 6) and adds the heading, the safety push and the stop: none of which this field holds. It is
  impenetrable (Eq 8): never inward on a neighbour's Gamma = 1 set where no other neighbour is at
  contact too (tested).
- ``agent``: the linear velocity ``(vx, vy)`` that :func:`~furniture_dsm.law.compute_twists`
  commands the whole agent with its centre at ``x``, its heading, goal and priority unchanged and
  the neighbours as they are: the full law (every stage of the law, the limits included).

Neither field is a trajectory: the neighbours are frozen at the instant, and in ``agent`` the heading.

Exit status: 0 done; 2 on bad input (one line ``error: ...`` naming the argument or file, no
traceback, no PNG left behind; the PNG is written through a temporary file renamed into place).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from furniture_dsm.errors import ConfigError
from furniture_dsm.law import Bodies, Command, Params, check_law, compute_twists, law_of, load_params, obstacle_field
from furniture_dsm.law.kinematics import attractor_velocity
from furniture_dsm.law.modulation import modulate_point
from furniture_dsm.law.perception import in_range
from furniture_dsm.law.walls import walls_field
from furniture_dsm.scenario import Scenario, load_scenario, resolve_scenario

from .outputs import check_output_file, run_tool, writing
from .simulator import Simulation, Trajectory

__all__ = ["FIELDS", "GAMMA_LEVELS", "FieldScene", "FieldArrays", "scene_at_start", "row_at",
           "scene_from_trajectory", "published_priorities", "agent_command", "grid_points", "default_extent",
           "neighbour_field", "point_field", "agent_field", "compute_field", "main"]

#: The velocity fields the streamlines can show (module docstring).
FIELDS = ("point", "agent")
#: Gamma level sets drawn for each neighbour: 1 is its inflated boundary, 1 + d lies d m outside it.
GAMMA_LEVELS = (1.0, 1.5, 2.0, 3.0)
#: Grid points per axis: the default, and the accepted range (fewer draws no field; more costs
#: seconds for the ``agent`` field and nothing visible).
DEFAULT_GRID = 100
MIN_GRID, MAX_GRID = 10, 400
#: Margin (m) around the agent, its goal and its neighbours' inflated footprints in the default extent.
EXTENT_PAD_M = 1.0
#: Half-width (s) of the window around a row's stamp in which ``--time`` picks that row (stamps are
#: integer ns, a time typed in seconds rounds).
TIME_TOLERANCE_S = 1e-6
NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class FieldScene:
    """One agent and every body at one instant, as the agent's law sees them.

    Attributes
    ----------
    snapshot : Bodies (N): every body's pose [x, y, yaw] (m, m, rad, map frame), the velocity it is
        seen with [vx, vy, omega] (map frame, m/s, rad/s) and its published priority.
    footprints : (N,) Shape. names : (N,) str. agent : index of the agent in them.
    goal : (3,) the agent's goal pose, map frame. visible : (N,) bool, its neighbours (not itself;
        within ``params.perception.range_m`` if set).
    params : Params. law : the law's name. t_s : the instant (s). origin : where the state
        comes from (``start`` or the bag). recorded_twist : (3,) the twist applied in the recorded
        run from this instant (map frame), None for a scenario's start. walls : the scene's static
        walls (Wall objects; empty without).
    """

    snapshot: Bodies
    footprints: tuple
    names: tuple
    agent: int
    goal: np.ndarray
    visible: np.ndarray
    params: Params
    law: str
    t_s: float
    origin: str
    recorded_twist: Optional[np.ndarray] = None
    walls: tuple = ()

    @property
    def neighbours(self) -> np.ndarray:
        """(M,) int: indices of the visible neighbours, in the scene's order."""
        return np.flatnonzero(self.visible)


@dataclass(frozen=True)
class FieldArrays:
    """The arrays the picture is drawn from, on the grid ``points[r, c] = (xs[c], ys[r])``.

    xs (G,), ys (G,) m; points (G, G, 2) m, map frame; gamma (G, G, M) each visible neighbour's
    Gamma; velocity (G, G, 2) m/s, map frame (the ``kind`` field); command: the agent's own
    :class:`Command` at its pose (one row); wall_gamma (G, G, W) each wall's Gamma.
    """

    kind: str
    xs: np.ndarray
    ys: np.ndarray
    points: np.ndarray
    gamma: np.ndarray
    velocity: np.ndarray
    command: Command
    wall_gamma: Optional[np.ndarray] = None


def _visible(snapshot: Bodies, agent: int, params: Params) -> np.ndarray:
    """(N,) bool: the bodies the law weighs for ``agent`` (every other; within the sensing range if set)."""
    visible = np.arange(len(snapshot)) != agent
    if params.perception.range_m > 0.0:
        visible &= in_range(snapshot.pose[agent:agent + 1], snapshot.pose, params.perception.range_m)[0]
    return visible


def _agent_index(names: Sequence[str], controlled: Sequence[bool], agent: str, source: str) -> int:
    """The index of the controlled body ``agent``; :class:`ConfigError` on ``--agent`` otherwise."""
    if agent not in names:
        raise ConfigError("--agent", "", f"{agent!r} is not a body of {source} (its bodies: {', '.join(names)})")
    i = list(names).index(agent)
    if not controlled[i]:
        known = ", ".join(n for n, c in zip(names, controlled) if c) or "none"
        raise ConfigError("--agent", "", f"{agent!r} is not controlled in {source}: no law commands it "
                                         f"(controlled: {known})")
    return i


def scene_at_start(scenario: Scenario, params: Params, agent: str, law: Optional[str] = None) -> FieldScene:
    """The scene of ``scenario`` at its start: the first snapshot of the in-process simulator
    (:class:`~furniture_sim.simulator.Simulation`: start poses, at rest, scripted bodies on their
    path at t = 0, the base priorities)."""
    sim = Simulation(scenario, params, law)
    names = tuple(scenario.names)
    i = _agent_index(names, [a.controlled for a in scenario.agents], agent, scenario.source)
    snapshot = sim.snapshot()
    return FieldScene(snapshot, tuple(a.footprint for a in scenario.agents), names, i, sim.goals[i].copy(),
                      _visible(snapshot, i, params), params, sim.law_name, 0.0, "start", walls=scenario.walls)


def published_priorities(messages, names: Sequence[str], time_s: float, default) -> np.ndarray:
    """(N,) each body's priority as last published on ``/<name>/description`` at or before ``time_s``
    (yield-hdsm raises a stalled agent's), else ``default`` (N,). ``messages``: the bag's, in log-time
    order (:func:`furniture_sim.replay.bag_messages`); a corrupt description is skipped."""
    from furniture_dsm.ros.convert import description_from_msg

    from .bag import deserialize

    out = np.array(default, float)
    index = {f"/{n}/description": i for i, n in enumerate(names)}
    limit_ns = round((time_s + TIME_TOLERANCE_S) * NS_PER_S)
    for m in messages:
        if m.log_time_ns > limit_ns:
            break
        if m.topic in index:
            try:
                out[index[m.topic]] = description_from_msg(deserialize(m.msgtype, m.cdr, m.definition),
                                                           names[index[m.topic]]).priority
            except Exception:  # noqa: BLE001 - a corrupt recorded message: keep the previous priority
                continue
    return out


def row_at(t, time_s: float) -> int:
    """The last row of the stamps ``t`` (T,) s at or before ``time_s`` (s), within :data:`TIME_TOLERANCE_S`.

    Raises
    ------
    ConfigError
        ``--time`` outside ``[t[0], t[-1]]``.
    """
    if not (t[0] - TIME_TOLERANCE_S <= time_s <= t[-1] + TIME_TOLERANCE_S):
        raise ConfigError("--time", "", f"{time_s:g} s is outside the bag's run ({t[0]:.3f} .. {t[-1]:.3f} s)")
    return int(np.searchsorted(t, time_s + TIME_TOLERANCE_S, side="right")) - 1


def scene_from_trajectory(traj: Trajectory, params: Params, agent: str, time_s: float, law: str,
                          priority=None, origin: str = "bag") -> FieldScene:
    """The scene of a recorded run at its last row at or before ``time_s`` (s).

    Row k of ``traj`` holds the state of stamp k and the twist applied from it
    (:func:`furniture_sim.replay.trajectory_and_report`). The agent decided at stamp k from the
    odometry of that stamp, which carries the twist applied over the step before: that of row k - 1
    for a controlled body (zero at the first row), its own (row k) for an uncontrolled one.
    ``priority``: (N,) the published priorities (:func:`published_priorities`), default ``traj``'s.

    Raises
    ------
    ConfigError
        ``--time`` outside the recorded run; ``--agent`` not a controlled body of it.
    """
    t = traj.t
    k = row_at(t, time_s)
    names = tuple(str(n) for n in traj.names)
    i = _agent_index(names, traj.controlled, agent, origin)
    seen = traj.twist[k].copy()
    seen[traj.controlled] = traj.twist[k - 1, traj.controlled] if k > 0 else 0.0
    prio = traj.priority if priority is None else np.asarray(priority, float)
    snapshot = Bodies.from_shapes(traj.footprints, traj.pose[k], seen, prio,
                                  params.convergence.symmetric_rectangle_heading)
    return FieldScene(snapshot, tuple(traj.footprints), names, i, traj.goal[i].copy(), _visible(snapshot, i, params),
                      params, law, float(t[k]), origin, traj.twist[k, i].copy(), walls=traj.walls)


def agent_command(scene: FieldScene) -> Command:
    """The law's command of the agent at its pose (:func:`~furniture_dsm.law.compute_twists`, one row)."""
    i = scene.agent
    return compute_twists(scene.snapshot.take(np.array([i])), scene.goal[None], scene.snapshot, scene.visible[None],
                          scene.params, scene.law, walls=scene.walls)


def grid_points(extent, n: int):
    """``(xs (n,), ys (n,), points (n, n, 2))`` of ``extent`` (xmin, xmax, ymin, ymax), m: ``points[r, c]
    = (xs[c], ys[r])``, evenly spaced (what matplotlib's streamplot needs)."""
    xs = np.linspace(extent[0], extent[1], n)
    ys = np.linspace(extent[2], extent[3], n)
    gx, gy = np.meshgrid(xs, ys)
    return xs, ys, np.stack((gx, gy), -1)


def default_extent(scene: FieldScene) -> tuple:
    """(xmin, xmax, ymin, ymax), m: the agent's and its visible neighbours' inflated footprints and the
    agent's goal, with :data:`EXTENT_PAD_M` around them."""
    shown = [scene.agent, *scene.neighbours]
    outlines = [scene.footprints[j].outline(scene.snapshot.pose[j], inflated=True) for j in shown]
    xy = np.concatenate(outlines + [scene.goal[None, :2]])
    lo, hi = xy.min(axis=0) - EXTENT_PAD_M, xy.max(axis=0) + EXTENT_PAD_M
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def neighbour_field(scene: FieldScene, points):
    """Gamma, normal, reference direction of every visible neighbour at ``points`` (..., 2), m:
    an :class:`~furniture_dsm.law.ObstacleField` with ``gamma`` (..., M), ``normal`` and ``reference``
    (..., M, 2). The law's own kernel on the footprint inflated by the neighbour's margin (Sec II-B),
    as the law evaluates it at the agent's control points."""
    b = scene.snapshot
    nb = scene.neighbours
    inflated = b.shape_params[nb].copy()
    inflated[:, 2] += b.margin[nb]
    return obstacle_field(points, b.pose[nb, :2], b.pose[nb, 2], inflated, b.kernel[nb])


def point_field(scene: FieldScene, points, field=None) -> np.ndarray:
    """(..., 2) m/s, map frame: the ``point`` field at ``points`` (..., 2) (module docstring).

    At each point x, ``modulate_point(attractor_velocity(x, x^a), Gamma_j(x), n_j(x), r_j(x), v_j,
    p_agent / p_j)`` (Eq 1, 9; Eq 2-5, 7 and the fusion): the law's kernels, called point by point on
    the neighbours' field of :func:`neighbour_field` (``field``: it, if already computed at ``points``)
    and the walls' (after the neighbours, static, ratio 1, as the law takes them). With no visible
    neighbour and no wall it is the attractor alone.
    """
    points = np.asarray(points, float)
    field = neighbour_field(scene, points) if field is None else field
    walls = walls_field(points, scene.walls)
    m = len(scene.neighbours) + len(scene.walls)
    gamma = np.ascontiguousarray(np.concatenate((field.gamma, walls.gamma), -1).reshape(-1, m))
    normal = np.ascontiguousarray(np.concatenate((field.normal, walls.normal), -2).reshape(-1, m, 2))
    reference = np.ascontiguousarray(np.concatenate((field.reference, walls.reference), -2).reshape(-1, m, 2))
    b, prm = scene.snapshot, scene.params
    n_walls = len(scene.walls)
    velocity = np.ascontiguousarray(np.vstack((b.twist[scene.neighbours, :2], np.zeros((n_walls, 2)))))
    ratio = np.ascontiguousarray(np.r_[b.priority[scene.agent] / b.priority[scene.neighbours], np.ones(n_walls)])
    mod, lim = prm.modulation, prm.limits.max_linear_speed
    gx, gy = float(scene.goal[0]), float(scene.goal[1])
    flat = points.reshape(-1, 2)
    out = np.empty_like(flat)
    for p in range(len(flat)):
        vx, vy = attractor_velocity(flat[p, 0], flat[p, 1], gx, gy, mod.linear_gain, lim)
        out[p] = modulate_point(vx, vy, gamma[p], normal[p], reference[p], velocity, ratio, m, mod.gamma_floor,
                                mod.priority_exponent_max, mod.weight_epsilon, mod.tail_effect)
    return out.reshape(points.shape)


def agent_field(scene: FieldScene, points) -> np.ndarray:
    """(..., 2) m/s, map frame: the ``agent`` field at ``points`` (..., 2) (module docstring): the linear
    part of :func:`~furniture_dsm.law.compute_twists` for copies of the agent with their centres at
    ``points``, all at once (the law's vectorised call over agents)."""
    points = np.asarray(points, float)
    flat = points.reshape(-1, 2)
    n = len(flat)
    me = scene.snapshot.take(np.zeros(n, int) + scene.agent)
    pose = np.column_stack((flat, np.full(n, scene.snapshot.pose[scene.agent, 2])))
    copies = me.replace_state(pose=pose)
    visible = np.broadcast_to(scene.visible, (n, len(scene.visible)))
    cmd = compute_twists(copies, np.broadcast_to(scene.goal, (n, 3)), scene.snapshot, visible, scene.params,
                         scene.law, walls=scene.walls)
    return cmd.twist[:, :2].reshape(points.shape)


def compute_field(scene: FieldScene, kind: str = "point", extent=None, n: int = DEFAULT_GRID) -> FieldArrays:
    """Every array of the picture: the grid over ``extent`` (default :func:`default_extent`), each
    visible neighbour's Gamma on it, the ``kind`` field on it, and the agent's command."""
    if kind not in FIELDS:
        raise ValueError(f"unknown field {kind!r} (expected one of {', '.join(FIELDS)})")
    xs, ys, points = grid_points(default_extent(scene) if extent is None else extent, n)
    field = neighbour_field(scene, points)
    velocity = point_field(scene, points, field) if kind == "point" else agent_field(scene, points)
    return FieldArrays(kind, xs, ys, points, field.gamma, velocity, agent_command(scene),
                       walls_field(points, scene.walls).gamma)


# -- command line ---------------------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad usage as one line ``error: ...`` with status 2 (as furniture-eval)."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(2, f"error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="furniture-field", description=__doc__.splitlines()[0].replace("``", ""))
    p.add_argument("scenario", metavar="SCENARIO", help="scenario YAML file or name (ward, three_beds, ...)")
    p.add_argument("--agent", required=True, help="the controlled agent whose field is drawn")
    p.add_argument("--png", required=True, help="write the picture here (.png)")
    p.add_argument("--bag", help="a bag of a run of SCENARIO (rosbag2 directory or .mcap); needs --time")
    p.add_argument("--time", type=float, help="s: the instant of the bag (its last state at or before)")
    p.add_argument("--law", "--algorithm", dest="law", help="the law (default: the scenario's)")
    p.add_argument("--params", help="parameter YAML (default: the bag's /params, else config/params.yaml)")
    p.add_argument("--field", choices=FIELDS, default="point",
                   help="point: the modulated velocity of a point (default); agent: the whole agent's command")
    p.add_argument("--extent", type=float, nargs=4, metavar=("XMIN", "XMAX", "YMIN", "YMAX"),
                   help="m, map frame (default: the agent, its goal and its neighbours)")
    p.add_argument("--grid", type=int, default=DEFAULT_GRID,
                   help=f"grid points per axis, {MIN_GRID}..{MAX_GRID} (default {DEFAULT_GRID})")
    return p


def _check_options(args) -> None:
    """The options that need no file: raise :class:`ConfigError` naming the first bad one."""
    if args.time is not None and args.bag is None:
        raise ConfigError("--time", "", "needs --bag (without a bag the scene is the scenario's start)")
    if args.bag is not None and args.time is None:
        raise ConfigError("--bag", "", "needs --time T (s): the instant of the run to draw")
    if args.time is not None and not math.isfinite(args.time):
        raise ConfigError("--time", "", f"must be a finite number of seconds, got {args.time:g}")
    if not MIN_GRID <= args.grid <= MAX_GRID:
        raise ConfigError("--grid", "", f"must be in {MIN_GRID}..{MAX_GRID}, got {args.grid}")
    if args.extent is not None:
        x0, x1, y0, y1 = args.extent
        if not all(math.isfinite(v) for v in args.extent) or x0 >= x1 or y0 >= y1:
            raise ConfigError("--extent", "", f"must be finite with XMIN < XMAX and YMIN < YMAX, got "
                                              f"{' '.join(f'{v:g}' for v in args.extent)}")


def _bag_scene(args, scenario: Scenario, law: str, params: Params) -> FieldScene:
    """The scene of ``--bag`` at ``--time``: the run's own footprints, goals, params (its ``/params``
    unless ``--params`` is given; ``params`` otherwise) and, under a law with urgency, its published
    priorities."""
    from .replay import bag_messages, load_bag_trajectory, params_from_bag

    bag = Path(args.bag)
    traj, report = load_bag_trajectory(bag)
    if sorted(map(str, traj.names)) != sorted(scenario.names):
        raise ConfigError("--bag", "", f"{bag}: its bodies ({', '.join(map(str, traj.names))}) are not those of "
                                       f"{scenario.source} ({', '.join(scenario.names)})")
    if not report.finalized:
        print(f"furniture-field: {bag}: not finalized (the recorder was killed): read up to t = {traj.t[-1]:.2f} s",
              file=sys.stderr)
    if not args.params:
        try:
            params = params_from_bag(bag) or params
        except ConfigError:
            raise
        except Exception as exc:  # noqa: BLE001 - any decoding failure of the recorded /params
            raise ConfigError("--bag", "", f"{bag}: unreadable /params ({type(exc).__name__}); give --params") from None
    priority = None
    if law_of(law).urgency:  # the priorities published up to the row drawn (recorded on arrival: to a step)
        row_s = float(traj.t[row_at(traj.t, args.time)])
        priority = published_priorities(bag_messages(bag), [str(n) for n in traj.names], row_s, traj.priority)
    return scene_from_trajectory(traj, params, args.agent, args.time, law, priority, origin=bag.name)


def main(argv: Optional[Sequence[str]] = None) -> int:
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # --help (0), or bad usage (2, one line already printed)
        return int(exc.code or 0)
    return run_tool(_main, args)


def _main(args) -> int:
    _check_options(args)
    png = check_output_file(args.png, "--png", ".png")
    if args.bag is not None and not Path(args.bag).exists():
        raise ConfigError("--bag", "", f"{args.bag}: no such bag")
    params = load_params(args.params)
    scenario = load_scenario(resolve_scenario(args.scenario, "SCENARIO", ""), params.inputs)
    _agent_index(scenario.names, [a.controlled for a in scenario.agents], args.agent, scenario.source)
    law = check_law(args.law, "--law", "") if args.law else scenario.law
    if args.bag is None:
        scene = scene_at_start(scenario, params, args.agent, law)
    else:
        scene = _bag_scene(args, scenario, law, params)
    arrays = compute_field(scene, args.field, args.extent, args.grid)
    from .field_plot import draw_field

    with writing("--png", png):
        draw_field(scene, arrays, png, Path(args.scenario).name)
    v = arrays.command.twist[0]
    print(f"{png}: {scene.names[scene.agent]} at t = {scene.t_s:.2f} s ({scene.origin}), {scene.law}: "
          f"v = ({v[0]:.3f}, {v[1]:.3f}) m/s, omega = {v[2]:.3f} rad/s")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
