"""What the loop's decoder believes of the camera: MuJoCo's own, the board's calibration, or a calibration file."""

import dataclasses
from pathlib import Path

from sim.camera.board import calibrate_camera
from sim.camera.calibration import CameraCalibration, read_calibration
from sim.camera.pinhole import PinholeModel
from sim.world.build import OUT_OF_VIEW, board_scene
from sim.world.config import World


@dataclasses.dataclass(frozen=True)
class DecoderCamera:
    """What the decoder believes of the camera, and where that belief came from (summary.json's `calibration`)."""

    model: PinholeModel
    source: str
    reprojection_rms_px: float | None


_BOARD_CALIBRATIONS: dict[World, CameraCalibration] = {}


def decoder_camera(world: World, truth: PinholeModel) -> DecoderCamera:
    """The camera model the loop's decoder uses: MuJoCo's own ("truth"), the board's calibration of this camera
    ("board": calibrated once per camera and arena in a process, with seed 0, as a lab calibrates once), or a
    calibration file, which is then the camera's model for the render too."""
    source = world.camera.calibration
    if source == "truth":
        return DecoderCamera(truth, source, None)
    if source == "board":
        # The board's scene is the world without its obstacles and with the robot away: that is the key.
        key = dataclasses.replace(world, obstacles=(), start=OUT_OF_VIEW)
        if key not in _BOARD_CALIBRATIONS:
            _BOARD_CALIBRATIONS[key] = calibrate_camera(board_scene(world), world.camera)
        calibration = _BOARD_CALIBRATIONS[key]
        return DecoderCamera(calibration.camera_model(), source, calibration.reprojection_rms_px)
    calibration = read_calibration(Path(source))
    model = calibration.camera_model() if calibration.has_pose else truth
    return DecoderCamera(model, source, calibration.reprojection_rms_px)
