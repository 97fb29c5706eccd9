"""The ROS simulator's logic without ROS: a scenario run driven by commands arriving one at a time.

:class:`SimRun` wraps the in-process :class:`~furniture_sim.simulator.Simulation` (the same
integration, the same scripted bodies, the same stop rules as :func:`~furniture_sim.simulator.simulate`)
and adds what a distributed run needs: body-frame commands that arrive by topic, two ways to
decide when a step is taken, and the timing statistics of the replies.

- ``lockstep``: step k is taken when every controlled agent has answered state k (exactly one
  command each); runs are deterministic and equal the in-process simulator's.
- ``realtime``: a step is taken every dt of wall time with each agent's latest command; a command
  older than ``cmd_timeout_s`` counts as zero (the body of a dead agent is held still).

Every command is policed before it is applied (:func:`limit_command`): a non-finite one counts as
zero, one beyond the speed limits (``params.limits``) is scaled down, and the speed may rise by at
most the acceleration limit times dt per step (braking is never limited: a stop stops at once).
Each intervention is counted per agent (:class:`ReplyStats`) and reported.

State k as published: pose_k and the twists applied during step k-1 (what the in-process
simulator feeds to the controllers as the obstacles' velocity). Row k of the trajectory: state k
and the twists applied from it.

:data:`SIM_PARAMETERS` and :func:`sim_config` define and validate the node's parameters.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Optional

import numpy as np

from furniture_dsm.errors import ConfigError
from furniture_dsm.law import Command, Params, body_to_map_twist, config_dir, load_params
from furniture_dsm.spec import Spec, check

from .scenario import Scenario, load_scenario
from .simulator import Simulation, Trajectory

__all__ = ["MODES", "SIM_PARAMETERS", "SimConfig", "sim_config", "default_scenario_path", "SimRun", "ReplyStats",
           "CommandLimits", "limit_command", "AUTO_ACCELERATION", "DEFAULT_LINEAR_ACCELERATION",
           "DEFAULT_ANGULAR_ACCELERATION"]

MODES = ("realtime", "lockstep")
SOURCE = "parameter"
NS_PER_S = 1_000_000_000
#: ``max_*_acceleration`` value meaning: the default of the mode (realtime: the DEFAULT_* below;
#: lockstep: none, so that a lockstep run reproduces furniture-simulate, which has no such limit).
AUTO_ACCELERATION = -1.0
DEFAULT_LINEAR_ACCELERATION = 2.0
DEFAULT_ANGULAR_ACCELERATION = 2.0
#: Relative slack before a command counts as beyond a speed limit (rounding of the controller's own
#: clipping and of the body-frame rotation must not count, nor change a bit of the command).
_LIMIT_SLACK = 1e-9

SIM_PARAMETERS: tuple[Spec, ...] = (
    Spec("scenario", "str", "", "-", "scenario YAML file; empty: config/scenarios/ward.yaml (else three_beds.yaml)",
         read_only=True),
    Spec("mode", "str", "realtime", "-", f"{' | '.join(MODES)}: a fixed-rate clock, or a step once every agent "
         "answered (deterministic)", choices=MODES, read_only=True),
    Spec("params_file", "str", "", "-", "control-law parameter YAML (convergence tolerances); empty: the shipped one",
         read_only=True),
    Spec("bag", "str", "", "-", "record a rosbag2/MCAP bag into this new directory; empty: no recording",
         read_only=True),
    Spec("trajectory_file", "str", "", "-", "write the trajectory .npz here at the end; empty: none", read_only=True),
    Spec("stats_file", "str", "", "-", "write reply latency and deadline statistics (JSON) here at the end; "
         "empty: none", read_only=True),
    Spec("timeout_s", "float", 0.0, "s", "wall time after the start at which the run ends; 0: none", ge=0.0),
    Spec("max_steps", "int", 0, "-", "steps before the run ends unconverged; 0: the scenario's max_steps", ge=0,
         read_only=True),
    Spec("exit_on_done", "bool", True, "-", "the node ends (main returns) when the run ends: converged, max_steps, "
         "standstill or timeout"),
    Spec("cmd_timeout_s", "float", 0.25, "s", "realtime: a command older than this counts as zero", gt=0.0),
    Spec("startup_timeout_s", "float", 60.0, "s", "wait at most this long for every agent to appear; 0: forever",
         ge=0.0),
    Spec("stop_when_still", "bool", True, "-", "lockstep: end when every body is exactly at rest (a fixed point), "
         "as furniture-simulate does", read_only=True),
    Spec("marker_every", "int", 1, "-", "publish /markers every this many steps", ge=1),
    Spec("max_linear_acceleration", "float", AUTO_ACCELERATION, "m/s^2",
         f"the speed of a body may rise by at most this per second (braking is never limited); 0: no limit; -1: "
         f"{DEFAULT_LINEAR_ACCELERATION:g} in realtime, none in lockstep (which then reproduces furniture-simulate)"
         "; >= 0 or -1"),
    Spec("max_angular_acceleration", "float", AUTO_ACCELERATION, "rad/s^2",
         f"the same for |omega|; 0: no limit; -1: {DEFAULT_ANGULAR_ACCELERATION:g} in realtime, none in lockstep; "
         ">= 0 or -1"),
)
_SPECS = {p.name: p for p in SIM_PARAMETERS}


@dataclass(frozen=True)
class SimConfig:
    """Validated simulator parameters (see :data:`SIM_PARAMETERS`)."""

    scenario: Scenario
    scenario_path: str
    mode: str
    params: Params
    params_file: str
    bag: str
    trajectory_file: str
    stats_file: str
    timeout_s: float
    max_steps: int
    exit_on_done: bool
    cmd_timeout_s: float
    startup_timeout_s: float
    stop_when_still: bool
    marker_every: int
    max_linear_acceleration: float = 0.0
    max_angular_acceleration: float = 0.0

    @property
    def lockstep(self) -> bool:
        return self.mode == "lockstep"

    @property
    def limits(self) -> "CommandLimits":
        """What :func:`limit_command` enforces: params.limits and the acceleration limits."""
        lim = self.params.limits
        return CommandLimits(lim.max_linear_speed, lim.max_angular_speed, self.max_linear_acceleration,
                             self.max_angular_acceleration)


def default_scenario_path() -> Path:
    """``config/scenarios/ward.yaml`` if it exists, else ``three_beds.yaml``."""
    d = config_dir() / "scenarios"
    ward = d / "ward.yaml"
    return ward if ward.is_file() else d / "three_beds.yaml"


def _value(values, key):
    return check(_SPECS[key], values.get(key, _SPECS[key].default), SOURCE, key)


def _output(values, key, *, directory=False) -> str:
    path = _value(values, key)
    if not path:
        return ""
    p = Path(path)
    if directory:
        if p.exists() and (not p.is_dir() or any(p.iterdir())):
            raise ConfigError(SOURCE, key, f"{path}: exists and is not an empty directory")
        if not p.parent.exists():
            raise ConfigError(SOURCE, key, f"{path}: directory {p.parent} does not exist")
    elif not p.parent.exists():
        raise ConfigError(SOURCE, key, f"{path}: directory {p.parent} does not exist")
    return path


def _acceleration(values, key, mode: str, default: float) -> float:
    v = _value(values, key)
    if v == AUTO_ACCELERATION:
        return default if mode == "realtime" else 0.0
    if v < 0.0:
        raise ConfigError(SOURCE, key, f"must be >= 0 (0: no limit) or -1 (the mode's default), got {v!r}")
    return v


def sim_config(values: Mapping[str, Any]) -> SimConfig:
    """Validate the simulator's parameter values (and load its scenario and params files).

    Raises
    ------
    ConfigError
        ``parameter: FIELD: PROBLEM``, or the scenario's own ``FILE: FIELD: PROBLEM``.
    """
    unknown = sorted(set(values) - set(_SPECS))
    if unknown:
        raise ConfigError(SOURCE, unknown[0], f"unknown parameter (expected one of {', '.join(_SPECS)})")
    mode = _value(values, "mode")
    params_file = _value(values, "params_file")
    params = load_params(params_file or None)
    scenario_path = _value(values, "scenario") or str(default_scenario_path())
    scenario = load_scenario(scenario_path)
    if not any(a.controlled for a in scenario.agents):
        raise ConfigError(scenario_path, "agents", "no controlled agent to simulate")
    trajectory_file = _output(values, "trajectory_file")
    if trajectory_file and not trajectory_file.endswith(".npz"):
        raise ConfigError(SOURCE, "trajectory_file", f"{trajectory_file}: must end in .npz")
    return SimConfig(
        scenario=scenario, scenario_path=scenario_path, mode=mode, params=params, params_file=params_file,
        bag=_output(values, "bag", directory=True), trajectory_file=trajectory_file,
        stats_file=_output(values, "stats_file"), timeout_s=_value(values, "timeout_s"),
        max_steps=_value(values, "max_steps") or scenario.max_steps,
        exit_on_done=_value(values, "exit_on_done"), cmd_timeout_s=_value(values, "cmd_timeout_s"),
        startup_timeout_s=_value(values, "startup_timeout_s"),
        stop_when_still=_value(values, "stop_when_still"),
        marker_every=_value(values, "marker_every"),
        max_linear_acceleration=_acceleration(values, "max_linear_acceleration", mode, DEFAULT_LINEAR_ACCELERATION),
        max_angular_acceleration=_acceleration(values, "max_angular_acceleration", mode,
                                               DEFAULT_ANGULAR_ACCELERATION),
    )


@dataclass(frozen=True)
class CommandLimits:
    """What the simulator lets a command do: speed bounds (m/s, rad/s) and acceleration bounds
    (m/s^2, rad/s^2; 0: none) on the rise of the speed and of |omega|."""

    max_linear_speed: float
    max_angular_speed: float
    max_linear_acceleration: float = 0.0
    max_angular_acceleration: float = 0.0


def limit_command(twist, previous, limits: CommandLimits, dt: float) -> tuple[np.ndarray, bool, bool, bool]:
    """Police one command: ``(twist, non_finite, clipped_speed, clipped_acceleration)``.

    Parameters
    ----------
    twist : (3,) [vx, vy, omega] (any frame: only magnitudes are bounded).
    previous : (3,) the twist the body moved with during the previous step (same frame or rotated:
        only its magnitudes are used).

    A non-finite command becomes zero. Beyond ``max_linear_speed`` the linear part is scaled down
    (direction kept), ``omega`` clipped to ``max_angular_speed``. With an acceleration limit, the
    speed may exceed the previous speed by at most ``max_linear_acceleration * dt`` (scaled, the
    direction kept) and ``|omega|`` the previous ``|omega|`` by ``max_angular_acceleration * dt``;
    slowing down is never limited. Commands within the limits come back unchanged, bit for bit.
    """
    t = np.asarray(twist, float)
    if not np.all(np.isfinite(t)):
        return np.zeros(3), True, False, False
    vx, vy, w = float(t[0]), float(t[1]), float(t[2])
    speed = math.hypot(vx, vy)
    clipped_speed = clipped_acc = False
    vmax, wmax = limits.max_linear_speed, limits.max_angular_speed
    if speed > vmax * (1.0 + _LIMIT_SLACK):
        vx, vy, speed = vx * vmax / speed, vy * vmax / speed, vmax
        clipped_speed = True
    if abs(w) > wmax * (1.0 + _LIMIT_SLACK):
        w = math.copysign(wmax, w)
        clipped_speed = True
    if limits.max_linear_acceleration > 0.0:
        allowed = math.hypot(float(previous[0]), float(previous[1])) + limits.max_linear_acceleration * dt
        if speed > allowed * (1.0 + _LIMIT_SLACK):
            vx, vy = vx * allowed / speed, vy * allowed / speed
            clipped_acc = True
    if limits.max_angular_acceleration > 0.0:
        allowed = abs(float(previous[2])) + limits.max_angular_acceleration * dt
        if abs(w) > allowed * (1.0 + _LIMIT_SLACK):
            w = math.copysign(allowed, w)
            clipped_acc = True
    if not (clipped_speed or clipped_acc):
        return t.copy(), False, False, False
    return np.array([vx, vy, w]), False, clipped_speed, clipped_acc


@dataclass
class ReplyStats:
    """Timing of one agent's replies (wall clock, s).

    ``latency_s``: for each state, from the publication of the agent's own odometry of it to the
    first command received after it.
    ``missed``: steps taken (realtime) without a command received since the state was published.
    ``duplicates``: lockstep commands beyond the one expected per state.
    ``commands``: commands received. ``non_finite``: of them NaN or infinite (applied as zero).
    ``clipped_speed``: of them beyond the speed limits (scaled down).
    ``clipped_acceleration``: steps at which the acceleration limit reduced the command.
    ``timed_out``: realtime steps at which the latest command was older than ``cmd_timeout_s``
    (the body was held still).
    """

    latency_s: list = dataclasses.field(default_factory=list)
    missed: int = 0
    duplicates: int = 0
    commands: int = 0
    non_finite: int = 0
    clipped_speed: int = 0
    clipped_acceleration: int = 0
    timed_out: int = 0

    def summary(self) -> dict:
        lat = np.asarray(self.latency_s, float) * 1e3
        pct = (lambda q: float(np.percentile(lat, q))) if lat.size else (lambda q: float("nan"))
        return {"replies": int(lat.size), "latency_ms_mean": float(lat.mean()) if lat.size else float("nan"),
                "latency_ms_p50": pct(50), "latency_ms_p95": pct(95), "latency_ms_p99": pct(99),
                "latency_ms_max": float(lat.max()) if lat.size else float("nan"),
                "missed_deadlines": self.missed, "duplicates": self.duplicates, "commands": self.commands,
                "non_finite": self.non_finite, "clipped_speed": self.clipped_speed,
                "clipped_acceleration": self.clipped_acceleration, "timed_out": self.timed_out}


class SimRun:
    """A scenario run fed with commands (see the module docstring).

    Parameters
    ----------
    scenario, params : as for :class:`~furniture_sim.simulator.Simulation`.
    lockstep : the stepping rule. cmd_timeout_s : realtime command timeout (s).
    max_steps : step budget (None: the scenario's). stop_when_still : lockstep fixed-point stop.
    limits : what :func:`limit_command` enforces (default: ``params.limits``, no acceleration limit).
    """

    def __init__(self, scenario: Scenario, params: Params, *, lockstep: bool, cmd_timeout_s: float = 0.25,
                 max_steps: Optional[int] = None, stop_when_still: bool = True,
                 limits: Optional[CommandLimits] = None):
        self.scenario = scenario
        self.sim = Simulation(scenario, params)
        self.names = scenario.names
        self.index = {n: i for i, n in enumerate(self.names)}
        self.controlled = [a.name for a in scenario.agents if a.controlled]
        self.lockstep = lockstep
        self.cmd_timeout_s = float(cmd_timeout_s)
        self.max_steps = scenario.max_steps if max_steps is None else int(max_steps)
        self.stop_when_still = stop_when_still and lockstep
        self.scripted_end = max((a.path[-1][2] for a in scenario.agents if a.path), default=0.0)
        self.step_index = 0
        self.stopped_by: Optional[str] = None
        self.stats = {n: ReplyStats() for n in self.controlled}
        self.limits = limits or CommandLimits(params.limits.max_linear_speed, params.limits.max_angular_speed)
        self._cmd: dict[str, tuple[np.ndarray, float]] = {}
        self._answered: set[str] = set()
        self._published_s: Optional[float] = None
        self._odom_s: dict[str, float] = {}
        self._rows_t: list[float] = []
        self._rows_pose: list[np.ndarray] = []
        self._rows_twist: list[np.ndarray] = []

    # -- state ------------------------------------------------------------------------------

    @property
    def stamp_ns(self) -> int:
        """Stamp of the current state: sim time t_k in ns (k dt, rounded)."""
        return int(round(self.sim.t * NS_PER_S))

    @property
    def goals(self) -> np.ndarray:
        return self.sim.goals

    def state(self) -> tuple[int, np.ndarray, np.ndarray]:
        """``(stamp_ns, pose (N, 3), twist (N, 3) map frame)`` of the current state k."""
        return self.stamp_ns, self.sim.pose.copy(), self.sim.twist.copy()

    def published(self, now_s: float, odom_s: Optional[Mapping[str, float]] = None) -> None:
        """State k went out at wall time ``now_s``: replies are counted from here.

        ``odom_s``: when each agent's own odometry of state k was published (its reply latency is
        measured from there); default ``now_s``.
        """
        self._published_s = now_s
        self._odom_s = dict(odom_s or {})
        self._answered.clear()

    def set_goal(self, name: str, goal) -> None:
        """A new goal for agent ``name`` (counts for convergence from the next step)."""
        self.sim.goals[self.index[name]] = np.asarray(goal, float)

    # -- commands ----------------------------------------------------------------------------

    def receive(self, name: str, twist_body, now_s: float) -> bool:
        """A command from agent ``name`` (body frame [vx, vy, omega]).

        Returns True when (lockstep) every controlled agent has answered the current state.
        Unknown names are ignored.
        """
        st = self.stats.get(name)
        if st is None:
            return False
        st.commands += 1
        no_acc = dataclasses.replace(self.limits, max_linear_acceleration=0.0, max_angular_acceleration=0.0)
        twist, non_finite, clipped, _ = limit_command(twist_body, np.zeros(3), no_acc, self.sim.scenario.dt)
        st.non_finite += non_finite
        st.clipped_speed += clipped
        if self._published_s is not None and name not in self._answered:
            st.latency_s.append(now_s - self._odom_s.get(name, self._published_s))
            self._answered.add(name)
        elif self.lockstep:
            st.duplicates += 1
            return False
        self._cmd[name] = (twist, now_s)
        return self.all_answered()

    def all_answered(self) -> bool:
        return self._published_s is not None and len(self._answered) == len(self.controlled)

    def waiting_for(self) -> list[str]:
        """Controlled agents that have not answered the current state."""
        return [n for n in self.controlled if n not in self._answered]

    def _command_twists(self, now_s: float) -> np.ndarray:
        """(n_controlled, 3) map-frame twists of the controlled agents for this step."""
        out = np.zeros((len(self.controlled), 3))
        for k, name in enumerate(self.controlled):
            if not self.lockstep and name not in self._answered:
                self.stats[name].missed += 1
            entry = self._cmd.get(name)
            if entry is None:
                continue
            twist_body, received_s = entry
            if not self.lockstep and now_s - received_s > self.cmd_timeout_s:
                self.stats[name].timed_out += 1
                continue
            i = self.index[name]
            if self.limits.max_linear_acceleration > 0.0 or self.limits.max_angular_acceleration > 0.0:
                twist_body, _, _, acc = limit_command(twist_body, self.sim.twist[i], self.limits, self.sim.scenario.dt)
                self.stats[name].clipped_acceleration += acc
            out[k] = body_to_map_twist(twist_body, self.sim.pose[i, 2])
        return out

    # -- stepping ----------------------------------------------------------------------------

    def step(self, now_s: float) -> Optional[str]:
        """Apply the commands to state k, record row k, stop or advance to k + 1.

        Returns the stop reason (``converged``, ``max_steps``, ``standstill``) or None. In lockstep
        every agent must have answered (:meth:`all_answered`).
        """
        if self.stopped_by is not None:
            return self.stopped_by
        if self.lockstep and not self.all_answered():
            raise RuntimeError(f"lockstep step {self.step_index} before every agent answered "
                               f"(waiting for {', '.join(self.waiting_for())})")
        ctrl = self._command_twists(now_s)
        n = len(self.controlled)
        cmd = Command(twist=ctrl, emergency_stop=np.zeros(n, bool), safety_active=np.zeros(n, bool),
                      bad_input=np.zeros(n, bool),
                      min_gamma=np.full(n, np.inf))
        twist = self.sim.full_twist(cmd)
        self._rows_t.append(self.sim.t)
        self._rows_pose.append(self.sim.pose.copy())
        self._rows_twist.append(twist)
        if self.sim.converged():
            self.stopped_by = "converged"
        elif self.step_index >= self.max_steps:
            self.stopped_by = "max_steps"
        elif self.stop_when_still and self.sim.t >= self.scripted_end and not np.any(twist):
            self.stopped_by = "standstill"
        if self.stopped_by is not None:
            return self.stopped_by
        self.sim.advance(twist)
        self.step_index += 1
        self._published_s = None
        return None

    def stop(self, reason: str) -> None:
        """End the run from outside (timeout, shutdown); the first reason sticks."""
        if self.stopped_by is None:
            self.stopped_by = reason

    @property
    def rows(self) -> int:
        return len(self._rows_t)

    def trajectory(self) -> Trajectory:
        """Every recorded row (the goals are the current ones)."""
        n = len(self.names)
        t = np.asarray(self._rows_t, float)
        pose = np.asarray(self._rows_pose, float).reshape(-1, n, 3)
        twist = np.asarray(self._rows_twist, float).reshape(-1, n, 3)
        traj = Trajectory.from_arrays(self.scenario, t, pose, twist)
        return dataclasses.replace(traj, goal=self.sim.goals.copy())

    def converged_names(self) -> list[str]:
        from .simulator import converged_mask

        ok = converged_mask(self.sim.pose, self.sim.goals, self.sim.bodies.symmetric, self.sim.params)
        return [n for n, c in zip(self.names, ok) if c and n in self.controlled]
