"""What a planner is asked: start and goal points, circular obstacles, the region the path may use, the clearance."""

from dataclasses import dataclass

import numpy as np


class NoPathError(RuntimeError):
    """No path keeps the clearance from start to goal."""


@dataclass(frozen=True)
class Problem:
    """start, goal (2,) in metres; obstacles (n, 3) as x, y, radius; bounds (4,) xmin, ymin, xmax, ymax for the path."""

    start: np.ndarray
    goal: np.ndarray
    obstacles: np.ndarray
    bounds: np.ndarray
    inflation: float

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


def make_problem(start, goal, obstacles, arena_size, inflation: float, wall_margin: float) -> Problem:
    """A problem in an arena [0, size_x] x [0, size_y] whose walls the path keeps wall_margin from."""
    size_x, size_y = arena_size
    return Problem(
        start=np.asarray(start, dtype=float),
        goal=np.asarray(goal, dtype=float),
        obstacles=np.asarray(obstacles, dtype=float).reshape(-1, 3),
        bounds=np.array([wall_margin, wall_margin, size_x - wall_margin, size_y - wall_margin]),
        inflation=float(inflation),
    )
