"""Distance between true footprints, from the geometry alone (independent of Gamma).

Used to detect true overlaps (the metrics, the scenario check of start poses): a check of the
control law that does not rely on the control law's own distance function.
"""

from __future__ import annotations

import numpy as np

from ..frames import rotate

__all__ = ["box_vertices", "footprint_distance", "shapes_distance", "point_segment_distances"]


def box_vertices(pose, half_extents) -> np.ndarray:
    """(Q, 4, 2) corners (counter-clockwise) of core boxes at ``pose`` (Q, 3) with half extents (Q, 2)."""
    pose = np.asarray(pose, float)
    he = np.asarray(half_extents, float)
    signs = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    local = signs[None] * he[:, None, :]
    return rotate(local, pose[:, None, 2]) + pose[:, None, :2]


def point_segment_distances(p, a, b):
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
    d_ab = point_segment_distances(va[:, :, None, :], vb[:, None, :, :], vb[:, None, nxt, :])
    d_ba = point_segment_distances(vb[:, :, None, :], va[:, None, :, :], va[:, None, nxt, :])
    apart = np.minimum(d_ab.min(axis=(1, 2)), d_ba.min(axis=(1, 2)))
    core = np.where(separated, apart, -penetration)
    return core - np.asarray(round_a, float) - np.asarray(round_b, float)


def shapes_distance(shapes_a, pose_a, shapes_b, pose_b) -> np.ndarray:
    """:func:`footprint_distance` of footprints given as Shape objects (Q of each) at poses (Q, 3)."""
    he_a = np.array([s.half_extents for s in shapes_a], float).reshape(-1, 2)
    he_b = np.array([s.half_extents for s in shapes_b], float).reshape(-1, 2)
    ra = np.array([s.body_rounding for s in shapes_a], float)
    rb = np.array([s.body_rounding for s in shapes_b], float)
    return footprint_distance(pose_a, he_a, ra, pose_b, he_b, rb)
