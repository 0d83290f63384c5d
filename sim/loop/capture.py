"""The camera's side of the loop: what the shutter saw and what the decoder made of it, frame by frame.

The loop hands each frame over as a FrameJob (the state's positions when the shutter closed, the robot's poses
over the exposure, the pose the estimate predicts, whether the frame is lost or recorded whole) and takes its
FrameResult when the pose is due at the estimator. The camera's state (its read noise, the decoder's tracking,
the window it last read) lives in the Capture only and frames reach it in order, so a run's numbers do not
depend on where the Capture runs (inline or in a process of its own: sim/loop/transport.py).
"""

import time
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.camera.config import CameraConfig
from sim.camera.detector import Detection, DetectorConfig, TagDetector
from sim.camera.jpeg import encode_jpeg
from sim.camera.noise import SensorNoise
from sim.camera.optics import Optics
from sim.camera.render import OverheadCamera
from sim.camera.tag import TagConfig
from sim.camera.windows import Backdrop, Window, WindowCamera, window_over, window_side
from sim.loop.decoder import DecoderCamera
from sim.world.robot import RobotParams, resolve_ids


@dataclass(frozen=True)
class FrameJob:
    """What one frame must show: the state's positions (nq,) when the shutter closed; the robot's planar poses
    (k, 3) at the instants rendered over the exposure (none: one render of `qpos`); its pose at mid-exposure for a
    frame that is only recorded (None: `qpos` as it is); the estimate's predicted pose, if any; whether the frame
    is lost before it reaches the decoder, and whether the recording wants it whole."""

    qpos: np.ndarray
    exposure_poses: np.ndarray
    still_pose: np.ndarray | None
    predicted: np.ndarray | None
    lost: bool
    record: bool
    # Without a recording to take it, a frame to record is not rendered, but its read noise is drawn in its turn,
    # so the frames after it are the same with a recording or without.
    recording: bool = True
    # In a world that moves: the mocap bodies' positions (k, 3) when the shutter closed (None: nothing moves).
    mocap: np.ndarray | None = None
    # Encode the frame recorded whole as JPEG here too (a capture in a process of its own: off the loop's thread);
    # its window is encoded wherever the recording takes JPEG.
    encode_full: bool = False


@dataclass(frozen=True)
class FrameResult:
    """What the decoder found (None: nothing); the window it read (grey) and where, when it read a window; the
    full frame (RGB, grey) when one was rendered, to search or to record; and the wall time (s) spent on each."""

    found: Detection | None
    read: np.ndarray | None
    window: Window | None
    full: tuple[np.ndarray, np.ndarray] | None
    render_s: float
    detect_s: float
    # The window, and the frame recorded whole as the recording shows it, as the recording keeps them (JPEG at
    # camera.jpeg_quality), encoded here for a recording that takes JPEG, and the wall time that took (s): in a
    # capture process of its own, off the loop's thread.
    read_jpeg: bytes | None = None
    full_jpeg: bytes | None = None
    encode_s: float = 0.0


@dataclass(frozen=True)
class CameraChain:
    """What a capture renders and decodes with: the camera, the robot's tag, the decoder's settings, and what the
    decoder believes of the camera; others: the names' prefixes of a fleet's other robots under the camera (their
    frames to record are rendered whole: the backdrop drawn once would hold the others where they stood)."""

    camera: CameraConfig
    tag: TagConfig
    detector: DetectorConfig
    decoder: DecoderCamera
    others: tuple[str, ...] = ()

    @property
    def alone(self) -> bool:
        return not self.others


class Capture:
    """One camera chain on a model and state of its own: renderers, optics, read noise and the tag decoder."""

    def __init__(
        self,
        model: mujoco.MjModel,
        chain: CameraChain,
        robot: RobotParams,
        qpos_root: int,
        camera: OverheadCamera | None = None,
    ) -> None:
        """camera: the renderer to use, shared with other captures of the same model (a fleet's lanes: one GL
        context for all, since making another current costs 0.2-0.5 ms a render under llvmpipe); None: its own."""
        self.model = model
        self.data = mujoco.MjData(model)
        mujoco.mj_forward(model, self.data)
        self.chain, self.decoder, self.root = chain, chain.decoder, qpos_root
        self.plate_height = robot.plate_height
        c = chain.camera
        self.camera = camera if camera is not None else OverheadCamera(model, self.data, c)
        self.windows: WindowCamera | None = None
        if c.aoi:
            plate_px = self.camera.truth.pixels_per_m(self.plate_height) * chain.tag.plate_side_m
            side = window_side(plate_px, chain.detector.roi_scale, chain.detector.edge_reach_px)
            self.windows = WindowCamera(self.camera, side)
        # The decoder's frame when it reads a window: zero but for the last window read into it.
        self.window_frame = np.zeros((c.height, c.width), dtype=np.uint8)
        self.last_window: Window | None = None
        self.optics = Optics(c)
        self.ideal = self.optics.ideal and c.noise_std == 0  # the recording shows the RGB render, else the grey frame
        # A fleet's other robots: where their free joints are in qpos, and their geoms, left out of a window's render
        # when they are out of its reach (they would not show in it).
        others = [resolve_ids(model, prefix) for prefix in chain.others]
        self.other_roots = np.array([ids.qpos_root for ids in others], dtype=int)
        self.other_geoms = [frozenset(ids.geoms.tolist()) for ids in others]
        self.robot_px = self.camera.truth.pixels_per_m(0.0) * robot.circumscribed_radius
        self.backdrop = Backdrop(self.camera, qpos_root, robot.circumscribed_radius, robot.plate_height)
        # The recording's static scene is drawn now: so a missing GL fails the set-up, not the first frame, and the
        # renderer's shaders are compiled here (15 ms under llvmpipe) rather than in the run.
        self.backdrop.prepare(self.data)

    def reset(self, seed: int, stream: tuple[int, ...] = ()) -> None:
        """A new run: the read noise's own stream from the seed (so it never shifts the planner's draws; a fleet's
        robot after the first draws its `stream` of it), a decoder that has seen nothing."""
        chain, c = self.chain, self.chain.camera
        self.noise = SensorNoise(c.noise_std, c.height, c.width, np.random.default_rng([seed, 1, *stream]))
        self.detector = TagDetector(self.decoder.model, chain.tag, self.plate_height, chain.detector)
        self.window_frame[:] = 0
        self.last_window = None

    def capture(self, job: FrameJob) -> FrameResult:
        """Render, degrade and decode one frame. With area-of-interest readout the decoder reads a window around
        the predicted tag, and a full frame only when it must search (no prediction, or the window missed)."""
        c = self.chain.camera
        window, found, full, read, piece = None, None, None, None, None
        render_s = detect_s = 0.0
        if not job.lost and self._reads_window(job.predicted):
            # A frame to be tracked reads only the tag's surroundings; if its edges do not hold, the same exposure is
            # read out over the decoder's window and decoded there.
            tag = self._tag_window(job.predicted) if self.detector.tracks(job.predicted) else None
            if tag is not None:
                found, read, piece, seconds = self._read(job, tag, decode=False)
                render_s, detect_s = render_s + seconds[0], detect_s + seconds[1]
            if found is None:
                window = self._window_for(job.predicted)
                found, read, piece, seconds = self._read(job, window, track=tag is None, again=tag is not None)
                render_s, detect_s = render_s + seconds[0], detect_s + seconds[1]
            else:
                window = tag
        search = found is None and not job.lost
        if search or (job.record and job.recording):
            t0 = time.perf_counter()
            # A frame only for the recording is one render at mid-exposure: the window shows the exposure's blur.
            rgb = self.rendered(job, None).copy() if search else self._still(job, window, piece)
            t1 = time.perf_counter()
            gray = self.optics.deliver(rgb, self.noise)
            full = rgb, gray
            if search:
                found = self.detector.detect(gray, job.predicted)
                window, read = None, None
            render_s += t1 - t0
            detect_s += time.perf_counter() - t1
        elif job.record:  # a frame to record with no recording to take it: its noise drawn in its turn all the same
            self.noise.draw()
        read_jpeg = full_jpeg = None
        t0 = time.perf_counter()
        if job.recording and not c.raw_images:
            if read is not None:
                read_jpeg = encode_jpeg(read, c.jpeg_quality)
            if job.encode_full and job.record and full is not None:
                # What the recording shows: the decoder's grey frame whenever the camera is not ideal.
                full_jpeg = encode_jpeg(full[0] if self.ideal else full[1], c.jpeg_quality)
        encode_s = time.perf_counter() - t0
        return FrameResult(
            found=found,
            read=read,
            window=window,
            full=full,
            render_s=render_s,
            detect_s=detect_s,
            read_jpeg=read_jpeg,
            full_jpeg=full_jpeg,
            encode_s=encode_s,
        )

    def rendered(self, job: FrameJob, window: Window | None) -> np.ndarray:
        """The frame (or window) the shutter saw: one render, or the mean over the exposure."""
        view = self.camera if window is None else self.windows.view(window)
        self.data.qpos[:] = job.qpos
        if job.mocap is not None:
            self.data.mocap_pos[:] = job.mocap
        offscreen = self.camera.offscreen
        offscreen.hidden = frozenset() if window is None else self._out_of(window, job.qpos)
        try:
            if len(job.exposure_poses):
                return self.camera.render_exposure(self.data, self.root, job.exposure_poses, view)
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_camlight(self.model, self.data)  # cameras and lights are placed here, not by kinematics
            return view.render(self.data)
        finally:
            offscreen.hidden = frozenset()

    def _out_of(self, window: Window, qpos: np.ndarray) -> frozenset[int]:
        """The geoms of the other robots too far from `window` to show in it: each whose centre projects further
        from the window than twice its circumscribed radius at the floor's scale (a robot's body is smaller, and
        nearer the floor, than that)."""
        if not len(self.other_roots):
            return frozenset()
        centres = np.column_stack([qpos[self.other_roots], qpos[self.other_roots + 1], qpos[self.other_roots + 2]])
        pixels = self.camera.truth.project(centres)
        dx = np.maximum(np.maximum(window.x0 - pixels[:, 0], pixels[:, 0] - (window.x0 + window.width)), 0.0)
        dy = np.maximum(np.maximum(window.y0 - pixels[:, 1], pixels[:, 1] - (window.y0 + window.height)), 0.0)
        far = np.flatnonzero(np.hypot(dx, dy) > 2.0 * self.robot_px)
        return frozenset().union(*(self.other_geoms[k] for k in far.tolist()))

    def close(self) -> None:
        """Free the renderer's GL context."""
        self.camera.close()

    def _reads_window(self, predicted: np.ndarray | None) -> bool:
        """Whether the decoder reads a window, not the full frame: area-of-interest readout, a prediction, and the
        tag not lost by the last frame."""
        return self.windows is not None and predicted is not None and self.detector.since_decode != 0

    def _window_for(self, predicted: np.ndarray) -> Window:
        """The decoder's window, round where its camera model puts the predicted tag."""
        centre = np.array([[predicted[0], predicted[1], self.plate_height]])
        return self.windows.around(self.decoder.model.project(centre)[0])

    def _read(
        self, job: FrameJob, window: Window, track: bool = True, decode: bool = True, again: bool = False
    ) -> tuple[Detection | None, np.ndarray, np.ndarray, tuple[float, float]]:
        """One window read out and decoded (track / decode as TagDetector.detect takes them; again: a second
        window of this frame's exposure): what was found, the grey window read, its RGB render, and the
        seconds spent rendering and decoding."""
        t0 = time.perf_counter()
        rgb = self.rendered(job, window)
        t1 = time.perf_counter()
        read = self.optics.deliver(rgb, self.noise, (window.x0, window.y0), again)
        if self.last_window is not None:
            self.last_window.crop(self.window_frame)[:] = 0
        window.crop(self.window_frame)[:] = read
        self.last_window = window
        found = self.detector.detect(self.window_frame, job.predicted, search=False, track=track, decode=decode)
        return found, read, rgb, (t1 - t0, time.perf_counter() - t1)

    def _tag_window(self, predicted: np.ndarray) -> Window | None:
        """The smallest window that tracking the tag from this prediction reads all of as the full frame would
        give it: what the tracker reads round the expected corners (TagDetector.track_reach_px), and past it the band
        at a window's border that the optics change (Optics.window_border_px), on whole blocks of the grid windows
        start on; None when the corners are out of the image."""
        c = self.chain.camera
        margin = self.detector.track_reach_px() + self.optics.window_border_px + 1
        return window_over(self.detector.expected_corners(predicted), c.width, c.height, margin, whole_blocks=True)

    def _still(self, job: FrameJob, window: Window | None, piece: np.ndarray | None) -> np.ndarray:
        """One full frame with the robot at mid-exposure, for the recording: the static scene with the robot's window
        rendered over it (sim/camera/windows.py's Backdrop). With no exposure, the decoder's window `piece` (its RGB render)
        shows the same instant: when it holds the robot's window, it is pasted instead, and nothing is rendered."""
        if job.mocap is not None or not self.chain.alone:  # things move that the backdrop drawn once does not hold
            self.data.qpos[:] = job.qpos
            if job.mocap is not None:
                self.data.mocap_pos[:] = job.mocap
            if job.still_pose is not None:
                return self.camera.render_exposure(self.data, self.root, job.still_pose[None, :], self.camera).copy()
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_camlight(self.model, self.data)
            return self.camera.render(self.data).copy()
        if window is not None and job.still_pose is None:
            robot = self.backdrop.robot_window(*job.qpos[self.root : self.root + 2])
            if robot is None or window.holds(robot):
                return self.backdrop.over(piece, window)
        self.data.qpos[:] = job.qpos
        if job.still_pose is None:
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_camlight(self.model, self.data)
        return self.backdrop.render(self.data, job.still_pose)
