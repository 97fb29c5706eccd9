"""Scenario files: the agents of a run, their footprints, start and goal poses (a user interface).

Schema (YAML; optional fields with their defaults)::

    dt: 0.05                 # [s] integration step, in (0, 1]
    max_steps: 1000          # steps before the run stops unconverged, >= 1
    law: safe-hdsm     # hdsm | drag-hdsm | safe-hdsm
    agents:                  # at least one
      - name: bed1           # unique; letters, digits, '_' (used in ROS topic names)
        shape: rectangle     # rectangle | circle
        length: 2.0          # [m] rectangle, > 0 (along body x)
        width: 1.0           # [m] rectangle, > 0
        radius: 0.3          # [m] circle, > 0
        margin: 0.9          # [m] clearance others' control points keep from it, >= 0
        priority: 1.0        # > 0 (Eq 7)
        start: [x, y, yaw]   # [m, m, rad], map frame
        goal: [x, y, yaw]    # default: start (a passive agent holds its place and yields)
        controlled: true     # false: not commanded (static, or scripted with `path`)
        control_points: [[0.4, 0.0], [-0.4, 0.0]]  # [m] body frame; default rectangle +-0.2 length, circle centre
        path: [[x, y, t], ...]  # only with controlled: false; piecewise-linear scripted motion, t [s] increasing
    walls:                   # optional, static (issue 26); none: no walls
      - points: [[x, y], ...]  # [m] a polyline, map frame, >= 2 points; closed when the last equals the first
        thickness: 0.2       # [m] > 0
        margin: 0.9          # [m] >= 0: clearance agents' control points keep from the wall's surface

Every field is checked; a problem raises :class:`~furniture_dsm.errors.ConfigError` with the file,
the field (``agents[3].length``, ``walls[2].points[1]``) and the problem. Start footprints must not
overlap, nor goal footprints (true shapes, no margins; touching is allowed): a controlled agent's
goal footprint must not overlap another controlled agent's goal footprint, nor an uncontrolled body
where it rests (its start, or the end of its ``path``), since no law could bring it there. A start
may overlap another agent's goal (the agents sort it out on the way). Walls may touch and cross each
other; a controlled agent's footprint must keep at least a wall's margin from its surface at its
start and at its goal, and an uncontrolled body's footprint must not overlap a wall where it starts
or rests.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from .errors import ConfigError, read_yaml
from .law import LAWS, SHAPES, Shape, check_law, config_dir, shape_from_dict, shapes_distance
from .law.bodies import PRIORITY_SPEC
from .law.shapes import shape_class
from .law.shapes.base import MARGIN_SPEC
from .law.inputs import check_body, check_state
from .law.params import InputParams
from .law.laws import law_key
from .law.walls import WALL_FIELDS, Wall, footprint_wall_distance, wall_from_dict, wall_to_dict
from .spec import Spec, check, check_mapping

__all__ = ["AgentSpec", "Scenario", "Wall", "load_scenario", "scenario_from_dict", "scenario_to_dict", "NAME_PATTERN",
           "scenario_dirs", "scenario_names", "resolve_scenario", "default_scenario_path", "agent_node_parameters",
           "SCENARIO_FIELDS", "AGENT_FIELDS", "WALL_FIELDS", "MAX_DT"]

#: Agent names become ROS topic prefixes (``/<name>/odom``): ROS name rules.
NAME_PATTERN = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")

DEFAULT_DT = 0.05
#: Largest integration step (s). At the speed limit (1 m/s) a bed already moves 1 m per step, more
#: than its margin (0.9 m); a longer step carries it through margins, and through neighbours
#: between two checks of the run.
MAX_DT = 1.0
DEFAULT_MAX_STEPS = 1000
DEFAULT_LAW = "safe-hdsm"
#: How far (m) a footprint may fall short of a wall's margin in the scenario check: the rounding of the
#: distance (a bed whose side is exactly the margin from a wall computes 0.8999999999999999 m of 0.9 m).
WALL_TOLERANCE = 1e-9

#: The top-level fields of a scenario file.
SCENARIO_FIELDS = (
    Spec("dt", "float", DEFAULT_DT, "s", "integration step", gt=0.0, le=MAX_DT),
    Spec("max_steps", "int", DEFAULT_MAX_STEPS, "-", "steps before the run stops unconverged", ge=1),
    Spec("law", "str", DEFAULT_LAW, "-", "the control law: " + " | ".join(LAWS) + " (or recommended)"),
    Spec("agents", "floats", None, "-", "the agents (at least one)"),
    Spec("walls", "floats", None, "-", "static walls (polylines, WALL_FIELDS); default: none", optional=True),
)
#: The fields of an agent (besides its shape's dimensions, which its kind declares).
AGENT_FIELDS = (
    Spec("name", "str", None, "-", "unique; letters, digits, '_' (it prefixes the agent's ROS topics)"),
    Spec("shape", "str", None, "-", "footprint kind: " + " | ".join(SHAPES), choices=SHAPES),
    dataclasses.replace(MARGIN_SPEC, default=None),  # required here: a scene gives every body field
    PRIORITY_SPEC,
    Spec("start", "vector", None, "m, m, rad", "start pose [x, y, yaw], map frame", length=3),
    Spec("goal", "vector", None, "m, m, rad", "goal pose [x, y, yaw]; default: start (a passive agent)", length=3,
         optional=True),
    Spec("controlled", "bool", True, "-", "false: a static obstacle (or a scripted one, with path)"),
    Spec("control_points", "floats", None, "m", "[[x, y], ...] body frame; default: the shape's", optional=True),
    Spec("path", "floats", None, "m, m, s", "[[x, y, t], ...] scripted motion (controlled: false only)",
         optional=True),
)
_AGENT_SPECS = {s.name: s for s in AGENT_FIELDS}
_PATH_POINT = Spec("path", "vector", None, "m, m, s", "", length=3)


@dataclass(frozen=True)
class AgentSpec:
    """One agent of a scenario (see the module docstring for the schema)."""

    name: str
    footprint: Shape
    start: tuple
    goal: tuple
    priority: float = PRIORITY_SPEC.default
    controlled: bool = True
    path: Optional[tuple] = None

    @property
    def kind(self) -> str:
        return self.footprint.kind

    def scripted_pose(self, t: float) -> np.ndarray:
        """Pose [x, y, yaw] of a scripted agent at time ``t`` (s); the start pose without a path."""
        if self.path is None:
            return np.asarray(self.start, float)
        p = np.asarray(self.path, float)
        x = np.interp(t, p[:, 2], p[:, 0])
        y = np.interp(t, p[:, 2], p[:, 1])
        return np.array([x, y, self.start[2]])

    def scripted_velocity(self, t: float) -> np.ndarray:
        """Twist [vx, vy, 0] (map frame) of a scripted agent on the segment holding ``t``."""
        if self.path is None:
            return np.zeros(3)
        p = np.asarray(self.path, float)
        k = int(np.searchsorted(p[:, 2], t, side="right"))
        if k == 0 or k >= len(p):
            return np.zeros(3)
        dt = p[k, 2] - p[k - 1, 2]
        return np.array([(p[k, 0] - p[k - 1, 0]) / dt, (p[k, 1] - p[k - 1, 1]) / dt, 0.0])


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: time step, step budget, law, agents and the static ``walls``
    (a tuple of :class:`~furniture_dsm.law.walls.Wall`, empty without walls)."""

    agents: tuple
    dt: float = DEFAULT_DT
    max_steps: int = DEFAULT_MAX_STEPS
    law: str = DEFAULT_LAW
    source: str = "scenario"
    walls: tuple = ()

    @property
    def names(self) -> list[str]:
        return [a.name for a in self.agents]

    def agent(self, name: str) -> AgentSpec:
        for a in self.agents:
            if a.name == name:
                return a
        raise KeyError(name)


def _agent(data, index, source) -> AgentSpec:
    where = f"agents[{index}]"
    if not isinstance(data, Mapping):
        raise ConfigError(source, where, "must be a mapping")
    dims = {d.name for kind in SHAPES for d in shape_class(kind).DIMENSIONS}
    unknown = sorted(set(map(str, data)) - set(_AGENT_SPECS) - dims)
    if unknown:
        raise ConfigError(source, f"{where}.{unknown[0]}",
                          f"unknown field (expected one of {', '.join(list(_AGENT_SPECS) + sorted(dims))})")
    for required in ("name", "shape", "margin", "start"):
        if required not in data:
            raise ConfigError(source, f"{where}.{required}", "missing")
    name = check(_AGENT_SPECS["name"], data["name"], source, f"{where}.name")
    if not NAME_PATTERN.match(name):
        raise ConfigError(source, f"{where}.name", f"must match {NAME_PATTERN.pattern} (a ROS name), got {name!r}")
    footprint = shape_from_dict(data, source, where)
    common = {k: v for k, v in data.items() if k in _AGENT_SPECS and k not in ("name", "shape", "margin",
                                                                              "control_points", "path")}
    values = check_mapping([s for s in AGENT_FIELDS if s.name in ("priority", "start", "goal", "controlled")],
                           common, source, where)
    start = values["start"]
    goal = values["goal"] if values["goal"] is not None else start
    controlled = values["controlled"]
    path = None
    if data.get("path") is not None:
        if controlled:
            raise ConfigError(source, f"{where}.path", "only allowed with controlled: false")
        raw = data["path"]
        if not isinstance(raw, (list, tuple)) or len(raw) < 2:
            raise ConfigError(source, f"{where}.path", "must be a list of at least two [x, y, t]")
        path = tuple(check(_PATH_POINT, p, source, f"{where}.path[{i}]") for i, p in enumerate(raw))
        times = [p[2] for p in path]
        if times[0] < 0:
            raise ConfigError(source, f"{where}.path[0]", "t must be >= 0")
        for i in range(1, len(times)):
            if not times[i] > times[i - 1]:
                raise ConfigError(source, f"{where}.path[{i}]", "t must increase strictly")
        if math.hypot(path[0][0] - start[0], path[0][1] - start[1]) > 1e-9:
            raise ConfigError(source, f"{where}.path[0]", "must start at the agent's start [x, y]")
    return AgentSpec(name=name, footprint=footprint, start=start, goal=goal, priority=values["priority"],
                     controlled=controlled, path=path)


def scenario_from_dict(data: Any, source: str = "scenario", inputs: Optional[InputParams] = None) -> Scenario:
    """Validate a (YAML-loaded) mapping into a :class:`Scenario`; raise :class:`ConfigError`.

    Every agent is also held to the law's input bounds (``inputs``: the run's ``params.inputs``;
    default: the defaults), as its neighbours will hold its description and odometry
    (:mod:`furniture_dsm.law.inputs`): a ``priority: 1e-300`` is refused here, not a silent stop later."""
    if not isinstance(data, Mapping):
        raise ConfigError(source, "(top level)", "must be a mapping with an 'agents' list")
    top = check_mapping([s for s in SCENARIO_FIELDS if s.name not in ("agents", "walls")],
                        law_key({k: v for k, v in data.items() if k not in ("agents", "walls")}, source), source)
    law = check_law(top["law"], source, "law")
    agents_raw = data.get("agents")
    if not isinstance(agents_raw, (list, tuple)) or len(agents_raw) == 0:
        raise ConfigError(source, "agents", "must be a non-empty list")
    agents = tuple(_agent(a, i, source) for i, a in enumerate(agents_raw))
    seen: dict[str, int] = {}
    for i, a in enumerate(agents):
        if a.name in seen:
            raise ConfigError(source, f"agents[{i}].name", f"duplicate name {a.name!r} (also agents[{seen[a.name]}])")
        seen[a.name] = i
    bounds = InputParams() if inputs is None else inputs
    for i, a in enumerate(agents):
        check_body(a.footprint, a.priority, bounds, source, f"agents[{i}].")
        for field, pose in (("start", a.start), ("goal", a.goal), *((f"path[{k}]", (p[0], p[1], 0.0))
                                                                     for k, p in enumerate(a.path or ()))):
            check_state(pose, (0.0, 0.0, 0.0), bounds, source, f"agents[{i}].{field}.")
    _check_starts_apart(agents, source)
    _check_goals_apart(agents, source)
    walls = _walls(data.get("walls"), bounds, source)
    _check_clear_of_walls(agents, walls, source)
    return Scenario(agents=agents, dt=top["dt"], max_steps=top["max_steps"], law=law, source=source,
                    walls=walls)


def _walls(raw: Any, bounds: InputParams, source: str) -> tuple:
    """The ``walls`` list validated (absent or null: none); points within ``max_abs_position``, thickness
    and margin within ``max_size`` (the law's input bounds)."""
    if raw is None:
        return ()
    if not isinstance(raw, (list, tuple)):
        raise ConfigError(source, "walls", "must be a list of walls (points, thickness, margin)")
    walls = tuple(wall_from_dict(w, source, f"walls[{i}]") for i, w in enumerate(raw))
    for i, w in enumerate(walls):
        for k, (x, y) in enumerate(w.points):
            if max(abs(x), abs(y)) > bounds.max_abs_position:
                raise ConfigError(source, f"walls[{i}].points[{k}]", f"({x:g}, {y:g}) m is beyond "
                                  f"params.inputs.max_abs_position ({bounds.max_abs_position:g} m)")
        for field in ("thickness", "margin"):
            if getattr(w, field) > bounds.max_size:
                raise ConfigError(source, f"walls[{i}].{field}", f"{getattr(w, field):g} m is beyond "
                                  f"params.inputs.max_size ({bounds.max_size:g} m)")
    return walls


def _check_clear_of_walls(agents: Sequence[AgentSpec], walls: tuple, source: str) -> None:
    """A controlled agent's footprint keeps at least each wall's margin from its surface at its start and
    at its goal (no law brings it out of, or into, a wall's margin); an uncontrolled body's footprint does
    not overlap a wall where it starts or rests (the margin is what agents' control points keep: a table
    may stand against a wall). Touching a wall's margin is allowed."""
    if not walls:
        return
    for i, a in enumerate(agents):
        fp = a.footprint
        places = (("start", a.start), ("goal", a.goal)) if a.controlled else (("start", a.start),
                                                                               ("path", _resting_pose(a)))
        d = footprint_wall_distance(np.array([p for _, p in places], float), np.tile(fp.half_extents, (2, 1)),
                                    np.full(2, fp.body_rounding), walls)
        for (field, _), row in zip(places, d):
            for w, wall in enumerate(walls):
                need = wall.margin if a.controlled else 0.0
                if row[w] < need - WALL_TOLERANCE:
                    where = "overlaps" if row[w] < 0.0 else f"is {row[w]:.3g} m from"
                    rule = f", less than its margin {wall.margin:g} m" if a.controlled and row[w] >= 0.0 else ""
                    at = {"start": "at its start", "goal": "at its goal", "path": "at the end of its path"}[field]
                    raise ConfigError(source, f"agents[{i}].{field}",
                                      f"footprint of {a.name} {at} {where} walls[{w}]{rule}")


def _overlapping_pairs(footprints: Sequence[Shape], poses: np.ndarray, pairs: tuple) -> np.ndarray:
    """Indices into ``pairs`` (two index arrays) of the pairs whose true footprints at ``poses`` overlap
    (signed distance < 0: touching is not an overlap), in pair order."""
    i, j = pairs
    if len(i) == 0:
        return np.zeros(0, int)
    d = shapes_distance([footprints[k] for k in i], poses[i], [footprints[k] for k in j], poses[j])
    return np.flatnonzero(d < 0.0)


def _check_starts_apart(agents: Sequence[AgentSpec], source: str) -> None:
    n = len(agents)
    if n < 2:
        return
    i, j = np.triu_indices(n, 1)
    pose = np.array([a.start for a in agents], float)
    bad = _overlapping_pairs([a.footprint for a in agents], pose, (i, j))
    if bad.size:
        a, b = int(i[bad[0]]), int(j[bad[0]])
        raise ConfigError(source, f"agents[{b}].start", f"footprint overlaps agents[{a}] ({agents[a].name})")


def _resting_pose(agent: AgentSpec) -> tuple:
    """Where ``agent`` is meant to end: a controlled agent at its goal, an uncontrolled one at its start
    or, when scripted, at the end of its path (heading unchanged)."""
    if agent.controlled:
        return agent.goal
    if agent.path is not None:
        return (agent.path[-1][0], agent.path[-1][1], agent.start[2])
    return agent.start


def _check_goals_apart(agents: Sequence[AgentSpec], source: str) -> None:
    """No controlled agent's goal footprint overlaps another's, nor an uncontrolled body where it rests.

    Two uncontrolled bodies are not compared (their starts are; their paths are theirs)."""
    n = len(agents)
    if n < 2:
        return
    i, j = np.triu_indices(n, 1)
    controlled = np.array([a.controlled for a in agents], bool)
    keep = controlled[i] | controlled[j]
    i, j = i[keep], j[keep]
    pose = np.array([_resting_pose(a) for a in agents], float)
    bad = _overlapping_pairs([a.footprint for a in agents], pose, (i, j))
    if not bad.size:
        return
    a, b = int(i[bad[0]]), int(j[bad[0]])
    if not agents[b].controlled:  # name the goal to change: the controlled agent's
        a, b = b, a
    other = agents[a]
    if other.controlled:
        where = "at its goal"
    elif other.path is not None:
        where = "at the end of its path"
    else:
        where = "(uncontrolled, it stays at its start)"
    raise ConfigError(source, f"agents[{b}].goal",
                      f"footprint of {agents[b].name} at its goal overlaps agents[{a}] ({other.name}) {where}")


def load_scenario(path, inputs: Optional[InputParams] = None) -> Scenario:
    """Load and validate a scenario YAML file (errors name the file as given); ``inputs``: as
    :func:`scenario_from_dict`."""
    data = read_yaml(path, str(path))
    return scenario_from_dict(data, str(path), inputs)


def scenario_to_dict(scenario: Scenario) -> dict:
    """The YAML-ready mapping of a scenario (round-trips through :func:`scenario_from_dict`)."""
    agents = []
    for a in scenario.agents:
        d: dict[str, Any] = {"name": a.name, **a.footprint.to_dict()}
        d.update(priority=a.priority, start=list(a.start), goal=list(a.goal), controlled=a.controlled)
        if a.path is not None:
            d["path"] = [list(p) for p in a.path]
        agents.append(d)
    out = {"dt": scenario.dt, "max_steps": scenario.max_steps, "law": scenario.law, "agents": agents}
    if scenario.walls:
        out["walls"] = [wall_to_dict(w) for w in scenario.walls]
    return out


def scenario_dirs() -> list[Path]:
    """Where scenario names are looked up, in order: the repository's (or ``$FURNITURE_DSM_CONFIG_DIR``'s)
    ``scenarios/``, then ``share/furniture_sim/config/scenarios`` of an installed furniture_sim."""
    dirs = [config_dir() / "scenarios"]
    try:
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory("furniture_sim")) / "config" / "scenarios")
    except (ImportError, LookupError, ValueError, OSError):  # not installed, or no AMENT_PREFIX_PATH
        pass
    return dirs


def scenario_names() -> list[str]:
    """Every scenario name that :func:`resolve_scenario` finds, sorted."""
    return sorted({p.stem for d in scenario_dirs() if d.is_dir() for p in d.glob("*.yaml")})


def resolve_scenario(value: str, source: str = "parameter", field: str = "scenario") -> Path:
    """The scenario file of ``value``: a path to a file, or a name (``ward``, ``ward.yaml``) looked up
    in :func:`scenario_dirs`.

    Raises
    ------
    ConfigError
        ``source: field: ...`` when ``value`` is neither an existing file nor a known name. A path
        (with a ``/``) that does not exist is left to the scenario loader, which says so.
    """
    path = Path(value).expanduser()
    if path.is_file() or "/" in value:
        return path
    stem = path.stem if path.suffix in (".yaml", ".yml") else value
    for d in scenario_dirs():
        candidate = d / f"{stem}.yaml"
        if candidate.is_file():
            return candidate
    raise ConfigError(source, field, f"{value!r}: no such file, and no scenario of that name (known: "
                      f"{', '.join(scenario_names()) or 'none'}; in {', '.join(map(str, scenario_dirs()))})")


def default_scenario_path() -> Path:
    """The ``ward`` scenario if there is one, else ``three_beds``."""
    try:
        return resolve_scenario("ward")
    except ConfigError:
        return resolve_scenario("three_beds")


def agent_node_parameters(scenario: Scenario, name: str, source: str = "scenario") -> dict:
    """The agent node parameters of the controlled agent ``name`` of ``scenario``: its body (shape,
    dimensions, margin, control points), priority, goal, the scenario's law and its rate (1/dt),
    as the agent takes them (``agent_node -p scenario:=...``; ``run_scenario.sh``'s parameters file).

    Raises
    ------
    ConfigError
        ``source: name: ...`` when the scenario has no controlled agent of that name. (The walls are not
        parameters: the agents take them from the simulator's ``/ward/walls``.)
    """
    agent = next((a for a in scenario.agents if a.name == name), None)
    if agent is None or not agent.controlled:
        known = ", ".join(a.name for a in scenario.agents if a.controlled) or "none"
        raise ConfigError(source, "name", f"{name!r} is not a controlled agent of the scenario (its agents: {known})")
    d = agent.footprint.to_dict()
    return {**{k: v for k, v in d.items() if k != "control_points"}, "priority": float(agent.priority),
            "control_points": [float(v) for xy in agent.footprint.control_points for v in xy],
            "goal": [float(v) for v in agent.goal], "law": scenario.law, "rate": 1.0 / scenario.dt}
