"""Random scenarios of the quantitative comparison (Sec VII-D, Fig 8-9): N beds in an open ward.

(A third family, ``rooms``, puts beds between walls: corridors, doors and wards; it is
:mod:`furniture_sim.rooms`, registered in :data:`FAMILIES` here.)

Two scene families sample start and goal poses of N beds 2 m x 1 m (margin 0.9 m, the default
control points +-0.4 m) in an 11 m x 9 m area centred on the origin, no walls:

- ``ours`` (:class:`GeneratorConfig`): centres uniform in the area, yaw uniform in (-pi, pi],
  each footprint at least ``clearance_m`` (0.8 m) from every footprint already placed. Sparser,
  hence easier, than the paper's scenes.
- ``paper`` (:class:`PaperGeneratorConfig`): as the authors' generator samples (spec-notes,
  'Evaluation', measured on their code): centres on a 40 x 40 grid of the area, yaw uniform in
  [-3.15, 3.15], a new centre never within 1.5 m of a footprint already placed. Footprints never
  overlap (a bed's half diagonal is 1.118 m < 1.5 m) but gaps go down to 1.5 - 1.118 = 0.38 m.

In both, starts are placed one after another, then goals the same way among goals, independently
of the starts (a start may overlap another agent's goal: the agents must sort it out, as in the
paper). If an agent finds no place within ``max_attempts`` draws, the whole set is redrawn (the
stream continues, so this stays deterministic).

Each scenario is a pure function of ``(family, seed, n_agents, index)``: its random stream is
``numpy.random.SeedSequence([seed, n_agents, index])``, so scenario 17 of size 6 is the same
whatever else is generated, in whatever order, on however many workers.

Why a 0.8 m placement clearance in ``ours`` (``DEFAULT_CLEARANCE_M``): every point of a bed is at
least ``w/2 = 0.5 m`` from its long side, so with a footprint gap ``g`` each control point (and
the centre) lies at least ``g + 0.5`` from the other bed and has ``Gamma >= g + 0.5 - margin + 1``.
With ``g = 0.8`` that is ``Gamma >= 1.4``. The goal set must be a rest point of the control laws
*at the convergence tolerance*, not only at the exact goals: within ``d`` of its goal an agent's
critical Gamma is ``Gamma_c(d) = 1.2 + 0.8 d`` (Eq 13), 1.4 at d = 0.25 m, so a gap of 0.8 m
keeps every agent that is within 0.25 m of its goal out of its neighbours' critical regions. With
the 0.6 m we used first (Gamma >= 1.2 = Gamma_min), neighbours at their goals pushed an arriving
agent back to where Gamma_c(d) equals their Gamma, up to 0.1 m and more from its goal, and it
never converged (visible as agents jittering 0.1-0.2 m from their goals at the step budget).
At the start no agent is in virtual collision or emergency stop either. In the ``paper`` family
97 % of the 10-bed scenes have some start or goal gap under 0.8 m (0.38 m at the least, where a
control point can sit inside a neighbour's margin, Gamma >= 0.98): that is the paper's setting.
About 1 scene in 400 of the ``paper`` family has a control point inside a neighbour's margin at
the start (a virtual collision at step 0, whatever the law) or at the goals; such draws are kept,
as the authors keep them, and the campaign names them (results.csv ``scene_inside_margin``,
:func:`furniture_sim.metrics.inside_margin`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import ClassVar, Iterator, Sequence

import numpy as np

from furniture_dsm.law import Rectangle, obstacle_field, wrap_angle
from furniture_dsm.spec import check_number

from .metric_kernels import cross_clearance
from furniture_dsm.scenario import DEFAULT_DT, DEFAULT_MAX_STEPS, MAX_DT, Scenario, scenario_from_dict

__all__ = [
    "DEFAULT_CLEARANCE_M",
    "SceneConfig",
    "GeneratorConfig",
    "PaperGeneratorConfig",
    "FAMILIES",
    "scene_config",
    "scenario_rng",
    "sample_poses",
    "random_scenario_dict",
    "random_scenario",
]

#: Smallest gap between true footprints at placement in ``ours`` (m); derivation in the module docstring.
DEFAULT_CLEARANCE_M = 0.8
#: Draws per agent before the whole set of poses is redrawn.
DEFAULT_MAX_ATTEMPTS = 2000
#: Redraws of a whole set before giving up (only reachable with an impossible density).
DEFAULT_MAX_RESTARTS = 100
#: Candidate poses drawn and tested at once.
_BATCH = 32


@dataclass(frozen=True)
class SceneConfig:
    """What every scene family shares: the ward, the bed, the placement budget, the run settings.

    Attributes
    ----------
    area_x_m, area_y_m : float, m. Size of the spawn area of the centres, centred on the origin
        (11 x 9; a footprint may stick out of it by up to its half diagonal).
    length_m, width_m : float, m. Bed footprint (2 x 1), long axis along body x.
    margin_m : float, m. Bed margin (0.9).
    max_attempts : int, >= 1. Draws per agent before the set is redrawn (rounded up to a batch).
    max_restarts : int, >= 1. Redraws of the set before :func:`sample_poses` raises.
    dt_s : float, s, in (0, 1]. Integration step written into the scenario (0.05).
    max_steps : int. Step budget written into the scenario (1000, i.e. 50 s).
    """

    #: The family's name (``furniture-eval --scenes``, results.csv's ``scenes`` column).
    family: ClassVar[str] = ""
    #: Every scene is beds only, all controlled, no walls: every law of a campaign runs each one, so the
    #: campaign asks no scene whether a law supports it (``Contender.unsupported``).
    plain: ClassVar[bool] = True

    area_x_m: float = 11.0
    area_y_m: float = 9.0
    length_m: float = 2.0
    width_m: float = 1.0
    margin_m: float = 0.9
    max_attempts: int = DEFAULT_MAX_ATTEMPTS
    max_restarts: int = DEFAULT_MAX_RESTARTS
    dt_s: float = DEFAULT_DT
    max_steps: int = DEFAULT_MAX_STEPS

    def __post_init__(self):
        """Raise :class:`~furniture_dsm.errors.ConfigError` (a ValueError) on a field out of bounds."""
        for name in ("area_x_m", "area_y_m", "length_m", "width_m"):
            check_number(getattr(self, name), type(self).__name__, name, gt=0.0)
        check_number(self.dt_s, type(self).__name__, "dt_s", gt=0.0, le=MAX_DT)
        check_number(self.margin_m, type(self).__name__, "margin_m", ge=0.0)
        for name in ("max_attempts", "max_restarts", "max_steps"):
            check_number(getattr(self, name), type(self).__name__, name, ge=1, integer=True)

    @cached_property
    def footprint(self) -> Rectangle:
        """The bed footprint (default control points)."""
        return Rectangle(self.length_m, self.width_m, self.margin_m)

    @property
    def half_area(self) -> np.ndarray:
        """(2,) half sizes of the spawn area (m)."""
        return np.array([self.area_x_m, self.area_y_m]) / 2.0

    def keys(self, agents: Sequence[int], scenarios: int) -> Iterator[tuple[int, int]]:
        """A campaign's scenes as ``(n_agents, index)`` for ``--agents`` and ``--scenarios``: every N, and
        ``scenarios`` scenes of each."""
        return ((n, i) for n in agents for i in range(scenarios))

    def kind(self, index: int) -> str:
        """The kind of scene ``index`` (results.csv's ``scene_kind``; '' for a family of one kind)."""
        return ""

    def scenario_dict(self, rng: np.random.Generator, n_agents: int, index: int, law: str) -> dict:
        """The scenario mapping of scene ``index`` from its stream ``rng``: ``n_agents`` beds, starts drawn
        first, then goals (:func:`sample_poses`), named ``bed0`` .. ``bed{N-1}``."""
        starts = sample_poses(rng, n_agents, self)
        goals = sample_poses(rng, n_agents, self)
        agents = [
            {
                "name": f"bed{i}",
                "shape": "rectangle",
                "length": self.length_m,
                "width": self.width_m,
                "margin": self.margin_m,
                "start": [float(v) for v in starts[i]],
                "goal": [float(v) for v in goals[i]],
            }
            for i in range(n_agents)
        ]
        return {"dt": self.dt_s, "max_steps": int(self.max_steps), "law": law, "agents": agents}

    def draw(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """(count, 3) candidate poses [x, y, yaw] (m, m, rad), independent draws."""
        raise NotImplementedError

    def clear(self, candidates: np.ndarray, placed: np.ndarray) -> np.ndarray:
        """(B,) bool: which candidate poses (B, 3) may join the placed poses (k >= 1, 3)."""
        raise NotImplementedError

    def describe(self) -> str:
        """One line for reports."""
        raise NotImplementedError


@dataclass(frozen=True)
class GeneratorConfig(SceneConfig):
    """Family ``ours``: uniform centres and yaws, ``clearance_m`` between footprints (see the module).

    Attributes
    ----------
    clearance_m : float, m, >= 0. Smallest gap between start footprints, and between goal
        footprints. Raising it makes scenarios sparser and easier; below ~0.4 m some goal
        sets put control points inside a neighbour's margin.
    (the others: :class:`SceneConfig`)
    """

    family: ClassVar[str] = "ours"

    clearance_m: float = DEFAULT_CLEARANCE_M

    def __post_init__(self):
        super().__post_init__()
        check_number(self.clearance_m, type(self).__name__, "clearance_m", ge=0.0)

    def draw(self, rng: np.random.Generator, count: int) -> np.ndarray:
        cand = np.empty((count, 3))
        cand[:, :2] = rng.uniform(-self.half_area, self.half_area, size=(count, 2))
        cand[:, 2] = wrap_angle(rng.uniform(-np.pi, np.pi, size=count))
        return cand

    def clear(self, candidates: np.ndarray, placed: np.ndarray) -> np.ndarray:
        b, k = len(candidates), len(placed)
        he = np.ascontiguousarray(np.broadcast_to(self.footprint.half_extents, (max(b, k), 2)))
        rounding = np.zeros(max(b, k))
        gap = np.empty((b, k))
        cross_clearance(candidates, he[:b], rounding[:b], np.ascontiguousarray(placed), he[:k], rounding[:k], gap)
        return (gap >= self.clearance_m).all(axis=1)

    def describe(self) -> str:
        return (f"ours: centres uniform in {self.area_x_m:g} m x {self.area_y_m:g} m, yaw uniform, "
                f">= {self.clearance_m:g} m between footprints")


@dataclass(frozen=True)
class PaperGeneratorConfig(SceneConfig):
    """Family ``paper``: the authors' sampling (spec-notes, 'Evaluation'; see the module).

    Attributes
    ----------
    grid_points : int, >= 2. Centres are drawn uniformly from a ``grid_points`` x ``grid_points``
        grid spanning the area edge to edge (40 x 40: steps of 0.28 m x 0.23 m).
    yaw_limit_rad : float, rad, > 0. Yaw drawn uniform in [-limit, limit] (3.15, slightly more
        than pi, as the authors do), then wrapped to (-pi, pi] (the same pose).
    centre_clearance_m : float, m, > 0. A new centre keeps at least this distance from every
        true footprint already placed (1.5). Above the bed's half diagonal no two footprints
        overlap; the smallest gap is this minus the half diagonal (0.38 m).
    (the others: :class:`SceneConfig`)
    """

    family: ClassVar[str] = "paper"

    grid_points: int = 40
    yaw_limit_rad: float = 3.15
    centre_clearance_m: float = 1.5

    def __post_init__(self):
        super().__post_init__()
        check_number(self.grid_points, type(self).__name__, "grid_points", ge=2, integer=True)
        for name in ("yaw_limit_rad", "centre_clearance_m"):
            check_number(getattr(self, name), type(self).__name__, name, gt=0.0)

    @property
    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        """The centre grid: x values (grid_points,), y values (grid_points,), m."""
        hx, hy = self.half_area
        return np.linspace(-hx, hx, self.grid_points), np.linspace(-hy, hy, self.grid_points)

    def draw(self, rng: np.random.Generator, count: int) -> np.ndarray:
        gx, gy = self.grid
        cand = np.empty((count, 3))
        cand[:, 0] = gx[rng.integers(0, self.grid_points, size=count)]
        cand[:, 1] = gy[rng.integers(0, self.grid_points, size=count)]
        cand[:, 2] = wrap_angle(rng.uniform(-self.yaw_limit_rad, self.yaw_limit_rad, size=count))
        return cand

    def clear(self, candidates: np.ndarray, placed: np.ndarray) -> np.ndarray:
        bed = self.footprint
        # signed distance from each candidate centre to each placed true footprint (the law's kernel, no margin)
        sd = obstacle_field(candidates[:, :2], placed[None, :, :2], placed[None, :, 2],
                            bed.kernel_params[None, None], bed.kernel).sd  # (B, k)
        return (sd >= self.centre_clearance_m).all(axis=1)

    def describe(self) -> str:
        return (f"paper: centres on a {self.grid_points} x {self.grid_points} grid of {self.area_x_m:g} m x "
                f"{self.area_y_m:g} m, yaw uniform in [-{self.yaw_limit_rad:g}, {self.yaw_limit_rad:g}], "
                f"each centre >= {self.centre_clearance_m:g} m from every footprint placed before")


from .rooms import RoomsConfig  # noqa: E402 - rooms builds on SceneConfig, defined above

#: The scene families by name (``furniture-eval --scenes``): ``rooms`` (walls) is :mod:`furniture_sim.rooms`.
FAMILIES: dict[str, type[SceneConfig]] = {c.family: c for c in (GeneratorConfig, PaperGeneratorConfig, RoomsConfig)}


def scene_config(family: str) -> SceneConfig:
    """The default configuration of a scene family; ``ValueError`` names the known ones."""
    if family not in FAMILIES:
        raise ValueError(f"unknown scene family {family!r} (expected one of {', '.join(FAMILIES)})")
    return FAMILIES[family]()


def scenario_rng(seed: int, n_agents: int, index: int, *extra: int) -> np.random.Generator:
    """The random stream of scenario ``index`` of size ``n_agents`` under ``seed`` (all ints >= 0).

    ``extra`` keys a further independent stream of the same scenario (e.g. ORCA's perturbation).
    """
    keys = (seed, n_agents, index, *extra)
    if any(int(k) != k or k < 0 for k in keys):
        raise ValueError(f"seed, n_agents, index must be integers >= 0, got {keys}")
    return np.random.default_rng(np.random.SeedSequence([int(k) for k in keys]))


def _place(rng: np.random.Generator, n: int, config: SceneConfig) -> np.ndarray | None:
    """One attempt at n poses accepted by ``config.clear``; None if an agent found no place.

    Candidates are drawn in batches of ``_BATCH`` and tested at once (vectorised); the first
    one accepted is taken, the rest of the batch discarded (rejection sampling, one draw at a time
    in effect).
    """
    poses = np.empty((n, 3))
    for k in range(n):
        found = None
        for _ in range(-(-config.max_attempts // _BATCH)):
            cand = config.draw(rng, _BATCH)
            if k == 0:
                found = cand[0]
                break
            ok = np.flatnonzero(config.clear(cand, poses[:k]))
            if ok.size:
                found = cand[ok[0]]
                break
        if found is None:
            return None
        poses[k] = found
    return poses


def sample_poses(rng: np.random.Generator, n: int, config: SceneConfig) -> np.ndarray:
    """(n, 3) poses [x, y, yaw] (m, m, rad, yaw in (-pi, pi]) placed by ``config``'s family.

    Raises
    ------
    RuntimeError
        No placement found in ``max_restarts`` redraws (density too high for the area).
    """
    for _ in range(config.max_restarts):
        poses = _place(rng, n, config)
        if poses is not None:
            return poses
    raise RuntimeError(f"cannot place {n} beds ({config.describe()}) after {config.max_restarts} redraws")


def random_scenario_dict(seed: int, n_agents: int, index: int, config: SceneConfig = GeneratorConfig(),
                         law: str = "safe-hdsm") -> dict:
    """The scenario mapping (the YAML schema of :mod:`furniture_dsm.scenario`) of one random scenario
    of ``config``'s family (default ``ours``), from the stream :func:`scenario_rng` ``(seed, n_agents,
    index)`` (:meth:`SceneConfig.scenario_dict`: for ``ours`` and ``paper`` starts are drawn first,
    then goals; agents are named ``bed0`` .. ``bed{N-1}``).
    """
    if n_agents < 1:
        raise ValueError(f"n_agents: must be >= 1, got {n_agents}")
    return config.scenario_dict(scenario_rng(seed, n_agents, index), n_agents, index, law)


def random_scenario(seed: int, n_agents: int, index: int, config: SceneConfig = GeneratorConfig(),
                    law: str = "safe-hdsm") -> Scenario:
    """Random scenario ``index`` of size ``n_agents`` under ``seed``, validated into a :class:`Scenario`."""
    data = random_scenario_dict(seed, n_agents, index, config, law)
    return scenario_from_dict(data, source=f"random({config.family}, seed={seed}, n={n_agents}, index={index})")
