"""Ground truth read from the simulation state: named queries on MjData (m, rad, s)."""

import math

import mujoco
import numpy as np

from sim.world.robot import RobotIds


def true_pose(data: mujoco.MjData, ids: RobotIds) -> np.ndarray:
    """(x, y, theta) of the axle centre; theta is the yaw of the chassis."""
    px, py, _, w, x, y, z = data.qpos[ids.qpos_root : ids.qpos_root + 7].tolist()  # floats: a tenth of the cost
    return np.array([px, py, math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))])


def true_velocity(data: mujoco.MjData, ids: RobotIds) -> np.ndarray:
    """(xdot, ydot, thetadot) of the axle centre in the world frame."""
    vx, vy, _, wx, wy, wz = data.qvel[ids.qvel_root : ids.qvel_root + 6].tolist()
    # A free joint's angular velocity is in the body frame; rotate it to the world for the yaw rate (the rotation's
    # last row; in floats, as true_pose).
    _, _, _, _, _, _, r20, r21, r22 = data.xmat[ids.chassis].tolist()
    return np.array([vx, vy, r20 * wx + r21 * wy + r22 * wz])


def sensed_wheel_speeds(data: mujoco.MjData, ids: RobotIds) -> tuple[float, float]:
    """(left, right) wheel speeds from the speed encoders (rad/s)."""
    left, right = (float(data.sensordata[adr]) for adr in ids.wheel_speeds)
    return left, right


def wheel_torques(data: mujoco.MjData, ids: RobotIds) -> tuple[float, float]:
    """(left, right) net torque from each motor on its wheel, viscous loss included (N m)."""
    left, right = (float(data.qfrc_actuator[d] + data.qfrc_passive[d]) for d in ids.wheel_dof)
    return left, right
