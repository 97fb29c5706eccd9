"""The peer baseline ``orca``: ORCA (RVO2, through the PyPI package pyrvo) on the same scenarios.

ORCA [26] plans velocities for discs. Each agent is its footprint's enclosing circle (a bed
2 m x 1 m: radius sqrt(1 + 0.25) = 1.118 m), plus an optional padding; ORCA picks the
velocity nearest to the preferred one that stays collision-free for ``time_horizon_s``.
The preferred velocity is the same linear attractor as the DSM laws, ``k (x_a - x)`` clipped
to the speed limit (Eq 1, 9), so the comparison changes only the avoidance.

ORCA controls no heading. Each bed turns in place toward its goal heading (the nearer of
goal and goal + pi, as for DSM) at the angular speed limit, without overshoot. A turning bed
stays inside its enclosing circle, so ORCA's guarantee covers the true footprint.

Deadlocks: perfectly symmetric encounters are equilibria of ORCA. As RVO2's own examples do
("perturb a little to avoid deadlocks due to perfect symmetry"), each preferred velocity gets
a small random perturbation every step, drawn from a stream keyed by the scenario's
``(seed, n_agents, index)``, hence deterministic and independent of the worker count.

The run is recorded in the simulator's :class:`~furniture_sim.simulator.Trajectory` format, so
:func:`~furniture_sim.metrics.compute_metrics` measures ORCA exactly as it measures DSM.
RVO2 computes in single precision; poses are stored as float64.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from furniture_dsm.law import Shape
from furniture_dsm.law.arrival import arrived_kernel
from furniture_dsm.law.frames import heading_error_kernel, wrap
from furniture_dsm.law.jit import njit, vectorize
from furniture_dsm.spec import check_number
from furniture_dsm.law import Params

from ..metrics import GammaProbe
from furniture_dsm.scenario import Scenario
from ..simulator import SimResult, StepCommands, run, scenario_bodies

__all__ = [
    "ORCA_DESCRIPTION",
    "ORCA_MARGIN_DESCRIPTION",
    "OrcaParams",
    "enclosing_radius",
    "margin_padding",
    "turn_rate",
    "heading_rate",
    "OrcaSimulation",
    "simulate_orca",
]

ORCA_DESCRIPTION = ("peer baseline: ORCA (RVO2/pyrvo) on each bed's enclosing circle; heading turned "
                    "to the goal at the angular limit")
ORCA_MARGIN_DESCRIPTION = ("ORCA with circles padded so that no control point can enter another bed's "
                           "margin (the paper's collision metric)")

#: Integer key of ORCA's perturbation stream, appended to (seed, n_agents, index).
PERTURBATION_STREAM = 1


@dataclass(frozen=True)
class OrcaParams:
    """ORCA settings (RVO2's agent parameters; speed limits come from :class:`Params`).

    Attributes
    ----------
    time_horizon_s : float, s, > 0. ORCA avoids collisions within this time. Longer: agents
        react earlier and more cautiously (more detours, more deadlocks); shorter: later,
        sharper avoidance.
    neighbor_dist_m : float, m, > 0. Only agents whose centres are closer are considered.
        It must exceed the distance covered within the horizon plus two radii to be safe.
    max_neighbors : int, >= 1. At most this many nearest neighbours are considered.
    radius_padding_m : float, m, >= 0. Added to the enclosing-circle radius.
    pad_to_margin : bool. Also pad each agent's disc by :func:`margin_padding` of its footprint
        (``orca-margin``), so that no control point enters an identical neighbour's margin.
    perturbation_mps : float, m/s, >= 0. Largest magnitude of the per-step random perturbation
        of the preferred velocity (deadlock breaking); 0 disables it.
    """

    time_horizon_s: float = 2.0
    neighbor_dist_m: float = 15.0
    max_neighbors: int = 16
    radius_padding_m: float = 0.0
    perturbation_mps: float = 0.01
    pad_to_margin: bool = False

    def __post_init__(self):
        """Raise :class:`~furniture_dsm.errors.ConfigError` (a ValueError) on a field out of bounds."""
        for name in ("time_horizon_s", "neighbor_dist_m"):
            check_number(getattr(self, name), "OrcaParams", name, gt=0.0)
        for name in ("radius_padding_m", "perturbation_mps"):
            check_number(getattr(self, name), "OrcaParams", name, ge=0.0)
        check_number(self.max_neighbors, "OrcaParams", "max_neighbors", ge=1, integer=True)


def enclosing_radius(footprint: Shape) -> float:
    """Radius (m) of the smallest circle about the centre enclosing the true footprint."""
    return footprint.enclosing_radius


def margin_padding(footprint: Shape) -> float:
    """Padding (m) after which ORCA discs keep every control point out of an identical neighbour's margin.

    A control point is within ``rho = max |cp|`` of its centre and the neighbour's footprint
    within ``R = enclosing_radius`` of its centre, so the point keeps
    ``|c_a - c_b| - rho - R`` from it. Discs of radius ``(rho + R + margin) / 2`` kept apart
    make that at least the margin. Bed 2 x 1, margin 0.9, rho 0.4: 1.209 m, padding 0.091 m.
    """
    rho = float(np.max(np.hypot(*footprint.control_points_array.T)))
    r = enclosing_radius(footprint)
    return max(0.0, 0.5 * (rho + r + footprint.margin) - r)


@njit
def turn_rate(yaw, goal_yaw, symmetric, max_angular, dt):
    """Turn toward the goal heading at the angular limit without overshooting (rad/s), one agent.

    ``omega = clip(err / dt, -max_angular, max_angular)`` with ``err`` the heading error to the
    nearer equivalent goal heading (``symmetric``: pi-symmetric rectangles; the law's kernel).
    """
    return min(max(heading_error_kernel(yaw, goal_yaw, symmetric) / dt, -max_angular), max_angular)


def _turn_rate_elementwise(yaw, goal_yaw, symmetric, max_angular, dt):
    return turn_rate(yaw, goal_yaw, symmetric, max_angular, dt)


_heading_rate_ufunc = vectorize(_turn_rate_elementwise)


def heading_rate(yaw, goal_yaw, symmetric, max_angular: float, dt: float):
    """:func:`turn_rate` of every agent (broadcasting), rad/s."""
    return _heading_rate_ufunc(np.asarray(yaw, float), np.asarray(goal_yaw, float), np.asarray(symmetric, bool),
                               float(max_angular), float(dt))


@njit
def _at_goals(pose, goal, symmetric, position_tolerance, yaw_tolerance):
    """Every agent at its goal (:func:`furniture_dsm.law.arrival.arrived_kernel`, as everywhere), in
    ORCA's compiled step loop."""
    for i in range(pose.shape[0]):
        if not arrived_kernel(pose[i, 0], pose[i, 1], pose[i, 2], goal[i, 0], goal[i, 1], goal[i, 2], symmetric[i],
                              position_tolerance, yaw_tolerance, False):
            return False
    return True


@njit
def _command(pose, goal, symmetric, gain, max_speed, max_angular, dt, noise, noise_max, pref, omega, yaw_next):
    """One ORCA step's inputs: the preferred velocities ``pref`` (N, 2) (the linear attractor of Eq 1
    clipped to ``max_speed``, plus the perturbation of uniforms ``noise`` (2, N): angle, magnitude),
    the turn rates ``omega`` (N,) and the headings after the step ``yaw_next`` (N,)."""
    for i in range(pose.shape[0]):
        px = gain * (goal[i, 0] - pose[i, 0])
        py = gain * (goal[i, 1] - pose[i, 1])
        speed = math.hypot(px, py)
        scale = min(1.0, max_speed / (speed if speed > 0 else 1.0))
        angle = 2.0 * math.pi * noise[0, i]
        mag = noise_max * noise[1, i]
        pref[i, 0] = px * scale + mag * math.cos(angle)
        pref[i, 1] = py * scale + mag * math.sin(angle)
        omega[i] = turn_rate(pose[i, 2], goal[i, 2], symmetric[i], max_angular, dt)
        yaw_next[i] = wrap(pose[i, 2] + omega[i] * dt)


class _Perturbation:
    """Uniforms of the per-step random perturbation of the preferred velocities: (2, N) per :meth:`next`
    (angles then magnitudes, as fractions of 2 pi and of the largest magnitude).

    Each step draws N uniform angles then N uniform magnitudes from ``rng``; the draws are made a
    block of steps at a time, which yields the same numbers in the same order as drawing them step
    by step. Without a perturbation nothing is drawn.
    """

    BLOCK = 64

    def __init__(self, rng: np.random.Generator, n: int, magnitude: float):
        self.rng, self.n, self.magnitude = rng, n, magnitude
        self._zeros = np.zeros((2, n))
        self._block = np.empty((0, 2, n))
        self._k = 0

    def next(self) -> np.ndarray:
        if self.magnitude <= 0:
            return self._zeros
        if self._k == len(self._block):
            self._block = self.rng.random((self.BLOCK, 2, self.n))
            self._k = 0
        self._k += 1
        return self._block[self._k - 1]


class OrcaSimulation:
    """ORCA's :class:`~furniture_sim.simulator.Stepper`: RVO2 (pyrvo) moves the discs, each bed turns in
    place (:func:`turn_rate`); :func:`~furniture_sim.simulator.run` steps it as it steps the DSM laws.

    Phase 1 (:meth:`step_commands`) hands the preferred velocities (Eq 1 clipped, plus the perturbation)
    to RVO2 and takes the velocities it chose; RVO2 integrates its discs in the same call, and phase 2
    (:meth:`advance`) takes their positions, with the headings turned at the chosen rates.

    Raises
    ------
    ValueError
        An agent is not controlled (ORCA assumes every agent reciprocates).
    """

    def __init__(self, scenario: Scenario, params: Params, orca: OrcaParams = OrcaParams(),
                 rng: Optional[np.random.Generator] = None):
        import pyrvo  # installed with --no-deps; imported here so the DSM tools never need it

        if not all(a.controlled for a in scenario.agents):
            raise ValueError(f"{scenario.source}: the orca baseline needs every agent controlled")
        self.params, self.orca, self.dt = params, orca, scenario.dt
        bodies = scenario_bodies(scenario, params)
        self.goal = np.array([a.goal for a in scenario.agents], float)
        self.n = n = len(scenario.agents)
        self.rvo = pyrvo.RVOSimulator()
        self.rvo.set_time_step(self.dt)
        lim = params.limits
        for a in scenario.agents:
            radius = enclosing_radius(a.footprint) + orca.radius_padding_m
            if orca.pad_to_margin:
                radius += margin_padding(a.footprint)
            self.rvo.add_agent((a.start[0], a.start[1]), orca.neighbor_dist_m, int(orca.max_neighbors),
                               orca.time_horizon_s, orca.time_horizon_s, radius, lim.max_linear_speed)
        self.t = 0.0
        self.pose = bodies.pose.copy()
        self.symmetric = np.ascontiguousarray(bodies.symmetric, bool)
        self._min_gamma = GammaProbe(bodies)
        self._noise = _Perturbation(np.random.default_rng(0) if rng is None else rng, n, orca.perturbation_mps)
        self._pref, self._yaw_next = np.empty((n, 2)), np.empty(n)

    def step_commands(self) -> StepCommands:
        """Phase 1: RVO2's velocities and the turn rates from the current state (RVO2 also moves its discs)."""
        lim, twist = self.params.limits, np.zeros((self.n, 3))
        collided = bool(self._min_gamma(self.pose) < 1.0)
        _command(self.pose, self.goal, self.symmetric, self.params.modulation.linear_gain, lim.max_linear_speed,
                 lim.max_angular_speed, self.dt, self._noise.next(), self.orca.perturbation_mps, self._pref,
                 twist[:, 2], self._yaw_next)
        for i, v in enumerate(self._pref.tolist()):  # python floats: pybind11 converts them without numpy's overhead
            self.rvo.set_agent_pref_velocity(i, (v[0], v[1]))
        self.rvo.do_step()
        twist[:, :2] = [self.rvo.get_agent_velocity(i).to_tuple() for i in range(self.n)]
        return StepCommands(twist, 0, collided)

    def converged(self) -> bool:
        """Every agent at its goal (full pose)."""
        tol = self.params.convergence
        return bool(_at_goals(self.pose, self.goal, self.symmetric, tol.position_tolerance, tol.yaw_tolerance))

    def at_fixed_point(self, twist) -> bool:
        """Never: the perturbation keeps moving the discs (the run ends converged or at its budget)."""
        return False

    def advance(self, twist) -> None:
        """Phase 2: the discs where RVO2 moved them, the headings turned at the chosen rates."""
        self.pose[:, :2] = [self.rvo.get_agent_position(i).to_tuple() for i in range(self.n)]
        self.pose[:, 2] = self._yaw_next
        self.t += self.dt


def simulate_orca(
    scenario: Scenario,
    params: Params,
    orca: OrcaParams = OrcaParams(),
    *,
    rng: Optional[np.random.Generator] = None,
    max_steps: Optional[int] = None,
    stop_on_collision: bool = False,
) -> SimResult:
    """Run ``scenario`` with ORCA and record it like :func:`~furniture_sim.simulator.simulate`
    (:func:`~furniture_sim.simulator.run` of an :class:`OrcaSimulation`).

    Parameters
    ----------
    scenario : Scenario whose agents are all controlled (ORCA assumes every agent reciprocates).
    params : Params: speed limits, linear gain of the preferred velocity, convergence tolerances.
    orca : OrcaParams.
    rng : stream of the deadlock perturbation (default: a fixed seed); pass
        ``generator.scenario_rng(seed, n, index, PERTURBATION_STREAM)`` in campaigns.
    max_steps : step budget (default ``scenario.max_steps``).
    stop_on_collision : end at the first virtual collision (a control point inside another
        agent's margin), as the DSM evaluation does.

    Returns
    -------
    SimResult. ``stopped_by`` is ``converged`` (full pose), ``max_steps`` or ``collision``;
    ``emergency_stops`` is 0 (ORCA has none).

    Raises
    ------
    ValueError
        An agent is not controlled.
    """
    return run(OrcaSimulation(scenario, params, orca, rng), scenario, max_steps=max_steps,
               stop_on_collision=stop_on_collision, stop_when_still=False)
