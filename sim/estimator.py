"""The robot's pose as the controller knows it, and its velocity as reacTIVision's TUIO messages carry it.

`reset` (the estimator the loop uses): each decoded camera pose replaces the estimate, and wheel odometry
from the encoders carries it between frames. Velocity comes from a fit over the latest decoded frames.
"""

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np

from planner.bounds import BoundsError, bounded, check_bounds
from planner.geometry import wrap_angle
from sim.kinematics import body_velocity, integrate_odometry


@dataclass(frozen=True, kw_only=True)
class EstimatorConfig:
    """kind: how camera poses and odometry combine ("reset": the camera pose replaces the estimate).

    Velocity at the newest frame from a least-squares polynomial over the last `window` decoded frames.
    A straight line's slope is the mean velocity over the window, half a window late while accelerating;
    a quadratic's derivative at the newest frame is unbiased under constant acceleration, and the
    decoded poses are precise enough (tens of micrometres) that its extra noise is small.
    """

    kind: Literal["reset"] = "reset"
    window: int = bounded(5, 2, 60, "frames in the velocity fit")
    degree: int = bounded(2, 1, 5, "of the velocity fit's polynomial")

    def __post_init__(self) -> None:
        check_bounds(self)
        if self.degree >= self.window:
            raise BoundsError("degree", f"must be below window ({self.window}), not {self.degree}")


class ResetEstimator:
    """Camera pose when a frame is decoded, dead reckoning from the (left, right) encoder angles in between."""

    def __init__(self, wheel_radius: float, half_track: float) -> None:
        self.wheel_radius = wheel_radius
        self.half_track = half_track
        self.pose: np.ndarray | None = None

    def reset(self, t: float, angles: tuple[float, float]) -> None:
        """Nothing known yet; odometry counts from these encoder angles (rad) at time t (s)."""
        self.pose = None
        self.last_t, self.last_angles = t, angles

    def camera(self, t: float, pose: np.ndarray, angles: tuple[float, float]) -> None:
        """A decoded pose (x, y, theta) exposed at t, with the encoder angles read then."""
        self.pose = np.array(pose, dtype=float)
        self.last_t, self.last_angles = t, angles

    def odometry(self, t: float, angles: tuple[float, float]) -> np.ndarray | None:
        """The estimate at t after the wheels turned to angles (rad); None before the first decoded frame."""
        span = t - self.last_t
        if self.pose is not None and span > 0:
            v, omega = body_velocity(
                (angles[0] - self.last_angles[0]) / span,
                (angles[1] - self.last_angles[1]) / span,
                self.wheel_radius,
                self.half_track,
            )
            self.pose = integrate_odometry(self.pose, v, omega, span)
        self.last_t, self.last_angles = t, angles
        return self.pose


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
            unwrapped[2] = last + wrap_angle(pose[2] - last)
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
        pose_out[2] = wrap_angle(pose_out[2])
        self.latest = Estimate(time=time, pose=pose_out, velocity=velocity)
        return self.latest
