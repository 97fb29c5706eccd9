"""The Shape protocol and the registry of footprint kinds.

A footprint kind is a frozen dataclass subclass of :class:`Shape` registered with
:func:`register`. It declares its size parameters (``DIMENSIONS``, specs with units and bounds:
every surface, scenario files, descriptions, node parameters, validates them the same way), its
defaults (control points, pi-symmetry), and how it compiles to a geometric kernel
(:attr:`Shape.kernel`, :attr:`Shape.kernel_params`); Gamma, the normal, the reference direction,
the outline and the enclosing radius then come from that kernel, the same compiled code the
control law runs. Adding a kind is one module in this package (found at import) and a test.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping

import numpy as np

from ...errors import ConfigError
from ...spec import Spec, check
from ..jit import njit
from .kernel import shape_field

__all__ = ["Shape", "register", "shape_class", "shape_kinds", "shape_from_dict", "ObstacleField", "obstacle_field",
           "drag_symmetry_of", "MARGIN_SPEC", "CONTROL_POINT_SPEC", "basis_determinant_min", "basis_problem"]

#: The margin of a body, declared once for every door (scenario files, the agent's parameters, descriptions);
#: its default is the default body's (a 2 x 1 m bed, like the dimensions' defaults), which the agent node
#: uses; a scenario file and a description give every body field explicitly (a missing one is an error).
MARGIN_SPEC = Spec("margin", "float", 0.9, "m", "clearance other agents' control points keep from this footprint "
                   "(Gamma = 1 on the footprint inflated by it)", ge=0.0)
CONTROL_POINT_SPEC = Spec("control_points", "vector", None, "m", "a control point [x, y] in the body frame", length=2)

_REGISTRY: dict[str, type] = {}


def register(cls):
    """Class decorator: make ``cls`` (a Shape subclass with a unique ``kind``) a footprint kind."""
    if not (isinstance(cls, type) and issubclass(cls, Shape)):
        raise TypeError(f"{cls!r} is not a Shape")
    if cls.kind in _REGISTRY and _REGISTRY[cls.kind] is not cls:
        raise ValueError(f"shape kind {cls.kind!r} is registered already")
    _REGISTRY[cls.kind] = cls
    return cls


def shape_kinds() -> tuple[str, ...]:
    """The registered kinds, in registration order."""
    return tuple(_REGISTRY)


def shape_class(kind: Any, source: str = "", path: str = "shape") -> type:
    """The Shape subclass of ``kind``; an unknown kind raises :class:`ConfigError`."""
    if not isinstance(kind, str) or kind not in _REGISTRY:
        raise ConfigError(source, path, f"unknown shape {kind!r} (expected one of {', '.join(_REGISTRY)})")
    return _REGISTRY[kind]


def drag_symmetry_of(half_extents, rounding) -> float:
    """The drag symmetry (rad) of a rounded box with core ``half_extents`` (2,) and corner radius
    ``rounding`` (m): pi with a long axis, pi/2 for a square, 0 for a circle (no core)."""
    hx, hy = (float(v) for v in np.asarray(half_extents, float).reshape(2))
    if hx != hy:
        return math.pi
    return math.pi / 2.0 if hx > 0.0 else 0.0


@njit
def basis_determinant_min(hx, hy, rounding):
    """The smallest r . n (det E of Eq 4) on and outside a rounded box with core half extents ``hx``,
    ``hy`` and corner ``rounding`` (body rounding + margin, m): at the end of a flat side, where r
    leans furthest from n; outward and round the corners r turns toward n. 1 for a circle, 0 for a
    footprint of no size."""
    long_side = math.hypot(hx, hy + rounding)
    short_side = math.hypot(hx + rounding, hy)
    if long_side == 0.0 or short_side == 0.0:
        return 0.0
    return min((hy + rounding) / long_side, (hx + rounding) / short_side)


def basis_problem(shape: "Shape") -> str | None:
    """Why ``shape`` is too thin for its length, or None: its basis determinant falls below the
    modulation's floor (:data:`~furniture_dsm.law.modulation.MIN_BASIS_DETERMINANT`) on its own
    boundary, where the floor would damp velocities the field should leave unchanged. Names the
    smallest margin that makes it acceptable."""
    from ..modulation import MIN_BASIS_DETERMINANT as floor

    hx, hy = (float(v) for v in shape.half_extents)
    have = basis_determinant_min(hx, hy, float(shape.rounding))
    if have >= floor:
        return None
    # on the long side: (h_short + rounding) / hypot(h_long, h_short + rounding) >= floor
    need = floor / math.sqrt(1.0 - floor * floor) * max(hx, hy) - min(hx, hy) - shape.body_rounding
    size = " x ".join(f"{v:g}" for v in shape.size)
    return (f"{shape.margin:g} m is too small for a {size} m {shape.kind}: Eq 4's basis determinant r . n falls "
            f"to {have:.3f} at the end of its long side, below the floor {floor:g}, and would damp velocities "
            f"there; give it a margin of at least {math.ceil(need * 1000.0) / 1000.0:g} m")


def shape_from_dict(data: Mapping, source: str = "", prefix: str = "") -> "Shape":
    """A footprint from its dict form (:meth:`Shape.to_dict`): ``shape``, its dimensions, ``margin``
    and optionally ``control_points``. Other keys are not this function's business (the caller
    checks them). Raises :class:`ConfigError` ``source: prefix.field: problem``."""
    def where(name: str) -> str:
        return f"{prefix}.{name}" if prefix else name

    if "shape" not in data:
        raise ConfigError(source, where("shape"), "missing")
    cls = shape_class(data["shape"], source, where("shape"))
    for other in _REGISTRY.values():  # another kind's size parameter: a likely mix-up, said plainly
        for spec in other.DIMENSIONS:
            if spec.name in data and spec.name not in cls.dimension_names():
                given = ", ".join(cls.dimension_names())
                raise ConfigError(source, where(spec.name), f"not allowed for a {cls.kind} (give {given})")
    values = {}
    for spec in cls.DIMENSIONS:
        if spec.name not in data:
            raise ConfigError(source, where(spec.name), f"missing (a {cls.kind} needs "
                              f"{' and '.join(cls.dimension_names())})")
        values[spec.name] = check(spec, data[spec.name], source, where(spec.name))
    if "margin" not in data:
        raise ConfigError(source, where("margin"), "missing")
    margin = check(MARGIN_SPEC, data["margin"], source, where("margin"))
    cps: tuple = ()
    if data.get("control_points") is not None:
        raw = data["control_points"]
        if isinstance(raw, (str, bytes, Mapping)) or not hasattr(raw, "__len__") or len(raw) == 0:
            raise ConfigError(source, where("control_points"), "must be a non-empty list of [x, y]")
        cps = tuple(check(CONTROL_POINT_SPEC, p, source, f"{where('control_points')}[{i}]") for i, p in enumerate(raw))
    return cls(**values, margin=margin, control_points=cps)


@dataclass(frozen=True)
class ObstacleField:
    """Gamma and directions of footprints at points: ``gamma`` (...), ``normal``/``reference`` (..., 2).

    Attributes
    ----------
    gamma : Gamma(x): 1 on the inflated boundary, 1 + distance (m) outside, in [0, 1) inside.
    sd : signed distance to the inflated boundary, m (< 0 inside).
    normal : unit outward normal of the inflated footprint (the gradient of ``sd``).
    reference : unit reference direction r(x) = (x - c) / |x - c| of Eq 4, c the footprint centre.
    """

    gamma: np.ndarray
    sd: np.ndarray
    normal: np.ndarray
    reference: np.ndarray

    @property
    def surface(self) -> np.ndarray:
        """The nearest point of the inflated boundary (m)."""
        return -self.sd[..., None] * self.normal


@njit
def _field_flat(px, py, cx, cy, yaw, kernel, a, b, c, gamma, sd, nx, ny, rx, ry):
    for i in range(px.shape[0]):
        gamma[i], sd[i], nx[i], ny[i], rx[i], ry[i] = shape_field(
            kernel[i], px[i], py[i], cx[i], cy[i], math.cos(yaw[i]), math.sin(yaw[i]), a[i], b[i], c[i])


def obstacle_field(points, centre, yaw, params, kernel=0) -> ObstacleField:
    """Footprints evaluated at points, broadcasting (Sec II-B; the law's own compiled kernel).

    Parameters
    ----------
    points : (..., 2) m, map frame.
    centre : (..., M, 2) m: footprint centres. yaw : (..., M) rad.
    params : (..., M, 3) kernel parameters of the *inflated* footprints (the rounded box: hx, hy,
        body rounding + margin): see :meth:`Shape.kernel_params`.
    kernel : (..., M) int kernel ids (default: the rounded box).
    The footprint arrays broadcast against ``points[..., None, :]``.

    Returns
    -------
    ObstacleField with ``gamma`` of shape ``(..., M)``.
    """
    x = np.asarray(points, float)[..., None, :]
    centre = np.asarray(centre, float)
    params = np.asarray(params, float)
    yaw = np.asarray(yaw, float)
    kernel = np.asarray(kernel, np.int64)
    shape = np.broadcast_shapes(x.shape[:-1], centre.shape[:-1], yaw.shape, kernel.shape, params.shape[:-1])
    flat = [np.ascontiguousarray(np.broadcast_to(a, shape)).ravel() for a in (
        x[..., 0], x[..., 1], centre[..., 0], centre[..., 1], yaw, kernel, params[..., 0], params[..., 1],
        params[..., 2])]
    n = flat[0].size
    out = [np.empty(n) for _ in range(6)]
    _field_flat(*flat, *out)
    gamma, sd, nx, ny, rx, ry = (o.reshape(shape) for o in out)
    return ObstacleField(gamma, sd, np.stack((nx, ny), -1), np.stack((rx, ry), -1))


class Shape(ABC):
    """A footprint kind: the true footprint, its margin and its control points (body frame, m).

    Subclasses are frozen dataclasses with their ``DIMENSIONS`` as fields, then ``margin`` and
    ``control_points`` (() takes :meth:`default_control_points`). Conventions: body frame x
    forward, y left (REP 103); sizes in m.
    """

    #: The kind's name in scenario files, descriptions and messages.
    kind: ClassVar[str] = ""
    #: Size parameters, in order (their specs: unit, bounds, meaning; the default is a typical value, used
    #: by node parameters: a scenario file must give every dimension).
    DIMENSIONS: ClassVar[tuple[Spec, ...]] = ()
    #: Id of the geometric kernel (shapes.kernel.KERNELS).
    kernel: ClassVar[int] = 0
    #: Heading pi-symmetric (a rectangle looks the same turned by pi; see ConvergenceParams).
    pi_symmetric: ClassVar[bool] = False

    margin: float
    control_points: tuple

    # -- what a kind defines --------------------------------------------------------------------

    @property
    @abstractmethod
    def half_extents(self) -> np.ndarray:
        """(2,) core half extents of the true footprint as a rounded box (m)."""

    @property
    @abstractmethod
    def body_rounding(self) -> float:
        """Corner radius of the true footprint as a rounded box (m)."""

    @abstractmethod
    def default_control_points(self) -> tuple:
        """Control points when none are given, ((x, y), ...) body frame, m."""

    # -- common --------------------------------------------------------------------------------

    def _validate(self) -> None:
        """Check the fields (called by subclasses' ``__post_init__``); normalise control points."""
        for spec in self.DIMENSIONS:
            object.__setattr__(self, spec.name, check(spec, getattr(self, spec.name), "", spec.name))
        object.__setattr__(self, "margin", check(MARGIN_SPEC, self.margin, "", "margin"))
        cps = self.control_points if len(self.control_points) else self.default_control_points()
        pts = tuple(check(CONTROL_POINT_SPEC, p, "", f"control_points[{i}]") for i, p in enumerate(cps))
        object.__setattr__(self, "control_points", pts)

    @classmethod
    def dimension_names(cls) -> tuple[str, ...]:
        return tuple(s.name for s in cls.DIMENSIONS)

    @property
    def size(self) -> tuple:
        """The dimensions' values, in ``DIMENSIONS`` order (m)."""
        return tuple(getattr(self, n) for n in self.dimension_names())

    @property
    def rounding(self) -> float:
        """Corner radius of the footprint inflated by the margin (m)."""
        return self.body_rounding + self.margin

    @property
    def kernel_params(self) -> np.ndarray:
        """(3,) the kernel's parameters of the *true* footprint: hx, hy, body rounding (m); the law
        adds the margin to the rounding."""
        hx, hy = self.half_extents
        return np.array([hx, hy, self.body_rounding])

    @property
    def enclosing_radius(self) -> float:
        """Radius of the smallest circle about the centre holding the true footprint (m)."""
        return float(np.hypot(*self.half_extents)) + self.body_rounding

    @property
    def extents(self) -> np.ndarray:
        """(2,) extent of the true footprint along body x and y (m)."""
        return 2.0 * (np.asarray(self.half_extents, float) + self.body_rounding)

    @property
    def drag_factor(self) -> float:
        """mu = L / l, the longest over the shortest axis (Eq 11); 1 for a circle."""
        e = self.extents
        return float(e.max() / e.min())

    @property
    def drag_symmetry(self) -> float:
        """The turn (rad) that leaves the footprint's virtual drag unchanged (Sec V-A): pi for a
        rectangle (a long axis, two headings), pi/2 for a square (four), 0 for a circle (every
        heading: no drag heading, docs/interpretation.md #34)."""
        return drag_symmetry_of(self.half_extents, self.body_rounding)

    @property
    def long_axis_yaw(self) -> float:
        """Body-frame angle of the long axis (rad): 0 if it is body x, else pi/2."""
        e = self.extents
        return 0.0 if e[0] >= e[1] else math.pi / 2.0

    @property
    def control_points_array(self) -> np.ndarray:
        """(K, 2) control points, body frame, m."""
        return np.asarray(self.control_points, float).reshape(-1, 2)

    def field(self, points, pose=(0.0, 0.0, 0.0), inflated: bool = True) -> ObstacleField:
        """Gamma, normal and reference direction of this footprint at ``pose`` at ``points`` (..., 2)."""
        params = self.kernel_params.copy()
        if inflated:
            params[2] += self.margin
        pose = np.asarray(pose, float)
        f = obstacle_field(points, pose[None, :2], pose[None, 2], params[None], np.array([self.kernel]))
        return ObstacleField(f.gamma[..., 0], f.sd[..., 0], f.normal[..., 0, :], f.reference[..., 0, :])

    def gamma(self, points, pose=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Gamma of the inflated footprint at ``points`` (..., 2) -> (...)."""
        return self.field(points, pose).gamma

    def outline(self, pose=(0.0, 0.0, 0.0), inflated: bool = False, n_arc: int = 16) -> np.ndarray:
        """Closed-loop outline (V, 2) of the true footprint (or the inflated one, Gamma = 1) at ``pose``, m."""
        hx, hy = self.half_extents
        rounding = self.rounding if inflated else self.body_rounding
        pts = []
        for cx, cy, a0 in ((hx, hy, 0.0), (-hx, hy, np.pi / 2), (-hx, -hy, np.pi), (hx, -hy, 1.5 * np.pi)):
            if rounding > 0:
                a = a0 + np.linspace(0.0, np.pi / 2, n_arc)
                pts.append(np.stack((cx + rounding * np.cos(a), cy + rounding * np.sin(a)), axis=-1))
            else:
                pts.append(np.array([[cx, cy]]))
        body = np.concatenate(pts)
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        return np.stack((c * body[:, 0] - s * body[:, 1] + x, s * body[:, 0] + c * body[:, 1] + y), axis=-1)

    def to_dict(self) -> dict:
        """The dict form (scenario files, descriptions): ``shape``, the dimensions, ``margin``,
        ``control_points``; :func:`shape_from_dict` reads it back."""
        d: dict[str, Any] = {"shape": self.kind}
        d.update({n: float(v) for n, v in zip(self.dimension_names(), self.size)})
        d["margin"] = float(self.margin)
        d["control_points"] = [[float(x), float(y)] for x, y in self.control_points]
        return d

    def describe(self) -> str:
        """One line for logs, e.g. ``rectangle 2 x 1 m, margin 0.9 m, 2 control points``."""
        size = " x ".join(f"{v:g}" for v in self.size)
        dims = "r " + size if self.dimension_names() == ("radius",) else size
        return f"{self.kind} {dims} m, margin {self.margin:g} m, {len(self.control_points)} control points"

    @classmethod
    def from_dict(cls, data: Mapping, source: str = "", prefix: str = "") -> "Shape":
        """:func:`shape_from_dict` (any registered kind)."""
        return shape_from_dict(data, source, prefix)

