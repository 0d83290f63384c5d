"""The planner's configuration: the swarm, the path's shape, the clearance."""

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    """PSO planner settings; lengths in metres.

    waypoints: interior points of the polyline each particle encodes (2 x waypoints dimensions).
    safety_margin_m: clearance beyond the robot's circumscribed radius.
    refine_candidates: how many of the best homotopy classes the swarm visited are rebuilt as taut paths.
    restarts: further swarms (continuing the same random stream) while no particle has been feasible yet.
    topology, neighbours: the swarm's social network (planner/pso.py).
    spacing_m: largest distance between consecutive points of the output path (contract: 2 cm).
    """

    particles: int = 40
    iterations: int = 60
    waypoints: int = 4
    inertia: float = 0.72
    cognitive: float = 1.49
    social: float = 1.49
    velocity_limit: float = 0.2
    topology: Literal["global", "ring", "clusters"] = "clusters"
    neighbours: int = 5
    safety_margin_m: float = 0.03
    refine_candidates: int = 16
    restarts: int = 2
    spacing_m: float = 0.02
