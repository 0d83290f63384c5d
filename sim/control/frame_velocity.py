"""The tag's velocity from the camera alone: a polynomial fitted to the last frames' poses (no odometry)."""

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from planner.geometry import wrap_angle
from sim.control.estimator import EstimatorConfig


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


# The velocity fit keeps the weights of at most this many frame spacings.
MAX_SPACINGS = 64


class PoseTracker:
    """Keeps the recent decoded poses; a missed frame adds nothing, and a long gap restarts the fit."""

    def __init__(self, config: EstimatorConfig, max_gap_s: float) -> None:
        self.config = config
        self.max_gap_s = max_gap_s
        self.history: deque[tuple[float, np.ndarray]] = deque(maxlen=config.window)
        self.latest: Estimate | None = None
        # The fit's velocity is a fixed weighting of the poses for a given spacing of the frames in time, which a
        # steady camera repeats: the weights by spacing (in whole nanoseconds), worked out once each.
        self.weights: dict[tuple[int, ...], np.ndarray] = {}

    def update(self, time: float, pose: np.ndarray) -> Estimate:
        """Add a decoded pose at `time` and return the new estimate."""
        if self.history and time - self.history[-1][0] > self.max_gap_s:
            self.history.clear()
        unwrapped = np.array(pose, dtype=float)
        if self.history:
            last = self.history[-1][1][2]
            unwrapped[2] = last + wrap_angle(pose[2] - last)
        self.history.append((time, unwrapped))
        velocity = np.zeros(3)
        times = [t - time for t, _ in self.history]
        if len(times) >= 2 and times[0] < 0:
            key = tuple(round(1e9 * t) for t in times)
            weights = self.weights.get(key)
            if weights is None:
                if len(self.weights) >= MAX_SPACINGS:  # a camera that drops frames at random: start again
                    self.weights.clear()
                weights = self.weights[key] = self._velocity_weights(np.array(times))
            velocity = weights @ np.array([p for _, p in self.history])
        pose_out = unwrapped.copy()
        pose_out[2] = wrap_angle(pose_out[2])
        self.latest = Estimate(time=time, pose=pose_out, velocity=velocity)
        return self.latest

    def _velocity_weights(self, times: np.ndarray) -> np.ndarray:
        """The row (n,) that takes poses (n, 3) at times (n,), relative to the newest (0), to the fitted polynomial's
        velocity at the newest. Columns 1, u, u^2 ... in u = t / span (so the normal equations are well
        conditioned): the u coefficient over the span is the velocity now."""
        span = -float(times[0])
        degree = min(self.config.degree, len(times) - 1)
        basis = np.vander(times / span, degree + 1, increasing=True)
        try:
            solution = np.linalg.solve(basis.T @ basis, basis.T)
        except np.linalg.LinAlgError:  # frames at repeated times: the least-squares fit of what is there
            solution = np.linalg.pinv(basis)
        return solution[1] / span
