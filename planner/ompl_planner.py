"""OMPL's geometric planners as a diffbot planner: `[planner] kind = "ompl"`, the field's planning library beside PSO.

The point robot in R^2 (the obstacles already grown by the clearance, as for every planner here), with OMPL's
path-length objective. Validity is exact: a state is valid outside every grown circle, and a motion is checked
as a whole segment against every circle (a MotionValidator of ours), not sampled at a resolution, so an OMPL
path keeps the clearance exactly as PSO's and the exact planner's do. The path OMPL returns is the plan; the
testbed checks and densifies it as it does any planner's.

OMPL plans for a wall-clock budget (`time_budget_s`), so its paths are not reproducible number for number; its
random stream is seeded once per process, from the first plan's generator.
"""

import functools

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
        validator = _segment_validator_class(base)(info, centres, radii)
        info.setMotionValidator(validator)
        info.setup()
        definition = base.ProblemDefinition(info)
        start, goal = space.allocState(), space.allocState()
        for axis in range(2):
            start[axis], goal[axis] = float(problem.start_xy[axis]), float(problem.goal_xy[axis])
        definition.setStartAndGoalStates(start, goal)
        definition.setOptimizationObjective(base.PathLengthOptimizationObjective(info))
        planner = getattr(geometric, self.config.ompl.algorithm)(info)
        planner.setProblemDefinition(definition)
        planner.setup()
        planner.solve(float(self.config.ompl.time_budget_s))
        if not definition.hasExactSolution():
            raise NoPathError(
                f"OMPL {self.config.ompl.algorithm} found no path in {self.config.ompl.time_budget_s:g} s keeping "
                f"{problem.inflation:.3f} m from the obstacles"
            )
        path = definition.getSolutionPath()
        return np.array([[path.getState(i)[0], path.getState(i)[1]] for i in range(path.getStateCount())])


@functools.cache
def _segment_validator_class(base):
    """Our exact segment check as an OMPL MotionValidator: the class is made once, when OMPL is first used."""

    class SegmentValidator(base.MotionValidator):
        """A motion is valid when the whole segment keeps out of every grown circle (touching allowed)."""

        def __init__(self, info, centres: np.ndarray, radii: np.ndarray) -> None:
            super().__init__(info)
            self.centres, self.radii = centres, radii

        def checkMotion(self, s1, s2, *_) -> bool:
            a = np.array([s1[0], s1[1]])
            ab = np.array([s2[0], s2[1]]) - a
            t = np.clip((self.centres - a) @ ab / max(float(ab @ ab), 1e-18), 0.0, 1.0)
            nearest = a + t[:, None] * ab - self.centres
            return bool(np.all(np.hypot(nearest[:, 0], nearest[:, 1]) >= self.radii))

    return SegmentValidator
