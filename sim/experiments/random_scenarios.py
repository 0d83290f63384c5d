"""Random scenarios for benchmarks, seeded: circular obstacles, start and goal far apart, a path existing.

Three families: the sparse 4 x 3 m arena of the paper (4-16 obstacles), dense 6 x 4.5 m worlds (20-45 obstacles)
and 20 x 15 m halls (200 obstacles). The sparse set draws exactly as it always has, so its figures carry over.
"""

import math
from dataclasses import dataclass

import numpy as np

from planner.exact import exact_shortest_path
from planner.problem import NoPathError
from sim.loop.planning import problem_for
from sim.scenario.model import Scenario, ScenarioError
from sim.world.config import Obstacle, Pose
from sim.world.robot import RobotParams


@dataclass(frozen=True)
class Family:
    """How a family's worlds are drawn: the arena (m), obstacle radii (m), the least start-to-goal distance (m)."""

    arena: tuple[float, float]
    radii: tuple[float, float]
    min_start_goal: float


SPARSE = Family(arena=(4.0, 3.0), radii=(0.08, 0.35), min_start_goal=2.0)
DENSE = Family(arena=(6.0, 4.5), radii=(0.08, 0.3), min_start_goal=3.5)
HALL = Family(arena=(20.0, 15.0), radii=(0.1, 0.45), min_start_goal=14.0)
# Obstacle centres keep this far (m) from the walls.
WALL_GAP = 0.3


def random_scenario(
    rng: np.random.Generator, n_obstacles: int, robot: RobotParams, name: str, family: Family = SPARSE
) -> Scenario:
    """Draw until the start and goal keep the clearance and the exact planner finds a path."""
    arena = family.arena
    while True:
        start, goal = (_random_pose(rng, robot, arena) for _ in range(2))
        if math.hypot(goal.x - start.x, goal.y - start.y) < family.min_start_goal:
            continue
        centres = rng.uniform([WALL_GAP, WALL_GAP], [arena[0] - WALL_GAP, arena[1] - WALL_GAP], size=(n_obstacles, 2))
        radii = rng.uniform(*family.radii, size=n_obstacles)
        obstacles = tuple(Obstacle(x=float(x), y=float(y), radius=float(r)) for (x, y), r in zip(centres, radii))
        scenario = Scenario(
            name=name, source=f"<{name}>", arena_size=arena, start=start, goal=goal, obstacles=obstacles
        )
        try:
            exact_shortest_path(problem_for(scenario, robot))
        except (ScenarioError, NoPathError):
            continue
        return scenario


def _random_pose(rng: np.random.Generator, robot: RobotParams, arena: tuple[float, float]) -> Pose:
    margin = robot.circumscribed_radius + 0.05
    x, y = rng.uniform([margin, margin], [arena[0] - margin, arena[1] - margin])
    return Pose(x=float(x), y=float(y), theta=float(rng.uniform(-math.pi, math.pi)))


def benchmark_scenarios(robot: RobotParams, seed: int = 2026, count: int = 18) -> list[Scenario]:
    """The fixed sparse set: obstacle counts cycling through 4..16 in steps of 2-3."""
    rng = np.random.default_rng(seed)
    counts = np.linspace(4, 16, count).round().astype(int)
    return [random_scenario(rng, int(n), robot, f"random_{i:02d}_{n}obs") for i, n in enumerate(counts)]


def dense_scenarios(robot: RobotParams, seed: int = 2027, count: int = 12) -> list[Scenario]:
    """The fixed dense set: 6 x 4.5 m worlds of 20..45 obstacles."""
    rng = np.random.default_rng(seed)
    counts = np.linspace(20, 45, count).round().astype(int)
    return [random_scenario(rng, int(n), robot, f"dense_{i:02d}_{n}obs", DENSE) for i, n in enumerate(counts)]


def hall_scenarios(robot: RobotParams, seed: int = 2028, count: int = 3, n_obstacles: int = 200) -> list[Scenario]:
    """The fixed halls: 20 x 15 m, 200 obstacles, start and goal at least 14 m apart."""
    rng = np.random.default_rng(seed)
    return [random_scenario(rng, n_obstacles, robot, f"hall_{i:02d}_{n_obstacles}obs", HALL) for i in range(count)]


# The growth table's worlds keep the halls' density: this much floor (m^2) per obstacle, in a 4 x 3 arena.
AREA_PER_OBSTACLE = 1.5


def growth_scenarios(robot: RobotParams, counts=(5, 10, 20, 50, 100, 200), per_count: int = 3, seed: int = 2029):
    """Worlds of each obstacle count at the halls' density (a 3.2 x 2.4 m arena for 5, the 20 x 15 m hall for 200),
    start and goal at least 0.7 of the arena's width apart: (count, scenarios) pairs."""
    rng = np.random.default_rng(seed)
    out = []
    for n in counts:
        width = math.sqrt(AREA_PER_OBSTACLE * n * 4 / 3)
        family = Family(arena=(width, 0.75 * width), radii=HALL.radii, min_start_goal=0.7 * width)
        out.append((n, [random_scenario(rng, n, robot, f"growth_{n}obs_{i}", family) for i in range(per_count)]))
    return out
