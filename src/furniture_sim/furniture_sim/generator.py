"""Random scenarios of the quantitative comparison (Sec VII-D, Fig 8-9): N beds in an open ward.

Each scenario is a pure function of ``(seed, n_agents, index)``: its random stream is
``numpy.random.SeedSequence([seed, n_agents, index])``, so scenario 17 of size 6 is the same
whatever else is generated, in whatever order, on however many workers.

Sampling (spec-notes, 'Evaluation'):

- N beds 2 m x 1 m with a 0.9 m margin, control points the default ones (+-0.4 m).
- Start and goal *centres* uniform in an 11 m x 9 m area centred on the origin (a footprint may
  stick out of it by up to its half diagonal); yaw uniform in (-pi, pi]. No walls.
- Starts are placed one after another, each redrawn until its true footprint keeps at least
  ``clearance_m`` from every start already placed; goals the same among goals (a start may
  overlap another agent's goal: the agents must then sort it out, as in the paper).
- If an agent finds no place within ``max_attempts`` draws, the whole set is redrawn (the
  stream continues, so this stays deterministic).

Why a 0.8 m placement clearance (``DEFAULT_CLEARANCE_M``): every point of a bed is at least
``w/2 = 0.5 m`` from its long side, so with a footprint gap ``g`` each control point (and the
centre) lies at least ``g + 0.5`` from the other bed and has ``Gamma >= g + 0.5 - margin + 1``.
With ``g = 0.8`` that is ``Gamma >= 1.4``. The goal set must be a rest point of the control laws
*at the convergence tolerance*, not only at the exact goals: within ``d`` of its goal an agent's
critical Gamma is ``Gamma_c(d) = 1.2 + 0.8 d`` (Eq 13), 1.4 at d = 0.25 m, so a gap of 0.8 m
keeps every agent that is within 0.25 m of its goal out of its neighbours' critical regions. With
the 0.6 m we used first (Gamma >= 1.2 = Gamma_min), neighbours at their goals pushed an arriving
agent back to where Gamma_c(d) equals their Gamma, up to 0.1 m and more from its goal, and it
never converged (visible as agents jittering 0.1-0.2 m from their goals at the step budget).
At the start no agent is in virtual collision or emergency stop either. The authors' generator
enforced no clearance at all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from furniture_dsm.law import Rectangle, footprint_distance, wrap_angle

from .scenario import DEFAULT_DT, DEFAULT_MAX_STEPS, Scenario, scenario_from_dict

__all__ = [
    "DEFAULT_CLEARANCE_M",
    "GeneratorConfig",
    "scenario_rng",
    "sample_poses",
    "random_scenario_dict",
    "random_scenario",
]

#: Smallest gap between true footprints at placement (m); derivation in the module docstring.
DEFAULT_CLEARANCE_M = 0.8
#: Draws per agent before the whole set of poses is redrawn.
DEFAULT_MAX_ATTEMPTS = 2000
#: Redraws of a whole set before giving up (only reachable with an impossible density).
DEFAULT_MAX_RESTARTS = 100
#: Candidate poses drawn and tested at once.
_BATCH = 32


@dataclass(frozen=True)
class GeneratorConfig:
    """Parameters of the random scenarios (Sec VII-D).

    Attributes
    ----------
    area_x_m, area_y_m : float, m. Size of the spawn area, centred on the origin (11 x 9).
    length_m, width_m : float, m. Bed footprint (2 x 1), long axis along body x.
    margin_m : float, m. Bed margin (0.9).
    clearance_m : float, m, >= 0. Smallest gap between start footprints, and between goal
        footprints. Raising it makes scenarios sparser and easier; below ~0.4 m some goal
        sets put control points inside a neighbour's margin.
    max_attempts : int, >= 1. Draws per agent before the set is redrawn (rounded up to a batch).
    max_restarts : int, >= 1. Redraws of the set before :func:`sample_poses` raises.
    dt_s : float, s. Integration step written into the scenario (0.05).
    max_steps : int. Step budget written into the scenario (1000, i.e. 50 s).
    """

    area_x_m: float = 11.0
    area_y_m: float = 9.0
    length_m: float = 2.0
    width_m: float = 1.0
    margin_m: float = 0.9
    clearance_m: float = DEFAULT_CLEARANCE_M
    max_attempts: int = DEFAULT_MAX_ATTEMPTS
    max_restarts: int = DEFAULT_MAX_RESTARTS
    dt_s: float = DEFAULT_DT
    max_steps: int = DEFAULT_MAX_STEPS

    def __post_init__(self):
        for name in ("area_x_m", "area_y_m", "length_m", "width_m", "dt_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be > 0, got {v!r}")
        for name in ("margin_m", "clearance_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be >= 0, got {v!r}")
        for name in ("max_attempts", "max_restarts", "max_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: must be >= 1")

    @property
    def footprint(self) -> Rectangle:
        """The bed footprint (default control points)."""
        return Rectangle(self.length_m, self.width_m, self.margin_m)


def scenario_rng(seed: int, n_agents: int, index: int, *extra: int) -> np.random.Generator:
    """The random stream of scenario ``index`` of size ``n_agents`` under ``seed`` (all ints >= 0).

    ``extra`` keys a further independent stream of the same scenario (e.g. ORCA's perturbation).
    """
    keys = (seed, n_agents, index, *extra)
    if any(int(k) != k or k < 0 for k in keys):
        raise ValueError(f"seed, n_agents, index must be integers >= 0, got {keys}")
    return np.random.default_rng(np.random.SeedSequence([int(k) for k in keys]))


def _place(rng: np.random.Generator, n: int, config: GeneratorConfig) -> np.ndarray | None:
    """One attempt at n poses with pairwise clearance; None if an agent found no place.

    Candidates are drawn in batches of ``_BATCH`` and tested at once (vectorised); the first
    one clear of every placed footprint is taken, the rest of the batch discarded.
    """
    he = config.footprint.half_extents
    half = np.array([config.area_x_m, config.area_y_m]) / 2.0
    reach = 2.0 * float(np.hypot(*he)) + config.clearance_m  # centre distance beyond which beds are clear
    poses = np.empty((n, 3))
    for k in range(n):
        found = None
        for _ in range(-(-config.max_attempts // _BATCH)):
            cand = np.empty((_BATCH, 3))
            cand[:, :2] = rng.uniform(-half, half, size=(_BATCH, 2))
            cand[:, 2] = wrap_angle(rng.uniform(-np.pi, np.pi, size=_BATCH))
            if k == 0:
                found = cand[0]
                break
            centre_gap = np.hypot(cand[:, None, 0] - poses[None, :k, 0], cand[:, None, 1] - poses[None, :k, 1])
            clear = centre_gap >= reach  # far apart whatever the headings: no exact test needed
            near = np.nonzero(~clear)
            if near[0].size:
                q = near[0].size
                gap = footprint_distance(cand[near[0]], np.broadcast_to(he, (q, 2)), np.zeros(q),
                                         poses[near[1]], np.broadcast_to(he, (q, 2)), np.zeros(q))
                clear[near] = gap >= config.clearance_m
            ok = np.flatnonzero(clear.all(axis=1))
            if ok.size:
                found = cand[ok[0]]
                break
        if found is None:
            return None
        poses[k] = found
    return poses


def sample_poses(rng: np.random.Generator, n: int, config: GeneratorConfig) -> np.ndarray:
    """(n, 3) poses [x, y, yaw] (m, m, rad, yaw in (-pi, pi]) whose footprints keep ``clearance_m``.

    Raises
    ------
    RuntimeError
        No placement found in ``max_restarts`` redraws (density too high for the area).
    """
    for _ in range(config.max_restarts):
        poses = _place(rng, n, config)
        if poses is not None:
            return poses
    raise RuntimeError(f"cannot place {n} beds {config.clearance_m} m apart in "
                       f"{config.area_x_m} x {config.area_y_m} m after {config.max_restarts} redraws")


def random_scenario_dict(seed: int, n_agents: int, index: int, config: GeneratorConfig = GeneratorConfig(),
                         algorithm: str = "safe-hdsm") -> dict:
    """The scenario mapping (the YAML schema of :mod:`furniture_sim.scenario`) of one random scenario.

    Starts are drawn first, then goals, from :func:`scenario_rng` ``(seed, n_agents, index)``.
    Agents are named ``bed0`` .. ``bed{N-1}``.
    """
    if n_agents < 1:
        raise ValueError(f"n_agents: must be >= 1, got {n_agents}")
    rng = scenario_rng(seed, n_agents, index)
    starts = sample_poses(rng, n_agents, config)
    goals = sample_poses(rng, n_agents, config)
    agents = [
        {
            "name": f"bed{i}",
            "shape": "rectangle",
            "length": config.length_m,
            "width": config.width_m,
            "margin": config.margin_m,
            "start": [float(v) for v in starts[i]],
            "goal": [float(v) for v in goals[i]],
        }
        for i in range(n_agents)
    ]
    return {"dt": config.dt_s, "max_steps": int(config.max_steps), "algorithm": algorithm, "agents": agents}


def random_scenario(seed: int, n_agents: int, index: int, config: GeneratorConfig = GeneratorConfig(),
                    algorithm: str = "safe-hdsm") -> Scenario:
    """Random scenario ``index`` of size ``n_agents`` under ``seed``, validated into a :class:`Scenario`."""
    data = random_scenario_dict(seed, n_agents, index, config, algorithm)
    return scenario_from_dict(data, source=f"random(seed={seed}, n={n_agents}, index={index})")
