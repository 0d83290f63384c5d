"""A camera's calibration as a lab keeps it: OpenCV FileStorage YAML with the intrinsics, the lens's distortion and,
when known, the camera's pose over the floor.

Keys written (and read): `image_width`, `image_height`, `camera_matrix` (3 x 3), `distortion_coefficients`
(1 x 5: k1, k2, p1, p2, k3, OpenCV's model), and, from a board on the floor, `rotation` (3 x 3, world to
camera in OpenCV's axes: x right, y down, z forward) and `camera_position` (3 x 1, m, world frame), with
`reprojection_rms_px` and `views` from the calibration itself. A matrix may also be a plain map with `rows`,
`cols` and a `data` list, the layout of ROS's camera_info files, so a real camera's file can be used as it is.
"""

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sim.camera.config import DISTORTION_LIMITS
from sim.camera.pinhole import PinholeModel
from sim.errors import BadInput

MAX_FILE_BYTES = 1 << 20
# Focal lengths (px) a camera file may give: a 180 deg fish-eye over 64 px has about 20, a telescope's far more.
FOCAL_MIN_PX, FOCAL_MAX_PX = 1.0, 1e6
POSITION_MAX_M = 1000.0  # a camera this far from the arena's corner sees nothing of it


class CalibrationError(BadInput):
    """A calibration file that cannot be read or does not describe a camera."""

    prefix = "bad calibration file: "


@dataclass(frozen=True)
class CameraCalibration:
    """Intrinsics K (3, 3), distortion (5,), image size; the camera's pose if the floor was calibrated."""

    K: np.ndarray
    distortion: np.ndarray
    width: int
    height: int
    rotation: np.ndarray | None = None  # (3, 3) world to camera, OpenCV axes
    position: np.ndarray | None = None  # (3,) camera centre in the world (m)
    reprojection_rms_px: float | None = None
    views: int | None = None

    @property
    def has_pose(self) -> bool:
        return self.rotation is not None and self.position is not None

    def camera_model(self) -> PinholeModel:
        """The pinhole-and-lens model a decoder uses; needs the pose."""
        if not self.has_pose:
            raise CalibrationError("the calibration has no camera pose over the floor (rotation, camera_position)")
        return PinholeModel(
            K=self.K,
            rotation=self.rotation,
            position=self.position,
            width=self.width,
            height=self.height,
            distortion=self.distortion,
        )


def write_calibration(path: Path, calibration: CameraCalibration) -> None:
    """The calibration as OpenCV FileStorage YAML at path (the caller picks a temporary name and renames it)."""
    with open(path, "wb"):  # an unwritable place fails here, with the system's reason, before OpenCV logs its own
        pass
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
    if not storage.isOpened():
        raise OSError(f"cannot write {path}")
    storage.write("image_width", calibration.width)
    storage.write("image_height", calibration.height)
    storage.write("camera_matrix", np.asarray(calibration.K, dtype=np.float64))
    storage.write("distortion_coefficients", np.asarray(calibration.distortion, dtype=np.float64).reshape(1, 5))
    if calibration.has_pose:
        storage.write("rotation", np.asarray(calibration.rotation, dtype=np.float64))
        storage.write("camera_position", np.asarray(calibration.position, dtype=np.float64).reshape(3, 1))
    if calibration.reprojection_rms_px is not None:
        storage.write("reprojection_rms_px", float(calibration.reprojection_rms_px))
    if calibration.views is not None:
        storage.write("views", int(calibration.views))
    storage.release()


def read_calibration(path: Path) -> CameraCalibration:
    """A calibration file read back; CalibrationError, saying what is wrong, for anything that is not one."""
    shown = str(path)
    if not path.is_file():
        raise CalibrationError(f"{shown} is not a file")
    if path.stat().st_size > MAX_FILE_BYTES:
        raise CalibrationError(f"{shown} is larger than {MAX_FILE_BYTES} bytes")
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_FORMAT_YAML)
    except (cv2.error, SystemError):  # OpenCV's parser raises either on text that is not its YAML
        storage = None
    if storage is None or not storage.isOpened():
        raise CalibrationError(
            f"{shown} is not an OpenCV YAML file (it must start with %YAML 1.2, as diffbot calibrate and OpenCV write it, or %YAML:1.0)"
        )
    try:
        K = _shaped(_matrix(storage, "camera_matrix", shown, required=True), (3, 3), "camera_matrix", shown)
        coefficients = _matrix(storage, "distortion_coefficients", shown, required=True).ravel()
        width, height = _integer(storage, "image_width", shown), _integer(storage, "image_height", shown)
        rotation = _matrix(storage, "rotation", shown)
        position = _matrix(storage, "camera_position", shown)
        rms, views = (storage.getNode(key) for key in ("reprojection_rms_px", "views"))
        rms = None if rms.empty() else _ranged(rms.real(), 0.0, 100.0, "reprojection_rms_px", shown, "px")
        views = None if views.empty() else int(_ranged(views.real(), 0, 100_000, "views", shown, "views"))
    except (cv2.error, SystemError) as error:
        raise CalibrationError(
            f"{shown}: not readable as OpenCV YAML ({str(error).strip().splitlines()[-1]})"
        ) from None
    finally:
        storage.release()
    if coefficients.size not in (4, 5):
        raise CalibrationError(f"{shown}: distortion_coefficients must have 4 or 5 values (k1 k2 p1 p2 [k3])")
    coefficients = np.pad(coefficients, (0, 5 - coefficients.size))
    if not (np.isfinite(K).all() and np.isfinite(coefficients).all()):
        raise CalibrationError(f"{shown}: camera_matrix and distortion_coefficients must be finite")
    if K[0, 0] <= 0 or K[1, 1] <= 0 or K[0, 1] != 0 or K[1, 0] != 0 or K[2].tolist() != [0, 0, 1]:
        raise CalibrationError(f"{shown}: camera_matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
    # The ranges a real camera's file keeps: a focal length from a fish-eye's to a telescope's, the principal point
    # on the image, the lens within the scenario's own camera.distortion limits.
    for name, value, hi in (
        ("fx", K[0, 0], FOCAL_MAX_PX),
        ("fy", K[1, 1], FOCAL_MAX_PX),
        ("cx", K[0, 2], width),
        ("cy", K[1, 2], height),
    ):
        _ranged(value, FOCAL_MIN_PX if name[0] == "f" else 0.0, hi, f"camera_matrix {name}", shown, "px")
    for i, (value, limit) in enumerate(zip(coefficients, DISTORTION_LIMITS)):
        _ranged(value, -limit, limit, f"distortion_coefficients[{i}]", shown, "as camera.distortion")
    if (rotation is None) != (position is None):
        raise CalibrationError(f"{shown}: rotation and camera_position come together or not at all")
    if rotation is not None:
        rotation = _shaped(rotation, (3, 3), "rotation", shown)
        position = _shaped(position, (3,), "camera_position", shown)
        if not np.isfinite(rotation).all() or not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6):
            raise CalibrationError(f"{shown}: rotation must be a 3 x 3 rotation (world to camera)")
        for axis, value in zip("xyz", position):
            _ranged(value, -POSITION_MAX_M, POSITION_MAX_M, f"camera_position {axis}", shown, "m")
    return CameraCalibration(
        K=K,
        distortion=coefficients,
        width=width,
        height=height,
        rotation=rotation,
        position=position,
        reprojection_rms_px=rms,
        views=views,
    )


def _matrix(storage: cv2.FileStorage, key: str, shown: str, required: bool = False) -> np.ndarray | None:
    node = storage.getNode(key)
    if node.empty() or node.isNone():
        if required:
            raise CalibrationError(f"{shown}: {key} is missing")
        return None
    if node.isMap() and not node.getNode("data").empty():  # ROS camera_info layout
        data = node.getNode("data")
        values = [data.at(i).real() for i in range(data.size())]
        return np.array(values, dtype=np.float64)
    matrix = node.mat()
    if matrix is None:
        raise CalibrationError(f"{shown}: {key} is not a matrix")
    return np.asarray(matrix, dtype=np.float64)


def _integer(storage: cv2.FileStorage, key: str, shown: str) -> int:
    node = storage.getNode(key)
    if node.empty() or not node.isReal() and not node.isInt():
        raise CalibrationError(f"{shown}: {key} is missing or not a number")
    value = _ranged(node.real(), 1, 1 << 16, key, shown, "px")
    if not value.is_integer():
        raise CalibrationError(f"{shown}: {key} must be a whole number of pixels, not {value:g}")
    return int(value)


def _shaped(values: np.ndarray, shape: tuple[int, ...], key: str, shown: str) -> np.ndarray:
    """values as an array of `shape`; CalibrationError naming the key when they are not that many."""
    if values.size != math.prod(shape):
        wanted = " x ".join(map(str, shape))
        raise CalibrationError(f"{shown}: {key} must be {wanted} values, not {values.size}")
    return values.reshape(shape)


def _ranged(value: float, lo: float, hi: float, key: str, shown: str, unit: str) -> float:
    """A finite number in [lo, hi]; CalibrationError naming the key otherwise."""
    value = float(value)
    if not math.isfinite(value) or not lo <= value <= hi:
        raise CalibrationError(f"{shown}: {key} must lie in [{lo:g}, {hi:g}] ({unit}), not {value:g}")
    return value


def calibration_json(calibration: CameraCalibration, truth: PinholeModel, file: str) -> dict:
    """The contract's `diffbot calibrate` document: the calibration, MuJoCo's camera beside it, and the file."""

    def rounded(values, digits: int = 6) -> list:
        return np.round(np.asarray(values, dtype=float), digits).tolist()

    return {
        "views": calibration.views,
        "reprojection_rms_px": round(float(calibration.reprojection_rms_px), 4),
        "camera_matrix": rounded(calibration.K, 4),
        "distortion": rounded(calibration.distortion),
        "camera_position_m": rounded(calibration.position),
        "truth": {
            "camera_matrix": rounded(truth.K, 4),
            "distortion": rounded(truth.distortion),
            "camera_position_m": rounded(truth.position),
        },
        "file": file,
    }


def write_calibration_file(calibration: CameraCalibration, out: Path) -> None:
    """The YAML written whole or not at all: to a temporary name beside it, then renamed."""
    out = Path(out)
    temporary = out.with_name(f".{out.name}.partial.yaml")
    try:
        write_calibration(temporary, calibration)
        temporary.replace(out)
    finally:
        temporary.unlink(missing_ok=True)
