"""The simulated world, composed with MjSpec from models/scene.xml: the arena, its camera, obstacles, the robot."""

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np

from sim.camera.calibration import read_calibration
from sim.camera.config import CALIBRATION_SOURCES
from sim.camera.lens import canvas_for
from sim.camera.pinhole import CAMERA, MJ_TO_CV, fitted_camera_matrix, set_intrinsics
from sim.camera.tag import TagConfig, tag_image
from sim.world import robot as names
from sim.world.config import MotorConfig, Placement, Pose, World
from sim.world.motion import absent_z, position, present

FLOOR = "floor"
OBSTACLE_PREFIX = "obstacle_"
OBSTACLES_VISUAL = "obstacles_visual"
OBSTACLES_BODY = "obstacles"
# A contact sensor on the robot's subtree (the chassis and all under it) against the obstacles' body: its one
# value is the number of such contacts (its data "found", bit 0; no reduction; one slot).
TOUCH_SENSOR = "touching_obstacle"
# A fleet's robots: each one's sensors against the obstacles under its own prefix, and one sensor a pair of robots
# (ROBOTS_TOUCH_SENSOR + "_<i>_<j>", the robots' indices in the fleet) counting their touches of each other.
ROBOTS_TOUCH_SENSOR = "touching_robots"
# An obstacle that moves or appears late is a mocap body of its own (MOVER_PREFIX + its index), with a contact sensor
# of its own (TOUCH_SENSOR + "_" + its index).
MOVER_PREFIX = "mover_"
CONTACT_FOUND = 1
# Geom group the renderer leaves out (MjvOption shows groups 0-2): the obstacles' collision cylinders.
HIDDEN_GROUP = 3
VISUAL_SIDES = 32


def build_spec(world: World) -> mujoco.MjSpec:
    """The scene of a world: arena size, camera over it, obstacles, the robot at its start pose."""
    spec = mujoco.MjSpec.from_file(str(names.SCENE_XML))
    spec.option.timestep = world.sim.timestep
    size_x, size_y = world.arena_size
    floor = spec.geom(FLOOR)
    floor.pos = [size_x / 2, size_y / 2, 0.0]
    floor.size = [size_x / 2, size_y / 2, floor.size[2]]
    _place_camera(spec, world)
    height = world.sim.obstacle_height
    fixed = [(i, o) for i, o in enumerate(world.obstacles) if not o.dynamic]
    if fixed:
        # The obstacles' cylinders in a static body of their own, so a contact sensor counts the robot's touches
        # of any of them inside mj_step (the loop reads one number a step, not the contact list).
        obstacles = spec.worldbody.add_body(name=OBSTACLES_BODY)
        for i, obstacle in fixed:
            obstacles.add_geom(
                name=f"{OBSTACLE_PREFIX}{i}",
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=[obstacle.radius, height / 2, 0.0],
                pos=[obstacle.x, obstacle.y, height / 2],
                group=HIDDEN_GROUP,
            )
        _add_obstacles_visual(spec, [o for _, o in fixed], height)
    _add_movers(spec, world, height)
    _place(spec, "", world.start)
    _set_tag(spec, world.robot.tag, "")
    _set_motors(spec, world.motors, "")
    for other in world.others:
        _add_robot(spec, world, other)
    prefixes = ["", *(other.prefix for other in world.others)]
    for prefix in prefixes:
        if fixed:
            _touch_sensor(spec, f"{prefix}{TOUCH_SENSOR}", OBSTACLES_BODY, prefix)
        for i, obstacle in enumerate(world.obstacles):
            if obstacle.dynamic:
                _touch_sensor(spec, f"{prefix}{TOUCH_SENSOR}_{i}", f"{MOVER_PREFIX}{i}", prefix)
    for i, first in enumerate(prefixes):
        for j in range(i + 1, len(prefixes)):  # robot against robot: the other's whole subtree
            _touch_sensor(
                spec,
                f"{ROBOTS_TOUCH_SENSOR}_{i}_{j}",
                f"{prefixes[j]}{names.CHASSIS}",
                first,
                mujoco.mjtObj.mjOBJ_XBODY,
            )
    return spec


def _place(spec: mujoco.MjSpec, prefix: str, start: Pose) -> None:
    """A robot's chassis on its start pose."""
    chassis = spec.body(f"{prefix}{names.CHASSIS}")
    chassis.pos = [start.x, start.y, chassis.pos[2]]
    chassis.quat = [math.cos(start.theta / 2), 0.0, 0.0, math.sin(start.theta / 2)]


def _add_robot(spec: mujoco.MjSpec, world: World, placement: Placement) -> None:
    """One more of a fleet's robots: robot.xml's body attached under its prefix (its actuators, sensors, textures
    and materials come with it), on its start pose, wearing its own tag."""
    child = mujoco.MjSpec.from_file(str(names.ROBOT_XML))
    spec.worldbody.add_frame().attach_body(child.body(names.CHASSIS), placement.prefix, "")
    _place(spec, placement.prefix, placement.start)
    _set_tag(spec, dataclasses.replace(world.robot, tag_id=placement.tag_id).tag, placement.prefix)
    _set_motors(spec, world.motors, placement.prefix)


def build_model(world: World) -> mujoco.MjModel:
    return build_spec(world).compile()


# Where the robot is carried to be out of the camera's view (m).
OUT_OF_VIEW = Pose(x=-100.0, y=-100.0, theta=0.0)


def board_scene(world: World) -> mujoco.MjSpec:
    """The world's arena and camera as a calibration board is shown to it: no obstacles, the robot out of view."""
    return build_spec(dataclasses.replace(world, obstacles=(), start=OUT_OF_VIEW, others=()))


def _touch_sensor(
    spec: mujoco.MjSpec, name: str, body: str, prefix: str, kind: mujoco.mjtObj = mujoco.mjtObj.mjOBJ_BODY
) -> None:
    """A contact sensor counting the robot's (`prefix`'s) touches of `body`'s geoms (kind mjOBJ_XBODY: of its whole
    subtree): data "found", bit 0; no reduction; one slot."""
    spec.add_sensor(
        name=name,
        type=mujoco.mjtSensor.mjSENS_CONTACT,
        objtype=mujoco.mjtObj.mjOBJ_XBODY,
        objname=f"{prefix}{names.CHASSIS}",
        reftype=kind,
        refname=body,
        intprm=[CONTACT_FOUND, 0, 1],
    )


def _add_movers(spec: mujoco.MjSpec, world: World, height: float) -> None:
    """Each obstacle that moves or appears late: a mocap body (kinematic: the loop sets where it is, nothing pushes
    it) carrying a colliding cylinder the renderer leaves out and a drawn one that does not collide, placed where
    it is at t = 0 (or under the floor, until it appears)."""
    for i, obstacle in enumerate(world.obstacles):
        if not obstacle.dynamic:
            continue
        x, y, z = (*position(obstacle, 0.0), 0.0 if present(obstacle, 0.0) else absent_z(height))
        body = spec.worldbody.add_body(name=f"{MOVER_PREFIX}{i}", mocap=True, pos=[x, y, z])
        size = [obstacle.radius, height / 2, 0.0]
        body.add_geom(
            name=f"{OBSTACLE_PREFIX}{i}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=size,
            pos=[0, 0, height / 2],
            group=HIDDEN_GROUP,
        )
        body.add_geom(
            name=f"{OBSTACLE_PREFIX}{i}_visual",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=size,
            pos=[0, 0, height / 2],
            material="obstacle",
            contype=0,
            conaffinity=0,
            group=1,
        )


def touch_sensors(model: mujoco.MjModel, prefix: str = "") -> list[int]:
    """Addresses in sensordata of every obstacle contact sensor of the robot (`prefix`'s): the fixed obstacles' one
    and each mover's."""
    return [
        int(model.sensor_adr[s])
        for s in range(model.nsensor)
        if (model.sensor(s).name or "").startswith(f"{prefix}{TOUCH_SENSOR}")
    ]


def robots_touch_sensors(model: mujoco.MjModel) -> dict[tuple[int, int], int]:
    """A fleet's robot-against-robot contact sensors: sensordata address by the pair's indices (i, j), i < j."""
    found = {}
    for s in range(model.nsensor):
        name = model.sensor(s).name or ""
        if name.startswith(f"{ROBOTS_TOUCH_SENSOR}_"):
            i, j = name[len(ROBOTS_TOUCH_SENSOR) + 1 :].split("_")
            found[int(i), int(j)] = int(model.sensor_adr[s])
    return found


def _add_obstacles_visual(spec: mujoco.MjSpec, obstacles: list, height: float) -> None:
    """All obstacles drawn as one mesh of prisms: llvmpipe pays about 50 us per geom drawn, one draw each.

    The cylinders themselves collide but are not drawn; this mesh has no contacts and no mass.
    """
    vertices, faces = [], []
    angles = np.linspace(0.0, 2 * np.pi, VISUAL_SIDES, endpoint=False)
    ring = np.column_stack([np.cos(angles), np.sin(angles)])
    for obstacle in obstacles:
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


def _place_camera(spec: mujoco.MjSpec, world: World) -> None:
    """The overhead camera over the arena's centre, its view fitted to the arena; or, with a calibration file,
    the camera that file describes (its intrinsics and lens, and its pose when it has one)."""
    size_x, size_y = world.arena_size
    camera = spec.camera(CAMERA)
    config = world.camera
    camera.pos = [size_x / 2, size_y / 2, config.height_m]
    plate = spec.geom(names.PLATE)
    plate_height = spec.body(names.CHASSIS).pos[2] + plate.pos[2] + plate.size[2]
    K, distortion = fitted_camera_matrix(config, world.arena_size, plate_height), np.array(config.distortion)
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


def _set_tag(spec: mujoco.MjSpec, tag: TagConfig, prefix: str) -> None:
    image = tag_image(tag)
    texture = spec.texture(f"{prefix}{names.TAG_TEXTURE}")
    texture.file = ""
    texture.width, texture.height, texture.nchannel = image.shape[1], image.shape[0], 3
    texture.data = np.ascontiguousarray(image).tobytes()
    plate = spec.geom(f"{prefix}{names.PLATE}")
    plate.size = [tag.plate_side_m / 2, tag.plate_side_m / 2, plate.size[2]]


def _set_motors(spec: mujoco.MjSpec, motors: MotorConfig, prefix: str) -> None:
    for name in names.MOTORS:
        actuator = spec.actuator(f"{prefix}{name}")
        actuator.ctrlrange = [-motors.supply_voltage, motors.supply_voltage]
        if motors.model == "eq12":
            actuator.dynprm[0] = 0.0
            actuator.actdim = 0


def obstacle_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Geom ids of the world's obstacles, in its order."""
    ids = [
        g
        for g in range(model.ngeom)
        if (model.geom(g).name or "").startswith(OBSTACLE_PREFIX) and not model.geom(g).name.endswith("_visual")
    ]
    return np.array(sorted(ids, key=lambda g: int(model.geom(g).name[len(OBSTACLE_PREFIX) :])), dtype=int)
