"""The overhead camera: offscreen rendering under EGL, and its pinhole-and-lens model read from the compiled model.

MuJoCo's camera carries the truth: its intrinsics (`sensorsize`, `focalpixel`, `principalpixel`, in pixels)
and, in its user data, the lens's distortion [k1, k2, p1, p2, k3] (sim/lens.py), which MuJoCo itself does
not render: the frame is rendered as a pinhole canvas and warped.
"""

import ctypes
import math
import os
from dataclasses import dataclass, field
from functools import cached_property

import mujoco
import numpy as np

from planner.bounds import BoundsError, bounded, check_bounds
from sim.camera.lens import lens_warp, to_distorted_pixels, to_ideal_pixels

CAMERA = "overhead"
# MuJoCo cameras look along their -z with y up; OpenCV's look along +z with y down.
MJ_TO_CV = np.diag([1.0, -1.0, -1.0])
# The distortion coefficients a lens may have: [k1, k2, p1, p2, k3], each within +-this.
DISTORTION_LIMITS = (1.0, 1.0, 0.1, 0.1, 1.0)
CALIBRATION_SOURCES = ("truth", "board")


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
    # An occlusion: from occlusion_start_s (sim time) for occlusion_s every frame is lost (someone walks under).
    occlusion_start_s: float = bounded(0.0, 0.0, 3600.0, "s of sim time")
    occlusion_s: float = bounded(0.0, 0.0, 3600.0, "s; 0: none")
    exposure_s: float = bounded(0.0, 0.0, 0.1, "s the shutter is open: renders over it blur the moving robot")
    defocus_px: float = bounded(0.0, 0.0, 5.0, "px, the sigma of the lens's blur")
    vignetting: float = bounded(0.0, 0.0, 0.9, "fraction darker at the image corners (cos^4 fall-off)")
    stream_jpeg_quality: int = bounded(0, 0, 100, "0: raw frames reach the decoder; 1-100: JPEG-compressed")
    # Area-of-interest readout: the decoder reads a window around the predicted tag (a full frame when it must
    # search), and full frames reach the recording at record_fps.
    aoi: bool = True
    record_fps: float = bounded(2.0, 0.1, 240.0, "full frames per second in the recording (at most fps)")
    # OpenCV's model [k1, k2, p1, p2, k3]; the render is warped by it (sim/lens.py).
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    # What the decoder believes of the camera: "truth" (MuJoCo's own camera), "board" (diffbot calibrate's
    # method, run on this camera), or an OpenCV YAML file, which then is the camera's model for the render too.
    calibration: str = "truth"

    def __post_init__(self) -> None:
        check_bounds(self)
        for i, (value, limit) in enumerate(zip(self.distortion, DISTORTION_LIMITS)):
            if not math.isfinite(value) or abs(value) > limit:
                raise BoundsError(f"distortion[{i}]", f"must lie in [-{limit:g}, {limit:g}], not {value!r}")
        if not self.calibration.strip():
            raise BoundsError("calibration", 'must be "truth", "board" or the path of an OpenCV YAML file')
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
        K=K, rotation=MJ_TO_CV @ cam_to_world.T, position=data.cam_xpos[camera].copy(), width=width, height=height,
        distortion=model.cam_user[camera, :5].copy(),
    )  # fmt: skip


class FrameDropout:
    """Frames lost in bursts (Gilbert's two-state channel): a burst lasts dropout_burst_frames on average, and
    the long-run share of lost frames is `dropout`. Seeded by the rng passed in."""

    def __init__(self, dropout: float, burst_frames: float, rng: np.random.Generator) -> None:
        self.rng = rng
        self.stay_lost = 1.0 - 1.0 / burst_frames
        self.start_losing = dropout / (burst_frames * (1.0 - dropout)) if dropout > 0 else 0.0
        self.lost = False

    def next_lost(self) -> bool:
        """Whether the next frame is lost to the channel."""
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
        self.last: tuple[int, int, int] | None = None  # the last frame's draw, for another window of it

    def draw(self) -> tuple[int, int, int] | None:
        """The next frame's field and offset into it (field, dy, dx); None when std is 0 (nothing is drawn). A
        frame that is not rendered still draws, so the frames after it get the noise they would have."""
        if self.std <= 0:
            return None
        k = int(self.rng.integers(self.FIELDS))
        dy, dx = (int(v) for v in self.rng.integers(0, self.PAD, 2))
        return k, dy, dx

    def apply(self, gray: np.ndarray, offset: tuple[int, int] = (0, 0), again: bool = False) -> np.ndarray:
        """The frame with noise added, clipped to 0..255; the frame itself when std is 0. A window of the frame
        (its top-left pixel at `offset`, (x, y)) gets the noise the full frame would have had there. again: the
        last frame's noise, not a new draw (another window read out of the same exposure)."""
        if self.std <= 0:
            return gray
        if not again:
            self.last = self.draw()
        k, dy, dx = self.last
        h, w = gray.shape
        dy, dx = dy + offset[1], dx + offset[0]
        noisy = gray.astype(np.int16) + self.bank[k, dy : dy + h, dx : dx + w]
        return np.clip(noisy, 0, 255).astype(np.uint8)


class Offscreen:
    """MuJoCo's offscreen framebuffer through its rendering API: one GL context, the overhead camera's view
    rendered into a viewport of any size up to the model's offscreen buffer and read back as RGB rows, top first.

    mujoco.Renderer fixes one image size per GL context; a lens's window needs a canvas of a different size in
    each part of the image (116 px across in the middle of a k1 = -0.2 lens, 206 px in its corners), so rendering
    just the canvas it needs halves its fragments there, and one context serves the full frame and the windows.
    """

    def __init__(self, model: mujoco.MjModel, camera_id: int, options: mujoco.MjvOption) -> None:
        self.model = model
        self.max_size = int(model.vis.global_.offwidth), int(model.vis.global_.offheight)
        try:
            self.gl = mujoco.GLContext(*self.max_size)
            self.gl.make_current()
            self.context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        except Exception as error:  # the GL backends raise several unrelated types
            backend = os.environ.get("MUJOCO_GL", "")
            raise RenderError(
                f"cannot make an offscreen OpenGL context (MUJOCO_GL={backend!r}; it must be set before mujoco "
                f"is first imported, and EGL needs libEGL, e.g. Debian's libegl1): {error}"
            ) from None
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.context)
        self.scene = mujoco.MjvScene(model, maxgeom=1000)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.camera.fixedcamid = camera_id
        self.options = options
        self.perturb = mujoco.MjvPerturb()
        self.buffers: dict[tuple[int, int], np.ndarray] = {}  # read-back buffers by size, reused
        self.is_current = _current_test(self.gl)

    def render(self, data: mujoco.MjData, width: int, height: int) -> np.ndarray:
        """The camera's view of `data` over width x height pixels (H, W, 3) uint8; the array is reused."""
        if width > self.max_size[0] or height > self.max_size[1]:
            raise ValueError(f"a {width} x {height} render exceeds the offscreen buffer's {self.max_size}")
        mujoco.mjv_updateScene(
            self.model, data, self.options, self.perturb, self.camera, mujoco.mjtCatBit.mjCAT_ALL, self.scene
        )
        # Other contexts (a calibration's, a user's renderer) may have been made current since.
        if self.is_current is None or not self.is_current():
            self.gl.make_current()
        viewport = mujoco.MjrRect(0, 0, width, height)
        mujoco.mjr_render(viewport, self.scene, self.context)
        rows = self.buffers.get((width, height))
        if rows is None:
            rows = self.buffers[width, height] = np.empty((height, width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rows, None, viewport, self.context)
        rows[:] = rows[::-1]  # OpenGL reads bottom row first
        return rows

    def close(self) -> None:
        if self.context is not None:
            self.gl.make_current()
            self.context.free()
            self.gl.free()
            self.context = None


def _current_test(gl: mujoco.GLContext):
    """A test of whether `gl` is this thread's current context, where the backend has a cheap one (EGL's, 0.3 us,
    against 6-20 us to make it current again, which Mesa does in full even when it is); None where it has not."""
    context = getattr(gl, "_context", None)
    if os.environ.get("MUJOCO_GL") != "egl" or not hasattr(context, "address"):
        return None
    try:  # the library mujoco's EGL backend (PyOpenGL) loaded, called directly: a third of PyOpenGL's wrapper
        current = ctypes.CDLL("libEGL.so.1").eglGetCurrentContext
    except (OSError, AttributeError):
        return None
    current.restype, current.argtypes = ctypes.c_void_p, []
    address = context.address
    return lambda: current() == address


class OverheadCamera:
    """Renders the overhead camera offscreen: no shadows, no multisampling, RGB frames (H, W, 3) uint8.

    Its model is MuJoCo's camera (pinhole_model); a lens with distortion renders a pinhole canvas and warps it.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, config: CameraConfig) -> None:
        self.config = config
        self.truth = pinhole_model(model, data)
        self.camera_id = model.camera(CAMERA).id
        self.model = model
        self.warp = None
        self.size = config.width, config.height
        if np.any(self.truth.distortion):
            self.warp = lens_warp(self.truth.K, self.truth.distortion, config.width, config.height)
            self.size = self.warp.canvas_size
        # The camera's own intrinsics, put back after each render of a canvas.
        self.intrinsics = model.cam_sensorsize[self.camera_id].copy(), model.cam_intrinsic[self.camera_id].copy()
        self.options = mujoco.MjvOption()
        # Only the world as a camera sees it: no sites, joints or contact markers.
        self.options.sitegroup[:] = 0
        self._offscreen: Offscreen | None = None

    @property
    def offscreen(self) -> Offscreen:
        """The offscreen buffer, made on first use (a camera that only models, never renders, makes none)."""
        if self._offscreen is None:
            self._offscreen = Offscreen(self.model, self.camera_id, self.options)
        return self._offscreen

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """The current frame; the returned array is reused by the next call."""
        return self.finish(self.canvas(data))

    def canvas(self, data: mujoco.MjData) -> np.ndarray:
        """The pinhole render before the lens: the frame itself without distortion, else the lens's canvas."""
        if self.warp is None:
            return self.offscreen.render(data, *self.size)
        return self.render_framed(data, self.warp.canvas_K, *self.size)

    def finish(self, canvas: np.ndarray) -> np.ndarray:
        """The lens's warp of a canvas into the frame (nothing without distortion)."""
        return canvas if self.warp is None else self.warp.apply(canvas)

    def render_framed(self, data: mujoco.MjData, K: np.ndarray, width: int, height: int) -> np.ndarray:
        """A render through this camera with its frustum set to K over width x height (a lens's canvas, or a
        window of the image), the camera's own frustum put back after."""
        set_frustum(self.model, self.camera_id, K, width, height)
        try:
            return self.offscreen.render(data, width, height)
        finally:
            self.model.cam_sensorsize[self.camera_id], self.model.cam_intrinsic[self.camera_id] = self.intrinsics

    def render_exposure(self, scratch: mujoco.MjData, root: int, poses: np.ndarray, view=None) -> np.ndarray:
        """A frame integrated over an exposure: the mean of renders of `scratch` with the robot's free joint (qpos
        from `root`) at each planar pose (k, 3), the rest of scratch's state as it is. Motion blur, from renders.
        view: what renders (default: the full frame; a window's view for area-of-interest). The pinhole canvases
        are averaged and the lens warps the mean once: its bilinear warp is linear, so the mean of warps is it."""
        view = view or self
        total = None
        for x, y, theta in poses:
            scratch.qpos[root : root + 2] = x, y
            scratch.qpos[root + 3 : root + 7] = math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2)
            mujoco.mj_kinematics(self.model, scratch)
            mujoco.mj_camlight(self.model, scratch)  # cameras and lights are placed here, not by kinematics
            canvas = view.canvas(scratch)
            if total is None:
                total = canvas.astype(np.uint16)
            else:
                total += canvas
        # The mean rounded half up, in integers: floor(total / k + 1/2).
        k = len(poses)
        return view.finish(((2 * total + k) // (2 * k)).astype(np.uint8))

    def close(self) -> None:
        if self._offscreen is not None:
            self._offscreen.close()
            self._offscreen = None
