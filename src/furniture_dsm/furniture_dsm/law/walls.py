"""Walls: static polylines the law avoids as obstacles of their own kind (issue 26), pure, compiled.

A :class:`Wall` is a polyline (K >= 2 points, map frame, m; closed when the last point equals the
first), a ``thickness`` and a ``margin``. Its true shape is the union of one *capsule* per
segment: the segment's centreline thickened by ``thickness / 2`` on every side, with round ends
(at a joint the capsules overlap, so a polyline is continuous and its outer corners are rounded).
The law sees each capsule inflated by the margin (radius ``thickness / 2 + margin``), as it sees a
body's footprint inflated by the body's margin (docs/interpretation.md #37-#42):

- :func:`segment_field` (Sec II-B, Eq 4-5): Gamma = 1 + the distance to the inflated capsule
  outside (1 on it; as the rounded box of the bodies, law.shapes.rounded_box), ``1 + sd / radius``
  inside (0 on the centreline); the outward normal n (the gradient of the distance to the
  centreline); and the reference direction r from the closest point *of the centreline*, which is
  n itself wherever the point is off the centreline: det E = r . n = 1 (Eq 4), so the modulation
  stays exact on thin, long walls (a ``controlled: false`` plank's r from its centre leaned up to
  90 degrees from n, below the basis floor).
- :func:`wall_field`: a polyline's field is the field of its nearest segment. The distance, the
  minimum over the segments, is continuous at the joints; one wall is one obstacle of the fusion.
- :func:`box_segment_distance`: the signed distance between a body's core box and a centreline,
  from the geometry alone (the scenario check and the wall-clearance metric, independent of Gamma).

Walls never move (velocity 0 in Eq 2) and every agent sees every wall (map knowledge: not culled
by ``perception.range_m``). How they enter the law (Eq 2-8 and 13-16): law.controller.with_walls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from ..errors import ConfigError
from ..spec import Spec, check
from .jit import njit

__all__ = ["Wall", "PackedWalls", "NO_WALLS", "pack_walls", "wall_from_dict", "wall_to_dict", "walls_from_arrays",
           "WALL_FIELDS", "segment_offset", "point_segment_distance", "segment_field", "wall_field", "walls_field",
           "box_segment_distance", "footprint_wall_distance", "capsule_outline", "SEGMENT_COLUMNS"]

#: The fields of a wall in a scenario file (all required: a wall's margin decides what touches it).
WALL_FIELDS = (
    Spec("points", "floats", None, "m", "[[x, y], ...] a polyline in the map frame (at least 2 points); closed when "
         "the last point equals the first"),
    Spec("thickness", "float", None, "m", "the wall's thickness (its centreline is the polyline)", gt=0.0),
    Spec("margin", "float", None, "m", "clearance agents' control points keep from the wall's surface (Gamma = 1 on "
         "the wall inflated by it); at least an agent's reach beyond its control points (a 2 x 1 m bed: 0.78 m) "
         "keeps its footprint off the wall", ge=0.0),
)
_SPECS = {s.name: s for s in WALL_FIELDS}
_POINT_SPEC = Spec("points", "vector", None, "m", "a point [x, y] of a wall", length=2)

#: Columns of :attr:`PackedWalls.segments`: the centreline a-b, half the thickness, the margin (m).
SEGMENT_COLUMNS = ("ax", "ay", "bx", "by", "half_thickness", "margin")


@dataclass(frozen=True)
class Wall:
    """A static wall: a polyline ``points`` ((K, 2) as K ``(x, y)`` pairs, m, map frame, K >= 2, no two
    consecutive points equal), its ``thickness`` (m, > 0) and ``margin`` (m, >= 0). Checked on
    construction (:class:`ConfigError` ``wall: FIELD: PROBLEM``; :func:`wall_from_dict` names the file
    and the wall)."""

    points: tuple
    thickness: float
    margin: float

    def __post_init__(self):
        object.__setattr__(self, "points", _check_points(self.points, "", "points"))
        object.__setattr__(self, "thickness", check(_SPECS["thickness"], self.thickness, "", "thickness"))
        object.__setattr__(self, "margin", check(_SPECS["margin"], self.margin, "", "margin"))

    @property
    def points_array(self) -> np.ndarray:
        """(K, 2) the polyline, m."""
        return np.array(self.points, float).reshape(-1, 2)

    @property
    def closed(self) -> bool:
        """The last point equals the first (a room)."""
        return self.points[0] == self.points[-1]

    @property
    def segments(self) -> np.ndarray:
        """(K - 1, 2, 2) the segments' end points, m."""
        p = self.points_array
        return np.stack((p[:-1], p[1:]), axis=1)

    def outline(self, inflated: bool = False, n_arc: int = 8) -> list:
        """Per segment, the capsule's outline (M, 2) (m; ``inflated``: by the margin), for drawing."""
        radius = 0.5 * self.thickness + (self.margin if inflated else 0.0)
        return [capsule_outline(a, b, radius, n_arc) for a, b in self.segments]


def _check_points(raw: Any, source: str, where: str) -> tuple:
    if isinstance(raw, (str, bytes, Mapping)) or not hasattr(raw, "__len__"):
        raise ConfigError(source, where, "must be a list of [x, y] points")
    if len(raw) < 2:
        raise ConfigError(source, where, f"needs at least 2 points, got {len(raw)}")
    points = tuple(check(_POINT_SPEC, p, source, f"{where}[{i}]") for i, p in enumerate(raw))
    for i in range(1, len(points)):
        if points[i] == points[i - 1]:
            raise ConfigError(source, f"{where}[{i}]", f"equals {where}[{i - 1}]: a zero-length segment")
    return points


def wall_from_dict(data: Any, source: str = "", prefix: str = "wall") -> Wall:
    """A :class:`Wall` from its scenario form (``points``, ``thickness``, ``margin``, all required);
    :class:`ConfigError` ``source: prefix.FIELD: PROBLEM`` otherwise (an unknown key, a missing field,
    fewer than 2 points, a non-finite number, a zero-length segment, thickness <= 0, margin < 0)."""
    if not isinstance(data, Mapping):
        raise ConfigError(source, prefix, "must be a mapping with points, thickness and margin")
    unknown = sorted(set(map(str, data)) - set(_SPECS))
    if unknown:
        raise ConfigError(source, f"{prefix}.{unknown[0]}", f"unknown field (expected one of {', '.join(_SPECS)})")
    for name in _SPECS:
        if name not in data:
            raise ConfigError(source, f"{prefix}.{name}", "missing")
    points = _check_points(data["points"], source, f"{prefix}.points")
    thickness = check(_SPECS["thickness"], data["thickness"], source, f"{prefix}.thickness")
    margin = check(_SPECS["margin"], data["margin"], source, f"{prefix}.margin")
    return Wall(points=points, thickness=thickness, margin=margin)


def walls_from_arrays(start, x, y, thickness, margin, source: str = "walls", inputs=None,
                      max_points: int = 100_000) -> tuple[Wall, ...]:
    """Walls from their struct-of-arrays form (the ``furniture_msgs/Walls`` message's): wall k's points are
    ``(x[i], y[i])`` for ``start[k] <= i < start[k + 1]`` (m, map), its ``thickness[k]`` and ``margin[k]`` (m).

    ``inputs``: the law's input bounds (:class:`~furniture_dsm.law.params.InputParams`; default its
    defaults): every coordinate within ``max_abs_position``, thickness and margin at most ``max_size``.

    Raises
    ------
    ConfigError
        ``source: FIELD: PROBLEM`` on the first bad field: ``start`` not 0, growing by at least 2, ending
        at ``len(x)``; ``x`` and ``y`` of different lengths or more than ``max_points``; ``thickness``
        or ``margin`` not one per wall; a non-finite or out-of-bounds point (``x``); a thickness or
        margin beyond the bounds (``thickness[k]``); a wall that is no valid :class:`Wall`
        (``walls[k].FIELD``: a zero-length segment, thickness <= 0, margin < 0). All or nothing: a
        wall half-read would be a wall missing.
    """
    from .params import InputParams

    inputs = InputParams() if inputs is None else inputs
    x, y, start = np.asarray(x, float), np.asarray(y, float), np.asarray(start, np.int64)
    if len(x) != len(y) or len(x) > max_points:
        raise ConfigError(source, "x", f"x and y must have one entry per point (at most {max_points}), "
                          f"got {len(x)} and {len(y)}")
    if len(start) == 0 or start[0] != 0 or start[-1] != len(x) or np.any(np.diff(start) < 2):
        raise ConfigError(source, "start", "must begin at 0, grow by at least 2 points per wall and end at len(x)")
    n = len(start) - 1
    thickness, margin = np.asarray(thickness, float), np.asarray(margin, float)
    for name, values in (("thickness", thickness), ("margin", margin)):
        if len(values) != n:
            raise ConfigError(source, name, f"must have one entry per wall ({n}), got {len(values)}")
    xy = np.concatenate((x, y))
    if not np.all(np.isfinite(xy)) or np.any(np.abs(xy) > inputs.max_abs_position):
        raise ConfigError(source, "x", f"every point must be finite and within {inputs.max_abs_position:g} m of "
                          "the origin (inputs.max_abs_position)")
    walls = []
    for k in range(n):
        for name, values in (("thickness", thickness), ("margin", margin)):
            if not values[k] <= inputs.max_size:
                raise ConfigError(source, f"{name}[{k}]", f"must be at most {inputs.max_size:g} m "
                                  f"(inputs.max_size), got {values[k]:g}")
        points = list(zip(x[start[k]:start[k + 1]].tolist(), y[start[k]:start[k + 1]].tolist()))
        try:
            walls.append(Wall(points=points, thickness=float(thickness[k]), margin=float(margin[k])))
        except ConfigError as exc:
            raise ConfigError(source, f"walls[{k}].{exc.field}", exc.problem) from None
    return tuple(walls)


def wall_to_dict(wall: Wall) -> dict:
    """The YAML-ready mapping of a wall (round-trips through :func:`wall_from_dict`)."""
    return {"points": [list(p) for p in wall.points], "thickness": wall.thickness, "margin": wall.margin}


@dataclass(frozen=True)
class PackedWalls:
    """Walls as the compiled law reads them.

    Attributes
    ----------
    segments : (S, 6) float64, one row per segment: :data:`SEGMENT_COLUMNS` (m).
    start : (W + 1,) int64: wall w's segments are rows ``start[w]:start[w + 1]``.
    """

    segments: np.ndarray
    start: np.ndarray

    def __len__(self) -> int:
        return int(self.start.shape[0] - 1)


#: No walls (what the law runs with when none are given).
NO_WALLS = PackedWalls(np.empty((0, len(SEGMENT_COLUMNS))), np.zeros(1, np.int64))


def pack_walls(walls: Optional[Sequence[Wall]]) -> PackedWalls:
    """``walls`` (Wall objects; None or empty: :data:`NO_WALLS`) as :class:`PackedWalls`; a PackedWalls
    is returned as is."""
    if walls is None:
        return NO_WALLS
    if isinstance(walls, PackedWalls):
        return walls
    walls = tuple(walls)
    if not walls:
        return NO_WALLS
    rows, start = [], [0]
    for w in walls:
        if not isinstance(w, Wall):
            raise TypeError(f"not a Wall: {w!r}")
        for a, b in w.segments:
            rows.append((a[0], a[1], b[0], b[1], 0.5 * w.thickness, w.margin))
        start.append(len(rows))
    return PackedWalls(np.ascontiguousarray(rows, float).reshape(-1, len(SEGMENT_COLUMNS)),
                       np.array(start, np.int64))


@njit(inline="always")
def segment_offset(px, py, ax, ay, bx, by):
    """``(dx, dy)``: the point (px, py) minus its nearest point on the segment a-b (m; a zero-length
    segment allowed: its point)."""
    abx = bx - ax
    aby = by - ay
    length2 = abx * abx + aby * aby
    t = 0.0
    if length2 > 0.0:
        t = min(max(((px - ax) * abx + (py - ay) * aby) / length2, 0.0), 1.0)
    return px - (ax + t * abx), py - (ay + t * aby)


@njit
def segment_field(px, py, ax, ay, bx, by, radius):
    """``(gamma, sd, nx, ny, rx, ry)`` of the capsule of centreline a-b and radius ``radius`` (half the
    thickness + the margin, m, > 0) at the point (px, py) (m, map frame) (Sec II-B, Eq 4).

    ``sd`` is the signed distance to the capsule (m, < 0 inside); Gamma is ``1 + sd`` outside (1 on
    the inflated boundary) and ``1 + sd / radius`` inside (0 on the centreline), continuous and
    monotone. ``n`` is the unit outward normal, (p - c) / |p - c| with c the closest point of the
    centreline; ``r`` (Eq 4's reference direction, its reference point c) is n: r . n = 1. On the
    centreline itself n = r is the segment's left normal (a zero-length segment: +x).
    """
    abx = bx - ax
    aby = by - ay
    length2 = abx * abx + aby * aby
    dx, dy = segment_offset(px, py, ax, ay, bx, by)
    dist = math.hypot(dx, dy)
    if dist > 0.0:
        nx = dx / dist
        ny = dy / dist
    elif length2 > 0.0:
        length = math.sqrt(length2)
        nx = -aby / length
        ny = abx / length
    else:
        nx = 1.0
        ny = 0.0
    sd = dist - radius
    if sd >= 0.0:
        gamma = 1.0 + sd
    else:
        gamma = 1.0 + sd / radius
    return gamma, sd, nx, ny, nx, ny


@njit
def wall_field(px, py, segments, first, last):
    """The field ``(gamma, sd, nx, ny, rx, ry)`` of the wall made of ``segments[first:last]`` (rows of
    :data:`SEGMENT_COLUMNS`) at (px, py): that of its nearest segment (the first of equals), the wall
    inflated by its margin. Its sd, the minimum over the segments, is continuous at the joints."""
    best_g = best_sd = np.inf
    bnx = bny = brx = bry = np.nan
    for s in range(first, last):
        g, sd, nx, ny, rx, ry = segment_field(px, py, segments[s, 0], segments[s, 1], segments[s, 2],
                                              segments[s, 3], segments[s, 4] + segments[s, 5])
        if sd < best_sd:
            best_g, best_sd, bnx, bny, brx, bry = g, sd, nx, ny, rx, ry
    return best_g, best_sd, bnx, bny, brx, bry


@njit
def _walls_field_flat(points, segments, start, gamma, sd, normal, reference):
    for p in range(points.shape[0]):
        for w in range(start.shape[0] - 1):
            g, d, nx, ny, rx, ry = wall_field(points[p, 0], points[p, 1], segments, start[w], start[w + 1])
            gamma[p, w] = g
            sd[p, w] = d
            normal[p, w, 0] = nx
            normal[p, w, 1] = ny
            reference[p, w, 0] = rx
            reference[p, w, 1] = ry


def walls_field(points, walls):
    """Every wall's field at ``points`` (..., 2) (m, map frame): an
    :class:`~furniture_dsm.law.shapes.ObstacleField` with ``gamma`` and ``sd`` (..., W), ``normal`` and
    ``reference`` (..., W, 2), by the law's own :func:`wall_field`. ``walls``: Wall objects or
    :class:`PackedWalls`."""
    from .shapes import ObstacleField

    packed = pack_walls(walls)
    points = np.asarray(points, float)
    flat = np.ascontiguousarray(points.reshape(-1, 2))
    w = len(packed)
    gamma, sd = np.empty((len(flat), w)), np.empty((len(flat), w))
    normal, reference = np.empty((len(flat), w, 2)), np.empty((len(flat), w, 2))
    _walls_field_flat(flat, packed.segments, packed.start, gamma, sd, normal, reference)
    lead = points.shape[:-1]
    return ObstacleField(gamma.reshape(*lead, w), sd.reshape(*lead, w), normal.reshape(*lead, w, 2),
                         reference.reshape(*lead, w, 2))


@njit(inline="always")
def point_segment_distance(px, py, ax, ay, bx, by):
    """Distance (m) from the point (px, py) to the segment a-b (a zero-length segment allowed)."""
    dx, dy = segment_offset(px, py, ax, ay, bx, by)
    return math.hypot(dx, dy)


@njit(inline="always")
def _point_box(px, py, hx, hy):
    """Distance from a point (box frame) to the box [-hx, hx] x [-hy, hy] (0 inside)."""
    return math.hypot(max(abs(px) - hx, 0.0), max(abs(py) - hy, 0.0))


@njit
def box_segment_distance(x, y, yaw, hx, hy, ax, ay, bx, by):
    """Signed distance (m) between a core box (centre (x, y), yaw, half extents hx, hy >= 0) and the
    segment a-b, from the geometry alone: exact when apart; when they intersect, minus the smallest
    separating-axis depth (the box's two axes and the segment's normal). Subtract the body's rounding
    and the wall's half thickness for the distance between the true shapes."""
    c = math.cos(yaw)
    s = math.sin(yaw)
    lax = c * (ax - x) + s * (ay - y)  # the segment in the box's frame
    lay = c * (ay - y) - s * (ax - x)
    lbx = c * (bx - x) + s * (by - y)
    lby = c * (by - y) - s * (bx - x)
    depth = min(hx - min(lax, lbx), max(lax, lbx) + hx)  # along the box's x axis
    depth = min(depth, hy - min(lay, lby), max(lay, lby) + hy)  # along its y axis
    dx = lbx - lax
    dy = lby - lay
    length = math.hypot(dx, dy)
    if length > 0.0:  # along the segment's normal: the segment projects to one value
        nx = -dy / length
        ny = dx / length
        d0 = lax * nx + lay * ny
        depth = min(depth, hx * abs(nx) + hy * abs(ny) - abs(d0))
    if depth > 0.0:
        return -depth
    best = min(_point_box(lax, lay, hx, hy), _point_box(lbx, lby, hx, hy))
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            best = min(best, point_segment_distance(sx * hx, sy * hy, lax, lay, lbx, lby))
    return best


@njit
def _footprint_wall_flat(pose, half_extents, rounding, segments, start, out):
    for q in range(pose.shape[0]):
        for w in range(start.shape[0] - 1):
            best = np.inf
            for s in range(start[w], start[w + 1]):
                d = box_segment_distance(pose[q, 0], pose[q, 1], pose[q, 2], half_extents[q, 0], half_extents[q, 1],
                                         segments[s, 0], segments[s, 1], segments[s, 2], segments[s, 3])
                best = min(best, d - segments[s, 4])
            out[q, w] = best - rounding[q]


def footprint_wall_distance(pose, half_extents, rounding, walls) -> np.ndarray:
    """Distance (m) from true footprints to walls' surfaces: ``(Q, W)``, negative where they overlap.

    Parameters
    ----------
    pose : (Q, 3) [x, y, yaw] (m, m, rad). half_extents : (Q, 2) core half extents (m).
    rounding : (Q,) the footprints' body rounding (m). walls : Wall objects or :class:`PackedWalls`.
    """
    packed = pack_walls(walls)
    pose = np.ascontiguousarray(pose, float).reshape(-1, 3)
    out = np.empty((pose.shape[0], len(packed)))
    _footprint_wall_flat(pose, np.ascontiguousarray(half_extents, float).reshape(-1, 2),
                         np.ascontiguousarray(rounding, float).reshape(-1), packed.segments, packed.start, out)
    return out


def capsule_outline(a, b, radius: float, n_arc: int = 8) -> np.ndarray:
    """(2 n_arc + 2, 2) outline of the capsule of centreline a-b and ``radius`` (m), counter-clockwise."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    heading = math.atan2(b[1] - a[1], b[0] - a[0])
    arc = np.linspace(-0.5 * math.pi, 0.5 * math.pi, n_arc + 1)
    end_b = b + radius * np.stack((np.cos(heading + arc), np.sin(heading + arc)), -1)
    end_a = a + radius * np.stack((np.cos(heading + math.pi + arc), np.sin(heading + math.pi + arc)), -1)
    return np.vstack((end_b, end_a))
