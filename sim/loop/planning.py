"""From a scenario to the planner's problem, and from any planner's path to a plan the loop may track.

The testbed checks every path before it is tracked, whoever planned it: finite points from the start
to the goal, inside the bounds, every segment keeping the clearance. A path that fails is refused with
InvalidPathError (exit 1), never driven into an obstacle.
"""

import time

import mujoco
import numpy as np

from planner import PlannerConfig
from planner.exact import exact_shortest_path
from planner.geometry import segment_penetration
from planner.path import densify
from planner.problem import NoPathError, Problem, make_problem
from planner.pso_planner import Plan
from sim.control.plugins import failed, make_planner, plugin_name
from sim.control.samson import ControllerConfig
from sim.errors import RunFailed
from sim.scenario.model import Scenario
from sim.scenario.validate import check_clearance
from sim.world.build import build_model
from sim.world.config import SimConfig
from sim.world.robot import ROBOT_XML, RobotParams, robot_params

# How far a path's ends may lie from start and goal, and how much it may cut bounds and clearances (m).
END_TOLERANCE_M = 1e-3
CLEARANCE_TOLERANCE_M = 1e-6


class InvalidPathError(RunFailed):
    """A planner's path that the robot must not follow; the message says where it fails."""

    prefix = "invalid path: "


def scenario_robot(scenario: Scenario) -> RobotParams:
    """The robot's parameters as this scenario builds it (its tag plate sets the footprint)."""
    return robot_params(build_model(scenario.world))


def inflation(robot: RobotParams, config: PlannerConfig) -> float:
    """The planner's clearance: the robot's circumscribed radius plus the safety margin (m)."""
    return robot.circumscribed_radius + config.safety_margin_m


def problem_for(scenario: Scenario, robot: RobotParams, fixed_only: bool = False) -> Problem:
    """The planning problem of a scenario; raises ScenarioError if start or goal break the clearance. fixed_only:
    among the obstacles that never move nor appear alone (what no waiting can open)."""
    clearance = inflation(robot, scenario.planner)
    check_clearance(scenario, clearance, robot.circumscribed_radius)
    kept = [o for o in scenario.obstacles if not (fixed_only and o.dynamic)]
    obstacles = np.array([[o.x, o.y, o.radius] for o in kept]).reshape(-1, 3)
    start, goal = scenario.start, scenario.goal
    return make_problem(
        (start.x, start.y, start.theta),
        (goal.x, goal.y, goal.theta),
        obstacles,
        scenario.arena_size,
        clearance,
        robot.circumscribed_radius,
    )


def problem_from(scenario: Scenario, robot: RobotParams, pose: np.ndarray) -> Problem:
    """The planning problem from the robot's pose (3,) as it is estimated to the scenario's goal, among its obstacles
    that are there from the start (a new goal's plan in a world where nothing moves); the start is kept inside the
    arena by the robot's radius, and not held to the clearance (the robot is where it is)."""
    margin = robot.circumscribed_radius
    start = np.array(pose, dtype=float)
    start[:2] = np.clip(start[:2], margin, np.array(scenario.arena_size) - margin)
    fixed = np.array([[o.x, o.y, o.radius] for o in scenario.obstacles if not o.dynamic]).reshape(-1, 3)
    goal = scenario.goal
    return make_problem(
        start, (goal.x, goal.y, goal.theta), fixed, scenario.arena_size, inflation(robot, scenario.planner), margin
    )


def make_plan(planner, problem: Problem, rng: np.random.Generator, spacing: float, name: str) -> Plan:
    """Ask a planner for its path and check it; a shipped planner's `solve` also gives its history.

    Raises NoPathError (the planner found none) or InvalidPathError (what it found must not be tracked)."""
    solve = getattr(planner, "solve", None)
    started = time.perf_counter()
    if callable(solve):
        plan = solve(problem, rng)
        check_path(problem, plan.path, name)
        return plan
    try:
        raw = planner.plan(problem, rng)
    except NoPathError:
        raise
    except (Exception, SystemExit) as error:  # a user's planner may raise anything, exit included
        raise failed("planner", name, error) from None
    elapsed = time.perf_counter() - started
    return Plan.of_path(problem, densify(check_path(problem, raw, name), spacing), elapsed)


def replan(planner, problem: Problem, rng: np.random.Generator, budget_s: float, spacing: float, name: str) -> Plan:
    """Plan again mid-run, checked as the first plan is: a planner with `replan(problem, rng, budget_s)` (the shipped
    PSO, warm from its last swarm) is given the budget; any other plans afresh, and its time is what it takes."""
    again = getattr(planner, "replan", None)
    if callable(again):
        started = time.perf_counter()
        try:
            plan = again(problem, rng, budget_s)
        except NoPathError:
            raise
        except (Exception, SystemExit) as error:  # a user's planner may raise anything, exit included
            raise failed("planner", name, error) from None
        path = getattr(plan, "path", plan)  # a Plan, or a bare path
        checked = check_path(problem, path, name)
        if isinstance(plan, Plan):
            return plan
        return Plan.of_path(problem, densify(checked, spacing), time.perf_counter() - started)
    return make_plan(planner, problem, rng, spacing, name)


def check_path(problem: Problem, path, name: str) -> np.ndarray:
    """The path as a float (n, 2) array if the robot may follow it; else InvalidPathError naming the first fault."""
    fail = f"planner {name!r}: its path"
    try:
        points = np.array(path, dtype=float)
    except (TypeError, ValueError) as error:
        raise InvalidPathError(f"{fail} is not an array of numbers ({error})") from None
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 2:
        raise InvalidPathError(f"{fail} must be an (n, 2) array with n >= 2, not shape {points.shape}")
    if not np.isfinite(points).all():
        raise InvalidPathError(
            f"{fail} has a point that is not finite (row {int(np.argmin(np.isfinite(points).all(1)))})"
        )
    for end, target, row in (("start", problem.start_xy, 0), ("goal", problem.goal_xy, -1)):
        gap = float(np.hypot(*(points[row] - target)))
        if gap > END_TOLERANCE_M:
            raise InvalidPathError(
                f"{fail} {'starts' if row == 0 else 'ends'} {gap:.3f} m from the {end} {tuple(target)}"
            )
    outside = np.flatnonzero(~problem.inside(points, CLEARANCE_TOLERANCE_M))
    if len(outside):
        x, y = points[outside[0]]
        raise InvalidPathError(f"{fail} leaves the arena's free region at point {outside[0]} ({x:.3f}, {y:.3f})")
    if len(problem.obstacles):
        depth = segment_penetration(points[:-1], points[1:], problem.inflated)
        if depth.max() > CLEARANCE_TOLERANCE_M:
            k, obstacle = np.unravel_index(int(np.argmax(depth)), depth.shape)
            raise InvalidPathError(
                f"{fail} cuts {depth[k, obstacle]:.3f} m into the {problem.inflation:.3f} m clearance of "
                f"obstacles[{obstacle}] on segment {k} ({points[k][0]:.3f}, {points[k][1]:.3f}) -> "
                f"({points[k + 1][0]:.3f}, {points[k + 1][1]:.3f})"
            )
    return points


def default_robot() -> RobotParams:
    """The robot of models/robot.xml as it stands, without building a scenario."""
    return robot_params(mujoco.MjModel.from_xml_path(str(ROBOT_XML)))


def plan_scenario(scenario: Scenario, seed: int, robot: RobotParams | None = None, planner=None) -> Plan:
    """Plan a scenario from one seed with its `[planner] kind` (or the planner given); checked as make_plan does."""
    robot = robot or scenario_robot(scenario)
    name = plugin_name(planner, scenario.planner.kind)
    planner = planner or make_planner(scenario.planner, scenario.base_dir)
    rng = np.random.default_rng(seed)
    return make_plan(planner, problem_for(scenario, robot), rng, scenario.planner.spacing_m, name)


def has_path(problem: Problem) -> bool:
    """Whether any path keeps the problem's clearance (the exact planner's answer)."""
    try:
        exact_shortest_path(problem)
    except NoPathError:
        return False
    return True


# However slow the controller is set to cruise, the run allows this many times the path's length at that speed.
CRUISE_TIME_FACTOR = 2.0


def run_timeout(sim: SimConfig, controller: ControllerConfig, length: float) -> float:
    """Sim seconds the run may take: the base, and per metre of path the configured share or, for a controller set
    to cruise slowly, twice the time at its cruise speed, whichever is longer."""
    per_m = max(sim.timeout_per_m_s, CRUISE_TIME_FACTOR / controller.cruise_speed)
    return sim.timeout_base_s + per_m * length
