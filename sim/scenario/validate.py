"""Checks of a scenario that need its compiled world or its robot; `plan` and `run` both make them, so they agree on what is valid."""

import math

import mujoco

from sim.camera.pinhole import pinhole_model
from sim.scenario.model import Scenario, ScenarioError
from sim.world.motion import position, present
from sim.world.robot import RobotParams

# Narrowest tag cell (px) the decoder is trusted with: measured to decode every pose at 1.35 px
# (1.7 mm RMS there), against 2.7 px at the default 640 x 480 over a 4 x 3 m arena.
MIN_CELL_PX = 1.4


def tag_cell_px(scenario: Scenario, model: mujoco.MjModel, robot: RobotParams) -> float:
    """Width (px) of one of the tag's cells in the overhead camera's image."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    pinhole = pinhole_model(model, data)
    return pinhole.pixels_per_m(robot.plate_height) * scenario.robot.tag.cell_m


def check_world(scenario: Scenario, model: mujoco.MjModel, robot: RobotParams) -> None:
    """Refuse a camera that would see the tag's cells narrower than MIN_CELL_PX (ScenarioError, exit 2)."""
    cell_px = tag_cell_px(scenario, model, robot)
    if cell_px <= 0:
        raise ScenarioError(
            f"{scenario.source}: camera: the camera is at or below the tag's plate ({robot.plate_height:.3f} m up): "
            "raise camera.height_m, or the camera_position of camera.calibration's file"
        )
    if cell_px < MIN_CELL_PX:
        raise ScenarioError(
            f"{scenario.source}: camera: the tag's cells would be {cell_px:.2f} px wide over this arena; decoding "
            f"needs {MIN_CELL_PX} px: raise camera.width and camera.height, lower camera.height_m, or raise "
            f"robot.tag_size_m"
        )


def check_clearance(scenario: Scenario, inflation: float, wall_margin: float) -> None:
    """Start and goal must leave the robot `wall_margin` from the walls and `inflation` from every obstacle edge."""
    size_x, size_y = scenario.arena_size
    for key, pose in (("start", scenario.start), ("goal", scenario.goal)):
        # A scenario made in code (dataclasses.replace) has not been through the file's checks: outside is outside.
        if not (0.0 <= pose.x <= size_x and 0.0 <= pose.y <= size_y):
            raise ScenarioError(
                f"{scenario.source}: {key}: ({pose.x}, {pose.y}) is outside the arena [0, {size_x}] x [0, {size_y}]"
            )
        if min(pose.x, pose.y, size_x - pose.x, size_y - pose.y) < wall_margin:
            raise ScenarioError(
                f"{scenario.source}: {key}: ({pose.x}, {pose.y}) is within the robot's radius {wall_margin:.3f} m "
                "of the arena wall"
            )
        for i, obstacle in enumerate(scenario.obstacles):
            # The start against every obstacle there at t = 0, where it is then; the goal against the fixed ones
            # (one that moves may cross it, and the robot waits for it to pass).
            if (key == "goal" and obstacle.dynamic) or not present(obstacle, 0.0):
                continue
            x, y = position(obstacle, 0.0)
            gap = math.hypot(pose.x - x, pose.y - y) - obstacle.radius
            if gap < inflation:
                when = " at t = 0" if obstacle.dynamic else ""
                raise ScenarioError(
                    f"{scenario.source}: {key}: is {gap:.3f} m from the edge of obstacles[{i}]{when}, within the "
                    f"clearance {inflation:.3f} m"
                )
