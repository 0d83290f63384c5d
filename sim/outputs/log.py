"""What the loop hands its outputs, and nothing more: one `Log` interface that the Rerun recording (RunLog), the
ROS 2 bag (BagLog), both at once (TeeLog) and no output at all (NullLog) implement. The loop passes quantities in SI
units and sim time; where each goes (Rerun entities, ROS topics) is the implementation's own business."""

from enum import Enum
from typing import Protocol


class Event(Enum):
    """The kinds of line in a run's story (each its own entity in the recording)."""

    SAFETY = "safety"  # a safety stop, a hold, the robot moving again
    REPLAN = "replans"  # a replan: its time and length, or no path


class Log(Protocol):
    """Everything a run logs, call by call: `step` is the physics step, `time` the sim time (s)."""

    motors_logged: bool  # whether motors() is wanted for every physics step (a cost the loop skips otherwise)
    control_logged: bool  # whether ground_truth(), command() and wheels() are wanted each control step
    frames_logged: bool  # whether frame() wants the frames recorded whole (their renders cost the loop)

    def motors(self, steps, times, volts, currents, speeds, setpoints) -> None:
        """Both motors at each physics step of a control period: steps (n,), sim times (n,), and (n, 2) arrays of
        (left, right) voltage (V), current (A), speed and setpoint (rad/s)."""

    def truth(self, step: int, time: float, pose) -> None:
        """MuJoCo's pose (x, y, theta) at a frame."""

    def decoded(self, step: int, time: float, pose) -> None:
        """A frame's decoded pose (x, y, theta), or None."""

    def frame(self, step: int, time: float, image, corners, delivered, jpeg=None) -> None:
        """A frame: the image to record (RGB, or grey as the decoder saw it) or None for a frame not recorded whole,
        the tag's corners in it (4, 2) or None for a miss, the grey frame the camera delivered (or None), and the
        image as JPEG where the capture encoded it."""

    def window(self, step: int, time: float, gray, K, offset, jpeg=None) -> None:
        """The window (h, w) grey the decoder read, under the camera's matrix K (3, 3) moved by the window's
        offset (x0, y0) px; jpeg: it as JPEG already, where the capture encoded it."""

    def errors_estimate(self, step: int, time: float, position: float, heading_deg: float) -> None:
        """A decoded pose's error against the truth: position (m) and heading (deg)."""

    def velocity(self, step: int, time: float, estimated, true) -> None:
        """The estimated and true (v, omega)."""

    def fused(self, step: int, time: float, pose, covariance, twist) -> None:
        """The estimate the controller was given, its covariance (3, 3) and twist (v, omega)."""

    def arrival(self, step: int, time: float, exposed: float) -> None:
        """A pose reaching the estimator at `time`, exposed at `exposed` (s)."""

    def errors_tracking(self, step: int, time: float, cross_track: float, heading_deg: float) -> None:
        """The true cross-track (m) and heading error (deg) against the path in force."""

    def plan_version(self, step: int, time: float, path) -> None:
        """A replan's path (n, 2), in force from `time` on."""

    def event(self, kind: Event, step: int, time: float, text: str, warn: bool = False) -> None:
        """A line of the run's story."""

    def movers(self, step: int, time: float, rows, present, centres, radii, height: float) -> None:
        """The obstacles that move or appear at a recorded frame: rows (k,), present (k,), centres (k, 2), radii
        (k,), their height (m)."""

    def separation(self, step: int, time: float, gap: float) -> None:
        """A fleet's smallest gap between two robots (m)."""

    def tick(self, step: int, time: float) -> None:
        """A control step begins (the bag's /clock), before the estimate and the controller's answer."""

    def ground_truth(self, step: int, time: float, pose, velocity) -> None:
        """The truth at a control step, for the bag's /ground_truth/odom."""

    def command(self, step: int, time: float, v: float, omega: float) -> None:
        """What the wheels were asked at a control step (m/s, rad/s)."""

    def wheels(self, step: int, time: float, angles: tuple, speeds: tuple, torques: tuple) -> None:
        """The wheels' (left, right) angles (rad), speeds (rad/s) and torques (N m)."""

    def send(self) -> None:
        """Everything buffered, sent."""

    def close(self) -> None:
        """The log's end: buffers sent, files closed."""


class NullLog:
    """The Log of a run that records nothing (sim.run with out=None): every call is accepted and dropped."""

    motors_logged = False
    control_logged = False

    def motors(self, *args) -> None:
        pass

    def truth(self, *args) -> None:
        pass

    def decoded(self, *args) -> None:
        pass

    def frame(self, *args) -> None:
        pass

    def window(self, *args) -> None:
        pass

    def errors_estimate(self, *args) -> None:
        pass

    def velocity(self, *args) -> None:
        pass

    def fused(self, *args) -> None:
        pass

    def arrival(self, *args) -> None:
        pass

    def errors_tracking(self, *args) -> None:
        pass

    def plan_version(self, *args) -> None:
        pass

    def event(self, *args, **kwargs) -> None:
        pass

    def separation(self, *args) -> None:
        pass

    def movers(self, *args) -> None:
        pass

    def tick(self, *args) -> None:
        pass

    def ground_truth(self, *args) -> None:
        pass

    def command(self, *args) -> None:
        pass

    def wheels(self, *args) -> None:
        pass

    def send(self) -> None:
        pass

    def close(self) -> None:
        pass


class TeeLog:
    """Several run logs as one (the recording and the ROS 2 bag): each call is made on every one, in order."""

    def __init__(self, *logs) -> None:
        self.logs = logs
        self.motors_logged = any(getattr(log, "motors_logged", True) for log in logs)
        self.control_logged = any(getattr(log, "control_logged", True) for log in logs)
        self.frames_logged = any(getattr(log, "frames_logged", True) for log in logs)

    def __getattr__(self, name: str):
        calls = [getattr(log, name) for log in self.logs]

        def every(*args, **kwargs) -> None:
            for call in calls:
                call(*args, **kwargs)

        setattr(self, name, every)  # looked up once, then found on the instance
        return every
