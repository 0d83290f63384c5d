"""Checks of a scenario that need its compiled world or its robot; `plan` and `run` both make them, so they agree on what is valid."""

import math

import mujoco
import numpy as np

from sim.camera.optics import vignetting_gain
from sim.camera.pinhole import pinhole_model
from sim.scenario.model import Scenario, ScenarioError
from sim.world.motion import position, present
from sim.world.robot import RobotParams

# Narrowest tag cell (px) the decoder is trusted with: measured to decode every pose at 1.35 px
# (1.7 mm RMS there), against 2.7 px at the default 640 x 480 over a 4 x 3 m arena.
MIN_CELL_PX = 1.4
# The least share of its contrast the tag's finest pattern (cells alternating, 1 / (2 cell) cycles a pixel) may keep
# under the lens's Gaussian blur (camera.defocus_px, its sigma). Measured, no prediction, 40 random poses each: 0.35
# kept decodes 92-100 % of frames (defocus 1.25 px at 640 x 480, 2.5 px at 1280 x 960), 0.22 kept 57-72 %, 0.13 kept
# 0-2.5 %, 0.07 nothing; the same share gives the same reading at both sizes.
MIN_CELL_CONTRAST = 0.15
# The least share of that contrast the exposure's motion blur may keep: a box of the robot's travel over the exposure,
# whose transfer function sin(x) / x, x = pi L / (2 cell), falls faster and goes negative. Measured, no prediction, 40
# random poses driven at 0.35 m/s: 0.41 kept decoded every frame (65 ms at 640 x 480), 0.34 kept 98 % (70 ms),
# 0.19-0.21 kept none (80 ms at 640 x 480 and at 1280 x 960).
MIN_MOTION_CONTRAST = 0.3


# Together, the imperfections spend one budget. The blurs multiply (motion's share weighed so that its own limit
# counts as defocus's: MOTION_WEIGHT), and the read noise and the stream's JPEG raise the contrast the blurs must
# leave: MIN_CELL_CONTRAST x sqrt(sigma^2 + NOISE_FLOOR^2) / NOISE_FLOOR, sigma the noise (grey levels) over the
# frame's median vignetting gain. Measured (40 random poses on `open` at 640 x 480, no prediction): the defocus that
# halves the decoded share keeps 0.14 of the contrast without noise, 0.18 / 0.255 / 0.43 under read noise 8 / 16 / 32,
# which NOISE_FLOOR = 11 grey levels fits within 0.01; JPEG decodes as read noise of JPEG_NOISE x the IJG quantiser's
# scale / 100 (q 10 / 20 / 40 / 75 as noise 17 / 9 / 5 / 2); vignetting 0.3 / 0.6 / 0.9 with noise 16 as noise 16 /
# 20 / 30 (the median gain's 18 / 22 / 44: on the safe side). The case it was made for: defocus 1.66 px (alone within
# its limit) with noise 16, JPEG 20 and vignetting 0.6 decoded 0 of 40 poses; it is refused.
NOISE_FLOOR = 11.0
JPEG_NOISE = 3.5
MOTION_WEIGHT = math.log(MIN_CELL_CONTRAST) / math.log(MIN_MOTION_CONTRAST)


def jpeg_noise(quality: int) -> float:
    """The read noise (grey levels, std) a JPEG stream of this quality (1-100; 0: none) decodes as."""
    if quality == 0:
        return 0.0
    scale = 5000.0 / quality if quality < 50 else 200.0 - 2.0 * quality  # the IJG quantiser's scale (%)
    return JPEG_NOISE * scale / 100.0


def needed_contrast(noise_std: float, quality: int, vignetting: float, height: int, width: int) -> float:
    """The share of its contrast the tag's finest pattern must keep through the blurs under this noise (the frame's
    median vignetting gain darkening the signal under it)."""
    gain = float(np.median(vignetting_gain(height, width, vignetting))) if vignetting > 0 else 1.0
    sigma = math.hypot(noise_std, jpeg_noise(quality)) / gain
    return MIN_CELL_CONTRAST * math.hypot(sigma, NOISE_FLOOR) / NOISE_FLOOR


def cell_contrast(cell_px: float, defocus_px: float) -> float:
    """The share of contrast a pattern of alternating cells `cell_px` wide keeps under a Gaussian blur of
    `defocus_px` sigma: the blur's transfer function, exp(-2 (pi sigma f)^2), at f = 1 / (2 cell)."""
    return math.exp(-2.0 * (math.pi * defocus_px / (2.0 * cell_px)) ** 2)


def motion_contrast(cell_px: float, blur_px: float) -> float:
    """The share of contrast cells `cell_px` wide keep under a box blur `blur_px` long (the robot's travel over the
    exposure, in px): the box's transfer function, sin(x) / x at x = pi blur / (2 cell) (negative: reversed)."""
    x = math.pi * blur_px / (2.0 * cell_px)
    return 1.0 if x == 0 else math.sin(x) / x


def max_exposure_s(cell_px: float, speed_px_per_s: float) -> float:
    """The exposure (s) at which a tag moving `speed_px_per_s` keeps MIN_MOTION_CONTRAST (by bisection on the
    transfer function's first lobe)."""
    lo, hi = 0.0, 2.0 * cell_px  # the first zero: sin(x) / x = 0 at blur = 2 cell
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if motion_contrast(cell_px, mid) >= MIN_MOTION_CONTRAST else (lo, mid)
    return lo / speed_px_per_s if speed_px_per_s > 0 else math.inf


def max_defocus_px(cell_px: float) -> float:
    """The defocus (sigma, px) at which cells `cell_px` wide keep MIN_CELL_CONTRAST."""
    return 2.0 * cell_px / math.pi * math.sqrt(-math.log(MIN_CELL_CONTRAST) / 2.0)


def tag_cell_px(scenario: Scenario, model: mujoco.MjModel, robot: RobotParams) -> float:
    """Width (px) of one of the tag's cells in the overhead camera's image."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    pinhole = pinhole_model(model, data)
    return pinhole.pixels_per_m(robot.plate_height) * scenario.robot.tag.cell_m


def check_world(scenario: Scenario, model: mujoco.MjModel, robot: RobotParams) -> None:
    """Refuse a camera that would see the tag's cells narrower than MIN_CELL_PX, or blurred by its lens past
    MIN_CELL_CONTRAST (ScenarioError, exit 2): no decoder reads them, and the run would end "never decoded"."""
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
    defocus = scenario.camera.defocus_px
    kept = cell_contrast(cell_px, defocus)
    if kept < MIN_CELL_CONTRAST:
        raise ScenarioError(
            f"{scenario.source}: camera: a defocus of {defocus:g} px keeps {100 * kept:.0f} % of the contrast of the "
            f"tag's {cell_px:.2f} px cells; decoding needs {100 * MIN_CELL_CONTRAST:.0f} % (camera.defocus_px at most "
            f"{max_defocus_px(cell_px):.2f} here): lower camera.defocus_px, raise camera.width and camera.height, or "
            f"raise robot.tag_size_m"
        )
    # The tag's fastest travel through an exposure: driving at cruise, or its plate's corners turning in place.
    exposure, c = scenario.camera.exposure_s, scenario.controller
    speed_m_s = max(c.cruise_speed, c.turn_rate * scenario.robot.tag.plate_side_m / math.sqrt(2))
    speed_px_s = speed_m_s * cell_px / scenario.robot.tag.cell_m
    blur_px = speed_px_s * exposure
    kept = motion_contrast(cell_px, blur_px)
    if kept < MIN_MOTION_CONTRAST:
        raise ScenarioError(
            f"{scenario.source}: camera: an exposure of {exposure:g} s blurs the tag over {blur_px:.1f} px as the "
            f"robot goes {speed_m_s:.2f} m/s (controller.cruise_speed, or controller.turn_rate at the plate's "
            f"corners), keeping {100 * max(kept, 0.0):.0f} % of the contrast of its {cell_px:.2f} px cells; decoding "
            f"needs {100 * MIN_MOTION_CONTRAST:.0f} % (camera.exposure_s at most {max_exposure_s(cell_px, speed_px_s):.3f} "
            f"here): lower camera.exposure_s or the controller's speeds, or raise camera.width and camera.height"
        )
    cam = scenario.camera
    together = cell_contrast(cell_px, defocus) * motion_contrast(cell_px, blur_px) ** MOTION_WEIGHT
    needed = needed_contrast(cam.noise_std, cam.stream_jpeg_quality, cam.vignetting, cam.height, cam.width)
    if together < needed:
        raise ScenarioError(
            f"{scenario.source}: camera: together the imperfections leave the tag's {cell_px:.2f} px cells "
            f"{100 * together:.0f} % of their contrast (camera.defocus_px {defocus:g}, camera.exposure_s {exposure:g}), "
            f"and under camera.noise_std {cam.noise_std:g}, camera.stream_jpeg_quality {cam.stream_jpeg_quality} and "
            f"camera.vignetting {cam.vignetting:g} decoding needs {100 * needed:.0f} %: lower one of them, or raise "
            "camera.width and camera.height"
        )


def check_clearance(
    scenario: Scenario, inflation: float, wall_margin: float, where: str = "", check_start: bool = True
) -> None:
    """Start and goal must leave the robot `wall_margin` from the walls and `inflation` from every obstacle edge
    (where: what the keys are under, a fleet's `robots[i].`; check_start false: the goal alone, a new one)."""
    size_x, size_y = scenario.arena_size
    poses = ((f"{where}start", scenario.start), (f"{where}goal", scenario.goal))
    for key, pose in poses if check_start else poses[1:]:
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
            if (key.endswith("goal") and obstacle.dynamic) or not present(obstacle, 0.0):
                continue
            x, y = position(obstacle, 0.0)
            gap = math.hypot(pose.x - x, pose.y - y) - obstacle.radius
            if gap < inflation:
                when = " at t = 0" if obstacle.dynamic else ""
                raise ScenarioError(
                    f"{scenario.source}: {key}: is {gap:.3f} m from the edge of obstacles[{i}]{when}, within the "
                    f"clearance {inflation:.3f} m"
                )


def check_fleet(scenario: Scenario, radius: float, inflation: float) -> None:
    """A fleet's robots must stand apart at the start (their footprints, `radius` round each axle centre, may not
    overlap) and park apart at their goals (none within another's clearance: `inflation` beyond its footprint)."""
    robots = scenario.robots
    for j, b in enumerate(robots):
        for i, a in enumerate(robots[:j]):
            gap = math.hypot(a.start.x - b.start.x, a.start.y - b.start.y)
            if gap < 2 * radius:
                raise ScenarioError(
                    f"{scenario.source}: robots[{j}].start: overlaps robots[{i}] ({a.name!r}) at the start: their "
                    f"centres are {gap:.3f} m apart, the robots {2 * radius:.3f} m across"
                )
            gap = math.hypot(a.goal.x - b.goal.x, a.goal.y - b.goal.y)
            if gap < radius + inflation:
                raise ScenarioError(
                    f"{scenario.source}: robots[{j}].goal: is {gap:.3f} m from robots[{i}]'s ({a.name!r}) goal, within "
                    f"the clearance {radius + inflation:.3f} m a robot parked there keeps"
                )
