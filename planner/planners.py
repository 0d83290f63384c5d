"""The shipped planners behind one protocol: `plan(problem, rng) -> (n, 2)` path from start to goal.

Each also has `solve(problem, rng) -> Plan`, the path with how it was found (iterations, cost history,
the swarm), which the testbed records when a planner offers it.
"""

import time
from dataclasses import replace

import numpy as np

from planner.config import PlannerConfig
from planner.exact import exact_shortest_path
from planner.path import densify, pieces_polyline
from planner.problem import NoPathError, Problem
from planner.pso import pso
from planner.pso_planner import (
    Plan,
    initial_swarm,
    path_cost,
    plan_path,
    polylines,
    replan_path,
    swarm_polylines,
    worst_length,
)


class PSOPlanner:
    """The testbed's planner: niching PSO, the archive of homotopy classes, taut refinement (planner/pso_planner.py)."""

    def __init__(self, config: PlannerConfig) -> None:
        self.config = config
        self.last: tuple[np.ndarray, np.ndarray] | None = None  # the last plan's path and swarm, to warm a replan

    def solve(self, problem: Problem, rng: np.random.Generator) -> Plan:
        plan = plan_path(problem, self.config, rng)
        self.last = plan.path, plan.swarm[-1]
        return plan

    def plan(self, problem: Problem, rng: np.random.Generator) -> np.ndarray:
        return self.solve(problem, rng).path

    def replan(self, problem: Problem, rng: np.random.Generator, budget_s: float) -> Plan:
        """Plan again from a new start within budget_s, warm from the last plan (planner/pso_planner.py)."""
        plan, self.last = replan_path(problem, self.config, rng, budget_s, self.last)
        return plan


class PlainPSOPlanner:
    """Eq. 13-14 as the paper prints them: one global-best swarm over the waypoints, its best polyline as the path.

    No niching, no archive, no refinement: the method under study on its own, so [planner.pso]'s particles,
    iterations and coefficients show in the length. The swarm starts as PSOPlanner's does.
    """

    def __init__(self, config: PlannerConfig) -> None:
        self.config = config

    def solve(self, problem: Problem, rng: np.random.Generator) -> Plan:
        started = time.perf_counter()
        c = self.config
        swarm_config = replace(c.pso, topology="global")
        lower, upper = np.tile(problem.bounds[:2], c.waypoints), np.tile(problem.bounds[2:], c.waypoints)
        swarm = initial_swarm(problem, swarm_config.particles, c.waypoints, rng)
        run = pso(lambda x: path_cost(problem, x), lower, upper, swarm, swarm_config, rng)
        if run.best_cost >= worst_length(problem, c.waypoints):
            raise NoPathError(f"plain PSO's best polyline cuts the {problem.inflation:.3f} m clearance")
        path = densify(polylines(problem, run.best[None])[0], c.spacing_m)
        return Plan.of_path(
            problem,
            path,
            time.perf_counter() - started,
            iterations=swarm_config.iterations,
            evaluations=run.evaluations,
            cost_history=run.cost_history,
            swarm=swarm_polylines(problem, run),
        )

    def plan(self, problem: Problem, rng: np.random.Generator) -> np.ndarray:
        return self.solve(problem, rng).path


class ExactPlanner:
    """The tangent-graph reference (planner/exact.py) as a planner: the shortest path, up to floating point."""

    def __init__(self, config: PlannerConfig) -> None:
        self.config = config

    def solve(self, problem: Problem, rng: np.random.Generator) -> Plan:
        started = time.perf_counter()
        exact = exact_shortest_path(problem)
        path = pieces_polyline(exact.pieces, self.config.spacing_m)
        return Plan.of_path(problem, path, time.perf_counter() - started)

    def plan(self, problem: Problem, rng: np.random.Generator) -> np.ndarray:
        return self.solve(problem, rng).path


SHIPPED = {"pso": PSOPlanner, "pso_plain": PlainPSOPlanner, "exact": ExactPlanner}
