"""The overhead camera: offscreen rendering under EGL, and its pinhole model read from the compiled model."""

import math
import os
from dataclasses import dataclass

import mujoco
import numpy as np

from planner.bounds import BoundsError, bounded, check_bounds

CAMERA = "overhead"
# MuJoCo cameras look along their -z with y up; OpenCV's look along +z with y down.
MJ_TO_CV = np.diag([1.0, -1.0, -1.0])


class RenderError(RuntimeError):
    """No OpenGL context could be made for offscreen rendering."""


@dataclass(frozen=True, kw_only=True)
class CameraConfig:
    """The overhead camera: resolution (px), frame rate (Hz), height over the floor (m), margin seen around the arena (m).

    How its frames are recorded: JPEG at jpeg_quality (1-100), or raw RGB when raw_images is true.
    noise_std: Gaussian read noise (grey levels, std) added to the grey image the decoder sees; 0: none.
    """

    width: int = bounded(640, 64, 4096, "pixels; 4096 is the largest offscreen buffer every GL driver here makes")
    height: int = bounded(480, 48, 4096, "pixels; as width")
    fps: float = bounded(30.0, 1.0, 240.0, "frames per second; each frame is rendered and decoded")
    height_m: float = bounded(3.0, 0.5, 20.0, "over the floor; the view is fitted at the tag's height")
    margin_m: float = bounded(0.1, 0.0, 5.0, "seen around the arena")
    jpeg_quality: int = bounded(90, 1, 100, "JPEG's own scale")
    raw_images: bool = False
    noise_std: float = bounded(0.0, 0.0, 64.0, "grey levels; at 64 the image is mostly noise")
    latency_s: float = bounded(0.0, 0.0, 1.0, "s from exposure to the pose reaching the estimator")
    dropout: float = bounded(0.0, 0.0, 1.0, "probability that a frame is lost", open_hi=True)
    dropout_burst_frames: float = bounded(1.0, 1.0, 1000.0, "mean length of a run of lost frames")
    exposure_s: float = bounded(0.0, 0.0, 0.1, "s the shutter is open: renders over it blur the moving robot")
    defocus_px: float = bounded(0.0, 0.0, 5.0, "px, the sigma of the lens's blur")
    vignetting: float = bounded(0.0, 0.0, 0.9, "fraction darker at the image corners (cos^4 fall-off)")
    stream_jpeg_quality: int = bounded(0, 0, 100, "0: raw frames reach the decoder; 1-100: JPEG-compressed")

    def __post_init__(self) -> None:
        check_bounds(self)
        # Lost frames come in bursts (a two-state chain); its chance of starting a burst cannot pass one.
        burst = self.dropout_burst_frames
        if self.dropout > burst / (burst + 1):
            raise BoundsError(
                "dropout",
                f"{self.dropout:g} cannot come in bursts of {burst:g} frames on average: at most {burst / (burst + 1):.3g}",
            )


def camera_fovy(config: CameraConfig, arena_size: tuple[float, float], plate_height: float) -> float:
    """Vertical field of view (deg) that shows the whole arena, plus margin, at the tag's height."""
    half_y = max(arena_size[1], arena_size[0] * config.height / config.width) / 2 + config.margin_m
    return math.degrees(2 * math.atan(half_y / (config.height_m - plate_height)))


@dataclass(frozen=True)
class PinholeModel:
    """Intrinsics K (3, 3) in OpenCV's pixel convention and the world-to-camera pose (OpenCV axes)."""

    K: np.ndarray
    rotation: np.ndarray  # (3, 3) world to camera
    position: np.ndarray  # (3,) camera centre in the world (m)
    width: int
    height: int

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (n, 3) to pixels (n, 2)."""
        cam = (points - self.position) @ self.rotation.T
        uv = cam @ self.K.T
        return uv[:, :2] / uv[:, 2:3]

    def rays(self, pixels: np.ndarray) -> np.ndarray:
        """Unit rays in the world frame (n, 3) through pixels (n, 2)."""
        homogeneous = np.column_stack([pixels, np.ones(len(pixels))])
        directions = np.linalg.solve(self.K, homogeneous.T).T @ self.rotation
        return directions / np.linalg.norm(directions, axis=1, keepdims=True)

    def intersect_plane(self, pixels: np.ndarray, z: float) -> np.ndarray:
        """World points (n, 3) where the rays through pixels (n, 2) meet the plane at height z."""
        rays = self.rays(pixels)
        t = (z - self.position[2]) / rays[:, 2]
        return self.position + rays * t[:, None]


def pinhole_model(model: mujoco.MjModel, data: mujoco.MjData, width: int, height: int) -> PinholeModel:
    """The overhead camera's model: fovy and pose from MuJoCo, principal point at ((W-1)/2, (H-1)/2)."""
    camera = model.camera(CAMERA).id
    focal = 0.5 * height / math.tan(math.radians(model.cam_fovy[camera]) / 2)
    K = np.array([[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0.0, 0.0, 1.0]])
    cam_to_world = data.cam_xmat[camera].reshape(3, 3)
    return PinholeModel(
        K=K, rotation=MJ_TO_CV @ cam_to_world.T, position=data.cam_xpos[camera].copy(), width=width, height=height
    )


class FrameDropout:
    """Frames lost in bursts (Gilbert's two-state channel): a burst lasts dropout_burst_frames on average, and
    the long-run share of lost frames is `dropout`. Seeded by the rng passed in."""

    def __init__(self, dropout: float, burst_frames: float, rng: np.random.Generator) -> None:
        self.rng = rng
        self.stay_lost = 1.0 - 1.0 / burst_frames
        self.start_losing = dropout / (burst_frames * (1.0 - dropout)) if dropout > 0 else 0.0
        self.lost = False

    def next_lost(self) -> bool:
        """Whether the next frame is lost."""
        if self.start_losing == 0.0:
            return False
        self.lost = self.rng.random() < (self.stay_lost if self.lost else self.start_losing)
        return self.lost


class SensorNoise:
    """Gaussian read noise on grey frames (H, W) uint8, drawn once into a bank of fields and cut at random offsets.

    Drawing 300 000 normals a frame costs more than rendering it; a bank of 8 fields with 32 x 32 offsets
    gives 8192 distinct fields at the cost of an add. Seeded by the rng passed in.
    """

    FIELDS, PAD = 8, 32

    def __init__(self, std: float, height: int, width: int, rng: np.random.Generator) -> None:
        self.std = std
        self.rng = rng
        self.shape = (height, width)
        if std > 0:
            bank = rng.standard_normal((self.FIELDS, height + self.PAD, width + self.PAD), dtype=np.float32) * std
            self.bank = np.round(bank).astype(np.int16)

    def apply(self, gray: np.ndarray) -> np.ndarray:
        """The frame with noise added, clipped to 0..255; the frame itself when std is 0."""
        if self.std <= 0:
            return gray
        k = int(self.rng.integers(self.FIELDS))
        dy, dx = (int(v) for v in self.rng.integers(0, self.PAD, 2))
        h, w = self.shape
        noisy = gray.astype(np.int16) + self.bank[k, dy : dy + h, dx : dx + w]
        return np.clip(noisy, 0, 255).astype(np.uint8)


class OverheadCamera:
    """Renders the overhead camera offscreen: no shadows, no multisampling, RGB frames (H, W, 3) uint8."""

    def __init__(self, model: mujoco.MjModel, config: CameraConfig) -> None:
        self.config = config
        try:
            self.renderer = mujoco.Renderer(model, height=config.height, width=config.width)
        except Exception as error:  # the GL backends raise several unrelated types
            backend = os.environ.get("MUJOCO_GL", "")
            raise RenderError(
                f"cannot make an offscreen OpenGL context (MUJOCO_GL={backend!r}; it must be set before mujoco "
                f"is first imported, and EGL needs libEGL, e.g. Debian's libegl1): {error}"
            ) from None
        self.camera_id = model.camera(CAMERA).id
        self.frame = np.empty((config.height, config.width, 3), dtype=np.uint8)
        self.options = mujoco.MjvOption()
        # Only the world as a camera sees it: no sites, joints or contact markers.
        self.options.sitegroup[:] = 0

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """The current frame; the returned array is reused by the next call."""
        self.renderer.update_scene(data, camera=self.camera_id, scene_option=self.options)
        return self.renderer.render(out=self.frame)

    def close(self) -> None:
        self.renderer.close()
