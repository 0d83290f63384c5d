"""The simulated world of one scenario, composed with MjSpec from models/scene.xml."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import mujoco
import numpy as np

from planner.bounds import bounded, check_bounds
from sim.camera.calibration import read_calibration
from sim.camera.lens import canvas_for
from sim.camera.render import CALIBRATION_SOURCES, CAMERA, MJ_TO_CV, fitted_camera_matrix, set_intrinsics
from sim.camera.tag import TAG_IDS, TagConfig, tag_image
from sim.world import robot as names

if TYPE_CHECKING:
    from sim.scenario.parse import Scenario

FLOOR = "floor"
OBSTACLE_PREFIX = "obstacle_"
OBSTACLES_VISUAL = "obstacles_visual"
OBSTACLES_BODY = "obstacles"
# A contact sensor on the robot's subtree (the chassis and all under it) against the obstacles' body: its one
# value is the number of such contacts (its data "found", bit 0; no reduction; one slot).
TOUCH_SENSOR = "touching_obstacle"
CONTACT_FOUND = 1
# Geom group the renderer leaves out (MjvOption shows groups 0-2): the obstacles' collision cylinders.
HIDDEN_GROUP = 3
VISUAL_SIDES = 32
MAX_TIMESTEP = 0.0025


@dataclass(frozen=True, kw_only=True)
class RobotConfig:
    """The robot's tag: AprilTag 36h11 id, black-square side (m), white quiet zone (cells)."""

    tag_id: int = bounded(0, 0, TAG_IDS - 1, "AprilTag 36h11 has 587 markers")
    tag_size_m: float = bounded(0.144, 0.02, 0.5, "the black square's side; its plate must fit the robot's top")
    tag_border_cells: int = bounded(1, 1, 4, "white quiet zone; the plate grows with it")

    def __post_init__(self) -> None:
        check_bounds(self)

    @property
    def tag(self) -> TagConfig:
        return TagConfig(id=self.tag_id, size_m=self.tag_size_m, border_cells=self.tag_border_cells)


@dataclass(frozen=True, kw_only=True)
class MotorConfig:
    """`eq11` integrates the armature current (inductance on); `eq12` is the reduced model, L_a = 0."""

    model: Literal["eq11", "eq12"] = "eq11"
    supply_voltage: float = bounded(12.0, 1.0, 24.0, "V; the 12 V motor's windings take twice that at most")

    def __post_init__(self) -> None:
        check_bounds(self)


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """Physics step (s), obstacle height (m), and the run's timeout: base + per metre of path (s)."""

    # The tyres' contacts have a 5 ms time constant: steps past half of it are not resolved.
    timestep: float = bounded(0.002, 1e-4, MAX_TIMESTEP, "s; half the tyres' 5 ms contact time constant at most")
    obstacle_height: float = bounded(0.2, 0.01, 2.0, "m")
    timeout_base_s: float = bounded(15.0, 1.0, 600.0, "s of sim time before the path's share")
    timeout_per_m_s: float = bounded(6.0, 0.0, 120.0, "s of sim time per metre of path")

    def __post_init__(self) -> None:
        check_bounds(self)


def build_spec(scenario: Scenario) -> mujoco.MjSpec:
    """The scene for a scenario: arena size, camera over it, obstacles, the robot at its start pose."""
    spec = mujoco.MjSpec.from_file(str(names.SCENE_XML))
    spec.option.timestep = scenario.sim.timestep
    size_x, size_y = scenario.arena_size
    floor = spec.geom(FLOOR)
    floor.pos = [size_x / 2, size_y / 2, 0.0]
    floor.size = [size_x / 2, size_y / 2, floor.size[2]]
    _place_camera(spec, scenario)
    height = scenario.sim.obstacle_height
    if scenario.obstacles:
        # The obstacles' cylinders in a static body of their own, so a contact sensor counts the robot's touches
        # of any of them inside mj_step (the loop reads one number a step, not the contact list).
        obstacles = spec.worldbody.add_body(name=OBSTACLES_BODY)
        spec.add_sensor(
            name=TOUCH_SENSOR, type=mujoco.mjtSensor.mjSENS_CONTACT, objtype=mujoco.mjtObj.mjOBJ_XBODY,
            objname=names.CHASSIS, reftype=mujoco.mjtObj.mjOBJ_BODY, refname=OBSTACLES_BODY,
            intprm=[CONTACT_FOUND, 0, 1],
        )  # fmt: skip
        for i, obstacle in enumerate(scenario.obstacles):
            obstacles.add_geom(
                name=f"{OBSTACLE_PREFIX}{i}",
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=[obstacle.radius, height / 2, 0.0],
                pos=[obstacle.x, obstacle.y, height / 2],
                group=HIDDEN_GROUP,
            )
        _add_obstacles_visual(spec, scenario, height)
    chassis = spec.body(names.CHASSIS)
    start = scenario.start
    chassis.pos = [start.x, start.y, chassis.pos[2]]
    chassis.quat = [math.cos(start.theta / 2), 0.0, 0.0, math.sin(start.theta / 2)]
    _set_tag(spec, scenario.robot.tag)
    _set_motors(spec, scenario.motors)
    return spec


def build_model(scenario: Scenario) -> mujoco.MjModel:
    return build_spec(scenario).compile()


def _add_obstacles_visual(spec: mujoco.MjSpec, scenario: Scenario, height: float) -> None:
    """All obstacles drawn as one mesh of prisms: llvmpipe pays about 50 us per geom drawn, one draw each.

    The cylinders themselves collide but are not drawn; this mesh has no contacts and no mass.
    """
    vertices, faces = [], []
    angles = np.linspace(0.0, 2 * np.pi, VISUAL_SIDES, endpoint=False)
    ring = np.column_stack([np.cos(angles), np.sin(angles)])
    for obstacle in scenario.obstacles:
        base = len(vertices)
        rim = np.array([obstacle.x, obstacle.y]) + obstacle.radius * ring
        # Separate vertices for the sides and each cap, so caps shade flat and sides smooth.
        for z in (0.0, height):
            vertices.extend([x, y, z] for x, y in rim)
        for z in (0.0, height):
            vertices.extend([x, y, z] for x, y in rim)
        vertices.extend([[obstacle.x, obstacle.y, 0.0], [obstacle.x, obstacle.y, height]])
        n = VISUAL_SIDES
        side_low, side_high, cap_low, cap_high = base, base + n, base + 2 * n, base + 3 * n
        centre_low, centre_high = base + 4 * n, base + 4 * n + 1
        for k in range(n):
            j = (k + 1) % n
            faces += [[side_low + k, side_low + j, side_high + j], [side_low + k, side_high + j, side_high + k]]
            faces += [[centre_high, cap_high + k, cap_high + j], [centre_low, cap_low + j, cap_low + k]]
    mesh = spec.add_mesh(name=OBSTACLES_VISUAL)
    mesh.uservert = np.asarray(vertices, dtype=float).reshape(-1)
    mesh.userface = np.asarray(faces, dtype=np.int32).reshape(-1)
    spec.worldbody.add_geom(
        name=OBSTACLES_VISUAL,
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=OBSTACLES_VISUAL,
        material="obstacle",
        contype=0,
        conaffinity=0,
        group=1,
    )


def _place_camera(spec: mujoco.MjSpec, scenario: Scenario) -> None:
    """The overhead camera over the arena's centre, its view fitted to the arena; or, with a calibration file,
    the camera that file describes (its intrinsics and lens, and its pose when it has one)."""
    size_x, size_y = scenario.arena_size
    camera = spec.camera(CAMERA)
    config = scenario.camera
    camera.pos = [size_x / 2, size_y / 2, config.height_m]
    plate = spec.geom(names.PLATE)
    plate_height = spec.body(names.CHASSIS).pos[2] + plate.pos[2] + plate.size[2]
    K, distortion = fitted_camera_matrix(config, scenario.arena_size, plate_height), np.array(config.distortion)
    if config.calibration not in CALIBRATION_SOURCES:
        calibration = read_calibration(Path(config.calibration))
        K, distortion = calibration.K, calibration.distortion
        if calibration.has_pose:
            camera.pos = calibration.position
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, (calibration.rotation.T @ MJ_TO_CV).ravel())
            camera.quat = quat
    spec.nuser_cam = max(spec.nuser_cam, 5)
    set_intrinsics(camera, K, distortion, config.width, config.height)
    # The offscreen buffer is what the largest render needs: the frame, or the lens's pinhole canvas.
    canvas = canvas_for(K, distortion, config.width, config.height)
    spec.visual.global_.offwidth, spec.visual.global_.offheight = (
        max(config.width, canvas[0]),
        max(config.height, canvas[1]),
    )


def _set_tag(spec: mujoco.MjSpec, tag: TagConfig) -> None:
    image = tag_image(tag)
    texture = spec.texture(names.TAG_TEXTURE)
    texture.file = ""
    texture.width, texture.height, texture.nchannel = image.shape[1], image.shape[0], 3
    texture.data = np.ascontiguousarray(image).tobytes()
    plate = spec.geom(names.PLATE)
    plate.size = [tag.plate_side_m / 2, tag.plate_side_m / 2, plate.size[2]]


def _set_motors(spec: mujoco.MjSpec, motors: MotorConfig) -> None:
    for name in names.MOTORS:
        actuator = spec.actuator(name)
        actuator.ctrlrange = [-motors.supply_voltage, motors.supply_voltage]
        if motors.model == "eq12":
            actuator.dynprm[0] = 0.0
            actuator.actdim = 0


def obstacle_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Geom ids of the scenario's obstacles, in scenario order."""
    ids = [g for g in range(model.ngeom) if (model.geom(g).name or "").startswith(OBSTACLE_PREFIX)]
    return np.array(sorted(ids, key=lambda g: int(model.geom(g).name[len(OBSTACLE_PREFIX) :])), dtype=int)
