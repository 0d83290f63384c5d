"""The path as the controllers and the scoring see it: dense points with arc length, heading and curvature, and
the pose's errors against it (paper-notes: the path-following frame)."""

import bisect
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from planner.geometry import wrap_angle


@dataclass(frozen=True)
class PathGeometry:
    """The path as dense points (n, 2) with arc length s (n,), tangent headings (n,) and signed curvature (n,)."""

    points: np.ndarray
    s: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray

    @property
    def length(self) -> float:
        return float(self.s[-1])

    @cached_property
    def segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x, y) of each segment's start, its (dx, dy), and 1 / its squared length, each (n - 1,): what the
        nearest-point search reads at every control step, worked out once."""
        start, step = self.points[:-1], np.diff(self.points, axis=0)
        inverse = 1.0 / np.einsum("ij,ij->i", step, step)
        return start[:, 0].copy(), start[:, 1].copy(), step[:, 0].copy(), step[:, 1].copy(), inverse

    @cached_property
    def arc(self) -> list[float]:
        """The arc lengths as Python floats: the window of the nearest-point search is bisected in them."""
        return self.s.tolist()


def path_geometry(points: np.ndarray) -> PathGeometry:
    """Arc length, tangent heading and curvature of a polyline, curvature from heading change per metre."""
    seg = np.diff(points, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    keep = np.concatenate([[True], seg_len > 1e-9])
    points = points[keep]
    if len(points) == 1:
        # Start on the goal: a path of no length, only the final turn.
        return PathGeometry(points=points, s=np.zeros(1), heading=np.zeros(1), curvature=np.zeros(1))
    seg = np.diff(points, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    s = np.concatenate([[0.0], np.cumsum(seg_len)])
    seg_heading = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
    heading = np.concatenate([seg_heading, seg_heading[-1:]])
    # Curvature at vertex i from the turn between its two segments over their mean length.
    turn = np.diff(seg_heading)
    mean_len = 0.5 * (seg_len[:-1] + seg_len[1:])
    curvature = np.concatenate([[0.0], turn / mean_len, [0.0]])
    # Smooth over a few centimetres: polygonal arcs concentrate their turning at vertices.
    kernel = np.ones(5) / 5
    curvature = np.convolve(np.pad(curvature, 2, mode="edge"), kernel, mode="valid")
    return PathGeometry(points=points, s=s, heading=heading, curvature=curvature)


# How far along the path, either way of the last nearest point, the next one is looked for (m): a control period's
# travel many times over, and less than any loop of a path back past itself.
SEARCH_BEHIND_M, SEARCH_AHEAD_M = 0.5, 2.0


def path_errors(path: PathGeometry, pose: np.ndarray, hint: int) -> tuple[int, float, float, float, float]:
    """(segment index, arc length s, cross-track e_y, heading error, curvature) of the pose's nearest path point.

    Searches the stretch from SEARCH_BEHIND_M behind `hint`'s point to SEARCH_AHEAD_M ahead of it, by arc length
    (a path's points may lie 2 cm or 4 um apart), so the robot never jumps to a far part of the path.
    """
    if len(path.points) == 1:  # start on the goal: the point itself, in the frame of its heading (0)
        rx, ry, heading = float(pose[0] - path.points[0, 0]), float(pose[1] - path.points[0, 1]), float(path.heading[0])
        return 0, 0.0, -math.sin(heading) * rx + math.cos(heading) * ry, wrap_angle(pose[2] - heading), 0.0
    arc = path.arc
    here = arc[hint]
    lo = max(bisect.bisect_left(arc, here - SEARCH_BEHIND_M) - 1, 0)
    hi = min(max(bisect.bisect_right(arc, here + SEARCH_AHEAD_M), lo + 1), len(arc) - 1)
    x, y = float(pose[0]), float(pose[1])
    x0, y0, dx, dy, inverse = (column[lo:hi] for column in path.segments)
    ex, ey = x - x0, y - y0
    # ndarray.clip, not np.clip: a third of the cost at this size.
    t = ((ex * dx + ey * dy) * inverse).clip(0.0, 1.0)
    rx, ry = ex - t * dx, ey - t * dy  # from the segment's nearest point to the pose
    k = int(np.argmin(rx * rx + ry * ry))
    i, tk = lo + k, float(t[k])
    heading = float(path.heading[i])
    e_y = -math.sin(heading) * float(rx[k]) + math.cos(heading) * float(ry[k])
    s = arc[i] + tk * (arc[i + 1] - arc[i])
    curvature = path.curvature[i] + tk * (path.curvature[i + 1] - path.curvature[i])
    return i, s, e_y, wrap_angle(pose[2] - heading), float(curvature)
