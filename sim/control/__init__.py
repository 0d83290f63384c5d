"""The control wing: what runs on the robot's side of the loop. Wheel odometry, the pose estimators and the
camera-only velocity fit, the path's geometry, the shipped controllers (Samson's, pure pursuit), the wheels'
PI loops, and the plug-in protocols by which a user's planner or controller takes their place.
"""

from sim.control.estimator import ESTIMATORS, EstimatorConfig, FusedEstimator, ResetEstimator
from sim.control.frame_velocity import PoseTracker
from sim.control.odometry import Encoders, OdometryConfig
from sim.control.path import PathGeometry, path_errors, path_geometry
from sim.control.plugins import Controller, FrameSink, Planner, PluginError, make_controller, make_planner
from sim.control.pure_pursuit import PurePursuitController
from sim.control.samson import ControllerConfig, PathController
from sim.control.wheel_pi import WheelControlConfig, WheelSpeedPI

__all__ = [
    "Controller",
    "ControllerConfig",
    "ESTIMATORS",
    "Encoders",
    "EstimatorConfig",
    "FrameSink",
    "FusedEstimator",
    "OdometryConfig",
    "PathController",
    "PathGeometry",
    "Planner",
    "PluginError",
    "PoseTracker",
    "PurePursuitController",
    "ResetEstimator",
    "WheelControlConfig",
    "WheelSpeedPI",
    "make_controller",
    "make_planner",
    "path_errors",
    "path_geometry",
]
