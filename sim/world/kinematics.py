"""Differential-drive kinematics (paper eq. 1-3, 5-6), in the world frame. Wheel pairs are (left, right)."""

import math

import numpy as np


def body_velocity(
    wheel_left: np.ndarray, wheel_right: np.ndarray, radius: float, half_track: float
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 5-6: wheel speeds (rad/s) to forward speed v (m/s) and yaw rate omega (rad/s)."""
    v = radius * (wheel_right + wheel_left) / 2.0
    omega = radius * (wheel_right - wheel_left) / (2.0 * half_track)
    return v, omega


def wheel_speeds(v: np.ndarray, omega: np.ndarray, radius: float, half_track: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 5-6 inverted: v (m/s), omega (rad/s) to (left, right) wheel speeds (rad/s)."""
    return (v - half_track * omega) / radius, (v + half_track * omega) / radius


def lateral_slip(xdot: np.ndarray, ydot: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Eq. 1 residual: the axle centre's sideways speed (m/s), zero without slip."""
    return xdot * np.sin(theta) - ydot * np.cos(theta)


def rolling_residuals(
    xdot: np.ndarray,
    ydot: np.ndarray,
    theta: np.ndarray,
    omega: np.ndarray,
    wheel_left: np.ndarray,
    wheel_right: np.ndarray,
    radius: float,
    half_track: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 2-3 residuals (m/s), (left, right): each wheel's contact slip along the heading, zero when rolling purely."""
    forward = xdot * np.cos(theta) + ydot * np.sin(theta)
    return forward - half_track * omega - radius * wheel_left, forward + half_track * omega - radius * wheel_right


def integrate_odometry(pose: np.ndarray, v: float, omega: float, dt: float) -> np.ndarray:
    """Advance (x, y, theta) by v, omega held for dt, exactly along the arc (m, rad)."""
    x, y, theta = pose.tolist() if isinstance(pose, np.ndarray) else (float(value) for value in pose)
    half = 0.5 * omega * dt
    # The chord of an arc of constant curvature points along the mean heading.
    chord = v * dt * (math.sin(half) / half if half != 0.0 else 1.0)
    return np.array([x + chord * math.cos(theta + half), y + chord * math.sin(theta + half), theta + 2 * half])
