"""The camera's pinhole-and-lens model, read from the compiled model, and the MjSpec camera it is written into.

MuJoCo's camera carries the truth: its intrinsics (`sensorsize`, `focalpixel`, `principalpixel`, in pixels)
and, in its user data, the lens's distortion [k1, k2, p1, p2, k3] (sim/camera/lens.py), which MuJoCo itself does
not render: the frame is rendered as a pinhole canvas and warped (sim/camera/render.py).
"""

import math
from dataclasses import dataclass, field
from functools import cached_property

import mujoco
import numpy as np

from sim.camera.config import CameraConfig
from sim.camera.lens import to_distorted_pixels, to_ideal_pixels

# The overhead camera's name in models/scene.xml.
CAMERA = "overhead"


# MuJoCo cameras look along their -z with y up; OpenCV's look along +z with y down.
MJ_TO_CV = np.diag([1.0, -1.0, -1.0])


def camera_fovy(config: CameraConfig, arena_size: tuple[float, float], plate_height: float) -> float:
    """Vertical field of view (deg) that shows the whole arena, plus margin, at the tag's height."""
    half_y = max(arena_size[1], arena_size[0] * config.height / config.width) / 2 + config.margin_m
    return math.degrees(2 * math.atan(half_y / (config.height_m - plate_height)))


def fitted_camera_matrix(config: CameraConfig, arena_size: tuple[float, float], plate_height: float) -> np.ndarray:
    """K (3, 3) of the camera the scenario describes: square pixels, the principal point at the image centre
    ((W - 1) / 2, (H - 1) / 2 in OpenCV's pixel-centre convention), the field of view fitted to the arena."""
    focal = 0.5 * config.height / math.tan(math.radians(camera_fovy(config, arena_size, plate_height)) / 2)
    return np.array([[focal, 0.0, (config.width - 1) / 2], [0.0, focal, (config.height - 1) / 2], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class PinholeModel:
    """Intrinsics K (3, 3) in OpenCV's pixel convention, the lens's distortion (5,) and the world-to-camera pose
    (OpenCV axes). Pixels are those of the distorted image, as the camera delivers it."""

    K: np.ndarray
    rotation: np.ndarray  # (3, 3) world to camera
    position: np.ndarray  # (3,) camera centre in the world (m)
    width: int
    height: int
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (n, 3) to pixels (n, 2)."""
        cam = (points - self.position) @ self.rotation.T
        uv = cam @ self.K.T
        return self.distorted(uv[:, :2] / uv[:, 2:3])

    def ideal(self, pixels: np.ndarray) -> np.ndarray:
        """Pixels (n, 2) where an ideal pinhole with this K would have seen what the lens put at `pixels`."""
        return to_ideal_pixels(pixels, self.K, self.distortion) if self.has_lens else pixels

    def distorted(self, pixels: np.ndarray) -> np.ndarray:
        """The inverse of ideal()."""
        return to_distorted_pixels(pixels, self.K, self.distortion) if self.has_lens else pixels

    @cached_property
    def has_lens(self) -> bool:
        """Whether the lens distorts at all (the decoder asks for every frame)."""
        return bool(np.any(self.distortion))

    def pixels_per_m(self, z: float) -> float:
        """Image scale (px per m) of the horizontal plane at height z, on the optical axis of a camera looking down."""
        return float(self.K[0, 0] / (self.position[2] - z))

    def intersect_plane(self, pixels: np.ndarray, z: float) -> np.ndarray:
        """World points (n, 3) where the rays through pixels (n, 2) meet the plane at height z."""
        to_world = self._pixel_to_world
        directions = self.ideal(pixels) @ to_world[:2] + to_world[2]  # along the rays, not unit
        t = (z - self.position[2]) / directions[:, 2]
        return self.position + directions * t[:, None]

    def plane_to_ideal(self, z: float) -> np.ndarray:
        """(3, 3): the horizontal plane at height z (world x, y, 1) to ideal pinhole pixels, homogeneous."""
        r = self.rotation
        return self.K @ np.column_stack([r[:, 0], r[:, 1], r[:, 2] * z - r @ self.position])

    @cached_property
    def _pixel_to_world(self) -> np.ndarray:
        """(3, 3): a homogeneous ideal pixel (u, v, 1) times it is its ray's direction in the world."""
        return np.linalg.inv(self.K).T @ self.rotation


def set_intrinsics(
    spec_camera: mujoco.MjsCamera, K: np.ndarray, distortion: np.ndarray, width: int, height: int
) -> None:
    """Make an MjSpec camera this K over width x height pixels, carrying the lens's distortion in its user data
    (the spec needs nuser_cam >= 5)."""
    spec_camera.sensor_size = [width, height]
    spec_camera.resolution = [width, height]
    spec_camera.focal_pixel = [K[0, 0], K[1, 1]]
    spec_camera.principal_pixel = [(width - 1) / 2 - K[0, 2], (height - 1) / 2 - K[1, 2]]
    spec_camera.userdata = list(np.asarray(distortion, dtype=float))


def set_frustum(model: mujoco.MjModel, camera: int, K: np.ndarray, width: int, height: int) -> None:
    """Point a compiled camera's frustum at K over a width x height render (a canvas, or a window of the image):
    MuJoCo's intrinsics in pixel units, the principal point as an offset from the render's centre."""
    model.cam_sensorsize[camera] = width, height
    model.cam_intrinsic[camera] = K[0, 0], K[1, 1], (width - 1) / 2 - K[0, 2], (height - 1) / 2 - K[1, 2]


def pinhole_model(model: mujoco.MjModel, data: mujoco.MjData) -> PinholeModel:
    """The overhead camera's true model, all from MuJoCo: intrinsics, distortion (user data) and pose."""
    camera = model.camera(CAMERA).id
    width, height = (int(v) for v in model.cam_resolution[camera])
    (sx, sy), (fx, fy, px, py) = model.cam_sensorsize[camera], model.cam_intrinsic[camera]
    # The compiler keeps lengths: focal = focal_pixel * sensor / resolution; back to pixels.
    fx, fy, px, py = fx * width / sx, fy * height / sy, px * width / sx, py * height / sy
    K = np.array([[fx, 0.0, (width - 1) / 2 - px], [0.0, fy, (height - 1) / 2 - py], [0.0, 0.0, 1.0]])
    cam_to_world = data.cam_xmat[camera].reshape(3, 3)
    return PinholeModel(
        K=K,
        rotation=MJ_TO_CV @ cam_to_world.T,
        position=data.cam_xpos[camera].copy(),
        width=width,
        height=height,
        distortion=model.cam_user[camera, :5].copy(),
    )
