"""Control-law parameters: frozen, validated dataclasses loaded from ``config/params.yaml``.

The defaults below are the values of the paper (Sec VII) and of ``spec-notes.md``; the shipped
``config/params.yaml`` repeats them (a test keeps the two identical), so a user edits the YAML,
never the code. Every field carries its :class:`~furniture_dsm.spec.Spec` (unit, meaning, bounds)
in its metadata, :func:`param_specs` lists them with their dotted names (the README's table is
written from it), and :func:`load_params` checks every one, raising
:class:`~furniture_dsm.errors.ConfigError` naming the file, the field and the problem.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

from ..errors import ConfigError, read_yaml
from ..spec import Spec, check, check_mapping
from .laws import LAW_DESCRIPTIONS, RECOMMENDED_LAW, law_key, resolve_law

__all__ = [
    "LAW_DESCRIPTIONS",
    "RECOMMENDED_LAW",
    "UrgencyParams",
    "ModulationParams",
    "DragParams",
    "SafetyParams",
    "LimitParams",
    "InputParams",
    "ConvergenceParams",
    "PerceptionParams",
    "RoutingParams",
    "Params",
    "param_specs",
    "load_params",
    "params_from_dict",
    "params_to_dict",
    "check_law",
    "config_dir",
    "default_params_path",
]

def _p(default, unit: str, doc: str, *, gt=None, ge=None, lt=None, le=None):
    """A dataclass field whose metadata holds its :class:`~furniture_dsm.spec.Spec` (named on use)."""
    kind = "bool" if isinstance(default, bool) else "int" if isinstance(default, int) else "float"
    return field(default=default, metadata=dict(spec=Spec("", kind, default, unit, doc, gt=gt, ge=ge, lt=lt, le=le)))


@dataclass(frozen=True)
class ModulationParams:
    """Dynamical-system modulation (Eq 2-5, 7)."""

    linear_gain: float = _p(
        1.0, "1/s", "attractor gain k in f = -k (x - x_a) (Eq 1, 9); higher arrives faster, saturates earlier", gt=0.0
    )
    gamma_floor: float = _p(
        1e-3, "-", "smallest Gamma used in (1/Gamma)^p inside an obstacle; bounds the repulsion", gt=0.0, lt=1.0
    )
    weight_epsilon: float = _p(
        1e-6, "-", "floor of (Gamma - 1) in the closeness weights of obstacles and control points", gt=0.0, lt=0.1
    )
    priority_exponent_max: float = _p(
        50.0, "-", "cap on p_self/p_other in Eq 7; beyond it D is the identity to double precision anyway", gt=1.0
    )
    tail_effect: bool = _p(False, "-", "keep modulating when the relative velocity points away from the obstacle")


@dataclass(frozen=True)
class DragParams:
    """Soft decoupling and virtual drag (Eq 9-12)."""

    angular_gain: float = _p(
        3.0, "1/s", "K in omega = K (phi_target - phi) (Eq 9; the authors used 3); higher turns sooner, swings more",
        gt=0.0
    )
    alpha: float = _p(1.5, "m", "goal distance at which the agent starts turning to its goal heading (Eq 12)", gt=0.0)
    k: float = _p(0.01, "m", "k in d/(d+k): makes a1 vanish at the goal (Eq 12)", gt=0.0)
    min_speed_for_heading: float = _p(
        1e-3, "m/s", "below this speed the direction of motion is undefined and phi_d = phi", gt=0.0
    )


@dataclass(frozen=True)
class SafetyParams:
    """Safety module and emergency stop (Eq 13-16), Sec VII values."""

    gamma_stop: float = _p(1.1, "-", "emergency stop when a control point has Gamma <= gamma_stop", gt=1.0)
    gamma_min: float = _p(1.2, "-", "critical Gamma at the goal (Eq 13); must exceed gamma_stop", gt=1.0)
    gamma_max: float = _p(
        2.0, "-", "critical Gamma far from the goal (Eq 13); must exceed gamma_min; larger pushes earlier", gt=1.0
    )
    d_c: float = _p(1.0, "m", "goal distance below which Gamma_c shrinks linearly (Eq 13)", gt=0.0)
    priority_gain_max: float = _p(
        4.0, "-", "largest factor by which a higher-priority neighbour widens Gamma_c - 1 and the push "
        "(1: the paper's priority-blind safety module)", ge=1.0)
    stop_approach_rate: float = _p(
        10.0, "1/s", "a pair may approach the stop zone no faster than this times its Gamma - gamma_stop "
        "(per second), so that no control step jumps across it; larger brakes later", gt=0.0)
    priority_gain_per_decade: float = _p(
        0.5, "-", "factor = 1 + this * log10(p_other / p_self), clipped to [1/max, max]: a person (x1e6) 4, an "
        "urgent bed (x100) 2", ge=0.0)
    wall_factor: float = _p(
        0.5, "-", "a wall's factor in the safety module (a neighbour's is its priority factor): its critical Gamma "
        "is 1 + this * (Gamma_c - 1), its push this times a neighbour's; 1 pushed two beds meeting in a 4 m "
        "corridor to its middle, head-on, and none passed (docs/interpretation.md #40)", gt=0.0, le=1.0)


@dataclass(frozen=True)
class UrgencyParams:
    """yield-hdsm: an agent that makes no progress raises the priority it publishes."""

    progress_speed: float = _p(0.1, "m/s", "an agent coming closer to its goal more slowly than this on average "
                               "counts as stalled (the stall time shrinks by progress / this)", gt=0.0)
    stall_delay_s: float = _p(4.0, "s", "time without progress before the published priority rises; shorter yields "
                                 "sooner but makes paths longer (2 s: +10 % at N = 10)", ge=0.0)
    ramp_s: float = _p(3.0, "s", "time over which it rises to the maximum; shorter yields sooner, more disturbance",
                       gt=0.0)
    max_priority_factor: float = _p(
        100.0, "-", "largest multiple of the base priority (a person's 1e3 stays above a bed's 100)", ge=1.0
    )
    stop_projection_iterations: int = _p(
        4, "-", "passes that remove the approaching part of the velocity in the one-sided stop", ge=1)


@dataclass(frozen=True)
class InputParams:
    """What the law accepts as a neighbour's state. A visible neighbour outside these bounds (or with
    any NaN or infinite field) is never ignored: the agent stops and flags it (``Command.bad_input``)."""

    max_abs_position: float = _p(1.0e4, "m", "largest |x|, |y| of a neighbour's pose", gt=0.0)
    max_abs_yaw: float = _p(1.0e4, "rad", "largest |yaw| of a neighbour's pose (beyond, an angle has lost its "
                            "precision)", gt=0.0)
    max_linear_speed: float = _p(50.0, "m/s", "largest speed of a neighbour", gt=0.0)
    max_angular_speed: float = _p(50.0, "rad/s", "largest |omega| of a neighbour", gt=0.0)
    max_size: float = _p(100.0, "m", "largest footprint extent, margin or control-point arm of a neighbour", gt=0.0)
    priority_range: float = _p(1.0e9, "-", "a neighbour's priority must lie in [1/this, this] (at least 10: a "
                               "range below makes no sense for priorities that span decades, Eq 7)", ge=10.0)


@dataclass(frozen=True)
class LimitParams:
    """Speed limits; every command is bounded by them (Sec VI: 'stretched ... within bounds')."""

    max_linear_speed: float = _p(1.0, "m/s", "bound on |v|", gt=0.0)
    max_angular_speed: float = _p(1.0, "rad/s", "bound on |omega|", gt=0.0)


@dataclass(frozen=True)
class ConvergenceParams:
    """When an agent counts as arrived (rectangles are pi-symmetric)."""

    position_tolerance: float = _p(0.1, "m", "centre within this distance of its goal", gt=0.0)
    yaw_tolerance: float = _p(0.1, "rad", "heading within this angle of the goal heading", gt=0.0)
    symmetric_rectangle_heading: bool = _p(
        True, "-", "a rectangle may arrive at goal yaw or goal yaw + pi (and steers to the nearer)")


@dataclass(frozen=True)
class PerceptionParams:
    """Which neighbours the law takes into account (not in the paper: docs/interpretation.md #36)."""

    range_m: float = _p(0.0, "m", "neighbours whose centre is farther than this from the agent's centre are left "
                        "out of the law (a sensing range); 0: unlimited, every neighbour counts, as in the paper",
                        ge=0.0)


@dataclass(frozen=True)
class RoutingParams:
    """Routes past walls: the attractor's point when the goal is behind a wall (not in the paper:
    law.route, docs/interpretation.md #43). Without walls nothing changes."""

    enabled: bool = _p(True, "-", "head for the next point of a route over the walls' roadmap when the straight "
                       "line to the goal is not clear of them; false: always for the goal (issue 26's first build)")
    clearance_m: float = _p(0.2, "m", "the roadmap's nodes lie this far beyond a wall's margin (room around "
                            "each: a control point there has Gamma >= 1 + this); the lines between them keep the "
                            "margin", ge=0.0)
    directions: int = _p(8, "-", "roadmap nodes around each end of a wall segment", ge=4)


@dataclass(frozen=True)
class Params:
    """All parameters of the control law.

    Derived values are properties; the preconditions that tie fields together
    (``gamma_stop < gamma_min < gamma_max``) are checked by :func:`params_from_dict`.
    """

    law: str = "safe-hdsm"
    modulation: ModulationParams = field(default_factory=ModulationParams)
    drag: DragParams = field(default_factory=DragParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    urgency: UrgencyParams = field(default_factory=UrgencyParams)
    limits: LimitParams = field(default_factory=LimitParams)
    inputs: InputParams = field(default_factory=InputParams)
    convergence: ConvergenceParams = field(default_factory=ConvergenceParams)
    perception: PerceptionParams = field(default_factory=PerceptionParams)
    routing: RoutingParams = field(default_factory=RoutingParams)

    def with_law(self, law: str) -> "Params":
        """A copy with another law (validated; ``recommended`` resolves)."""
        return dataclasses.replace(self, law=resolve_law(law, "parameter", "law"))


def check_law(name: Any, source: str, fieldname: str) -> str:
    """Return ``name`` if it is a known law (``recommended`` resolves), else raise :class:`ConfigError`."""
    return resolve_law(name, source, fieldname)


LAW_SPEC = Spec("law", "str", "safe-hdsm", "-", "the control law: " + " | ".join(LAW_DESCRIPTIONS))


def _specs(cls) -> dict:
    """``{field: Spec}`` of a parameter group, each spec named after its field."""
    return {f.name: dataclasses.replace(f.metadata["spec"], name=f.name) for f in dataclasses.fields(cls)}


def param_specs() -> Iterator[tuple[str, Spec]]:
    """Every control-law parameter as ``(dotted name, Spec)``, in the order of params.yaml."""
    yield "law", LAW_SPEC
    for f in dataclasses.fields(Params):
        if f.name == "law":
            continue
        for name, spec in _specs(f.default_factory).items():
            yield f"{f.name}.{name}", spec


def _build(cls, data: Any, source: str, prefix: str):
    """A parameter group from a mapping, every field validated by its spec."""
    specs = _specs(cls)
    return cls(**check_mapping(list(specs.values()), data, source, prefix))


def params_from_dict(data: Any, source: str = "params") -> Params:
    """Build and validate :class:`Params` from a (YAML-loaded) mapping.

    Missing fields take their defaults; unknown fields, wrong types, NaN/inf and out-of-range
    values raise :class:`ConfigError` (``source: field: problem``).
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(source, "(top level)", f"must be a mapping, got {type(data).__name__}")
    data = law_key(data, source)
    groups = {f.name: f.default_factory for f in dataclasses.fields(Params) if f.name != "law"}
    unknown = sorted(set(map(str, data)) - set(groups) - {"law"})
    if unknown:
        raise ConfigError(source, unknown[0], f"unknown field (expected one of law, {', '.join(groups)})")
    law = check_law(check(LAW_SPEC, data.get("law", LAW_SPEC.default), source, "law"), source, "law")
    params = Params(law=law, **{name: _build(cls, data.get(name), source, name) for name, cls in groups.items()})
    s = params.safety
    if not s.gamma_stop < s.gamma_min:
        raise ConfigError(source, "safety.gamma_min", f"must be > safety.gamma_stop ({s.gamma_stop:g})")
    if not s.gamma_min < s.gamma_max:
        raise ConfigError(source, "safety.gamma_max", f"must be > safety.gamma_min ({s.gamma_min:g})")
    return params


def params_to_dict(params: Params) -> dict:
    """The plain-dict form of ``params`` (what ``config/params.yaml`` holds)."""
    return dataclasses.asdict(params)


def config_dir() -> Path:
    """The directory holding ``params.yaml`` and ``scenarios/``.

    ``$FURNITURE_DSM_CONFIG_DIR`` if set; else the repository's ``config/`` (source checkout or
    editable install); else ``share/furniture_dsm/config`` of a colcon install.
    """
    env = os.environ.get("FURNITURE_DSM_CONFIG_DIR")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:  # the repository's config/ (a source checkout or an editable install)
        candidate = parent / "config" / "params.yaml"
        if candidate.is_file():
            return candidate.parent
    try:  # a colcon/ament install: share/<pkg>/config
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("furniture_dsm")) / "config"
    except Exception:  # noqa: BLE001 - no ament index: fall through to the default location
        return here.parents[4] / "config"


def default_params_path() -> Path:
    """Path of the shipped ``params.yaml``."""
    return config_dir() / "params.yaml"


def load_params(path: str | os.PathLike | None = None) -> Params:
    """Load :class:`Params` from a YAML file (``None``: the shipped ``config/params.yaml``).

    Raises
    ------
    ConfigError
        Unreadable file, invalid YAML, or any invalid field.

    Examples
    --------
    >>> from furniture_dsm.law import load_params
    >>> params = load_params()  # the shipped config/params.yaml
    >>> params.law, params.limits.max_linear_speed, params.safety.gamma_stop
    ('safe-hdsm', 1.0, 1.1)
    >>> load_params("no/such/params.yaml")
    Traceback (most recent call last):
        ...
    furniture_dsm.errors.ConfigError: no/such/params.yaml: cannot read file (No such file or directory)
    """
    p = Path(path) if path is not None else default_params_path()
    name = p.name if path is None else str(path)
    data = read_yaml(p, name)
    return params_from_dict(data, name)
