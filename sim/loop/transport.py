"""Where a run's camera is captured: inline on the loop's thread, or in a process of its own beside the physics.

Frames reach the Capture (sim/loop/capture.py) in order wherever it runs, so a run's numbers do not depend on it:

- inline, when a pose is due the instant it is exposed (no latency: nothing to overlap);
- in a process of its own (a Python running `sim.loop.transport.serve`) when the camera has latency: a pose that
  reaches the estimator 100 ms after its exposure has 100 ms of physics to be captured in, on the other core. A
  thread would not do: the decoder's Python and the physics' contend for the GIL, and measured slower than inline.

Sweeps and suites already run a process per core; their runs capture inline (DIFFBOT_CAPTURE=inline).
"""

import os
import pickle
import queue
import signal
import subprocess
import sys
import threading
import weakref

import mujoco

from sim.camera.config import CameraConfig
from sim.camera.render import OverheadCamera
from sim.env import captures_inline, child_env
from sim.loop.capture import CameraChain, Capture, FrameJob, FrameResult
from sim.world.build import build_model
from sim.world.config import World
from sim.world.robot import RobotParams

# The capture process: the caller's sys.path, then the serving loop.
PATH_ENV = "DIFFBOT_SYS_PATH"


SERVE = f"import os, sys; sys.path[:] = os.environ[{PATH_ENV!r}].split(os.pathsep); import sim.loop.transport; sim.loop.transport.serve()"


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

    def setup(
        self,
        model: mujoco.MjModel,
        world: World,
        chain: CameraChain,
        robot: RobotParams,
        qpos_root: int,
        camera: OverheadCamera | None = None,
    ) -> None:
        """camera: a renderer shared with other inline captures of `model` (a fleet's); None: its own."""
        self.capture = Capture(model, chain, robot, qpos_root, camera)

    def reset(self, seed: int, stream: tuple[int, ...] = ()) -> None:
        self.capture.reset(seed, stream)

    def submit(self, job: FrameJob) -> Ticket:
        return Ticket(self, self.capture.capture(job))

    def close(self) -> None:
        if self.capture is not None:
            self.capture.close()


class ProcessCapture:
    """Frames captured by a Python process serving `sim.loop.transport.serve`: jobs pickled down its stdin, results read
    back from its stdout by a thread as soon as they come (so the process never waits on the loop to write), and
    handed out in order. The process starts when this is made and is set up later, so its start-up overlaps the run's
    own (the board's calibration, the plan)."""

    def __init__(self) -> None:
        # The process imports what this one does from where this one does (a notebook's sys.path included): its
        # sys.path is set to this one's, in this one's order, once the interpreter is up (PYTHONPATH would put it
        # all ahead of the standard library).
        self.process = subprocess.Popen(
            [sys.executable, "-c", SERVE],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=child_env(**{PATH_ENV: os.pathsep.join(sys.path)}),
        )
        self.results: queue.SimpleQueue = queue.SimpleQueue()
        self.reader = threading.Thread(
            target=_read_results, args=(self.process.stdout, self.results), name="capture-results", daemon=True
        )
        self.reader.start()
        # Dropped without close() (an API caller's Simulation), the process still sees its stdin close, and exits.
        weakref.finalize(self, _close_quietly, self.process.stdin)
        self.pending: list[Ticket] = []
        self.unanswered = 0  # set-ups and resets sent and not yet answered

    def setup(
        self, model: mujoco.MjModel, world: World, chain: CameraChain, robot: RobotParams, qpos_root: int
    ) -> None:
        """What the process must capture: it builds the world's model itself (`model` is the caller's)."""
        self._send(("setup", world, chain, robot, qpos_root))
        self.unanswered += 1

    def reset(self, seed: int, stream: tuple[int, ...] = ()) -> None:
        self._settle_all()
        self._send(("reset", seed, stream))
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


def open_capture(camera: CameraConfig) -> InlineCapture | ProcessCapture:
    """The capture for a run, to be set up: in a process of its own when the camera's latency leaves time to
    overlap it with the physics (and nothing asked for inline), else inline."""
    if camera.latency_s > 0 and not captures_inline():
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
                    _, world, *rest = message
                    capture = Capture(build_model(world), *rest)
                    answer("ok", None)
                elif message[0] == "reset":
                    capture.reset(*message[1:])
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
