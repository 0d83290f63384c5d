"""The camera's side of the loop: what the shutter saw and what the decoder made of it, frame by frame.

The loop hands each frame over as a FrameJob (the state's positions when the shutter closed, the robot's poses
over the exposure, the pose the estimate predicts, whether the frame is lost or recorded whole) and takes its
FrameResult when the pose is due at the estimator. The camera's state (its read noise, the decoder's tracking,
the window it last read) lives in the Capture only and frames reach it in order, so a run's numbers do not
depend on where the Capture runs:

- inline, on the loop's thread, when a pose is due the instant it is exposed (no latency: nothing to overlap);
- in a process of its own (a Python running `sim.loop.capture.serve`) when the camera has latency: a pose that reaches the
  estimator 100 ms after its exposure has 100 ms of physics to be captured in, on the other core. A thread
  would not do: the decoder's Python and the physics' contend for the GIL, and measured slower than inline.

Sweeps and suites already run a process per core; their runs capture inline (DIFFBOT_CAPTURE=inline).
"""

import os
import pickle
import queue
import signal
import subprocess
import sys
import threading
import time
import weakref
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.camera.board import DecoderCamera
from sim.camera.detector import Detection, TagDetector
from sim.camera.optics import Optics
from sim.camera.render import OverheadCamera, SensorNoise
from sim.camera.windows import Backdrop, Window, WindowCamera, window_over, window_side
from sim.scenario.parse import Scenario
from sim.world.robot import RobotParams

# DIFFBOT_CAPTURE=inline keeps every frame on the loop's thread (set for the runs of sweeps and suites).
CAPTURE_ENV = "DIFFBOT_CAPTURE"
# The capture process: the caller's sys.path, then the serving loop.
PATH_ENV = "DIFFBOT_SYS_PATH"
SERVE = (
    f"import os, sys; sys.path[:] = os.environ[{PATH_ENV!r}].split(os.pathsep); import sim.loop.capture; sim.loop.capture.serve()"
)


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


class Capture:
    """One scenario's camera and decoder on a model and state of its own: renderers, optics, read noise and the
    tag decoder."""

    def __init__(
        self, model: mujoco.MjModel, scenario: Scenario, decoder: DecoderCamera, robot: RobotParams, qpos_root: int
    ) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        mujoco.mj_forward(model, self.data)
        self.scenario, self.decoder, self.root = scenario, decoder, qpos_root
        self.plate_height = robot.plate_height
        c = scenario.camera
        self.camera = OverheadCamera(model, self.data, c)
        self.windows: WindowCamera | None = None
        if c.aoi:
            plate_px = self.camera.truth.pixels_per_m(self.plate_height) * scenario.robot.tag.plate_side_m
            side = window_side(plate_px, scenario.detector.roi_scale, scenario.detector.edge_reach_px)
            self.windows = WindowCamera(self.camera, side)
        # The decoder's frame when it reads a window: zero but for the last window read into it.
        self.window_frame = np.zeros((c.height, c.width), dtype=np.uint8)
        self.last_window: Window | None = None
        self.optics = Optics(c)
        self.backdrop = Backdrop(self.camera, qpos_root, robot.circumscribed_radius, robot.plate_height)
        # The recording's static scene is drawn now: so a missing GL fails the set-up, not the first frame, and the
        # renderer's shaders are compiled here (15 ms under llvmpipe) rather than in the run.
        self.backdrop.prepare(self.data)

    def reset(self, seed: int) -> None:
        """A new run: the read noise's own stream from the seed (so it never shifts the planner's draws), a decoder
        that has seen nothing."""
        s, c = self.scenario, self.scenario.camera
        self.noise = SensorNoise(c.noise_std, c.height, c.width, np.random.default_rng([seed, 1]))
        self.detector = TagDetector(self.decoder.model, s.robot.tag, self.plate_height, s.detector)
        self.window_frame[:] = 0
        self.last_window = None

    def capture(self, job: FrameJob) -> FrameResult:
        """Render, degrade and decode one frame. With area-of-interest readout the decoder reads a window around
        the predicted tag, and a full frame only when it must search (no prediction, or the window missed)."""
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
        return FrameResult(found=found, read=read, window=window, full=full, render_s=render_s, detect_s=detect_s)

    def rendered(self, job: FrameJob, window: Window | None) -> np.ndarray:
        """The frame (or window) the shutter saw: one render, or the mean over the exposure."""
        view = self.camera if window is None else self.windows.view(window)
        self.data.qpos[:] = job.qpos
        if len(job.exposure_poses):
            return self.camera.render_exposure(self.data, self.root, job.exposure_poses, view)
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)  # cameras and lights are placed here, not by kinematics
        return view.render(self.data)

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
        give it: the edge fit's crop round the expected corners, and past it the band at a window's border that
        the optics change (Optics.window_border_px), on whole blocks of the grid windows start on; None when the
        corners are out of the image."""
        c = self.scenario.camera
        margin = self.detector.track_reach_px() + self.optics.window_border_px + 1
        return window_over(self.detector.expected_corners(predicted), c.width, c.height, margin, whole_blocks=True)

    def _still(self, job: FrameJob, window: Window | None, piece: np.ndarray | None) -> np.ndarray:
        """One full frame with the robot at mid-exposure, for the recording: the static scene with the robot's window
        rendered over it (sim/aoi.py's Backdrop). With no exposure, the decoder's window `piece` (its RGB render)
        shows the same instant: when it holds the robot's window, it is pasted instead, and nothing is rendered."""
        if window is not None and job.still_pose is None:
            robot = self.backdrop.robot_window(*job.qpos[self.root : self.root + 2])
            if robot is None or window.holds(robot):
                return self.backdrop.over(piece, window)
        self.data.qpos[:] = job.qpos
        if job.still_pose is None:
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_camlight(self.model, self.data)
        return self.backdrop.render(self.data, job.still_pose)


class Ticket:
    """A frame's result to come."""

    def __init__(self, source: "InlineCapture | ProcessCapture", value: FrameResult | None = None) -> None:
        self.source, self.value = source, value

    def result(self) -> FrameResult:
        if self.value is None:
            self.value = self.source.next_result(self)
        return self.value


class InlineCapture:
    """Frames captured on the caller's thread, as they are handed over."""

    def __init__(self) -> None:
        self.capture: Capture | None = None

    def setup(self, model: mujoco.MjModel, scenario: Scenario, decoder: DecoderCamera, robot: RobotParams,
              qpos_root: int) -> None:  # fmt: skip
        self.capture = Capture(model, scenario, decoder, robot, qpos_root)

    def reset(self, seed: int) -> None:
        self.capture.reset(seed)

    def submit(self, job: FrameJob) -> Ticket:
        return Ticket(self, self.capture.capture(job))

    def close(self) -> None:
        if self.capture is not None:
            self.capture.close()


class ProcessCapture:
    """Frames captured by a Python process serving `sim.loop.capture.serve`: jobs pickled down its stdin, results read
    back from its stdout by a thread as soon as they come (so the process never waits on the loop to write), and
    handed out in order. The process starts when this is made and is set up later, so its start-up overlaps the run's
    own (the board's calibration, the plan)."""

    def __init__(self) -> None:
        # The process imports what this one does from where this one does (a notebook's sys.path included): its
        # sys.path is set to this one's, in this one's order, once the interpreter is up (PYTHONPATH would put it
        # all ahead of the standard library).
        self.process = subprocess.Popen(
            [sys.executable, "-c", SERVE], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            env={**os.environ, CAPTURE_ENV: "inline", PATH_ENV: os.pathsep.join(sys.path)},
        )  # fmt: skip
        self.results: queue.SimpleQueue = queue.SimpleQueue()
        self.reader = threading.Thread(
            target=_read_results, args=(self.process.stdout, self.results), name="capture-results", daemon=True
        )
        self.reader.start()
        # Dropped without close() (an API caller's Simulation), the process still sees its stdin close, and exits.
        weakref.finalize(self, _close_quietly, self.process.stdin)
        self.pending: list[Ticket] = []
        self.unanswered = 0  # set-ups and resets sent and not yet answered

    def setup(self, model: mujoco.MjModel, scenario: Scenario, decoder: DecoderCamera, robot: RobotParams,
              qpos_root: int) -> None:  # fmt: skip
        """What the process must capture: it builds the scenario's model itself (`model` is the caller's)."""
        self._send(("setup", scenario, decoder, robot, qpos_root))
        self.unanswered += 1

    def reset(self, seed: int) -> None:
        self._settle_all()
        self._send(("reset", seed))
        self.unanswered += 1
        while self.unanswered:  # the set-up's answer first: ready, or why not (a missing GL, as inline would say)
            self.unanswered -= 1
            self._answer()

    def submit(self, job: FrameJob) -> Ticket:
        ticket = Ticket(self)
        self.pending.append(ticket)
        self._send(("frame", job))
        return ticket

    def next_result(self, ticket: Ticket) -> FrameResult:
        """Results come in order: those before `ticket` are filled in on the way."""
        while self.pending:
            first = self.pending.pop(0)
            first.value = self._answer()
            if first is ticket:
                return first.value
        raise RuntimeError("a frame's result was asked for twice")

    def close(self) -> None:
        """Stop the process: it finishes its frame, and exits when its stdin closes."""
        try:
            self._send(None)
        except RuntimeError:  # gone already
            pass
        try:
            self.process.stdin.close()
        except OSError:
            pass
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self.reader.join(timeout=5)

    def _settle_all(self) -> None:
        while self.pending:
            self.pending[-1].result()

    def _send(self, message) -> None:
        try:
            pickle.dump(message, self.process.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self.process.stdin.flush()
        except (BrokenPipeError, OSError, ValueError) as error:
            raise RuntimeError(f"the camera's process is gone ({error})") from None

    def _answer(self):
        while True:  # in slices, so a signal to the loop is handled while it waits
            try:
                kind, value = self.results.get(timeout=0.2)
                break
            except queue.Empty:
                continue
        if kind == "error":
            raise value
        if kind == "exit":
            self.results.put((kind, value))  # for whoever asks next: it is gone for them too
            raise RuntimeError(f"the camera's process exited (code {self.process.wait()})")
        return value


def _read_results(stream, results: queue.SimpleQueue) -> None:
    """The capture process's answers, unpickled as they come, then ("exit", None) when it is gone."""
    try:
        while True:
            results.put(pickle.load(stream))
    except (EOFError, OSError, ValueError, pickle.UnpicklingError):
        results.put(("exit", None))


def _close_quietly(stream) -> None:
    try:
        stream.close()
    except OSError:
        pass


def open_capture(scenario: Scenario) -> InlineCapture | ProcessCapture:
    """The capture for a run, to be set up: in a process of its own when the camera's latency leaves time to
    overlap it with the physics (and nothing asked for inline), else inline."""
    if scenario.camera.latency_s > 0 and os.environ.get(CAPTURE_ENV, "process") != "inline":
        return ProcessCapture()
    return InlineCapture()


def serve() -> None:
    """The capture process: setup, then resets and frames from stdin, each answered on stdout in order."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a terminal's Ctrl-C reaches the loop, which closes this
    inbox, outbox = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # nothing but answers on the answers' stream
    capture = None

    def answer(kind: str, value) -> None:
        pickle.dump((kind, value), outbox, protocol=pickle.HIGHEST_PROTOCOL)
        outbox.flush()

    try:
        while True:
            try:
                message = pickle.load(inbox)
            except EOFError:
                break
            if message is None:
                break
            try:
                if message[0] == "setup":
                    from sim.world.build import build_model

                    scenario = message[1]
                    capture = Capture(build_model(scenario), *message[1:])
                    answer("ok", None)
                elif message[0] == "reset":
                    capture.reset(message[1])
                    answer("ok", None)
                else:
                    answer("ok", capture.capture(message[1]))
            except Exception as error:  # handed back, to be raised where the loop asks for the result
                answer("error", error)
    except BrokenPipeError:
        pass
    finally:
        if capture is not None:
            capture.close()
