"""What a planner is asked: start and goal poses, circular obstacles, the region the path may use, the clearance."""

from dataclasses import dataclass

import numpy as np


class NoPathError(RuntimeError):
    """No path keeps the clearance from start to goal."""


@dataclass(frozen=True)
class Problem:
    """start, goal (3,) poses (x, y m, theta rad); obstacles (n, 3) as x, y, radius; bounds (4,) xmin, ymin, xmax,
    ymax that every point of the path keeps within; inflation: the clearance the path keeps from each obstacle's edge."""

    start: np.ndarray
    goal: np.ndarray
    obstacles: np.ndarray
    bounds: np.ndarray
    inflation: float

    @property
    def start_xy(self) -> np.ndarray:
        return self.start[:2]

    @property
    def goal_xy(self) -> np.ndarray:
        return self.goal[:2]

    @property
    def inflated(self) -> np.ndarray:
        """Obstacles grown by the clearance (n, 3): the path must stay outside these circles."""
        grown = np.array(self.obstacles, dtype=float).reshape(-1, 3).copy()
        grown[:, 2] += self.inflation
        return grown

    def inside(self, points: np.ndarray, tolerance: float = 1e-9) -> np.ndarray:
        """Whether points (..., 2) lie within the bounds."""
        lo, hi = self.bounds[:2] - tolerance, self.bounds[2:] + tolerance
        return np.all((points >= lo) & (points <= hi), axis=-1)


def as_pose(point_or_pose) -> np.ndarray:
    """(x, y) or (x, y, theta) as a (3,) pose; a bare point faces +x."""
    values = np.asarray(point_or_pose, dtype=float).reshape(-1)
    return values.copy() if len(values) == 3 else np.array([values[0], values[1], 0.0])


def make_problem(start, goal, obstacles, arena_size, inflation: float, wall_margin: float) -> Problem:
    """A problem in an arena [0, size_x] x [0, size_y] whose walls the path keeps wall_margin from.

    start, goal: (x, y) points or (x, y, theta) poses."""
    size_x, size_y = arena_size
    return Problem(
        start=as_pose(start),
        goal=as_pose(goal),
        obstacles=np.asarray(obstacles, dtype=float).reshape(-1, 3),
        bounds=np.array([wall_margin, wall_margin, size_x - wall_margin, size_y - wall_margin]),
        inflation=float(inflation),
    )
