"""The world wing: the MJCF robot and the arena composed with MjSpec, the robot's physical parameters and the
paper's models of it (kinematics, motors, reduced dynamics), and the ground truth read off the simulation.
"""

from sim.world.build import board_scene, build_model, build_spec
from sim.world.config import MotorConfig, Obstacle, Pose, RobotConfig, SimConfig, World
from sim.world.kinematics import body_velocity, integrate_odometry, wheel_speeds
from sim.world.motor import MotorParams, motor_params
from sim.world.robot import RobotIds, RobotParams, resolve_ids, robot_params
from sim.world.state import true_pose, true_velocity

__all__ = [
    "MotorConfig",
    "MotorParams",
    "Obstacle",
    "Pose",
    "RobotConfig",
    "RobotIds",
    "RobotParams",
    "SimConfig",
    "World",
    "board_scene",
    "body_velocity",
    "build_model",
    "build_spec",
    "integrate_odometry",
    "motor_params",
    "resolve_ids",
    "robot_params",
    "true_pose",
    "true_velocity",
    "wheel_speeds",
]
