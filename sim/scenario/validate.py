"""Checks of a scenario that need its compiled world; `plan` and `run` both make them, so they agree on what is valid."""

import mujoco

from sim.camera.render import pinhole_model
from sim.scenario.parse import Scenario, ScenarioError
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
    if cell_px < MIN_CELL_PX:
        raise ScenarioError(
            f"{scenario.source}: camera: the tag's cells would be {cell_px:.2f} px wide over this arena; decoding "
            f"needs {MIN_CELL_PX} px: raise camera.width and camera.height, lower camera.height_m, or raise "
            f"robot.tag_size_m"
        )
