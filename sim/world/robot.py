"""The robot's MJCF: its file, the names Python uses, and the physical parameters read from it."""

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
ROBOT_XML = MODELS_DIR / "robot.xml"
SCENE_XML = MODELS_DIR / "scene.xml"

CHASSIS = "chassis"
ROOT_JOINT = "root"
PLATE = "plate"
TAG_TEXTURE = "tag"
WHEEL_JOINTS = ("wheel_left", "wheel_right")
WHEEL_GEOMS = ("wheel_left", "wheel_right")
MOTORS = ("motor_left", "motor_right")
ENCODERS = ("encoder_left", "encoder_right")
WHEEL_SPEED_SENSORS = ("wheel_speed_left", "wheel_speed_right")


@dataclass(frozen=True)
class RobotIds:
    """Ids of the robot's named elements in one compiled model, resolved once."""

    chassis: int
    plate: int
    qpos_root: int | None  # None when the chassis is fixed (a lifted robot in tests)
    qvel_root: int | None
    wheel_qpos: tuple[int, int]
    wheel_dof: tuple[int, int]
    motors: tuple[int, int]
    motor_act: tuple[int | None, int | None]  # None where the motor has no inductance state (eq. 12)
    encoders: tuple[int, int]  # sensordata addresses
    wheel_speeds: tuple[int, int]
    geoms: np.ndarray  # (n_robot_geoms,) geom ids of the robot's bodies


def resolve_ids(model: mujoco.MjModel, prefix: str = "") -> RobotIds:
    """Look up every name the Python side uses, of the robot whose names carry `prefix` (a fleet's robot after the
    first); raises KeyError on a missing one."""
    chassis = model.body(prefix + CHASSIS).id
    free = model.body_jntnum[chassis] > 0
    wheels = [model.joint(prefix + name) for name in WHEEL_JOINTS]
    motors = [model.actuator(prefix + name).id for name in MOTORS]
    in_robot = np.isin(model.geom_bodyid, _subtree(model, chassis))
    root = model.joint(prefix + ROOT_JOINT) if free else None
    return RobotIds(
        chassis=chassis,
        plate=model.geom(prefix + PLATE).id,
        qpos_root=int(root.qposadr[0]) if free else None,
        qvel_root=int(root.dofadr[0]) if free else None,
        wheel_qpos=tuple(int(w.qposadr[0]) for w in wheels),
        wheel_dof=tuple(int(w.dofadr[0]) for w in wheels),
        motors=tuple(motors),
        motor_act=tuple(int(model.actuator_actadr[i]) if model.actuator_actadr[i] >= 0 else None for i in motors),
        encoders=tuple(int(model.sensor(prefix + n).adr[0]) for n in ENCODERS),
        wheel_speeds=tuple(int(model.sensor(prefix + n).adr[0]) for n in WHEEL_SPEED_SENSORS),
        geoms=np.flatnonzero(in_robot),
    )


def _subtree(model: mujoco.MjModel, root: int) -> np.ndarray:
    ids = [root]
    for body in range(root + 1, model.nbody):
        if model.body_parentid[body] in ids:
            ids.append(body)
    return np.array(ids)


@dataclass(frozen=True, kw_only=True)
class RobotParams:
    """The symbols of the paper's models (paper-notes), in SI units, from one compiled model."""

    wheel_radius: float  # R
    half_track: float  # L, half the wheel separation
    mass: float  # m, the whole robot
    first_moment: float  # m_c d: mass times forward offset of the centre of mass from the axle
    yaw_inertia: float  # I, about the vertical axis through the axle centre
    wheel_inertia: float  # I_w, one wheel's spin inertia plus its reflected rotor inertia
    circumscribed_radius: float  # of the robot's footprint about the axle centre
    footprint: np.ndarray  # (k, 2) the convex outline of its geoms seen from above, about the axle centre, heading +x
    plate_height: float  # height of the tag's surface above the floor when standing


def robot_params(model: mujoco.MjModel) -> RobotParams:
    """Read R, L, m, m_c d, I, I_w from the compiled model, so models and physics agree."""
    ids = resolve_ids(model)
    data = mujoco.MjData(model)
    mujoco.mj_resetData(model, data)
    # Stand the robot at the origin, heading +x, wheels on the floor.
    data.qpos[ids.qpos_root : ids.qpos_root + 7] = [0, 0, 0, 1, 0, 0, 0]
    mujoco.mj_kinematics(model, data)
    wheel_body = model.geom_bodyid[model.geom(WHEEL_GEOMS[0]).id]
    wheel_radius = float(model.geom_size[model.geom(WHEEL_GEOMS[0]).id][0])
    axle = 0.5 * (data.xpos[model.body(WHEEL_JOINTS[0]).id] + data.xpos[model.body(WHEEL_JOINTS[1]).id])
    bodies = _subtree(model, ids.chassis)
    masses = model.body_mass[bodies]
    offsets = data.xipos[bodies] - axle
    yaw = 0.0
    for body, m, r in zip(bodies, masses, offsets):
        inertia_world = (
            data.ximat[body].reshape(3, 3) @ np.diag(model.body_inertia[body]) @ data.ximat[body].reshape(3, 3).T
        )
        yaw += inertia_world[2, 2] + m * (r[0] ** 2 + r[1] ** 2)
    spin_axis = data.xmat[wheel_body].reshape(3, 3)[:, 1]
    wheel_rot = data.ximat[wheel_body].reshape(3, 3)
    spin = float(spin_axis @ (wheel_rot @ np.diag(model.body_inertia[wheel_body]) @ wheel_rot.T) @ spin_axis)
    motor = ids.motors[0]
    reflected = float(model.actuator_armature[motor] * model.actuator_gear[motor, 0] ** 2)
    plate = ids.plate
    plate_top = data.geom_xpos[plate][2] + model.geom_size[plate][2]
    return RobotParams(
        wheel_radius=wheel_radius,
        half_track=float(
            0.5 * np.linalg.norm(data.xpos[model.body(WHEEL_JOINTS[0]).id] - data.xpos[model.body(WHEEL_JOINTS[1]).id])
        ),
        mass=float(masses.sum()),
        first_moment=float(masses @ offsets[:, 0]),
        yaw_inertia=float(yaw),
        wheel_inertia=spin + reflected,
        circumscribed_radius=_footprint_radius(model, data, ids.geoms, axle),
        footprint=convex_hull(_outline_points(model, data, ids.geoms, axle)),
        plate_height=float(plate_top - axle[2] + wheel_radius),
    )


def _footprint_radius(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray, axle: np.ndarray) -> float:
    """Largest horizontal distance from the axle centre to any point of the robot's geoms (m)."""
    radius = 0.0
    for g in geoms:
        centre, rot, size = data.geom_xpos[g] - axle, data.geom_xmat[g].reshape(3, 3), model.geom_size[g]
        kind = model.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_BOX:
            corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * size
            points = centre + corners @ rot.T
            radius = max(radius, float(np.hypot(points[:, 0], points[:, 1]).max()))
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            # A cylinder's farthest points lie on its two rim circles.
            axis = rot[:, 2]
            for end in (centre + axis * size[1], centre - axis * size[1]):
                angles = np.linspace(0, 2 * np.pi, 73)
                rim = end + size[0] * (np.outer(np.cos(angles), rot[:, 0]) + np.outer(np.sin(angles), rot[:, 1]))
                radius = max(radius, float(np.hypot(rim[:, 0], rim[:, 1]).max()))
        else:
            radius = max(radius, float(np.hypot(centre[0], centre[1]) + model.geom_rbound[g]))
    return radius


def _outline_points(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray, axle: np.ndarray) -> np.ndarray:
    """Points (m, 2) about the axle centre whose convex hull holds every geom of the robot seen from above: boxes'
    corners, cylinders' rims (on polygons that circumscribe them), any other geom's bounding circle."""
    points = []
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    grow = 1.0 / np.cos(np.pi / 24)  # a 24-gon's vertices outside its inscribed circle
    for g in geoms:
        centre, rot, size = data.geom_xpos[g] - axle, data.geom_xmat[g].reshape(3, 3), model.geom_size[g]
        kind = model.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_BOX:
            corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * size
            points.append((centre + corners @ rot.T)[:, :2])
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            axis = rot[:, 2]
            for end in (centre + axis * size[1], centre - axis * size[1]):
                rim = end + grow * size[0] * (np.outer(np.cos(angles), rot[:, 0]) + np.outer(np.sin(angles), rot[:, 1]))
                points.append(rim[:, :2])
        else:
            radius = grow * float(model.geom_rbound[g])
            points.append(centre[:2] + radius * np.column_stack([np.cos(angles), np.sin(angles)]))
    return np.concatenate(points)


def convex_hull(points: np.ndarray) -> np.ndarray:
    """The convex hull (k, 2) of points (m, 2), counter-clockwise (Andrew's monotone chain)."""
    ordered = sorted(set(map(tuple, np.round(points, 12).tolist())))

    def half(sequence):
        chain: list = []
        for p in sequence:
            while len(chain) >= 2:
                (ax, ay), (bx, by) = chain[-2], chain[-1]
                if (bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax) > 0:
                    break
                chain.pop()
            chain.append(p)
        return chain[:-1]

    return np.array(half(ordered) + half(ordered[::-1]))
