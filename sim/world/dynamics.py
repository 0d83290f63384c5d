"""Reduced dynamics of the differential drive (paper eq. 10, after Dhaouadi & Hatab 2013)."""

import numpy as np

from sim.world.robot import RobotParams


def eq10_accelerations(
    robot: RobotParams, v: float, omega: float, tau_left: float, tau_right: float
) -> tuple[float, float]:
    """Eq. 10: (dv/dt (m/s^2), domega/dt (rad/s^2)) under wheel torques (N m)."""
    r, half, iw = robot.wheel_radius, robot.half_track, robot.wheel_inertia
    mass_eff = robot.mass + 2.0 * iw / r**2
    inertia_eff = robot.yaw_inertia + 2.0 * half**2 * iw / r**2
    dv = ((tau_right + tau_left) / r + robot.first_moment * omega**2) / mass_eff
    domega = (half * (tau_right - tau_left) / r - robot.first_moment * omega * v) / inertia_eff
    return dv, domega


def eq10_rollout(
    robot: RobotParams,
    times: np.ndarray,
    tau_left: np.ndarray,
    tau_right: np.ndarray,
    v0: float = 0.0,
    omega0: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate eq. 10 (RK4, torques interpolated linearly between samples) over `times` (n,); returns v, omega (n,)."""
    v, omega = np.empty(len(times)), np.empty(len(times))
    v[0], omega[0] = v0, omega0
    for k in range(len(times) - 1):
        dt = times[k + 1] - times[k]
        start, end = (tau_left[k], tau_right[k]), (tau_left[k + 1], tau_right[k + 1])
        mid = (0.5 * (start[0] + end[0]), 0.5 * (start[1] + end[1]))
        state = np.array([v[k], omega[k]])
        k1 = np.array(eq10_accelerations(robot, *state, *start))
        k2 = np.array(eq10_accelerations(robot, *(state + 0.5 * dt * k1), *mid))
        k3 = np.array(eq10_accelerations(robot, *(state + 0.5 * dt * k2), *mid))
        k4 = np.array(eq10_accelerations(robot, *(state + dt * k3), *end))
        v[k + 1], omega[k + 1] = state + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return v, omega
