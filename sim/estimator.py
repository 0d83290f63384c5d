"""Pose and velocity from successive tag detections, as reacTIVision's TUIO messages carry them."""

import math
from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True)
class EstimatorConfig:
    """Velocity at the newest frame from a least-squares polynomial over the last `window` decoded frames.

    A straight line's slope is the mean velocity over the window, half a window late while accelerating;
    a quadratic's derivative at the newest frame is unbiased under constant acceleration, and the
    decoded poses are precise enough (tens of micrometres) that its extra noise is small.
    """

    window: int = 5
    degree: int = 2


@dataclass(frozen=True)
class Estimate:
    time: float  # s, of the frame
    pose: np.ndarray  # (x, y, theta) m, rad
    velocity: np.ndarray  # (xdot, ydot, thetadot) m/s, rad/s in the world frame

    @property
    def speed(self) -> float:
        """Forward speed v along the heading (m/s)."""
        return float(self.velocity[0] * math.cos(self.pose[2]) + self.velocity[1] * math.sin(self.pose[2]))

    @property
    def yaw_rate(self) -> float:
        return float(self.velocity[2])


class PoseTracker:
    """Keeps the recent decoded poses; a missed frame adds nothing, and a long gap restarts the fit."""

    def __init__(self, config: EstimatorConfig, max_gap_s: float) -> None:
        self.config = config
        self.max_gap_s = max_gap_s
        self.history: deque[tuple[float, np.ndarray]] = deque(maxlen=config.window)
        self.latest: Estimate | None = None

    def update(self, time: float, pose: np.ndarray) -> Estimate:
        """Add a decoded pose at `time` and return the new estimate."""
        if self.history and time - self.history[-1][0] > self.max_gap_s:
            self.history.clear()
        unwrapped = np.array(pose, dtype=float)
        if self.history:
            last = self.history[-1][1][2]
            unwrapped[2] = last + (pose[2] - last + math.pi) % (2 * math.pi) - math.pi
        self.history.append((time, unwrapped))
        velocity = np.zeros(3)
        if len(self.history) >= 2:
            times = np.array([t for t, _ in self.history]) - time
            poses = np.array([p for _, p in self.history])
            degree = min(self.config.degree, len(self.history) - 1)
            # Columns 1, t, t^2 ... about the newest frame: the t coefficient is the velocity now.
            basis = np.vander(times, degree + 1, increasing=True)
            coefficients, *_ = np.linalg.lstsq(basis, poses, rcond=None)
            velocity = coefficients[1]
        pose_out = unwrapped.copy()
        pose_out[2] = (pose_out[2] + math.pi) % (2 * math.pi) - math.pi
        self.latest = Estimate(time=time, pose=pose_out, velocity=velocity)
        return self.latest
