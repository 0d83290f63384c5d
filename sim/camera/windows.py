"""Area-of-interest readout, as machine-vision cameras offer it: only a window of the sensor is read.

The window is rendered by a camera whose frustum is exactly that window of the full image: the same focal
lengths, the principal point moved by the window's offset, so its pixels are the full render's pixels (the
same pixel grid; tests/test_aoi.py holds them equal). With a lens, the window of the pinhole canvas that the
lens maps into the window is rendered and warped. Windows start on multiples of ALIGN pixels, the JPEG stream's
block, so the blocks inside a window are the full frame's blocks.
"""

import math
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from sim.camera.optics import JPEG_BLOCK
from sim.camera.render import OverheadCamera

ALIGN = JPEG_BLOCK


@dataclass(frozen=True)
class Window:
    """A window of the image: its top-left pixel (x0, y0) and its size (width, height) in pixels."""

    x0: int
    y0: int
    width: int
    height: int

    def crop(self, image: np.ndarray) -> np.ndarray:
        return image[self.y0 : self.y0 + self.height, self.x0 : self.x0 + self.width]

    def holds(self, other: "Window") -> bool:
        """Whether `other` lies wholly inside this window."""
        return (
            self.x0 <= other.x0
            and other.x0 + other.width <= self.x0 + self.width
            and self.y0 <= other.y0
            and other.y0 + other.height <= self.y0 + self.height
        )


def window_side(plate_px: float, roi_scale: float, reach_px: float) -> int:
    """The window's side (px): the decoder's ROI around the tag plus the edge fit's reach and the alignment's
    play on either side, rounded up to whole blocks of 2 * ALIGN."""
    need = roi_scale * plate_px + 2 * (reach_px + 2) + ALIGN
    return int(2 * ALIGN * math.ceil(need / (2 * ALIGN)))


class WindowCamera:
    """Renders windows of `camera`'s image (RGB (side, side, 3) uint8) around given pixels."""

    def __init__(self, camera: OverheadCamera, side: int) -> None:
        self.camera = camera
        width, height = camera.config.width, camera.config.height
        self.side = min(side, width, height)

    def around(self, pixel: np.ndarray) -> Window:
        """The aligned window centred nearest `pixel` (u, v), kept inside the image."""
        width, height = self.camera.config.width, self.camera.config.height
        x0 = ALIGN * round((pixel[0] - self.side / 2) / ALIGN)
        y0 = ALIGN * round((pixel[1] - self.side / 2) / ALIGN)
        return Window(
            int(min(max(x0, 0), width - self.side)), int(min(max(y0, 0), height - self.side)), self.side, self.side
        )

    def render(self, data: mujoco.MjData, window: Window) -> np.ndarray:
        """The window as the full render would show it."""
        return self.view(window).render(data)

    def view(self, window: Window) -> "WindowView":
        """What renders the window: through the camera's frustum moved onto it (or onto the canvas it samples)."""
        camera = self.camera
        if camera.warp is None:
            K = camera.truth.K.copy()
            K[:2, 2] -= [window.x0, window.y0]
            return WindowView(camera, K, window.width, window.height)
        bx, by, side = self._canvas_box(window)
        K = camera.warp.canvas_K.copy()
        K[:2, 2] -= [bx, by]
        map_x, map_y = window.crop(camera.warp.map_x), window.crop(camera.warp.map_y)
        outside = map_x < 0
        map_x = np.where(outside, -10.0, map_x - bx).astype(np.float32)
        map_y = np.where(outside, -10.0, map_y - by).astype(np.float32)
        return WindowView(camera, K, side, side, (map_x, map_y))

    def _canvas_box(self, window: Window) -> tuple[int, int, int]:
        """(x0, y0, side) of the square of the lens's canvas that the window samples."""
        map_x, map_y = window.crop(self.camera.warp.map_x), window.crop(self.camera.warp.map_y)
        inside = map_x >= 0
        if not inside.any():
            return 0, 0, self.side
        x0, y0 = int(math.floor(map_x[inside].min())) - 1, int(math.floor(map_y[inside].min())) - 1
        side = max(math.ceil(map_x[inside].max()) - x0, math.ceil(map_y[inside].max()) - y0) + 2
        return x0, y0, int(side)


class WindowView:
    """One window's render: the pinhole canvas (the window itself without a lens) and the lens's warp of it."""

    def __init__(self, camera: OverheadCamera, K: np.ndarray, width: int, height: int, maps=None) -> None:
        self.camera, self.K, self.width, self.height, self.maps = camera, K, width, height, maps

    def canvas(self, data: mujoco.MjData) -> np.ndarray:
        return self.camera.render_framed(data, self.K, self.width, self.height)

    def finish(self, canvas: np.ndarray) -> np.ndarray:
        if self.maps is None:
            return canvas
        return cv2.remap(canvas, *self.maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def render(self, data: mujoco.MjData) -> np.ndarray:
        return self.finish(self.canvas(data))


def window_over(
    pixels: np.ndarray, width: int, height: int, margin: float, whole_blocks: bool = False
) -> Window | None:
    """The smallest window starting on the ALIGN grid that holds every pixel (n, 2) with `margin` pixels round them,
    cut to the width x height image; None when none of it is in the image. whole_blocks: its ends on the grid too
    (a JPEG stream's blocks inside it are then the full frame's). In floats: a frame's worth of numpy calls on a few
    points costs more than their sums."""
    xs, ys = pixels.T.tolist()
    x0, y0 = (
        max(ALIGN * math.floor((min(xs) - margin) / ALIGN), 0),
        max(ALIGN * math.floor((min(ys) - margin) / ALIGN), 0),
    )
    x1, y1 = math.ceil(max(xs) + margin) + 1, math.ceil(max(ys) + margin) + 1
    if whole_blocks:
        x1, y1 = ALIGN * math.ceil(x1 / ALIGN), ALIGN * math.ceil(y1 / ALIGN)
    x1, y1 = min(x1, width), min(y1, height)
    if x1 <= x0 or y1 <= y0:
        return None
    return Window(x0, y0, x1 - x0, y1 - y0)


class Backdrop:
    """Full frames for the recording at the cost of a window: the static scene (everything but the robot) rendered
    once, and each frame only the robot's window rendered over it. A window render is the full render's window
    (tests/test_aoi.py) and nothing else in the scene moves (a fixed camera, its headlight the only light, no
    shadows or reflections), so the composite is the full render (tests/test_aoi.py holds them equal).

    radius: the robot's footprint about its axle centre (m); top: its highest point over the floor (m).
    """

    MARGIN_PX = 3.0  # round the robot's projected box: the rasteriser's edge pixels and the lens's rounding

    def __init__(self, camera: OverheadCamera, root: int, radius: float, top: float) -> None:
        self.camera, self.root = camera, root
        self.windows = WindowCamera(camera, ALIGN)  # its views only: each frame's window is the robot's box
        # The robot's box at the floor and at its top: where the camera can see any of it.
        square = radius * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])
        self.box = np.vstack([np.column_stack([square, np.full(4, z)]) for z in (0.0, top)])
        self.scene: np.ndarray | None = None  # rendered by prepare(), or at the first frame

    def render(self, scratch: mujoco.MjData, pose: np.ndarray | None = None) -> np.ndarray:
        """The full frame (RGB (H, W, 3), an array of its own) of `scratch`'s state, its kinematics done; or, with a
        planar pose (3,), with the robot's free joint moved there (as OverheadCamera.render_exposure does)."""
        self.prepare(scratch)
        root = self.root
        x, y = (pose[0], pose[1]) if pose is not None else scratch.qpos[root : root + 2]
        window = self.robot_window(x, y)
        if window is None:
            return self.scene.copy()
        view = self.windows.view(window)
        if pose is None:
            piece = view.render(scratch)
        else:
            piece = self.camera.render_exposure(scratch, root, pose[None, :], view)
        return self.over(piece, window)

    def robot_window(self, x: float, y: float) -> Window | None:
        """The window that holds every pixel of the robot with its axle centre at (x, y) (m); None if it is out of
        the image."""
        c = self.camera.config
        return window_over(self.camera.truth.project(self.box + [x, y, 0.0]), c.width, c.height, self.MARGIN_PX)

    def over(self, piece: np.ndarray, window: Window) -> np.ndarray:
        """The full frame: the static scene with a render of `window` (RGB) over it. Any window that holds the
        robot's gives the full render, the robot's own or a larger one rendered for something else (a decoder's)."""
        frame = self.scene.copy()
        window.crop(frame)[:] = piece
        return frame

    def prepare(self, scratch: mujoco.MjData) -> None:
        """Render the static scene now, if it is not yet."""
        if self.scene is None:
            self.scene = self._static_scene(scratch)

    def _static_scene(self, scratch: mujoco.MjData) -> np.ndarray:
        """The full render with the robot taken far out of the camera's view (its state put back after)."""
        model, root = self.camera.model, self.root
        kept = scratch.qpos[root : root + 3].copy()
        scratch.qpos[root : root + 3] = [1e4, 1e4, -1e4]
        try:
            mujoco.mj_kinematics(model, scratch)
            mujoco.mj_camlight(model, scratch)
            return self.camera.render(scratch).copy()
        finally:
            scratch.qpos[root : root + 3] = kept
            mujoco.mj_kinematics(model, scratch)
            mujoco.mj_camlight(model, scratch)
