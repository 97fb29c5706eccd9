"""The simulator node's parameters: :data:`SIM_PARAMETERS` (one Spec each) and :func:`sim_config`.

:func:`sim_config` validates the values (and loads the scenario and the control-law parameters)
into a frozen :class:`SimConfig`; a bad value raises :class:`~furniture_dsm.errors.ConfigError`
``parameter: FIELD: PROBLEM``. Pure: no rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from furniture_dsm.agent.operator import ANY_OPERATOR, parse_operators
from furniture_dsm.errors import ConfigError
from furniture_dsm.law import Params, load_params
from furniture_dsm.scenario import Scenario, default_scenario_path, load_scenario, resolve_scenario
from furniture_dsm.spec import Spec, check

from .core import CommandLimits

__all__ = ["MODES", "SIM_PARAMETERS", "SimConfig", "sim_config", "AUTO_ACCELERATION",
           "DEFAULT_LINEAR_ACCELERATION", "DEFAULT_ANGULAR_ACCELERATION", "ANY_OPERATOR"]

MODES = ("realtime", "lockstep")
SOURCE = "parameter"
#: ``max_*_acceleration`` value meaning: the default of the mode (realtime: the DEFAULT_* below;
#: lockstep: none, so that a lockstep run reproduces furniture-simulate, which has no such limit).
AUTO_ACCELERATION = -1.0
DEFAULT_LINEAR_ACCELERATION = 2.0
DEFAULT_ANGULAR_ACCELERATION = 2.0

SIM_PARAMETERS: tuple[Spec, ...] = (
    Spec("scenario", "str", "", "-", "scenario YAML file, or a scenario name (ward: config/scenarios/ward.yaml in "
         "the repository or share/furniture_sim/config/scenarios); empty: ward (else three_beds)", read_only=True),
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
    Spec("end_drain_s", "float", 5.0, "s", "after the run ends, keep the bag open at most this long for the commands "
         "every live agent says it sent (its /diagnostics run_commands)", ge=0.0),
    Spec("cmd_timeout_s", "float", 0.25, "s", "realtime: a command older than this counts as zero", gt=0.0),
    Spec("startup_timeout_s", "float", 60.0, "s", "wait at most this long for every agent to appear; 0: forever",
         ge=0.0),
    Spec("start_hold_s", "float", 10.0, "s", "realtime: once every agent is up, hold the clock at state 0 (sent "
         "again every dt, recorded once) until every controlled agent has answered it, at most this long: the "
         "agents' first answers (cold caches, every neighbour described) are paid before anything moves; "
         "0: no hold", ge=0.0),
    Spec("stop_when_still", "bool", True, "-", "lockstep: end when every body is exactly at rest (a fixed point), "
         "as furniture-simulate does", read_only=True),
    Spec("marker_every", "int", 4, "-", "publish /markers every this many steps (4: 5 Hz at 20 Hz, enough to watch; "
         "building them every step took over half of the simulator's CPU at 30 beds)", ge=1),
    Spec("max_linear_acceleration", "float", AUTO_ACCELERATION, "m/s^2",
         f"the velocity vector of a body may change by at most this per second beyond braking along it (braking "
         f"towards rest is not limited); 0: no limit; -1: "
         f"{DEFAULT_LINEAR_ACCELERATION:g} in realtime, none in lockstep (which then reproduces furniture-simulate)"
         "; >= 0 or -1"),
    Spec("ward_state", "bool", True, "-", "publish /ward/state (every body's state per tick: the agents take their "
         "neighbours from it); false: the robots' own localisation is gathered by furniture_dsm's ward_relay "
         "instead, from the /<name>/odom this node publishes as their drivers would"),
    Spec("allow_teleop", "str", "", "-", "who besides a bed's own agent may drive it on /<name>/cmd_vel: empty: "
         "nobody (every other publisher is ignored and reported); '*': any publisher; else fully qualified node "
         "names, comma-separated (e.g. /teleop_twist_keyboard). An operator's command, while it is younger than "
         "cmd_timeout_s, replaces the agent's: raw control, no avoidance (shared control, the default of "
         "run_scenario.sh --allow-operator, is the agents' operators parameter instead)"),
    Spec("source_timeout_s", "float", 3.0, "s", "a bed's agent is replaced by a new one (its new description, "
         "announcing another cmd_vel publisher) only once the old one has been silent this long or left the ROS "
         "graph (a restarted agent); until then the new description is flagged as an outside one", gt=0.0),
    Spec("max_angular_acceleration", "float", AUTO_ACCELERATION, "rad/s^2",
         f"the same for omega; 0: no limit; -1: {DEFAULT_ANGULAR_ACCELERATION:g} in realtime, none in lockstep; "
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
    allow_teleop: tuple = ()
    ward_state: bool = True
    source_timeout_s: float = 3.0
    end_drain_s: float = 5.0
    start_hold_s: float = 10.0

    @property
    def lockstep(self) -> bool:
        return self.mode == "lockstep"

    @property
    def limits(self) -> CommandLimits:
        """What :func:`limit_command` enforces: params.limits and the acceleration limits."""
        lim = self.params.limits
        return CommandLimits(lim.max_linear_speed, lim.max_angular_speed, self.max_linear_acceleration,
                             self.max_angular_acceleration)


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


def _operators(values) -> tuple:
    return parse_operators(_value(values, "allow_teleop"), SOURCE, "allow_teleop")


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
    try:
        params = load_params(params_file or None)
    except ConfigError as exc:
        raise ConfigError(SOURCE, "params_file", str(exc)) from None
    scenario_path = str(resolve_scenario(_value(values, "scenario")) if _value(values, "scenario")
                        else default_scenario_path())
    scenario = load_scenario(scenario_path, params.inputs)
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
        allow_teleop=_operators(values), ward_state=_value(values, "ward_state"),
        source_timeout_s=_value(values, "source_timeout_s"),
        end_drain_s=_value(values, "end_drain_s"), start_hold_s=_value(values, "start_hold_s"),
    )
