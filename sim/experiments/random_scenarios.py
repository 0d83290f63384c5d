"""Random scenarios for benchmarks: a 4 x 3 m arena, 4-16 circular obstacles, start and goal far apart, a path existing."""

import math

import numpy as np

from planner.exact import exact_shortest_path
from planner.problem import NoPathError
from sim.loop.planning import problem_for
from sim.scenario.model import Scenario, ScenarioError
from sim.world.config import Obstacle, Pose
from sim.world.robot import RobotParams

ARENA = (4.0, 3.0)
RADII = (0.08, 0.35)
MIN_START_GOAL = 2.0


def random_scenario(rng: np.random.Generator, n_obstacles: int, robot: RobotParams, name: str) -> Scenario:
    """Draw until the start and goal keep the clearance and the exact planner finds a path."""
    while True:
        start, goal = (_random_pose(rng, robot) for _ in range(2))
        if math.hypot(goal.x - start.x, goal.y - start.y) < MIN_START_GOAL:
            continue
        centres = rng.uniform([0.3, 0.3], [ARENA[0] - 0.3, ARENA[1] - 0.3], size=(n_obstacles, 2))
        radii = rng.uniform(*RADII, size=n_obstacles)
        obstacles = tuple(Obstacle(x=float(x), y=float(y), radius=float(r)) for (x, y), r in zip(centres, radii))
        scenario = Scenario(
            name=name, source=f"<{name}>", arena_size=ARENA, start=start, goal=goal, obstacles=obstacles
        )
        try:
            exact_shortest_path(problem_for(scenario, robot))
        except (ScenarioError, NoPathError):
            continue
        return scenario


def _random_pose(rng: np.random.Generator, robot: RobotParams) -> Pose:
    margin = robot.circumscribed_radius + 0.05
    x, y = rng.uniform([margin, margin], [ARENA[0] - margin, ARENA[1] - margin])
    return Pose(x=float(x), y=float(y), theta=float(rng.uniform(-math.pi, math.pi)))


def benchmark_scenarios(robot: RobotParams, seed: int = 2026, count: int = 18) -> list[Scenario]:
    """The fixed benchmark set: obstacle counts cycling through 4..16 in steps of 2-3."""
    rng = np.random.default_rng(seed)
    counts = np.linspace(4, 16, count).round().astype(int)
    return [random_scenario(rng, int(n), robot, f"random_{i:02d}_{n}obs") for i, n in enumerate(counts)]
