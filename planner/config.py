"""The planner's configuration: the swarm, the path's shape, the clearance."""

from dataclasses import dataclass, field

from planner.pso import PSOConfig


def planner_swarm() -> PSOConfig:
    """The swarm the planner uses: 8 clusters of 5 that never talk, 60 iterations (see planner/pso_planner.py)."""
    return PSOConfig(particles=40, iterations=60, topology="clusters", neighbours=5)


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    """Planner settings; lengths in metres.

    kind: "pso" (the default: niching PSO, archive, taut refinement), "pso_plain" (eq. 13-14 alone, the swarm's
    best polyline), "exact" (the tangent-graph reference), or "module:attr", a user's planner.

    pso: the optimiser (eq. 13-14 coefficients, swarm size, iterations, topology); [planner.pso] in a scenario.
    waypoints: interior points of the polyline each particle encodes (2 x waypoints dimensions).
    safety_margin_m: clearance beyond the robot's circumscribed radius.
    refine_candidates: how many of the best homotopy classes the swarm visited are rebuilt as taut paths.
    restarts: further swarms (continuing the same random stream) while no particle has been feasible yet.
    spacing_m: largest distance between consecutive points of the output path (contract: 2 cm).
    """

    kind: str = "pso"
    pso: PSOConfig = field(default_factory=planner_swarm)
    waypoints: int = 4
    safety_margin_m: float = 0.03
    refine_candidates: int = 16
    restarts: int = 2
    spacing_m: float = 0.02
