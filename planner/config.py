"""The planner's configuration: the swarm, the path's shape, the clearance."""

from dataclasses import dataclass, field

from planner.bounds import BoundsError, bounded, check_bounds
from planner.pso import PSOConfig

# Swarm evaluations a plan may take (particles x iterations x swarms): about 30 s of planning here.
MAX_EVALUATIONS = 2_000_000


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
    waypoints: int = bounded(4, 1, 20, "each adds two dimensions; 20 bends are more than any arena here needs")
    safety_margin_m: float = bounded(0.03, 0.0, 1.0, "beyond the robot's radius; a metre leaves no arena free")
    refine_candidates: int = bounded(16, 1, 64, "homotopy classes rebuilt; each costs a few milliseconds")
    restarts: int = bounded(2, 0, 10, "further swarms while none is feasible")
    spacing_m: float = bounded(0.02, 0.002, 0.02, "the contract's 2 cm at most; under 2 mm the path is needlessly long")

    def __post_init__(self) -> None:
        check_bounds(self)
        evaluations = self.pso.particles * (self.pso.iterations + 1) * (1 + self.restarts)
        if evaluations > MAX_EVALUATIONS:
            raise BoundsError(
                "pso",
                f"particles x iterations x swarms is {evaluations:,} evaluations, over the {MAX_EVALUATIONS:,} "
                "a plan may take (about 30 s)",
            )
