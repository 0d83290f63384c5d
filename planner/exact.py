"""The exact shortest path for a disc robot among circles: the tangent graph (common tangents plus arcs) and Dijkstra.

Independent of the PSO planner; it is the yardstick for its optimality gap. Every shortest path among
circles inside a convex region is made of tangent segments and arcs of the grown circles, so searching
that graph is exact (up to floating point).
"""

import heapq
from dataclasses import dataclass

import numpy as np

from planner.geometry import circle_tangent, segments_clear, tangent_from_point, tangent_to_point
from planner.path import Arc, Line, Piece
from planner.problem import NoPathError, Problem

TWO_PI = 2 * np.pi
ANGLE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class ExactPath:
    length: float
    pieces: tuple[Piece, ...]


def exact_shortest_path(problem: Problem) -> ExactPath:
    """The shortest path keeping problem.inflation from every obstacle and inside the bounds; raises NoPathError."""
    circles = problem.inflated
    start, goal = problem.start_xy, problem.goal_xy
    points, circle_of = [start, goal], [-1, -1]
    candidates = [(start, goal, -1, -1)]
    for i, (cx, cy, r) in enumerate(circles):
        centre = np.array([cx, cy])
        for turn in (1, -1):
            q = tangent_from_point(start, centre, r, turn)
            if q is not None:
                candidates.append((start, q, -1, i))
            q = tangent_to_point(centre, r, turn, goal)
            if q is not None:
                candidates.append((q, goal, i, -1))
        for j in range(i + 1, len(circles)):
            other = circles[j, :2]
            for t1 in (1, -1):
                for t2 in (1, -1):
                    pair = circle_tangent(centre, r, t1, other, circles[j, 2], t2)
                    if pair is not None:
                        candidates.append((pair[0], pair[1], i, j))
    a = np.array([c[0] for c in candidates])
    b = np.array([c[1] for c in candidates])
    usable = segments_clear(a, b, circles) & problem.inside(a) & problem.inside(b)
    edges: dict[int, list[tuple[int, float]]] = {0: [], 1: []}
    for (p, q, ci, cj), ok in zip(candidates, usable):
        if not ok:
            continue
        u = 0 if ci == -1 and p is start else _add_point(points, circle_of, edges, p, ci)
        v = 1 if cj == -1 and q is goal else _add_point(points, circle_of, edges, q, cj)
        length = float(np.hypot(*(q - p)))
        edges[u].append((v, length, Line(p, q)))
        edges[v].append((u, length, Line(q, p)))
    _add_arcs(problem, circles, points, circle_of, edges)
    route = _dijkstra(edges, 0, 1)
    if route is None:
        raise NoPathError("no path keeps the clearance from start to goal")
    return ExactPath(length=route[0], pieces=tuple(route[1]))


def _add_point(points: list, circle_of: list, edges: dict, p: np.ndarray, circle: int) -> int:
    points.append(p)
    circle_of.append(circle)
    edges[len(points) - 1] = []
    return len(points) - 1


def _blocked_intervals(problem: Problem, circles: np.ndarray, i: int) -> list[tuple[float, float]] | None:
    """Angular intervals (centre, half-width) of circle i's rim inside another circle or outside the bounds; None if all."""
    cx, cy, r = circles[i]
    intervals = []
    for j, (ox, oy, orad) in enumerate(circles):
        if j == i:
            continue
        d = float(np.hypot(ox - cx, oy - cy))
        if d >= r + orad or d + orad <= r:
            continue
        if d + r <= orad:
            return None
        cos_half = (d * d + r * r - orad * orad) / (2 * d * r)
        intervals.append((float(np.arctan2(oy - cy, ox - cx)), float(np.arccos(np.clip(cos_half, -1, 1)))))
    xmin, ymin, xmax, ymax = problem.bounds
    for gap, direction in ((cx - xmin, np.pi), (xmax - cx, 0.0), (cy - ymin, -np.pi / 2), (ymax - cy, np.pi / 2)):
        if gap <= -r:
            return None
        if gap < r:
            intervals.append((direction, float(np.arccos(gap / r))))
    return intervals


def _arc_is_free(start_angle: float, sweep: float, intervals: list[tuple[float, float]]) -> bool:
    """Whether the counter-clockwise arc [start, start + sweep] avoids every blocked interval's interior."""
    for centre, half in intervals:
        m = (centre - start_angle) % TWO_PI
        lo, hi = m - half, m + half
        if (lo < sweep - ANGLE_TOLERANCE and hi > ANGLE_TOLERANCE) or hi - TWO_PI > ANGLE_TOLERANCE:
            return False
    return True


def _add_arcs(problem: Problem, circles: np.ndarray, points: list, circle_of: list, edges: dict) -> None:
    on_circle: dict[int, list[int]] = {}
    for node, circle in enumerate(circle_of):
        if circle >= 0:
            on_circle.setdefault(circle, []).append(node)
    for circle, nodes in on_circle.items():
        intervals = _blocked_intervals(problem, circles, circle)
        if intervals is None or len(nodes) < 2:
            continue
        cx, cy, r = circles[circle]
        angles = np.array([np.arctan2(points[n][1] - cy, points[n][0] - cx) for n in nodes])
        order = np.argsort(angles)
        for k in range(len(order)):
            u, v = order[k], order[(k + 1) % len(order)]
            sweep = (angles[v] - angles[u]) % TWO_PI
            if _arc_is_free(angles[u], sweep, intervals):
                centre = np.array([cx, cy])
                edges[nodes[u]].append((nodes[v], r * sweep, Arc(centre, float(r), float(angles[u]), float(sweep))))
                edges[nodes[v]].append((nodes[u], r * sweep, Arc(centre, float(r), float(angles[v]), -float(sweep))))


def _dijkstra(
    edges: dict[int, list[tuple[int, float, Piece]]], source: int, target: int
) -> tuple[float, list[Piece]] | None:
    """(length, pieces) of the shortest route from source to target, or None."""
    best = {source: 0.0}
    previous: dict[int, tuple[int, tuple]] = {}
    queue = [(0.0, source)]
    while queue:
        cost, node = heapq.heappop(queue)
        if node == target:
            pieces = []
            while node != source:
                node, piece = previous[node]
                pieces.append(piece)
            return cost, pieces[::-1]
        if cost > best.get(node, np.inf):
            continue
        for nxt, length, piece in edges[node]:
            new = cost + length
            if new < best.get(nxt, np.inf):
                best[nxt], previous[nxt] = new, (node, piece)
                heapq.heappush(queue, (new, nxt))
    return None
