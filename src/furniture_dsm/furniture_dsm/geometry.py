"""Footprints and the distance function Gamma, its normal and reference direction (Sec II-B).

Every footprint, rectangle or circle, is handled as a *rounded box*: a core box of half
extents ``(hx, hy)`` in the body frame (x along the long axis) whose corners are rounded
by a radius. A circle of radius R is a box with zero half extents rounded by R; a
rectangle is a box rounded by 0. Inflating by the margin adds the margin to the rounding,
which gives exactly the "footprint inflated by the margin, with rounded corners" of
spec-notes.md. One code path serves both shapes, vectorised over any number of points
and obstacles.

Conventions (REP 103): metres, radians, yaw counter-clockwise from +x, map frame unless
stated. Arrays are ``(..., 2)``, never ``(2, ...)``.
"""

from __future__ import annotations

import math

from dataclasses import dataclass
from typing import Optional

import numpy as np

__all__ = [
    "SHAPES",
    "Footprint",
    "wrap_angle",
    "quaternion_yaw",
    "heading_error",
    "rotate",
    "points_to_map",
    "ObstacleField",
    "obstacle_field",
    "box_vertices",
    "footprint_distance",
]

#: Footprint shapes accepted everywhere (scenario files, node parameters, descriptions).
SHAPES = ("rectangle", "circle")
#: Default control points of a rectangle: on the long axis at +-this fraction of its length.
DEFAULT_RECTANGLE_CONTROL_FRACTION = 0.2


def wrap_angle(angle):
    """Wrap angles to ``(-pi, pi]`` rad (correct on both sides of +-pi, unlike the authors' wrap)."""
    a = np.asarray(angle, dtype=float)
    w = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    return w if w.ndim else float(w)


def quaternion_yaw(q) -> float:
    """Yaw (rad, ``(-pi, pi]``) of a planar quaternion: any object with ``x, y, z, w`` (a ROS message,
    a rosbags message). A non-unit quaternion is accepted; roll and pitch, if any, are ignored."""
    if q.x == 0.0 and q.y == 0.0:  # planar: the half-angle form rounds once, not twice
        yaw = 2.0 * math.atan2(q.z, q.w)
    else:
        yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    if yaw > math.pi:
        yaw -= 2.0 * math.pi
    elif yaw <= -math.pi:
        yaw += 2.0 * math.pi
    return yaw


def heading_error(yaw, goal_yaw, symmetric=False):
    """Signed heading error ``goal - yaw`` wrapped to ``(-pi, pi]``.

    With ``symmetric`` (pi-symmetric rectangles) the goal heading and goal + pi are
    equivalent and the error to the nearer one, in ``(-pi/2, pi/2]``, is returned.
    ``symmetric`` broadcasts (an array of bools is allowed).
    """
    err = wrap_angle(np.asarray(goal_yaw, float) - np.asarray(yaw, float))
    sym = np.asarray(symmetric, bool)
    if not sym.any():
        return err
    half = np.pi / 2.0 - np.mod(np.pi / 2.0 - np.asarray(err), np.pi)
    out = np.where(sym, half, err)
    return out if np.ndim(out) else float(out)


def rotate(vectors, yaw):
    """Rotate ``(..., 2)`` vectors by ``yaw`` (rad, broadcast over the leading axes)."""
    v = np.asarray(vectors, float)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack((c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]), axis=-1)


def points_to_map(pose, points_body):
    """Body-frame points to the map frame.

    Parameters
    ----------
    pose : (N, 3) array, [x, y, yaw] in m, m, rad (map frame).
    points_body : (N, K, 2) array, m, body frame (may hold NaN padding, which stays NaN).

    Returns
    -------
    (N, K, 2) array, m, map frame.
    """
    pose = np.asarray(pose, float)
    return rotate(points_body, pose[:, None, 2]) + pose[:, None, :2]


@dataclass(frozen=True)
class Footprint:
    """The shape an agent occupies and the margin others must keep from it.

    Parameters
    ----------
    kind : ``"rectangle"`` or ``"circle"``.
    length, width : float, m. Rectangle side lengths (body x and y); for a circle, both its diameter.
    margin : float, m. Clearance that other agents' control points must keep from this footprint
        (Gamma = 1 on the footprint inflated by it).
    control_points : (K, 2) array, m, body frame. Default: a rectangle has two on its long axis
        at +-0.2 length, a circle one at its centre.
    """

    kind: str
    length: float
    width: float
    margin: float
    control_points: tuple = ()

    def __post_init__(self):
        if self.kind not in SHAPES:
            raise ValueError(f"kind: unknown shape {self.kind!r} (expected one of {', '.join(SHAPES)})")
        for name in ("length", "width"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"{name}: must be > 0, got {v!r}")
        if not np.isfinite(self.margin) or self.margin < 0:
            raise ValueError(f"margin: must be >= 0, got {self.margin!r}")
        if self.kind == "circle" and self.length != self.width:
            raise ValueError("width: a circle's length and width are both its diameter")
        cps = self.control_points
        if len(cps) == 0:
            cps = self.default_control_points(self.kind, self.length)
        arr = np.asarray(cps, float).reshape(-1, 2)
        if not np.all(np.isfinite(arr)):
            raise ValueError("control_points: must be finite")
        object.__setattr__(self, "control_points", tuple(map(tuple, arr.tolist())))

    @classmethod
    def rectangle(cls, length, width, margin, control_points=()):
        """A rectangle ``length`` x ``width`` (m) with its long axis... along body x if length >= width."""
        return cls("rectangle", float(length), float(width), float(margin), tuple(control_points))

    @classmethod
    def circle(cls, radius, margin, control_points=()):
        """A circle of ``radius`` (m)."""
        return cls("circle", 2.0 * float(radius), 2.0 * float(radius), float(margin), tuple(control_points))

    @staticmethod
    def default_control_points(kind: str, length: float) -> np.ndarray:
        """(K, 2) default control points (body frame, m)."""
        if kind == "circle":
            return np.zeros((1, 2))
        a = DEFAULT_RECTANGLE_CONTROL_FRACTION * length
        return np.array([[a, 0.0], [-a, 0.0]])

    @property
    def radius(self) -> float:
        """Circle radius (m); for a rectangle, half its width."""
        return self.width / 2.0

    @property
    def half_extents(self) -> np.ndarray:
        """(2,) half extents of the core box (m): zero for a circle."""
        if self.kind == "circle":
            return np.zeros(2)
        return np.array([self.length / 2.0, self.width / 2.0])

    @property
    def body_rounding(self) -> float:
        """Corner radius of the true footprint (m): the radius for a circle, 0 for a rectangle."""
        return self.radius if self.kind == "circle" else 0.0

    @property
    def rounding(self) -> float:
        """Corner radius of the footprint inflated by the margin (m)."""
        return self.body_rounding + self.margin

    @property
    def drag_factor(self) -> float:
        """mu = L / l, longest over shortest axis (Eq 11); 1 for circles."""
        return max(self.length, self.width) / min(self.length, self.width)

    @property
    def long_axis_yaw(self) -> float:
        """Body-frame angle of the long axis (rad): 0 if length >= width, else pi/2."""
        return 0.0 if self.length >= self.width else np.pi / 2.0

    @property
    def control_points_array(self) -> np.ndarray:
        """(K, 2) control points, body frame, m."""
        return np.asarray(self.control_points, float).reshape(-1, 2)

    def polygon(self, pose=(0.0, 0.0, 0.0), n_arc: int = 16) -> np.ndarray:
        """Outline of the true footprint in the map frame, (V, 2) m (for plots and markers)."""
        return self._outline(pose, self.body_rounding, n_arc)

    def margin_polygon(self, pose=(0.0, 0.0, 0.0), n_arc: int = 8) -> np.ndarray:
        """Outline of the footprint inflated by the margin (Gamma = 1), (V, 2) m."""
        return self._outline(pose, self.rounding, n_arc)

    def _outline(self, pose, rounding, n_arc):
        hx, hy = self.half_extents
        pts = []
        for cx, cy, a0 in ((hx, hy, 0.0), (-hx, hy, np.pi / 2), (-hx, -hy, np.pi), (hx, -hy, 1.5 * np.pi)):
            if rounding > 0:
                a = a0 + np.linspace(0.0, np.pi / 2, n_arc)
                pts.append(np.stack((cx + rounding * np.cos(a), cy + rounding * np.sin(a)), axis=-1))
            else:
                pts.append(np.array([[cx, cy]]))
        body = np.concatenate(pts)
        x, y, yaw = pose
        return rotate(body, yaw) + np.array([x, y])


@dataclass(frozen=True)
class ObstacleField:
    """Gamma and directions of obstacles at points; shapes ``(..., M)`` and ``(..., M, 2)``.

    Attributes
    ----------
    gamma : Gamma(x): 1 on the inflated boundary, 1 + distance (m) outside, in [0, 1) inside,
        continuous and monotone in the signed distance.
    normal : outward unit normal of the inflated footprint (gradient of the signed distance).
    reference : unit reference direction r(x) = (x - c) / |x - c| (Eq 4), c the footprint centre.
    surface : the nearest point of the inflated boundary, map frame (m); used for the obstacle's
        own velocity at the contact (Eq 2).
    """

    gamma: np.ndarray
    normal: np.ndarray
    reference: np.ndarray
    surface: np.ndarray


def obstacle_field(points, centre, yaw, half_extents, rounding) -> ObstacleField:
    """Evaluate every obstacle at every point (Sec II-B, spec-notes 'Geometry').

    Parameters
    ----------
    points : (..., 2) array, m, map frame.
    centre : (M, 2) array, m: obstacle centres (the reference points x^r of Eq 4).
    yaw : (M,) array, rad.
    half_extents : (M, 2) array, m: core-box half extents (zero for circles).
    rounding : (M,) array, m: inflated corner radius (body rounding + margin), > 0.
    The obstacle arrays may carry leading axes that broadcast against ``points[..., None]``
    (e.g. one obstacle per time step: centre (T, 1, 1, 2) for points (T, K, 2)).

    Returns
    -------
    ObstacleField with ``gamma`` of shape ``(..., M)`` and directions ``(..., M, 2)``.

    Notes
    -----
    Inside the inflated footprint, Gamma = 1 + sd / (rounding + min(hx, hy)), with sd < 0 the
    signed distance: 1 on the boundary, 0 at the centre, so "inside" is always detectable
    (spec-notes). At a point exactly on the centre the reference direction falls back to the
    normal.
    """
    x = np.asarray(points, float)[..., None, :]
    p, o, h = _components_first((x, centre, half_extents))
    rounding = np.asarray(rounding, float)
    gamma, sd, normal, reference = _field(p, o, np.cos(yaw), np.sin(yaw), h, rounding,
                                          rounding + np.min(half_extents, axis=-1))
    normal = np.moveaxis(normal, 0, -1)
    surface = x - sd[..., None] * normal
    return ObstacleField(gamma, normal, np.moveaxis(reference, 0, -1), surface)


def _components_first(arrays):
    """(..., 2) arrays as (2, ...) arrays that broadcast against each other as the originals do."""
    arrays = [np.asarray(a, float) for a in arrays]
    ndim = max(a.ndim for a in arrays)
    return [np.moveaxis(a, -1, 0).reshape((2,) + (1,) * (ndim - a.ndim) + a.shape[:-1]) for a in arrays]


#: Smallest positive double: ``max(len, _TINY)`` is ``len`` for any ``len > 0`` and a harmless
#: non-zero divisor for ``len == 0`` (whose quotient is then discarded).
_TINY = 5e-324


def _field(p, o, c, s, h, rounding, inside_scale, normal=None, shape=None):
    """Kernel of :func:`obstacle_field` with the x/y components on a leading axis (the hot path).

    ``p`` (2, ..., 1) points; ``o`` (2, ..., M) obstacle centres, ``h`` (2, ..., M) half extents;
    ``c = cos(yaw), s = sin(yaw), rounding`` and ``inside_scale = rounding + min(hx, hy)``
    (..., M). The normal is written into ``normal`` ((2, ..., M), e.g. a view of the (..., M, 2)
    buffer the safety module reads) if given; ``shape``, (2, ..., M), the broadcast shape of all
    the inputs, if known. Returns ``gamma`` (..., M), Gamma not masked by visibility, ``sd``
    (..., M), the signed distance to the inflated boundary (m), and ``normal``, ``reference``
    (2, ..., M), the outward unit normal and the unit reference direction (Eq 4). The arithmetic
    is, element by element, the one documented in :func:`obstacle_field`.
    """
    if shape is None:
        shape = np.broadcast_shapes(p.shape, o.shape, h.shape, np.shape(c), np.shape(s))
    # (a few buffers are reused in place: fewer and smaller allocations)
    ed = np.empty((2,) + shape)  # e (below) and d, for one hypot of both
    d = np.subtract(p, o, out=ed[1])
    cd = c * d
    sdd = s * d
    ll = np.empty(shape)  # the point in the obstacle's body frame
    np.add(cd[0], sdd[1], out=ll[0])
    np.subtract(cd[1], sdd[0], out=ll[1])
    del sdd
    q = np.abs(ll, out=cd)
    q -= h
    e = np.maximum(q, 0.0, out=ed[0])
    out_len, dist = np.hypot(ed[:, 0], ed[:, 1])
    outside = out_len > 0.0  # outside the core box: the normal is along the excess e
    axis = np.empty(shape, bool)  # inside it: along the axis of the nearer face
    np.greater_equal(q[0], q[1], out=axis[0])
    np.logical_not(axis[0], out=axis[1])
    # sign(l) * magnitude, sign(+-0) = +1: the magnitudes are >= +0 and l + 0.0 turns -0.0 into +0.0
    nl = np.where(outside, e / np.maximum(out_len, _TINY), axis)
    np.copysign(nl, np.add(ll, 0.0, out=ll), out=nl)
    sd = out_len + np.minimum(np.maximum(q[0], q[1]), 0.0) - rounding
    gamma = 1.0 + sd / np.where(sd >= 0.0, 1.0, inside_scale)  # 1 + sd outside, 1 + sd / scale inside
    if normal is None:
        normal = np.empty(shape)
    cn = np.multiply(c, nl, out=q)
    sn = np.multiply(s, nl, out=ll)
    np.subtract(cn[0], sn[1], out=normal[0])
    np.add(sn[0], cn[1], out=normal[1])
    reference = np.where(dist <= 0.0, normal, np.divide(d, np.maximum(dist, _TINY), out=d))  # the normal at the centre
    return gamma, sd, normal, reference


def _wrap(a):
    """:func:`wrap_angle` without its conversions, for arrays and scalars alike (hot path)."""
    return np.pi - (np.pi - a) % (2.0 * np.pi)


def box_vertices(pose, half_extents) -> np.ndarray:
    """(Q, 4, 2) corners (counter-clockwise) of core boxes at ``pose`` (Q, 3) with half extents (Q, 2)."""
    pose = np.asarray(pose, float)
    he = np.asarray(half_extents, float)
    signs = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    local = signs[None] * he[:, None, :]
    return rotate(local, pose[:, None, 2]) + pose[:, None, :2]


def _point_segment_distance(p, a, b):
    """Distance from points p (..., 2) to segments a-b (..., 2); zero-length segments allowed."""
    ab = b - a
    denom = np.einsum("...i,...i->...", ab, ab)
    t = np.einsum("...i,...i->...", p - a, ab) / np.where(denom > 0, denom, 1.0)
    t = np.clip(np.where(denom > 0, t, 0.0), 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.linalg.norm(p - closest, axis=-1)


def footprint_distance(pose_a, he_a, round_a, pose_b, he_b, round_b) -> np.ndarray:
    """Signed distance between true footprints (rounded boxes), from the geometry alone.

    Independent of Gamma: used to detect true overlaps. Exact when the footprints are apart;
    when they intersect, minus the separating-axis penetration depth (< 0).

    Parameters
    ----------
    pose_a, pose_b : (Q, 3) arrays [x, y, yaw] (m, m, rad).
    he_a, he_b : (Q, 2) core half extents (m).
    round_a, round_b : (Q,) corner radii of the true footprints (m): radius for circles, 0 for rectangles.

    Returns
    -------
    (Q,) array, m: > 0 apart, <= 0 touching or overlapping.
    """
    va = box_vertices(pose_a, he_a)
    vb = box_vertices(pose_b, he_b)
    ya = np.asarray(pose_a, float)[:, 2]
    yb = np.asarray(pose_b, float)[:, 2]
    axes = np.stack(
        [np.stack((np.cos(t), np.sin(t)), -1) for t in (ya, ya + np.pi / 2, yb, yb + np.pi / 2)], axis=1
    )  # (Q, 4, 2)
    pa = np.einsum("qvi,qki->qkv", va, axes)
    pb = np.einsum("qvi,qki->qkv", vb, axes)
    overlap = np.minimum(pa.max(-1), pb.max(-1)) - np.maximum(pa.min(-1), pb.min(-1))  # (Q, 4)
    separated = np.any(overlap < 0.0, axis=-1)
    penetration = overlap.min(-1)
    nxt = [1, 2, 3, 0]
    d_ab = _point_segment_distance(va[:, :, None, :], vb[:, None, :, :], vb[:, None, nxt, :])
    d_ba = _point_segment_distance(vb[:, :, None, :], va[:, None, :, :], va[:, None, nxt, :])
    apart = np.minimum(d_ab.min(axis=(1, 2)), d_ba.min(axis=(1, 2)))
    core = np.where(separated, apart, -penetration)
    return core - np.asarray(round_a, float) - np.asarray(round_b, float)
