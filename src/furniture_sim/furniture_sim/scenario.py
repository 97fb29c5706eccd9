"""Scenario files: the agents of a run, their footprints, start and goal poses (a user interface).

Schema (YAML; optional fields with their defaults)::

    dt: 0.05                 # [s] integration step, > 0
    max_steps: 1000          # steps before the run stops unconverged, >= 1
    algorithm: safe-hdsm     # hdsm | drag-hdsm | safe-hdsm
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

Every field is checked; a problem raises :class:`~furniture_dsm.errors.ConfigError` with the file,
the field (``agents[3].length``) and the problem. Start footprints must not overlap.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from furniture_dsm.errors import ConfigError, read_yaml
from furniture_dsm.geometry import SHAPES, Footprint, footprint_distance
from furniture_dsm.params import ALGORITHMS, check_algorithm

__all__ = ["AgentSpec", "Scenario", "load_scenario", "scenario_from_dict", "scenario_to_dict", "NAME_PATTERN"]

#: Agent names become ROS topic prefixes (``/<name>/odom``): ROS name rules.
NAME_PATTERN = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")

_TOP_FIELDS = ("dt", "max_steps", "algorithm", "agents")
_AGENT_FIELDS = ("name", "shape", "length", "width", "radius", "margin", "priority", "start", "goal",
                 "controlled", "control_points", "path")
DEFAULT_DT = 0.05
DEFAULT_MAX_STEPS = 1000
DEFAULT_ALGORITHM = "safe-hdsm"


@dataclass(frozen=True)
class AgentSpec:
    """One agent of a scenario (see the module docstring for the schema)."""

    name: str
    footprint: Footprint
    start: tuple
    goal: tuple
    priority: float = 1.0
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
    """A validated scenario: time step, step budget, algorithm and agents."""

    agents: tuple
    dt: float = DEFAULT_DT
    max_steps: int = DEFAULT_MAX_STEPS
    algorithm: str = DEFAULT_ALGORITHM
    source: str = "scenario"

    @property
    def names(self) -> list[str]:
        return [a.name for a in self.agents]

    def agent(self, name: str) -> AgentSpec:
        for a in self.agents:
            if a.name == name:
                return a
        raise KeyError(name)


def _num(value, source, path, *, gt=None, ge=None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(source, path, f"must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(source, path, f"must be finite, got {value!r}")
    if gt is not None and not v > gt:
        raise ConfigError(source, path, f"must be > {gt:g}")
    if ge is not None and not v >= ge:
        raise ConfigError(source, path, f"must be >= {ge:g}")
    return v


def _vector(value, n, source, path) -> tuple:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ConfigError(source, path, f"must be a list of {n} numbers, got {value!r}")
    return tuple(_num(v, source, f"{path}[{i}]") for i, v in enumerate(value))


def _agent(data, index, source) -> AgentSpec:
    where = f"agents[{index}]"
    if not isinstance(data, Mapping):
        raise ConfigError(source, where, "must be a mapping")
    unknown = sorted(set(map(str, data)) - set(_AGENT_FIELDS))
    if unknown:
        raise ConfigError(source, f"{where}.{unknown[0]}", f"unknown field (expected one of {', '.join(_AGENT_FIELDS)})")
    for required in ("name", "shape", "margin", "start"):
        if required not in data:
            raise ConfigError(source, f"{where}.{required}", "missing")
    name = data["name"]
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        raise ConfigError(source, f"{where}.name", f"must match {NAME_PATTERN.pattern} (a ROS name), got {name!r}")
    shape = data["shape"]
    if shape not in SHAPES:
        raise ConfigError(source, f"{where}.shape", f"unknown shape {shape!r} (expected one of {', '.join(SHAPES)})")
    margin = _num(data["margin"], source, f"{where}.margin", ge=0.0)
    if shape == "rectangle":
        for f in ("length", "width"):
            if f not in data:
                raise ConfigError(source, f"{where}.{f}", "missing (a rectangle needs length and width)")
        if "radius" in data:
            raise ConfigError(source, f"{where}.radius", "not allowed for a rectangle")
        length = _num(data["length"], source, f"{where}.length", gt=0.0)
        width = _num(data["width"], source, f"{where}.width", gt=0.0)
    else:
        if "radius" not in data:
            raise ConfigError(source, f"{where}.radius", "missing (a circle needs a radius)")
        for f in ("length", "width"):
            if f in data:
                raise ConfigError(source, f"{where}.{f}", "not allowed for a circle (give radius)")
        length = width = 2.0 * _num(data["radius"], source, f"{where}.radius", gt=0.0)
    cps = ()
    if "control_points" in data:
        raw = data["control_points"]
        if not isinstance(raw, (list, tuple)) or len(raw) == 0:
            raise ConfigError(source, f"{where}.control_points", "must be a non-empty list of [x, y]")
        cps = tuple(_vector(p, 2, source, f"{where}.control_points[{i}]") for i, p in enumerate(raw))
    footprint = Footprint(shape, length, width, margin, cps)
    start = _vector(data["start"], 3, source, f"{where}.start")
    goal = _vector(data["goal"], 3, source, f"{where}.goal") if "goal" in data else start
    priority = _num(data.get("priority", 1.0), source, f"{where}.priority", gt=0.0)
    controlled = data.get("controlled", True)
    if not isinstance(controlled, bool):
        raise ConfigError(source, f"{where}.controlled", f"must be true or false, got {controlled!r}")
    path = None
    if "path" in data:
        if controlled:
            raise ConfigError(source, f"{where}.path", "only allowed with controlled: false")
        raw = data["path"]
        if not isinstance(raw, (list, tuple)) or len(raw) < 2:
            raise ConfigError(source, f"{where}.path", "must be a list of at least two [x, y, t]")
        path = tuple(_vector(p, 3, source, f"{where}.path[{i}]") for i, p in enumerate(raw))
        times = [p[2] for p in path]
        if times[0] < 0:
            raise ConfigError(source, f"{where}.path[0]", "t must be >= 0")
        for i in range(1, len(times)):
            if not times[i] > times[i - 1]:
                raise ConfigError(source, f"{where}.path[{i}]", "t must increase strictly")
        if math.hypot(path[0][0] - start[0], path[0][1] - start[1]) > 1e-9:
            raise ConfigError(source, f"{where}.path[0]", "must start at the agent's start [x, y]")
    return AgentSpec(name=name, footprint=footprint, start=start, goal=goal, priority=priority,
                     controlled=controlled, path=path)


def scenario_from_dict(data: Any, source: str = "scenario") -> Scenario:
    """Validate a (YAML-loaded) mapping into a :class:`Scenario`; raise :class:`ConfigError`."""
    if not isinstance(data, Mapping):
        raise ConfigError(source, "(top level)", "must be a mapping with an 'agents' list")
    unknown = sorted(set(map(str, data)) - set(_TOP_FIELDS))
    if unknown:
        raise ConfigError(source, unknown[0], f"unknown field (expected one of {', '.join(_TOP_FIELDS)})")
    dt = _num(data.get("dt", DEFAULT_DT), source, "dt", gt=0.0)
    raw_steps = data.get("max_steps", DEFAULT_MAX_STEPS)
    max_steps = _num(raw_steps, source, "max_steps", ge=1)
    if not float(max_steps).is_integer():
        raise ConfigError(source, "max_steps", f"must be an integer, got {raw_steps!r}")
    algorithm = check_algorithm(data.get("algorithm", DEFAULT_ALGORITHM), source, "algorithm")
    agents_raw = data.get("agents")
    if not isinstance(agents_raw, (list, tuple)) or len(agents_raw) == 0:
        raise ConfigError(source, "agents", "must be a non-empty list")
    agents = tuple(_agent(a, i, source) for i, a in enumerate(agents_raw))
    seen: dict[str, int] = {}
    for i, a in enumerate(agents):
        if a.name in seen:
            raise ConfigError(source, f"agents[{i}].name", f"duplicate name {a.name!r} (also agents[{seen[a.name]}])")
        seen[a.name] = i
    _check_no_overlap(agents, source)
    return Scenario(agents=agents, dt=dt, max_steps=int(max_steps), algorithm=algorithm, source=source)


def _check_no_overlap(agents: Sequence[AgentSpec], source: str) -> None:
    n = len(agents)
    if n < 2:
        return
    i, j = np.triu_indices(n, 1)
    fp = [a.footprint for a in agents]
    pose = np.array([a.start for a in agents], float)
    he = np.array([f.half_extents for f in fp])
    rr = np.array([f.body_rounding for f in fp])
    d = footprint_distance(pose[i], he[i], rr[i], pose[j], he[j], rr[j])
    bad = np.flatnonzero(d < 0.0)
    if bad.size:
        a, b = int(i[bad[0]]), int(j[bad[0]])
        raise ConfigError(source, f"agents[{b}].start", f"footprint overlaps agents[{a}] ({agents[a].name})")


def load_scenario(path) -> Scenario:
    """Load and validate a scenario YAML file (errors name the file as given)."""
    data = read_yaml(path, str(path))
    return scenario_from_dict(data, str(path))


def scenario_to_dict(scenario: Scenario) -> dict:
    """The YAML-ready mapping of a scenario (round-trips through :func:`scenario_from_dict`)."""
    agents = []
    for a in scenario.agents:
        f = a.footprint
        d: dict[str, Any] = {"name": a.name, "shape": f.kind}
        if f.kind == "rectangle":
            d.update(length=f.length, width=f.width)
        else:
            d.update(radius=f.radius)
        d.update(margin=f.margin, priority=a.priority, start=list(a.start), goal=list(a.goal),
                 controlled=a.controlled, control_points=[list(p) for p in f.control_points])
        if a.path is not None:
            d["path"] = [list(p) for p in a.path]
        agents.append(d)
    return {"dt": scenario.dt, "max_steps": scenario.max_steps, "algorithm": scenario.algorithm, "agents": agents}
