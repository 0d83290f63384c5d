"""The robot's pose as the controller knows it, and its velocity as reacTIVision's TUIO messages carry it.

Two estimators, both fed the encoders at every control step and each decoded camera pose when it arrives:
- `fused` (the default): an extended Kalman filter on (x, y, theta). Odometry predicts, with noise that grows
  with the distance and the turn; a camera pose updates the state *at its exposure time*, from a history of
  the last seconds, and the state is re-propagated to now, so latency costs no accuracy. A pose far outside
  the predicted uncertainty (Mahalanobis distance) is gated out, unless several in a row are.
- `reset`: the camera pose replaces the estimate when it arrives, stale or not; odometry carries it between.
Velocity comes from a fit over the latest decoded frames.
"""

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np

from planner.bounds import BoundsError, bounded, check_bounds
from planner.geometry import wrap_angle
from sim.world.kinematics import body_velocity, integrate_odometry


@dataclass(frozen=True, kw_only=True)
class EstimatorConfig:
    """kind: how camera poses and odometry combine ("reset": the camera pose replaces the estimate).

    Velocity at the newest frame from a least-squares polynomial over the last `window` decoded frames.
    A straight line's slope is the mean velocity over the window, half a window late while accelerating;
    a quadratic's derivative at the newest frame is unbiased under constant acceleration, and the
    decoded poses are precise enough (tens of micrometres) that its extra noise is small.
    """

    kind: Literal["fused", "reset"] = "fused"
    window: int = bounded(5, 2, 60, "frames in the velocity fit")
    degree: int = bounded(2, 1, 5, "of the velocity fit's polynomial")
    # The fused filter's noise: the camera's pose (std), and odometry's per metre driven and per radian turned.
    camera_std_m: float = bounded(0.0002, 1e-5, 0.5, "m, the decoded position's standard deviation")
    camera_std_deg: float = bounded(0.1, 0.001, 45.0, "deg, the decoded heading's standard deviation")
    odometry_std_per_m: float = bounded(0.02, 1e-4, 1.0, "m of distance error per metre driven")
    odometry_turn_std: float = bounded(0.02, 1e-4, 1.0, "rad of heading error per radian turned, and per metre")
    gate_sigma: float = bounded(5.0, 1.0, 100.0, "Mahalanobis distance past which a camera pose is an outlier")
    history_s: float = bounded(2.0, 0.1, 10.0, "s of state history kept to apply delayed camera poses")

    def __post_init__(self) -> None:
        check_bounds(self)
        if self.degree >= self.window:
            raise BoundsError("degree", f"must be below window ({self.window}), not {self.degree}")


class ResetEstimator:
    """Camera pose when a frame arrives, dead reckoning from the (left, right) encoder angles in between."""

    def __init__(self, config: EstimatorConfig, wheel_radius: float, half_track: float) -> None:
        self.wheel_radius = wheel_radius
        self.half_track = half_track
        self.pose: np.ndarray | None = None
        self.covariance: np.ndarray | None = None
        # The odometry's last (v, omega): the wheels' mean speed and yaw rate over its last step.
        self.twist: tuple[float, float] = (0.0, 0.0)
        self.rejected = 0

    def reset(self, t: float, angles: tuple[float, float]) -> None:
        """Nothing known yet; odometry counts from these encoder angles (rad) at time t (s)."""
        self.pose = None
        self.twist = (0.0, 0.0)
        self.last_t, self.last_angles = t, angles

    def camera(self, exposed_at: float, pose: np.ndarray, t: float, angles: tuple[float, float]) -> None:
        """A decoded pose exposed at exposed_at, arriving at t with the encoders at angles: it replaces the estimate."""
        self.odometry(t, angles)
        self.pose = np.array(pose, dtype=float)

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
            self.twist = (v, omega)
        self.last_t, self.last_angles = t, angles
        return self.pose


class FusedEstimator(ResetEstimator):
    """An EKF on (x, y, theta): odometry predicts, each camera pose updates at its exposure time (see module)."""

    def __init__(self, config: EstimatorConfig, wheel_radius: float, half_track: float) -> None:
        super().__init__(config, wheel_radius, half_track)
        self.config = config
        self.measurement = np.diag([config.camera_std_m**2] * 2 + [math.radians(config.camera_std_deg) ** 2])

    def reset(self, t: float, angles: tuple[float, float]) -> None:
        super().reset(t, angles)
        # (time, distance ds, turn dtheta of the step that ended then, state after it, covariance after it)
        self.history: deque[tuple[float, float, float, np.ndarray | None, np.ndarray | None]] = deque()
        self.history.append((t, 0.0, 0.0, None, None))
        self.rejected = 0

    def odometry(self, t: float, angles: tuple[float, float]) -> np.ndarray | None:
        r, half = self.wheel_radius, self.half_track
        d_left, d_right = angles[0] - self.last_angles[0], angles[1] - self.last_angles[1]
        ds, dtheta = r * (d_left + d_right) / 2.0, r * (d_right - d_left) / (2.0 * half)
        self.last_angles = angles
        if t > self.last_t:
            if self.pose is not None:
                self.twist = (ds / (t - self.last_t), dtheta / (t - self.last_t))
                self.pose, self.covariance = self._predict(self.pose, self.covariance, ds, dtheta)
            self.last_t = t
            self.history.append((t, ds, dtheta, self.pose, self.covariance))
            while self.history and t - self.history[0][0] > self.config.history_s:
                self.history.popleft()
        return self.pose

    def camera(self, exposed_at: float, pose: np.ndarray, t: float, angles: tuple[float, float]) -> None:
        self.odometry(t, angles)
        entries = self.history
        # The last entry at or before the exposure, searched from now: exposures are recent.
        k = len(entries) - 1
        while k > 0 and entries[k][0] > exposed_at + 1e-12:
            k -= 1
        # The state at the exposure: the entry before it, and the part of the next step that came before it.
        x, p = entries[k][3], entries[k][4]
        rest = 0.0
        if k + 1 < len(entries):
            t0, t1 = entries[k][0], entries[k + 1][0]
            fraction = (exposed_at - t0) / (t1 - t0) if t1 > t0 else 1.0
            if x is not None:
                x, p = self._predict(x, p, fraction * entries[k + 1][1], fraction * entries[k + 1][2])
            rest = 1.0 - fraction
        z = np.array(pose, dtype=float)
        x, p = self._update(x, p, z)
        # Re-propagate from the exposure to now through the stored steps, refreshing the history on the way.
        for i in range(k + 1, len(entries)):
            share = rest if i == k + 1 else 1.0
            when, ds, dtheta = entries[i][:3]
            x, p = self._predict(x, p, share * ds, share * dtheta)
            self.history[i] = (when, ds, dtheta, x, p)
        self.pose, self.covariance = x, p

    def _predict(self, x: np.ndarray, p: np.ndarray, ds: float, dtheta: float) -> tuple[np.ndarray, np.ndarray]:
        """Odometry's step: the exact arc, and the covariance grown by the step's noise (first order),
        F P F^T + G N G^T written out (F the arc's Jacobian in the state, G in (ds, dtheta), N their noise)."""
        c = self.config
        mid = float(x[2]) + 0.5 * dtheta
        sin, cos = math.sin(mid), math.cos(mid)
        a, b, h = -ds * sin, ds * cos, 0.5 * ds
        n0 = (c.odometry_std_per_m * abs(ds)) ** 2 + 1e-12
        n1 = (c.odometry_turn_std * (abs(dtheta) + abs(ds))) ** 2 + 1e-12
        (p00, p01, p02), (_, p11, p12), (_, _, p22) = p.tolist()
        r02, r12 = p02 + a * p22, p12 + b * p22
        q00 = p00 + a * p02 + a * r02 + n0 * cos * cos + n1 * h * h * sin * sin
        q01 = p01 + a * p12 + b * r02 + (n0 - n1 * h * h) * sin * cos
        q11 = p11 + b * p12 + b * r12 + n0 * sin * sin + n1 * h * h * cos * cos
        q02, q12, q22 = r02 - n1 * h * sin, r12 + n1 * h * cos, p22 + n1
        covariance = np.array(((q00, q01, q02), (q01, q11, q12), (q02, q12, q22)))
        # A step of length ds and turn dtheta is the arc of v = ds, omega = dtheta held for one second.
        return integrate_odometry(x, ds, dtheta, 1.0), covariance

    def _update(self, x: np.ndarray | None, p: np.ndarray | None, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The camera's pose z into the state: gated by Mahalanobis distance; the first pose, or a run of
        rejected ones (the robot is not where the filter thinks), starts the state afresh."""
        if x is None or self.rejected >= 5:
            self.rejected = 0
            return z.copy(), self.measurement.copy()
        innovation = z - x
        innovation[2] = wrap_angle(innovation[2])
        s_inverse = np.linalg.inv(p + self.measurement)  # one inverse for the gate and the gain
        distance2 = float(innovation @ s_inverse @ innovation)
        if distance2 > self.config.gate_sigma**2:
            self.rejected += 1
            return x, p
        self.rejected = 0
        gain = p @ s_inverse
        x_new = x + gain @ innovation
        x_new[2] = wrap_angle(x_new[2])
        identity_minus = np.eye(3) - gain
        # Joseph form: stays symmetric and positive however the gain rounds.
        return x_new, identity_minus @ p @ identity_minus.T + gain @ self.measurement @ gain.T


ESTIMATORS = {"fused": FusedEstimator, "reset": ResetEstimator}
