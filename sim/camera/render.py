"""The overhead camera rendered offscreen under EGL: one GL context, frames and windows of any size, a lens's warp.

Its model is MuJoCo's camera (sim/camera/pinhole.py); a lens with distortion renders a pinhole canvas and warps it.
"""

import ctypes
import math
import os

import mujoco
import numpy as np

from sim.camera.config import CameraConfig
from sim.camera.lens import lens_warp
from sim.camera.pinhole import CAMERA, pinhole_model, set_frustum
from sim.errors import RunFailed


class RenderError(RunFailed):
    """No OpenGL context could be made for offscreen rendering."""

    prefix = "cannot render: "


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
        # Geoms (model ids) left out of the renders while set: a fleet's robots outside a window (Capture).
        self.hidden: frozenset[int] = frozenset()
        self._geoms = self.scene.geoms  # the scene's geoms, wrapped once (each access of .geoms wraps all 1000)
        self._slots: tuple[int, dict[int, int]] = (-1, {})  # (scene's ngeom, model geom id -> slot in the scene)

    def render(self, data: mujoco.MjData, width: int, height: int) -> np.ndarray:
        """The camera's view of `data` over width x height pixels (H, W, 3) uint8; the array is reused."""
        if width > self.max_size[0] or height > self.max_size[1]:
            raise ValueError(f"a {width} x {height} render exceeds the offscreen buffer's {self.max_size}")
        mujoco.mjv_updateScene(
            self.model, data, self.options, self.perturb, self.camera, mujoco.mjtCatBit.mjCAT_ALL, self.scene
        )
        if self.hidden:
            self._hide(self.hidden)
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

    def _hide(self, hidden: frozenset[int]) -> None:
        """Leave these model geoms out of the scene just updated. llvmpipe draws every geom of a scene, about 20 us
        each, wherever it lands: one the view cannot show is made a geom of no type, which mjr_render skips (a
        window of one robot among four: 0.45 ms instead of 0.8 ms)."""
        geoms, ngeom = self._geoms, self.scene.ngeom
        if self._slots[0] != ngeom:  # the scene's geoms come in the model's order: where each is, found once
            kind = mujoco.mjtObj.mjOBJ_GEOM
            self._slots = ngeom, {g.objid: k for k, g in enumerate(geoms[:ngeom]) if g.objtype == kind}
        slots, none = self._slots[1], mujoco.mjtGeom.mjGEOM_NONE
        for geom_id in hidden:
            slot = slots.get(geom_id)
            if slot is not None:
                geoms[slot].type = none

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
