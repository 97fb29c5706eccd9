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
zero, one beyond the speed limits (``params.limits``) is scaled down, and the velocity vector may
change by at most the acceleration limit times dt per step beyond braking along the current velocity
(braking is not limited: a stop stops at once).
Each intervention is counted per agent (:class:`ReplyStats`) and reported.

State k as published: pose_k and the twists applied during step k-1 (what the in-process
simulator feeds to the controllers as the obstacles' velocity). Row k of the trajectory: state k
and the twists applied from it.

The node's parameters are in :mod:`furniture_sim.node.config`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Mapping, Optional

import numpy as np

from furniture_dsm.law import Command, Params
from furniture_dsm.law.jit import njit

from furniture_dsm.scenario import Scenario
from ..simulator import Simulation, Trajectory, converged_mask

__all__ = ["SimRun", "ReplyStats", "CommandLimits", "limit_command", "warm_up"]

NS_PER_S = 1_000_000_000
#: Relative slack before a command counts as beyond a speed limit (rounding of the controller's own
#: clipping and of the body-frame rotation must not count, nor change a bit of the command).
_LIMIT_SLACK = 1e-9


@dataclass(frozen=True)
class CommandLimits:
    """What the simulator lets a command do: speed bounds (m/s, rad/s) and acceleration bounds
    (m/s^2, rad/s^2; 0: none) on the change of the velocity vector and of omega per step (braking
    towards rest is not limited, see :func:`limit_command`)."""

    max_linear_speed: float
    max_angular_speed: float
    max_linear_acceleration: float = 0.0
    max_angular_acceleration: float = 0.0


@njit
def _accelerate(cx, cy, vx, vy, reach):
    """``c`` projected onto the velocities reachable from ``v`` in one step (2-vectors; omega as
    ``(w, 0)``): any braking along ``v`` (the segment [0, v]: its point closest to ``c``), then a
    change of at most ``reach`` (a capsule around that segment). Returns ``(x, y, limited)``; ``c``
    itself, unchanged, when it is reachable."""
    vv = vx * vx + vy * vy
    px = py = 0.0
    if vv != 0.0:
        s = min(max((cx * vx + cy * vy) / vv, 0.0), 1.0)
        px, py = vx * s, vy * s
    dx, dy = cx - px, cy - py
    dist = math.sqrt(dx * dx + dy * dy)
    if dist <= reach * (1.0 + _LIMIT_SLACK) + 1e-15:
        return cx, cy, False
    f = reach / dist
    return px + dx * f, py + dy * f, True


@njit
def _limit_kernel(tx, ty, tw, pvx, pvy, pw, vmax, wmax, linear_reach, angular_reach):
    """:func:`limit_command` of one command ``t`` from the previous twist ``pv`` (reaches: the
    acceleration times dt, <= 0 for none). Returns ``(x, y, w, non_finite, clipped_speed,
    clipped_acceleration)``; ``t`` itself when nothing was clipped."""
    if not (math.isfinite(tx) and math.isfinite(ty) and math.isfinite(tw)):
        return 0.0, 0.0, 0.0, True, False, False
    cx, cy, w = tx, ty, tw
    clipped_speed = clipped_acc = False
    speed = math.hypot(cx, cy)
    if speed > vmax * (1.0 + _LIMIT_SLACK):
        f = vmax / speed
        cx, cy = cx * f, cy * f
        clipped_speed = True
    if abs(w) > wmax * (1.0 + _LIMIT_SLACK):
        w = math.copysign(wmax, w)
        clipped_speed = True
    if linear_reach > 0.0:
        cx, cy, limited = _accelerate(cx, cy, pvx, pvy, linear_reach)
        clipped_acc |= limited
        speed = math.hypot(cx, cy)
        if speed > vmax:  # (the capsule reaches a little beyond |previous|; rest is inside it)
            f = vmax / speed
            cx, cy = cx * f, cy * f
    if angular_reach > 0.0:
        w_new, _, limited = _accelerate(w, 0.0, pw, 0.0, angular_reach)
        w = min(max(w_new, -wmax), wmax)
        clipped_acc |= limited
    if not (clipped_speed or clipped_acc):
        return tx, ty, tw, False, False, False
    return cx, cy, w, False, clipped_speed, clipped_acc


def _reaches(limits: "CommandLimits", dt: float) -> tuple[float, float]:
    """How far the velocity vector and omega may change in one step (0: no limit)."""
    lin, ang = limits.max_linear_acceleration, limits.max_angular_acceleration
    return (lin * dt if lin > 0.0 else 0.0), (ang * dt if ang > 0.0 else 0.0)


def limit_command(twist, previous, limits: CommandLimits, dt: float) -> tuple[np.ndarray, bool, bool, bool]:
    """Police one command: ``(twist, non_finite, clipped_speed, clipped_acceleration)``.

    Parameters
    ----------
    twist : (3,) [vx, vy, omega], the command.
    previous : (3,) the twist the body moved with during the previous step, in the frame of
        ``twist`` (the map frame: the velocity vector the body carries into this step).

    A non-finite command becomes zero. Beyond ``max_linear_speed`` the linear part is scaled down
    (direction kept), ``omega`` clipped to ``max_angular_speed``. With an acceleration limit the
    *velocity vector* may change by at most ``max_linear_acceleration * dt`` per step, after any
    amount of braking along the current velocity: the allowed set is the segment from rest to the
    previous velocity, widened by that radius (a capsule), and a command outside it is replaced
    by its closest point. So a reversal from +1 to -1 m/s becomes a stop and -a dt, a right-angle
    turn at speed keeps braking the old direction at once but builds the new one at ``a``, and an
    emergency stop (zero) always stops at once. ``omega`` likewise (the interval from rest to the
    previous omega, widened by ``max_angular_acceleration * dt``). Braking is not limited because
    the control law's emergency stop assumes an immediate stop (docs/reliability.md).
    Commands within the limits come back unchanged, bit for bit. One compiled call
    (:func:`_limit_kernel`), as every step's commands are (:meth:`SimRun._command_twists`).
    """
    t = np.asarray(twist, float)
    prev = np.asarray(previous, float)
    x, y, w, non_finite, clipped_speed, clipped_acc = _limit_kernel(
        float(t[0]), float(t[1]), float(t[2]), float(prev[0]), float(prev[1]), float(prev[2]),
        float(limits.max_linear_speed), float(limits.max_angular_speed), *_reaches(limits, dt))
    if non_finite:
        return np.zeros(3), True, False, False
    if not (clipped_speed or clipped_acc):
        return t.copy(), False, False, False
    return np.array([x, y, w]), False, clipped_speed, clipped_acc


@njit
def _step_commands(body, bodies, pose, previous, vmax, wmax, linear_reach, angular_reach, limit, out, limited):
    """The step's commands in the map frame: ``body`` (M, 3) body-frame commands of bodies ``bodies``
    (M,) (rows of ``pose`` and ``previous``, (N, 3) map frame) rotated to their yaw
    (:func:`~furniture_dsm.law.body_to_map_twist`) and, with ``limit``, policed for acceleration
    from the twist each carries into the step (:func:`_limit_kernel`); written to ``out`` (M, 3),
    ``limited`` (M,) set where the acceleration limit reduced one."""
    for j in range(body.shape[0]):
        i = bodies[j]
        c, s = math.cos(pose[i, 2]), math.sin(pose[i, 2])
        x = c * body[j, 0] - s * body[j, 1]
        y = s * body[j, 0] + c * body[j, 1]
        w = body[j, 2]
        acc = False
        if limit:
            x, y, w, _, _, acc = _limit_kernel(x, y, w, previous[i, 0], previous[i, 1], previous[i, 2], vmax, wmax,
                                               linear_reach, angular_reach)
        out[j, 0], out[j, 1], out[j, 2] = x, y, w
        limited[j] = acc


def warm_up() -> None:
    """Compile (cold cache) or load the step's command kernels now (:func:`_step_commands`,
    :func:`limit_command`): the simulator node does it while the agents come up, not on a run's first
    tick."""
    limits = CommandLimits(1.0, 1.0, 2.0, 2.0)
    limit_command(np.ones(3), np.zeros(3), limits, 0.05)
    _step_commands(np.ones((1, 3)), np.zeros(1, np.intp), np.zeros((1, 3)), np.zeros((1, 3)), 1.0, 1.0, 0.1, 0.1,
                   True, np.empty((1, 3)), np.zeros(1, np.bool_))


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
    (the body was held still). ``operator``: commands of an allowed operator (``allow_teleop``).
    ``ignored``: commands on the agent's cmd_vel from other publishers (neither its agent nor an
    allowed operator), never applied.
    """

    latency_s: list = dataclasses.field(default_factory=list)
    missed: int = 0
    duplicates: int = 0
    commands: int = 0
    non_finite: int = 0
    clipped_speed: int = 0
    clipped_acceleration: int = 0
    timed_out: int = 0
    operator: int = 0
    ignored: int = 0

    def summary(self) -> dict:
        lat = np.asarray(self.latency_s, float) * 1e3
        pct = (lambda q: float(np.percentile(lat, q))) if lat.size else (lambda q: float("nan"))
        return {"replies": int(lat.size), "latency_ms_mean": float(lat.mean()) if lat.size else float("nan"),
                "latency_ms_p50": pct(50), "latency_ms_p95": pct(95), "latency_ms_p99": pct(99),
                "latency_ms_max": float(lat.max()) if lat.size else float("nan"),
                "missed_deadlines": self.missed, "duplicates": self.duplicates, "commands": self.commands,
                "non_finite": self.non_finite, "clipped_speed": self.clipped_speed,
                "clipped_acceleration": self.clipped_acceleration, "timed_out": self.timed_out,
                "operator": self.operator, "ignored": self.ignored}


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
        self.scripted_end = self.sim.scripted_end
        self.step_index = 0
        self.stopped_by: Optional[str] = None
        self.stats = {n: ReplyStats() for n in self.controlled}
        self.limits = limits or CommandLimits(params.limits.max_linear_speed, params.limits.max_angular_speed)
        # a command is policed for speed when it arrives, for acceleration at the step (made once, not per command)
        self._speed_only = dataclasses.replace(self.limits, max_linear_acceleration=0.0, max_angular_acceleration=0.0)
        self._cmd: dict[str, tuple[np.ndarray, float]] = {}
        self._operator: dict[str, tuple[np.ndarray, float]] = {}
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
        """A new goal for agent ``name`` (counts for convergence from the next step; under yield-hdsm
        its progress starts over, as the agent's does, so a standstill is judged as the agent sees it)."""
        self.sim.set_goal(self.index[name], goal)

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
        no_acc = self._speed_only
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

    def operate(self, name: str, twist_body, now_s: float) -> None:
        """A command from an operator allowed to drive agent ``name`` (body frame): while it is younger
        than ``cmd_timeout_s`` it replaces the agent's (policed the same way); it answers no state."""
        st = self.stats.get(name)
        if st is None:
            return
        st.operator += 1
        no_acc = self._speed_only
        twist, non_finite, clipped, _ = limit_command(twist_body, np.zeros(3), no_acc, self.sim.scenario.dt)
        st.non_finite += non_finite
        st.clipped_speed += clipped
        self._operator[name] = (twist, now_s)

    def all_answered(self) -> bool:
        return self._published_s is not None and len(self._answered) == len(self.controlled)

    def waiting_for(self) -> list[str]:
        """Controlled agents that have not answered the current state."""
        return [n for n in self.controlled if n not in self._answered]

    def _command_twists(self, now_s: float) -> np.ndarray:
        """(n_controlled, 3) map-frame twists of the controlled agents for this step (one compiled call
        for every command: :func:`_step_commands`)."""
        out = np.zeros((len(self.controlled), 3))
        rows, bodies, commands = [], [], []
        for k, name in enumerate(self.controlled):
            if not self.lockstep and name not in self._answered:
                self.stats[name].missed += 1
            entry = self._cmd.get(name)
            operated = self._operator.get(name)
            if operated is not None and now_s - operated[1] <= self.cmd_timeout_s:
                entry = operated
            if entry is None:
                continue
            twist_body, received_s = entry
            if not self.lockstep and now_s - received_s > self.cmd_timeout_s:
                self.stats[name].timed_out += 1
                continue
            rows.append(k)
            bodies.append(self.index[name])
            commands.append(twist_body)
        if not rows:
            return out
        linear_reach, angular_reach = _reaches(self.limits, self.sim.scenario.dt)
        # in the map frame: the velocity vector the body carries into this step is sim.twist[i]
        limit = linear_reach > 0.0 or angular_reach > 0.0
        moved = np.empty((len(rows), 3))
        limited = np.zeros(len(rows), np.bool_)
        _step_commands(np.array(commands, float).reshape(-1, 3), np.array(bodies, np.intp), self.sim.pose,
                       self.sim.twist, float(self.limits.max_linear_speed), float(self.limits.max_angular_speed),
                       linear_reach, angular_reach, limit, moved, limited)
        out[rows] = moved
        for j in np.flatnonzero(limited).tolist():
            self.stats[self.controlled[rows[j]]].clipped_acceleration += 1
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
        twist = self.sim.full_twist(Command.neutral(ctrl))
        self._rows_t.append(self.sim.t)
        self._rows_pose.append(self.sim.pose.copy())
        self._rows_twist.append(twist)
        if self.sim.converged():
            self.stopped_by = "converged"
        elif self.step_index >= self.max_steps:
            self.stopped_by = "max_steps"
        elif self.stop_when_still and self.sim.at_fixed_point(twist):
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
        ok = converged_mask(self.sim.pose, self.sim.goals, self.sim.bodies.symmetric, self.sim.params)
        return [n for n, c in zip(self.names, ok) if c and n in self.controlled]
