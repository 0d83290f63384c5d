"""Exact planar geometry for paths among circles: segment distances, tangents, arcs. Arrays broadcast; lengths in metres."""

import numpy as np

# Tangent segments touch their circles exactly; this is what "touching" allows for round-off.
TOUCH_TOLERANCE = 1e-9


def segment_point_distance(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Distance from points p (..., 2) to segments a -> b (..., 2), exactly, broadcasting.

    Worked out a coordinate at a time: the same arithmetic as on (..., 2) arrays summed over their last axis, bit for
    bit, at less than half the cost, since no broadcast array carries a last axis of two."""
    ax, ay, px, py = a[..., 0], a[..., 1], p[..., 0], p[..., 1]
    abx, aby = b[..., 0] - ax, b[..., 1] - ay
    length2 = abx * abx + aby * aby
    t = ((px - ax) * abx + (py - ay) * aby) / np.where(length2 > 0.0, length2, 1.0)
    t = np.clip(t, 0.0, 1.0)
    ox, oy = px - (ax + t * abx), py - (ay + t * aby)
    return np.sqrt(ox * ox + oy * oy)


def segment_penetration(a: np.ndarray, b: np.ndarray, circles: np.ndarray) -> np.ndarray:
    """How deep each segment (..., 2) enters each circle (n, 3) of (x, y, radius): (..., n), 0 when clear."""
    d = segment_point_distance(a[..., None, :], b[..., None, :], circles[:, :2])
    return np.maximum(circles[:, 2] - d, 0.0)


def segments_clear(a: np.ndarray, b: np.ndarray, circles: np.ndarray) -> np.ndarray:
    """Whether each segment (..., 2) keeps out of every circle; touching is allowed. (...) bool."""
    if len(circles) == 0:
        return np.ones(a.shape[:-1], dtype=bool)
    d = segment_point_distance(a[..., None, :], b[..., None, :], circles[:, :2])
    return np.all(d >= circles[:, 2] * (1.0 - TOUCH_TOLERANCE) - TOUCH_TOLERANCE, axis=-1)


def wrap_angle(angle):
    """Angles (rad, scalar or array) wrapped to [-pi, pi): the house's one convention."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def polyline_length(points: np.ndarray) -> float:
    """Length of a polyline (n, 2)."""
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def tangent_from_point(p: np.ndarray, centre: np.ndarray, radius: float, turn: int) -> np.ndarray | None:
    """Where a straight path from p meets the circle it then follows (turn +1 counter-clockwise, -1 clockwise)."""
    offset = p - centre
    d = float(np.hypot(*offset))
    if d <= radius:
        return None
    # The tangent point sits at angle acos(r/d) from the centre-to-p direction, on the side that makes the turn.
    angle = np.arctan2(offset[1], offset[0]) + turn * np.arccos(radius / d)
    return centre + radius * np.array([np.cos(angle), np.sin(angle)])


def tangent_to_point(centre: np.ndarray, radius: float, turn: int, p: np.ndarray) -> np.ndarray | None:
    """Where a path following the circle (turn) leaves it straight for p: the reverse of arriving from p."""
    return tangent_from_point(p, centre, radius, -turn)


def circle_tangent(
    c1: np.ndarray, r1: float, turn1: int, c2: np.ndarray, r2: float, turn2: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """The segment leaving circle 1 (turning turn1) and arriving on circle 2 (turning turn2): (p1, p2), or None."""
    delta = c2 - c1
    d = float(np.hypot(*delta))
    # Same turn on both: an outer tangent; opposite turns: an inner (crossing) tangent.
    signed_r2 = r2 if turn1 == turn2 else -r2
    cos_angle = (r1 - signed_r2) / d if d > 0 else 2.0
    if abs(cos_angle) > 1.0:
        return None
    base = np.arctan2(delta[1], delta[0])
    angle = base - turn1 * np.arccos(cos_angle)
    # The normal from c1 to its tangent point; travel along the segment is turn1 times its left perpendicular.
    normal = np.array([np.cos(angle), np.sin(angle)])
    p1 = c1 + r1 * normal
    p2 = c2 + signed_r2 * normal
    return p1, p2


def arc_sweep(centre: np.ndarray, entry: np.ndarray, exit: np.ndarray, turn: int) -> float:
    """Angle (rad, in [0, 2 pi)) swept from entry to exit around centre in the turn's direction."""
    a0 = np.arctan2(*(entry - centre)[::-1])
    a1 = np.arctan2(*(exit - centre)[::-1])
    return float(((a1 - a0) * turn) % (2 * np.pi))


def arc_points(
    centre: np.ndarray, radius: float, entry: np.ndarray, sweep: float, turn: int, spacing: float
) -> np.ndarray:
    """Vertices (k, 2) of a polygon that follows the arc from entry and never cuts inside the circle.

    The chords of a regular polygon on radius r / cos(delta / 2) are tangent to the circle of radius r.
    The first and last vertices are the arc's own end points; n pieces give n + 2 vertices.
    """
    n = max(1, int(np.ceil(sweep * radius / spacing)))
    delta = sweep / n
    a0 = np.arctan2(*(entry - centre)[::-1])
    # Interior vertices midway between n + 1 tangent points, pushed out to the circumscribed radius.
    mid = a0 + turn * delta * (np.arange(n) + 0.5)
    angles = np.concatenate([[a0], mid, [a0 + turn * sweep]])
    radii = np.concatenate([[radius], np.full(n, radius / np.cos(delta / 2)), [radius]])
    return centre + radii[:, None] * np.column_stack([np.cos(angles), np.sin(angles)])
