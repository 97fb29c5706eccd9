"""Snapshots of bodies as the control law sees them, and the law's output.

A :class:`Bodies` snapshot holds, for N bodies, what an agent may know of another (decentralised):
pose, last observed velocity, footprint (as kernel parameters), margin, priority and control
points. The control law decides only from snapshots (one frozen snapshot per step).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import cached_property
from typing import Sequence

import numpy as np

from ..spec import Spec
from .shapes import Shape

__all__ = ["Bodies", "Command", "PACKED_FIELDS", "PRIORITY_SPEC"]

#: A body's priority, declared once for every door (scenario files, the agent's parameters, descriptions).
PRIORITY_SPEC = Spec("priority", "float", 1.0, "-", "priority gamma^s of Eq 7: higher keeps its course, others "
                     "yield (people get more)", gt=0.0)

#: Columns of :attr:`Bodies.packed` before the control points (x0, y0, x1, y1, ...).
PACKED_FIELDS = ("x", "y", "yaw", "vx", "vy", "omega", "kernel", "a", "b", "c", "margin", "priority",
                 "drag_factor", "long_axis_yaw", "drag_symmetry", "symmetric", "n_points")


@dataclass(frozen=True)
class Bodies:
    """A frozen snapshot of N bodies.

    Attributes
    ----------
    pose : (N, 3) [x, y, yaw], m, m, rad, map frame.
    twist : (N, 3) [vx, vy, omega], map frame (m/s, rad/s): the last velocity observed.
    kernel : (N,) int, geometric kernel of each footprint (shapes.KERNELS).
    shape_params : (N, 3) kernel parameters of the *true* footprint (rounded box: hx, hy, body rounding), m.
    margin : (N,) m. priority : (N,) gamma^s > 0 (Eq 7).
    control_points : (N, K, 2) body frame, m, NaN-padded to the largest K.
    drag_factor : (N,) mu (Eq 11). long_axis_yaw : (N,) body angle of the long axis, rad.
    drag_symmetry : (N,) rad, the turn that leaves the footprint's drag unchanged
        (:attr:`Shape.drag_symmetry`): pi a rectangle, pi/2 a square, 0 a circle (no preferred heading).
    symmetric : (N,) bool, pi-symmetric heading (rectangles, with ConvergenceParams).

    Examples
    --------
    Built from footprints (:meth:`from_shapes`), at rest unless a ``twist`` is given:

    >>> from furniture_dsm.law import Bodies, Circle, Rectangle
    >>> bodies = Bodies.from_shapes([Rectangle(2.0, 1.0, 0.9), Circle(0.3, 0.6)],
    ...                             pose=[[0.0, 0.0, 0.0], [2.5, 1.5, 0.0]], priority=[1.0, 1000.0])
    >>> len(bodies), bodies.pose.shape, bodies.control_points.shape  # N, (N, 3), (N, K, 2)
    (2, (2, 3), (2, 2, 2))
    >>> bodies.control_points[1].tolist()  # a circle's one control point, then NaN padding
    [[0.0, 0.0], [nan, nan]]
    >>> bodies.take([1]).priority.tolist()  # the person alone, e.g. as one agent's neighbour
    [1000.0]
    """

    pose: np.ndarray
    twist: np.ndarray
    kernel: np.ndarray
    shape_params: np.ndarray
    margin: np.ndarray
    priority: np.ndarray
    control_points: np.ndarray
    drag_factor: np.ndarray
    long_axis_yaw: np.ndarray
    drag_symmetry: np.ndarray
    symmetric: np.ndarray

    def __len__(self) -> int:
        return self.pose.shape[0]

    @property
    def half_extents(self) -> np.ndarray:
        """(N, 2) core half extents of the rounded-box footprints, m."""
        return self.shape_params[:, :2]

    @property
    def body_rounding(self) -> np.ndarray:
        """(N,) corner radius of the true footprints, m."""
        return self.shape_params[:, 2]

    @property
    def point_valid(self) -> np.ndarray:
        """(N, K) bool: real (not padding) control points."""
        return ~np.isnan(self.control_points[..., 0])

    @cached_property
    def packed(self) -> np.ndarray:
        """(N, 17 + 2K) float64: every field in one array (columns :data:`PACKED_FIELDS`, then the
        control points, NaN-padded), what the compiled law reads."""
        n = len(self)
        k = self.control_points.shape[1]
        out = np.empty((n, len(PACKED_FIELDS) + 2 * k))
        for name, (start, stop) in _COLUMNS.items():
            value = getattr(self, name)
            out[:, start:stop] = value.reshape(n, stop - start)
        out[:, _N_POINTS] = self.point_valid.sum(axis=1) if k else 0.0
        out[:, len(PACKED_FIELDS):] = self.control_points.reshape(n, 2 * k)
        return out

    @classmethod
    def from_shapes(cls, shapes: Sequence[Shape], pose, twist=None, priority=None,
                    symmetric_rectangles: bool = True) -> "Bodies":
        """Build the arrays from footprints; ``twist`` defaults to zero, ``priority`` to 1.

        ``symmetric_rectangles``: pi-symmetric kinds (rectangles) may arrive at goal yaw + pi
        (``ConvergenceParams.symmetric_rectangle_heading``).
        """
        n = len(shapes)
        pose = np.asarray(pose, float).reshape(n, 3)
        twist = np.zeros((n, 3)) if twist is None else np.asarray(twist, float).reshape(n, 3)
        priority = np.ones(n) if priority is None else np.asarray(priority, float).reshape(n)
        k = max((len(s.control_points) for s in shapes), default=1)
        cps = np.full((n, k, 2), np.nan)
        for i, s in enumerate(shapes):
            cps[i, : len(s.control_points)] = s.control_points_array
        return cls(
            pose=pose,
            twist=twist,
            kernel=np.array([s.kernel for s in shapes], np.int64),
            shape_params=np.array([s.kernel_params for s in shapes], float).reshape(n, 3),
            margin=np.array([s.margin for s in shapes], float),
            priority=priority,
            control_points=cps,
            drag_factor=np.array([s.drag_factor for s in shapes], float),
            long_axis_yaw=np.array([s.long_axis_yaw for s in shapes], float),
            drag_symmetry=np.array([s.drag_symmetry for s in shapes], float),
            symmetric=np.array([symmetric_rectangles and s.pi_symmetric for s in shapes], bool),
        )

    def _fields(self) -> dict:
        return {name: getattr(self, name) for name in _FIELD_NAMES}

    def take(self, index) -> "Bodies":
        """The bodies at ``index`` (an int array or a boolean mask), as a new snapshot."""
        return Bodies(**{k: v[index] for k, v in self._fields().items()})

    def replace(self, **changes) -> "Bodies":
        """The same bodies with some fields replaced (e.g. ``pose``, ``twist``, ``priority``, ``margin``)."""
        f = self._fields()
        for k, v in changes.items():
            if k not in f:
                raise TypeError(f"Bodies has no field {k!r}")
            f[k] = np.asarray(v, float) if k not in ("kernel", "symmetric") else np.asarray(v)
        out = Bodies(**f)
        if all(k in _COLUMNS for k in changes) and out.pose.shape[0] == len(self):
            # a state change (a neighbour table's footprints, the agent's own body, the simulator's
            # bodies, each step): the packed array is built once, then copied and its changed columns
            # written, not rebuilt
            packed = self.packed.copy()
            n = len(packed)
            for k in changes:
                start, stop = _COLUMNS[k]
                packed[:, start:stop] = f[k].reshape(n, stop - start)
            out.__dict__["packed"] = packed
        return out

    def replace_state(self, pose=None, twist=None) -> "Bodies":
        """The same bodies with another pose and/or twist ((N, 3) each, map frame).

        What every control period does (a neighbour table's snapshot, the agent's own body, the
        simulator's step): the footprints are shared, not copied, and the packed array is copied with
        its state columns written, not rebuilt."""
        n = len(self)
        packed = self.packed.copy()
        state = dict(self.__dict__)
        for name, value in (("pose", pose), ("twist", twist)):
            if value is not None:
                value = np.asarray(value, float).reshape(n, 3)
                start, stop = _COLUMNS[name]
                packed[:, start:stop] = value
                state[name] = value
        state["packed"] = packed
        out = object.__new__(Bodies)
        out.__dict__.update(state)  # a frozen dataclass: its fields set as __init__ would, unchecked
        return out


_FIELD_NAMES = tuple(f.name for f in fields(Bodies))
_WIDTH = {"pose": 3, "twist": 3, "shape_params": 3}
#: (start, stop) columns of :attr:`Bodies.packed` holding each field (all but the control points).
_COLUMNS = {}
for _name in ("pose", "twist", "kernel", "shape_params", "margin", "priority", "drag_factor", "long_axis_yaw",
              "drag_symmetry", "symmetric"):
    _start = PACKED_FIELDS.index({"pose": "x", "twist": "vx", "shape_params": "a"}.get(_name, _name))
    _COLUMNS[_name] = (_start, _start + _WIDTH.get(_name, 1))
_N_POINTS = PACKED_FIELDS.index("n_points")
del _name, _start


@dataclass(frozen=True)
class Command:
    """The output of :func:`~furniture_dsm.law.controller.compute_twists` for n agents.

    Attributes
    ----------
    twist : (n, 3) [vx, vy, omega], map frame, within the speed limits, never NaN.
    emergency_stop : (n,) bool, the stop fired (safe-hdsm, yield-hdsm).
    safety_active : (n,) bool, the safety module pushed (Eq 15-16).
    min_gamma : (n,) smallest Gamma of any visible obstacle (neighbour or wall) at any own control point (inf if
        none).
    bad_input : (n,) bool, a visible obstacle had a non-finite or absurd state or shape: the agent
        stopped rather than ignore it (docs/reliability.md).
    """

    twist: np.ndarray
    emergency_stop: np.ndarray
    safety_active: np.ndarray
    min_gamma: np.ndarray
    bad_input: np.ndarray

    @classmethod
    def neutral(cls, twist) -> "Command":
        """Commands of these twists ``(n, 3)`` that no law decided: no stop, no push, no bad input,
        min_gamma inf (a simulator applying received twists, a stop for a state too old to act on,
        an output buffer)."""
        twist = np.asarray(twist, float)
        n = len(twist)
        return cls(twist=twist, emergency_stop=np.zeros(n, bool), safety_active=np.zeros(n, bool),
                   min_gamma=np.full(n, np.inf), bad_input=np.zeros(n, bool))
