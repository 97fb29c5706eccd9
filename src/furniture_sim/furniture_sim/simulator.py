"""In-process kinematic simulator (no ROS): every agent decides from one frozen snapshot, then all move.

Like RVO2's step, a step has two phases: (1) every controlled agent computes its command from
the same snapshot of the swarm, seeing only its neighbours' pose, velocity, footprint and
priority (decentralised: no agent reads another's goal); (2) every body is integrated with
explicit Euler at ``dt``, holonomically. The result does not depend on agent order. The ROS
simulator node calls the same :func:`integrate`, the agent node the same
:func:`furniture_dsm.law.compute_twists`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Callable, Optional, Protocol, Sequence

import numpy as np

from furniture_dsm.law import (Bodies, Command, Params, Shape, advance_poses, compute_twists,
                               shape_from_dict)
from furniture_dsm.law import law_of
from furniture_dsm.law.arrival import arrived
from furniture_dsm.law.urgency import effective_priority, initial_progress, observe, restart, urgency_level
from furniture_dsm.law.controller import warm_up as warm_law
from furniture_dsm.law.perception import bounding_radius
from furniture_dsm.law.walls import pack_walls, wall_from_dict, wall_to_dict
from furniture_dsm.errors import ConfigError

from .outputs import atomic_output
from furniture_dsm.scenario import Scenario

__all__ = [
    "Trajectory",
    "SimResult",
    "Simulation",
    "StepCommands",
    "Stepper",
    "run",
    "integrate",
    "converged_mask",
    "simulate",
    "scenario_bodies",
]


def integrate(pose, twist, dt: float):
    """Explicit Euler, holonomic: pose (N, 3) + twist (N, 3, map frame) * dt; yaw wrapped to (-pi, pi]
    (:func:`furniture_dsm.law.advance_poses`, with which agents also predict)."""
    return advance_poses(pose, twist, float(dt))


def converged_mask(pose, goal, symmetric, params: Params):
    """(N,) bool: which bodies have arrived (:func:`furniture_dsm.law.arrival.arrived`: centre within
    ``position_tolerance`` and heading within ``yaw_tolerance`` of the goal; ``symmetric`` (N,) marks
    pi-symmetric rectangles, goal yaw or goal yaw + pi both count)."""
    return np.asarray(arrived(pose, goal, symmetric, params.convergence), bool)


def warm_up(params: Params) -> None:
    """Load every compiled kernel a step uses (the law's, the convergence test's, the integration's) now:
    loaded on the first tick of a run instead, they took 0.75 s (measured), longer than an agent's
    odometry timeout (0.5 s), and every agent stopped right after the start."""
    warm_law()
    converged_mask(np.zeros((2, 3)), np.ones((2, 3)), np.array([True, False]), params)
    integrate(np.zeros((2, 3)), np.ones((2, 3)), 0.05)


def scenario_bodies(scenario: Scenario, params: Params) -> Bodies:
    """The scenario's agents as :class:`Bodies` at their start poses, at rest."""
    return Bodies.from_shapes(
        [a.footprint for a in scenario.agents],
        [a.start for a in scenario.agents],
        priority=[a.priority for a in scenario.agents],
        symmetric_rectangles=params.convergence.symmetric_rectangle_heading,
    )


@dataclass(frozen=True)
class Trajectory:
    """Every step of a run; the ``.npz`` trajectory format.

    Row k is the state at ``t[k]`` and the command computed from it (applied over the next dt).

    Attributes
    ----------
    t : (T,) s. pose : (T, N, 3) [x, y, yaw] (m, m, rad), map frame. twist : (T, N, 3)
    [vx, vy, omega] map frame (m/s, rad/s). goal : (N, 3). names : (N,) str. shapes : (N,) str, each
    footprint's dict form as JSON (:meth:`~furniture_dsm.law.Shape.to_dict`: kind, dimensions, margin,
    control points). priority : (N,). controlled : (N,) bool. walls : the scene's static walls
    (:class:`~furniture_dsm.law.walls.Wall`, a tuple; empty without), in the ``.npz`` as ``walls``, a JSON
    list, only when there are some (a file without the key has none).
    """

    t: np.ndarray
    pose: np.ndarray
    twist: np.ndarray
    goal: np.ndarray
    names: np.ndarray
    shapes: np.ndarray
    priority: np.ndarray
    controlled: np.ndarray
    walls: tuple = ()

    FIELDS = ("t", "pose", "twist", "goal", "names", "shapes", "priority", "controlled")

    @property
    def n_agents(self) -> int:
        return int(self.pose.shape[1])

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else 0.0

    @cached_property
    def footprints(self) -> list[Shape]:
        """The agents' footprints (from ``shapes``, through the shape registry)."""
        return [shape_from_dict(json.loads(str(s)), "trajectory", f"shapes[{i}]") for i, s in enumerate(self.shapes)]

    @property
    def kind(self) -> np.ndarray:
        """(N,) each footprint's kind (for display)."""
        return np.array([f.kind for f in self.footprints])

    @property
    def margin(self) -> np.ndarray:
        """(N,) m."""
        return np.array([f.margin for f in self.footprints], float)

    def bodies(self, params: Optional[Params] = None, step: int = 0) -> Bodies:
        """The agents as :class:`Bodies` at row ``step`` (pose and twist of that row)."""
        sym = True if params is None else params.convergence.symmetric_rectangle_heading
        return Bodies.from_shapes(self.footprints, self.pose[step], self.twist[step], self.priority, sym)

    def save(self, path) -> Path:
        """Write the ``.npz`` atomically (a temporary file renamed into place: never half-written,
        and the temporary file removed if the write fails: :func:`furniture_sim.outputs.atomic_output`)."""
        path = Path(path)
        arrays = {k: getattr(self, k) for k in self.FIELDS}
        if self.walls:
            arrays["walls"] = np.array(json.dumps([wall_to_dict(w) for w in self.walls]))
        with atomic_output(path) as tmp, open(tmp, "wb") as f:  # a file: numpy appends no ".npz" to its name
            np.savez_compressed(f, **arrays)
        return path

    @classmethod
    def load(cls, path) -> "Trajectory":
        """Read a trajectory ``.npz``; raises ``ValueError`` naming a missing field."""
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in cls.FIELDS if k not in data]
            if missing:
                raise ValueError(f"{path}: {missing[0]}: missing from trajectory file")
            walls = ()
            if "walls" in data:
                walls = tuple(wall_from_dict(w, str(path), f"walls[{i}]")
                              for i, w in enumerate(json.loads(str(data["walls"]))))
            return cls(**{k: data[k] for k in cls.FIELDS}, walls=walls)

    @classmethod
    def from_footprints(cls, footprints, names, goal, priority, controlled, t, pose, twist,
                        walls=()) -> "Trajectory":
        """A trajectory of agents given by their footprints (Shapes) and recorded arrays (``walls``: the
        scene's Wall objects)."""
        return cls(
            t=np.asarray(t, float),
            pose=np.asarray(pose, float),
            twist=np.asarray(twist, float),
            goal=np.asarray(goal, float).reshape(-1, 3),
            names=np.array(list(names)),
            shapes=np.array([json.dumps(f.to_dict(), sort_keys=True) for f in footprints]),
            priority=np.asarray(priority, float),
            controlled=np.asarray(controlled, bool),
            walls=tuple(walls),
        )

    @classmethod
    def from_arrays(cls, scenario: Scenario, t, pose, twist) -> "Trajectory":
        """A trajectory of ``scenario``'s agents (and walls) from recorded arrays."""
        agents = scenario.agents
        return cls.from_footprints([a.footprint for a in agents], [a.name for a in agents], [a.goal for a in agents],
                                   [a.priority for a in agents], [a.controlled for a in agents], t, pose, twist,
                                   walls=scenario.walls)


@dataclass(frozen=True)
class SimResult:
    """Outcome of :func:`simulate`.

    ``steps`` integration steps were taken; ``converged`` is True when every controlled agent
    reached its goal; ``stopped_by`` names why the run ended (``converged``, ``max_steps``,
    ``collision`` or ``standstill``); ``emergency_stops`` counts agent-steps with the stop active;
    ``first_virtual_collision_step`` is the first step at which an agent's control point was inside
    another agent's margin or a wall's (``Command.min_gamma < 1``), None if never.
    """

    trajectory: Trajectory
    steps: int
    converged: bool
    stopped_by: str
    emergency_stops: int
    first_virtual_collision_step: Optional[int]


@dataclass(frozen=True)
class StepCommands:
    """Phase 1 of one step, as the run loop (:func:`run`) needs it.

    Attributes
    ----------
    twist : (N, 3) the twist of every body over the coming step (map frame: m/s, m/s, rad/s), scripted and
        static bodies included.
    emergency_stops : how many agents had the safety module's emergency stop on at this state.
    virtual_collision : a control point is inside another body's margin at this state.
    """

    twist: np.ndarray
    emergency_stops: int
    virtual_collision: bool


class Stepper(Protocol):
    """What :func:`run` steps: the DSM laws' :class:`Simulation` and ORCA's
    (:class:`furniture_sim.evaluation.orca.OrcaSimulation`)."""

    t: float
    pose: np.ndarray

    def step_commands(self) -> StepCommands: ...

    def converged(self) -> bool: ...

    def at_fixed_point(self, twist) -> bool: ...

    def advance(self, twist) -> None: ...


class Simulation:
    """The state of a running scenario and its two-phase :meth:`step`.

    Parameters
    ----------
    scenario : Scenario (its ``walls`` are packed once and given to the law every step). params : Params.
    law : overrides ``scenario.law``.
    laws : (N,) a law's name per body (uncontrolled bodies' entries unused), for :meth:`step_commands`
        (:meth:`commands_by_law`); default: every agent on ``law``.
    """

    def __init__(self, scenario: Scenario, params: Params, law: Optional[str] = None,
                 laws: Optional[Sequence[str]] = None):
        self.scenario = scenario
        self.params = params
        #: the law's name (``scenario.law`` unless overridden); :attr:`law` is its :class:`Law`.
        self.law_name = law or scenario.law
        self.laws = None if laws is None else list(laws)
        self.law = law_of(self.law_name)
        self.bodies = scenario_bodies(scenario, params)
        self.goals = np.array([a.goal for a in scenario.agents], float)
        self.walls = pack_walls(scenario.walls)
        self.controlled = np.array([a.controlled for a in scenario.agents], bool)
        self.scripted = [i for i, a in enumerate(scenario.agents) if not a.controlled and a.path is not None]
        #: s, when the last scripted path ends (0 without scripts).
        self.scripted_end = max((a.path[-1][2] for a in scenario.agents if a.path), default=0.0)
        self._ctrl_idx = np.flatnonzero(self.controlled)
        n = len(scenario.agents)
        # decentralised: agent i sees every other agent as an obstacle, never itself
        self._visible = ~np.eye(n, dtype=bool)[self._ctrl_idx]
        self._check_range(params.perception.range_m)
        self.t = 0.0
        self.pose = self.bodies.pose.copy()
        self.twist = np.zeros((n, 3))
        # yield-hdsm: each agent's progress decides the priority it publishes (furniture_dsm.urgency)
        self.base_priority = self.bodies.priority.copy()
        self.progress = initial_progress(n) if self.law.urgency else None
        self._apply_scripts()

    def _check_range(self, range_m: float) -> None:
        """A sensing range (``perception.range_m``, law.perception) must reach every neighbour that can touch:
        at least the centre distance at which the scene's two largest footprints can touch; a shorter one would
        leave out a neighbour in contact."""
        if range_m <= 0.0 or len(self.bodies) < 2:
            return
        b = self.bodies
        touch = float(np.sort(bounding_radius(b.shape_params))[-2:].sum())
        if range_m < touch:
            raise ConfigError("params", "perception.range_m",
                              f"{range_m:g} m is shorter than {touch:.2f} m, the centre distance at which two of this "
                              "scene's footprints can touch: a neighbour in contact would be left out")

    def _apply_scripts(self):
        for i in self.scripted:
            a = self.scenario.agents[i]
            self.pose[i] = a.scripted_pose(self.t)
            self.twist[i] = a.scripted_velocity(self.t)

    @property
    def priority(self) -> np.ndarray:
        """(N,) the priorities the agents publish now (the base ones, except for urgent yield-hdsm agents)."""
        if self.progress is None:
            return self.base_priority
        return effective_priority(self.base_priority, self.progress, self.params.urgency)

    def snapshot(self) -> Bodies:
        """The frozen snapshot every agent decides from: poses, last twists, published priorities."""
        snapshot = self.bodies.replace_state(pose=self.pose, twist=self.twist)
        if self.progress is not None:
            snapshot = snapshot.replace(priority=self.priority)
        return snapshot

    def commands(self) -> Command:
        """Phase 1: every controlled agent's command from the current snapshot (pose + last twists)."""
        snapshot = self.snapshot()
        agents = snapshot if len(self._ctrl_idx) == len(self.pose) else snapshot.take(self._ctrl_idx)
        return compute_twists(agents, self.goals[self._ctrl_idx], snapshot, self._visible, self.params, self.law,
                              walls=self.walls)

    def step_commands(self) -> StepCommands:
        """Phase 1 for :func:`run`: :meth:`commands` (or, given ``laws``, :meth:`commands_by_law`) with every
        body's twist (:meth:`full_twist`)."""
        cmd = self.commands() if self.laws is None else self.commands_by_law(self.laws)
        return StepCommands(self.full_twist(cmd), int(cmd.emergency_stop.sum()), bool(np.any(cmd.min_gamma < 1.0)))

    def commands_by_law(self, laws) -> Command:
        """Phase 1 with a law per body (``laws``: (N,) names; uncontrolled bodies' entries unused)."""
        snapshot = self.snapshot()
        ctrl = self._ctrl_idx
        per = [laws[i] for i in ctrl]
        n = len(ctrl)
        out = Command.neutral(np.zeros((n, 3)))
        for name in sorted(set(per)):
            rows = np.array([k for k, law in enumerate(per) if law == name])
            cmd = compute_twists(snapshot.take(ctrl[rows]), self.goals[ctrl[rows]], snapshot, self._visible[rows],
                                 self.params, name, walls=self.walls)
            for field in ("twist", "emergency_stop", "safety_active", "min_gamma", "bad_input"):
                getattr(out, field)[rows] = getattr(cmd, field)
        return out

    def full_twist(self, command: Command) -> np.ndarray:
        """(N, 3) twists of all bodies: the commands, scripted velocities, zero for static bodies."""
        twist = np.zeros_like(self.twist)
        twist[self._ctrl_idx] = command.twist
        for i in self.scripted:
            twist[i] = self.scenario.agents[i].scripted_velocity(self.t)
        return twist

    def advance(self, twist) -> None:
        """Phase 2: integrate every body at once over dt.

        Under yield-hdsm each agent first records its progress at the state the commands were
        computed from: the priority used at step k reflects the distances of steps 0..k-1.
        """
        if self.progress is not None:
            conv = converged_mask(self.pose, self.goals, self.bodies.symmetric, self.params) | ~self.controlled
            self.progress = observe(self.progress, self.pose, self.goals, conv, self.scenario.dt, self.params.urgency)
        self.pose = integrate(self.pose, twist, self.scenario.dt)
        self.twist = np.asarray(twist, float).copy()
        self.t += self.scenario.dt
        self._apply_scripts()

    def set_goal(self, i: int, goal) -> None:
        """A new goal for body ``i``; under a law with urgency its progress starts over, as the agent's
        does (:class:`furniture_dsm.agent.progress.UrgencyTracker`)."""
        self.goals[i] = np.asarray(goal, float)
        if self.progress is not None:
            self.progress = restart(self.progress, i)

    def at_fixed_point(self, twist) -> bool:
        """The state can never change again: every body at rest under ``twist`` (exactly), no script
        still running, and (laws with urgency) no published priority still rising, i.e. every agent
        at its goal or already at its highest urgency. Then the outcome of the run is final."""
        if np.any(twist) or self.t < self.scripted_end:
            return False
        if self.progress is None:
            return True
        conv = converged_mask(self.pose, self.goals, self.bodies.symmetric, self.params) | ~self.controlled
        level = urgency_level(self.progress, self.params.urgency)
        return bool(np.all(conv | (level >= 1.0)))

    def converged(self) -> bool:
        """Every controlled agent is at its goal (with none, once the scripts have ended)."""
        c = self._ctrl_idx
        if c.size == 0:
            return self.t >= self.scripted_end
        return bool(np.all(converged_mask(self.pose[c], self.goals[c], self.bodies.symmetric[c], self.params)))


def simulate(
    scenario: Scenario,
    params: Params,
    law: Optional[str] = None,
    *,
    max_steps: Optional[int] = None,
    stop_on_collision: bool = False,
    stop_when_still: bool = True,
    progress: Optional[Callable[[int, int], None]] = None,
) -> SimResult:
    """Run a scenario under a DSM law to convergence or ``max_steps`` and record every step
    (:func:`run` of a :class:`Simulation`; the keywords are :func:`run`'s)."""
    return run(Simulation(scenario, params, law), scenario, max_steps=max_steps,
               stop_on_collision=stop_on_collision, stop_when_still=stop_when_still, progress=progress)


def run(
    sim: Stepper,
    scenario: Scenario,
    *,
    max_steps: Optional[int] = None,
    stop_on_collision: bool = False,
    stop_when_still: bool = True,
    progress: Optional[Callable[[int, int], None]] = None,
) -> SimResult:
    """Step ``sim`` (phase 1 for every body, then phase 2) until a stop rule holds; record every step.

    The one stepping loop of the in-process runs: the DSM laws (:func:`simulate`) and ORCA
    (:func:`furniture_sim.evaluation.orca.simulate_orca`) differ only in their :class:`Stepper`.
    The rules, checked in this order at every state: every controlled agent at its goal
    (``converged``); ``max_steps`` steps taken; a virtual collision with ``stop_on_collision``
    (``collision``: the paper's evaluation stops the agents); a fixed point with ``stop_when_still``
    (``standstill``: :meth:`Simulation.at_fixed_point`, the outcome is then final).

    Parameters
    ----------
    max_steps : step budget (default ``scenario.max_steps``).
    progress : called as ``progress(step, max_steps)`` every step.
    """
    max_steps = scenario.max_steps if max_steps is None else int(max_steps)
    times, poses, twists = [], [], []
    stopped_by = "max_steps"
    first_collision = None
    stops = 0
    step = 0
    while True:
        cmd = sim.step_commands()
        times.append(sim.t)
        poses.append(sim.pose.copy())
        twists.append(cmd.twist)
        stops += cmd.emergency_stops
        if first_collision is None and cmd.virtual_collision:
            first_collision = step
        if sim.converged():
            stopped_by = "converged"
            break
        if step >= max_steps:
            break
        if stop_on_collision and first_collision is not None:
            stopped_by = "collision"
            break
        if stop_when_still and sim.at_fixed_point(cmd.twist):
            stopped_by = "standstill"
            break
        sim.advance(cmd.twist)
        step += 1
        if progress is not None:
            progress(step, max_steps)
    traj = Trajectory.from_arrays(scenario, times, poses, twists)
    return SimResult(trajectory=traj, steps=step, converged=stopped_by == "converged", stopped_by=stopped_by,
                     emergency_stops=stops, first_virtual_collision_step=first_collision)
