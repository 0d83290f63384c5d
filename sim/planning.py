"""From a scenario to the planner's problem, and the plan for it."""

import mujoco
import numpy as np

from planner import PlannerConfig
from planner.problem import Problem, make_problem
from planner.pso_planner import Plan, plan_path
from sim.robot import ROBOT_XML, RobotParams, robot_params
from sim.scenario import Scenario, check_clearance
from sim.world import build_model


def scenario_robot(scenario: Scenario) -> RobotParams:
    """The robot's parameters as this scenario builds it (its tag plate sets the footprint)."""
    return robot_params(build_model(scenario))


def inflation(robot: RobotParams, config: PlannerConfig) -> float:
    """The planner's clearance: the robot's circumscribed radius plus the safety margin (m)."""
    return robot.circumscribed_radius + config.safety_margin_m


def problem_for(scenario: Scenario, robot: RobotParams) -> Problem:
    """The planning problem of a scenario; raises ScenarioError if start or goal break the clearance."""
    clearance = inflation(robot, scenario.planner)
    check_clearance(scenario, clearance, robot.circumscribed_radius)
    obstacles = np.array([[o.x, o.y, o.radius] for o in scenario.obstacles]).reshape(-1, 3)
    start, goal = scenario.start, scenario.goal
    return make_problem(
        (start.x, start.y), (goal.x, goal.y), obstacles, scenario.arena_size, clearance, robot.circumscribed_radius
    )


def plan_scenario(scenario: Scenario, seed: int, robot: RobotParams | None = None) -> Plan:
    """Plan a scenario with PSO from one seed; raises ScenarioError (bad input) or NoPathError."""
    robot = robot or scenario_robot(scenario)
    return plan_path(problem_for(scenario, robot), scenario.planner, np.random.default_rng(seed))


def default_robot() -> RobotParams:
    """The robot of models/robot.xml as it stands, without building a scenario."""
    return robot_params(mujoco.MjModel.from_xml_path(str(ROBOT_XML)))
