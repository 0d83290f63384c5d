"""The camera wing: the overhead camera as a sensor, on any compiled model that has it. Its configuration, its
pinhole-and-lens model, offscreen rendering, what a real channel does to a frame (optics, read noise, lost
frames), windows of the image, the AprilTag and its decoder, and calibration (the board procedure, the file).
"""

from sim.camera.board import CalibrationFailed, calibrate_camera
from sim.camera.calibration import CalibrationError, CameraCalibration, read_calibration, write_calibration
from sim.camera.config import CameraConfig
from sim.camera.detector import Detection, DetectorConfig, TagDetector
from sim.camera.noise import FrameDropout, SensorNoise
from sim.camera.optics import Optics
from sim.camera.pinhole import CAMERA, PinholeModel, pinhole_model
from sim.camera.render import OverheadCamera, RenderError
from sim.camera.tag import TagConfig, tag_image
from sim.camera.windows import Backdrop, Window, WindowCamera

__all__ = [
    "Backdrop",
    "CAMERA",
    "CalibrationError",
    "CalibrationFailed",
    "CameraCalibration",
    "CameraConfig",
    "Detection",
    "DetectorConfig",
    "FrameDropout",
    "Optics",
    "OverheadCamera",
    "PinholeModel",
    "RenderError",
    "SensorNoise",
    "TagConfig",
    "TagDetector",
    "Window",
    "WindowCamera",
    "calibrate_camera",
    "pinhole_model",
    "read_calibration",
    "tag_image",
    "write_calibration",
]
