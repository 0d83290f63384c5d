"""Local refinement of a PSO path: pull it taut, then replace its bends by exact tangents and arcs.

The swarm decides which way round each obstacle the path goes (its homotopy class); this step finds the
shortest path of that class. It pulls the polyline taut (each vertex sees as far ahead as it can),
reads off which grown circle each remaining bend wraps and in which direction, and rebuilds the path
from the tangents and arcs of that wrap sequence, adding a circle the rebuilt path would cut and
dropping one it no longer touches.
"""

import numpy as np

from planner.geometry import (
    arc_sweep,
    circle_tangent,
    polyline_length,
    segment_penetration,
    segments_clear,
    tangent_from_point,
    tangent_to_point,
)
from planner.path import Line, Piece, arc_from, densify, pieces_polyline
from planner.problem import Problem

Wrap = tuple[int, int]  # (circle index, turn: +1 counter-clockwise, -1 clockwise)
# A wrap that would sweep more than this is one the path no longer touches (its true sweep is negative).
MAX_SWEEP = 1.5 * np.pi


def homotopy_signature(problem: Problem, paths: np.ndarray) -> np.ndarray:
    """Winding numbers (m, n_obstacles) of each path (m, k, 2) closed by the straight line back from goal to start.

    Two paths from start to goal go the same way round every obstacle exactly when their signatures agree.
    Counted by crossings (each edge of the loop that crosses the horizontal through a centre, upwards with the
    centre on its left or downwards with it on its right): exact integers, with no angle computed.
    """
    loop = np.concatenate([paths, paths[:, :1]], axis=1)
    a, b = loop[:, :-1, None, :], loop[:, 1:, None, :]  # (m, edges, 1, 2)
    cx, cy = problem.obstacles[:, 0], problem.obstacles[:, 1]
    ay, by = a[..., 1], b[..., 1]
    side = (b[..., 0] - a[..., 0]) * (cy - ay) - (cx - a[..., 0]) * (by - ay)  # > 0: centre left of the edge
    up = (ay <= cy) & (by > cy) & (side > 0)
    down = (ay > cy) & (by <= cy) & (side < 0)
    return up.sum(axis=1, dtype=np.int64) - down.sum(axis=1, dtype=np.int64)


def is_valid(problem: Problem, points: np.ndarray) -> bool:
    """Every segment keeps the clearance from every obstacle, and every point lies within the bounds."""
    circles = problem.inflated
    return bool(problem.inside(points).all() and segments_clear(points[:-1], points[1:], circles).all())


def pull_taut(problem: Problem, points: np.ndarray) -> np.ndarray:
    """From each kept vertex, jump to the farthest point of the (dense) polyline it can see."""
    circles = problem.inflated
    kept, i, last = [0], 0, len(points) - 1
    while i < last:
        ahead = points[i + 1 :]
        clear = segments_clear(np.broadcast_to(points[i], ahead.shape), ahead, circles)
        i = i + 1 + int(np.flatnonzero(clear)[-1]) if clear.any() else i + 1
        kept.append(i)
    return points[kept]


def bends_to_wraps(problem: Problem, vertices: np.ndarray) -> list[Wrap]:
    """For each bend of a taut polyline, the grown circle that stops it from being cut, and the turn."""
    circles = problem.inflated
    wraps: list[Wrap] = []
    for prev, here, nxt in zip(vertices[:-2], vertices[1:-1], vertices[2:]):
        depth = segment_penetration(prev, nxt, circles)
        if depth.max() > 0:
            circle = int(np.argmax(depth))
        else:
            circle = int(np.argmin(np.hypot(*(circles[:, :2] - here).T) - circles[:, 2]))
        u, w = here - prev, nxt - here
        turn = 1 if u[0] * w[1] - u[1] * w[0] > 0 else -1
        if not wraps or wraps[-1] != (circle, turn):
            wraps.append((circle, turn))
    return wraps


def wrap_path(problem: Problem, wraps: list[Wrap]) -> list[Piece] | None:
    """The tangent-and-arc path through the wraps, lines and arcs alternating, or None if a tangent does not exist."""
    circles = problem.inflated
    centres, radii = circles[:, :2], circles[:, 2]
    joints = []  # (leave point, arrive point) of each straight piece
    for k, (circle, turn) in enumerate(wraps):
        if k == 0:
            arrive = tangent_from_point(problem.start_xy, centres[circle], radii[circle], turn)
            if arrive is None:
                return None
            joints.append((problem.start_xy, arrive))
        if k + 1 < len(wraps):
            nxt, nturn = wraps[k + 1]
            pair = circle_tangent(centres[circle], radii[circle], turn, centres[nxt], radii[nxt], nturn)
            if pair is None:
                return None
            joints.append(pair)
        else:
            leave = tangent_to_point(centres[circle], radii[circle], turn, problem.goal_xy)
            if leave is None:
                return None
            joints.append((leave, problem.goal_xy))
    if not wraps:
        joints.append((problem.start_xy, problem.goal_xy))
    pieces: list[Piece] = [Line(*joints[0])]
    for k, (circle, turn) in enumerate(wraps):
        entry, exit_ = joints[k][1], joints[k + 1][0]
        sweep = arc_sweep(centres[circle], entry, exit_, turn)
        pieces.append(arc_from(centres[circle], radii[circle], entry, turn * sweep))
        pieces.append(Line(*joints[k + 1]))
    return pieces


def _deepest_cut(problem: Problem, pieces: list[Piece]) -> tuple[int, int, int] | None:
    """(line piece index, circle, turn that passes it on the side the piece is already on) of the deepest cut."""
    circles = problem.inflated
    lines = pieces[0::2]
    a = np.array([line.start for line in lines])
    b = np.array([line.end for line in lines])
    depth = segment_penetration(a, b, circles)
    if depth.max() <= 1e-9:
        return None
    k, circle = np.unravel_index(int(np.argmax(depth)), depth.shape)
    u, c = b[k] - a[k], circles[circle, :2] - a[k]
    return int(k), int(circle), 1 if u[0] * c[1] - u[1] * c[0] > 0 else -1


def class_path(
    problem: Problem, signature: np.ndarray, spacing: float, max_rounds: int = 40, memo: dict | None = None
) -> np.ndarray | None:
    """The taut path of a homotopy class given by its winding numbers (see homotopy_signature), or None.

    Start from the straight line; while a straight piece cuts a grown circle, wrap that circle on the
    side the class passes it: a circle the class leaves where the straight line does (winding 0) is
    passed as the line passes it, any other the other way.

    memo: a dict kept across the classes of one problem. What each wrap sequence leads to (the piece it drops, the
    circle it must wrap next, or the path it ends in) depends on the sequence alone, so classes that agree on the
    circles the construction meets share their work, and end in the very same path object.
    """
    memo = {} if memo is None else memo
    axis = problem.goal_xy - problem.start_xy
    rel = problem.obstacles[:, :2] - problem.start_xy
    left_of_line = np.where(axis[0] * rel[:, 1] - axis[1] * rel[:, 0] > 0, 1, -1)
    turns = np.where(signature == 0, left_of_line, -left_of_line)
    wraps: list[Wrap] = []
    for _ in range(max_rounds):
        key = tuple(wraps)
        step = memo.get(key)
        if step is None:
            step = memo[key] = _class_step(problem, wraps, spacing)
        kind, value = step
        if kind == "end":
            return value
        if kind == "drop":
            wraps.pop(value)
            continue
        k, circle = value
        wraps.insert(k, (circle, int(turns[circle])))
    return None


def _class_step(problem: Problem, wraps: list[Wrap], spacing: float) -> tuple[str, object]:
    """What class_path does with a wrap sequence: ("end", path or None), ("drop", the wrap to drop) or
    ("wrap", (where, circle)), the circle the path cuts deepest."""
    pieces = wrap_path(problem, wraps)
    if pieces is None:
        return "end", None
    loose = [k for k, arc in enumerate(pieces[1::2]) if abs(arc.sweep) > MAX_SWEEP]
    if loose:
        return "drop", loose[0]
    cut = _deepest_cut(problem, pieces)
    if cut is None:
        candidate = pieces_polyline(pieces, spacing)
        return "end", candidate if is_valid(problem, candidate) else None
    k, circle, _ = cut
    return "wrap", (k, circle)


def refine(
    problem: Problem, polyline: np.ndarray, spacing: float, max_rounds: int = 30, taut_spacing: float | None = None
) -> np.ndarray:
    """The shortest valid path found from a valid polyline (n, 2): never longer than the taut polyline.

    taut_spacing: how densely (m) the polyline is filled in to be pulled taut (default: spacing). Coarser is
    faster and finds the same bends (the path is rebuilt from exact tangents and arcs); every vertex is kept, so
    the points pulled through still lie on the valid polyline."""
    taut = pull_taut(problem, densify(polyline, taut_spacing or spacing))
    best = densify(taut, spacing)
    wraps = bends_to_wraps(problem, taut)
    seen = set()
    for _ in range(max_rounds):
        key = tuple(wraps)
        if key in seen:
            break
        seen.add(key)
        pieces = wrap_path(problem, wraps)
        if pieces is None:
            break
        loose = [k for k, arc in enumerate(pieces[1::2]) if abs(arc.sweep) > MAX_SWEEP]
        if loose:
            wraps = wraps[: loose[0]] + wraps[loose[0] + 1 :]
            continue
        candidate = pieces_polyline(pieces, spacing)
        if is_valid(problem, candidate):
            if polyline_length(candidate) < polyline_length(best):
                best = candidate
            break
        # Add the circle that a straight piece cuts deepest, on the side the piece passes it.
        cut = _deepest_cut(problem, pieces)
        if cut is None:
            break  # the arcs, not the lines, leave the free space: keep the taut polyline
        k, circle, turn = cut
        wraps = wraps[:k] + [(circle, turn)] + wraps[k:]
    return best
