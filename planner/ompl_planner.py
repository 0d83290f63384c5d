"""OMPL's geometric planners as a diffbot planner: `[planner] kind = "ompl"`, the field's planning library beside PSO.

The point robot in R^2 (the obstacles already grown by the clearance, as for every planner here), with OMPL's
path-length objective. Validity is exact: a state is valid outside every grown circle, and a motion is checked
as a whole segment against every circle (a MotionValidator of ours), not sampled at a resolution, so an OMPL
path keeps the clearance exactly as PSO's and the exact planner's do. The planner has SOLVE_SHARE of the budget
and OMPL's PathSimplifier (shortcuts, vertex reduction, smoothing; what SimpleSetup.simplifySolution does) the rest,
as OMPL's users expect; the testbed checks and densifies the result as it does any planner's.

Where the straight segment from start to goal is free it is the exact optimum, and it is the plan without asking
OMPL: there the informed samplers' ellipse has no width (SORRTstar then samples forever inside OMPL's C++, holding
the GIL, deaf to SIGINT and SIGTERM) and AORRTC returns a path of two goal states.

OMPL plans for a wall-clock budget (`time_budget_s`), so its paths are not reproducible number for number; its
random stream is seeded once per process, from the first plan's generator.
"""

import functools
import time

import numpy as np

from planner.config import PlannerConfig
from planner.problem import NoPathError, Problem

INSTALL = "pip install -e '.[ompl]'"


def _ompl():
    """OMPL's base, geometric and util modules; ImportError (saying how to install them) if the extra is missing."""
    try:
        from ompl import base, geometric, util
    except ImportError as error:
        raise ImportError(f"OMPL is not installed ({error}): {INSTALL}") from None
    util.setLogLevel(util.LOG_NONE)
    return base, geometric, util


def available() -> bool:
    """Whether the ompl extra is installed."""
    try:
        _ompl()
    except ImportError:
        return False
    return True


_seeded = False
# The share of time_budget_s the planner solves for; the simplifier has what is left of the budget after it.
SOLVE_SHARE = 0.75


class OMPLPlanner:
    """The planner `[planner.ompl] algorithm` names (RRTstar, BITstar, InformedRRTstar, PRMstar, ...), given
    `time_budget_s` of wall clock; NoPathError if it ends with no exact solution."""

    def __init__(self, config: PlannerConfig) -> None:
        self.config = config
        self._base, self._geometric, self._util = _ompl()
        if not hasattr(self._geometric, config.ompl.algorithm):
            raise ValueError(f"this OMPL has no geometric planner {config.ompl.algorithm!r}")

    def plan(self, problem: Problem, rng: np.random.Generator) -> np.ndarray:
        global _seeded
        base, geometric, util = self._base, self._geometric, self._util
        if not _seeded:  # OMPL takes one seed per process, before its first random draw
            util.RNG.setSeed(int(rng.integers(1, 2**31 - 1)))
            _seeded = True
        started = time.perf_counter()
        circles = problem.inflated
        centres, radii = circles[:, :2], circles[:, 2]
        if segment_clear(problem.start_xy, problem.goal_xy, centres, radii):
            return np.array([problem.start_xy, problem.goal_xy], dtype=float)
        space, info = _space_information(base, problem)
        definition = base.ProblemDefinition(info)
        start, goal = space.allocState(), space.allocState()
        for axis in range(2):
            start[axis], goal[axis] = float(problem.start_xy[axis]), float(problem.goal_xy[axis])
        definition.setStartAndGoalStates(start, goal)
        definition.setOptimizationObjective(base.PathLengthOptimizationObjective(info))
        planner = getattr(geometric, self.config.ompl.algorithm)(info)
        planner.setProblemDefinition(definition)
        planner.setup()
        budget = float(self.config.ompl.time_budget_s)
        planner.solve(SOLVE_SHARE * budget)
        if not definition.hasExactSolution():
            raise NoPathError(
                f"OMPL {self.config.ompl.algorithm} found no path in {budget:g} s keeping "
                f"{problem.inflation:.3f} m from the obstacles"
            )
        path = definition.getSolutionPath()
        geometric.PathSimplifier(info).simplify(path, max(budget - (time.perf_counter() - started), 0.0))
        return _from_start(_points(path), problem)


def simplified(problem: Problem, points: np.ndarray, seconds: float) -> np.ndarray:
    """A path's points (n, 2) as OMPL's PathSimplifier leaves them after at most `seconds` (and one pass at least),
    against the problem's grown circles."""
    base, geometric, _ = _ompl()
    space, info = _space_information(base, problem)
    path = geometric.PathGeometric(info)
    state = space.allocState()
    for x, y in points:
        state[0], state[1] = float(x), float(y)
        path.append(state)
    geometric.PathSimplifier(info).simplify(path, float(seconds))
    return _points(path)


def _points(path) -> np.ndarray:
    """An OMPL PathGeometric's states as points (n, 2)."""
    return np.array([[path.getState(i)[0], path.getState(i)[1]] for i in range(path.getStateCount())])


def _space_information(base, problem: Problem):
    """The plane within the problem's bounds, (space, SpaceInformation) with our exact state and segment checks."""
    circles = problem.inflated
    centres, radii = circles[:, :2], circles[:, 2]
    space = base.RealVectorStateSpace(2)
    bounds = base.RealVectorBounds(2)
    for axis in range(2):
        bounds.setLow(axis, float(problem.bounds[axis]))
        bounds.setHigh(axis, float(problem.bounds[2 + axis]))
    space.setBounds(bounds)
    info = base.SpaceInformation(space)

    def valid(state) -> bool:
        return bool(np.all(np.hypot(centres[:, 0] - state[0], centres[:, 1] - state[1]) >= radii))

    info.setStateValidityChecker(valid)
    info.setMotionValidator(_segment_validator_class(base)(info, centres, radii))
    info.setup()
    return space, info


def segment_clear(a: np.ndarray, b: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> bool:
    """Whether the segment a-b (m) keeps out of every circle (centres (n, 2), radii (n,)); touching allowed."""
    a = np.asarray(a, dtype=float)
    ab = np.asarray(b, dtype=float) - a
    t = np.clip((centres - a) @ ab / max(float(ab @ ab), 1e-18), 0.0, 1.0)
    nearest = a + t[:, None] * ab - centres
    return bool(np.all(np.hypot(nearest[:, 0], nearest[:, 1]) >= radii))


def _from_start(points: np.ndarray, problem: Problem) -> np.ndarray:
    """OMPL's path run from the start to the goal (some planners hand it back goal first); NoPathError where it does
    not join them."""
    ends = np.array([problem.start_xy, problem.goal_xy], dtype=float)
    if len(points) >= 2 and np.allclose(points[[-1, 0]], ends, atol=1e-9):
        points = points[::-1]
    if len(points) < 2 or not np.allclose(points[[0, -1]], ends, atol=1e-9):
        raise NoPathError(f"OMPL returned a path from {points[0]} to {points[-1]}, not from the start to the goal")
    return points


@functools.cache
def _segment_validator_class(base):
    """Our exact segment check as an OMPL MotionValidator: the class is made once, when OMPL is first used."""

    class SegmentValidator(base.MotionValidator):
        """A motion is valid when the whole segment keeps out of every grown circle (touching allowed)."""

        def __init__(self, info, centres: np.ndarray, radii: np.ndarray) -> None:
            super().__init__(info)
            self.centres, self.radii = centres, radii

        def checkMotion(self, s1, s2, *_) -> bool:
            return segment_clear((s1[0], s1[1]), (s2[0], s2[1]), self.centres, self.radii)

    return SegmentValidator
