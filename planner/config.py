"""The planner's configuration: the swarm, the path's shape, the clearance."""

from dataclasses import dataclass, field
from typing import Literal

from planner.bounds import BoundsError, bounded, check_bounds
from planner.pso import PSOConfig

# Swarm evaluations a plan may take (particles x iterations x swarms): about 30 s of planning here.
MAX_EVALUATIONS = 2_000_000


def planner_swarm() -> PSOConfig:
    """The swarm the planner uses: 8 clusters of 5 that never talk, 60 iterations (see planner/pso_planner.py)."""
    return PSOConfig(particles=40, iterations=60, topology="clusters", neighbours=5)


# OMPL 2.0's geometric planners that plan a path between two states (a user's own OMPL may have more).
OMPL_ALGORITHMS = (
    "RRTstar",
    "InformedRRTstar",
    "SORRTstar",
    "BITstar",
    "AORRTC",
    "PRMstar",
    "PRM",
    "FMT",
    "BFMT",
    "RRT",
    "RRTConnect",
    "KPIECE1",
    "BKPIECE1",
    "LBKPIECE1",
)
OMPLAlgorithm = Literal[OMPL_ALGORITHMS]  # type: ignore[valid-type]


@dataclass(frozen=True, kw_only=True)
class OMPLConfig:
    """`[planner.ompl]`: which OMPL geometric planner (kind = "ompl") and the wall clock it is given (s)."""

    algorithm: OMPLAlgorithm = "BITstar"
    time_budget_s: float = bounded(1.0, 0.01, 60.0, "s of wall clock OMPL plans for")

    def __post_init__(self) -> None:
        check_bounds(self)


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    """Planner settings; lengths in metres.

    kind: "pso" (the default: niching PSO, archive, taut refinement), "pso_plain" (eq. 13-14 alone, the swarm's
    best polyline), "exact" (the tangent-graph reference), "ompl" (an OMPL planner, the `ompl` extra), or
    "module:attr", a user's planner.
    ompl: [planner.ompl], the OMPL planner and its time budget (kind = "ompl").

    pso: the optimiser (eq. 13-14 coefficients, swarm size, iterations, topology); [planner.pso] in a scenario.
    waypoints: interior points of the polyline each particle encodes (2 x waypoints dimensions).
    safety_margin_m: clearance beyond the robot's circumscribed radius.
    refine_candidates: how many of the best homotopy classes the swarm visited are rebuilt as taut paths.
    restarts: further swarms (continuing the same random stream) while no particle has been feasible yet (and the
    guide has found no way).
    guide_routes: mutually distant near-shortest routes found on a grid (planner/guide.py), pulled taut, that stand
    beside the swarm's candidates: in dense worlds they find the corridors a few-waypoint swarm cannot name.
    spacing_m: largest distance between consecutive points of the output path (contract: 2 cm).
    replan: when the loop plans again in a world that moves: "never", "periodic" (every replan_period_s),
    "on_change" (when the world as the camera knows it no longer lets the path in force be driven); None: "never"
    where nothing moves or appears, "on_change" otherwise (the scenario resolves it).
    replan_budget_s: the planner's wall-clock budget per replan; PSO returns its best valid path when it ends.
    """

    kind: str = "pso"
    pso: PSOConfig = field(default_factory=planner_swarm)
    ompl: OMPLConfig = field(default_factory=OMPLConfig)
    waypoints: int = bounded(4, 1, 20, "each adds two dimensions; 20 bends are more than any arena here needs")
    safety_margin_m: float = bounded(0.03, 0.0, 1.0, "beyond the robot's radius; a metre leaves no arena free")
    refine_candidates: int = bounded(16, 1, 64, "homotopy classes rebuilt; each costs a few milliseconds")
    restarts: int = bounded(2, 0, 10, "further swarms while none is feasible")
    guide_routes: int = bounded(4, 0, 16, "routes found on a grid beside the swarm; 0 turns the guide off")
    spacing_m: float = bounded(0.02, 0.002, 0.02, "the contract's 2 cm at most; under 2 mm the path is needlessly long")
    replan: Literal["never", "periodic", "on_change"] | None = None
    replan_period_s: float = bounded(0.5, 0.05, 60.0, "s between periodic replans; under 50 ms the planner is all")
    replan_budget_s: float = bounded(0.25, 0.005, 5.0, "s of wall clock a replan may take")

    def __post_init__(self) -> None:
        check_bounds(self)
        evaluations = self.pso.particles * (self.pso.iterations + 1) * (1 + self.restarts)
        if evaluations > MAX_EVALUATIONS:
            raise BoundsError(
                "pso",
                f"particles x iterations x swarms is {evaluations:,} evaluations, over the {MAX_EVALUATIONS:,} "
                "a plan may take (about 30 s)",
            )
