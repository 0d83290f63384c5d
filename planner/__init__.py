"""diffbot's planner: PSO for the shortest safe path among circular obstacles, and an exact reference. numpy only."""

from planner.config import PlannerConfig

__all__ = ["PlannerConfig"]
