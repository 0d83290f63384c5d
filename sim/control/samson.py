"""Tracking controllers: turn onto the path, follow it, stop on the goal, turn to the goal heading.

Both shipped controllers share that sequence and the speed profile (cruise speed, acceleration,
lateral acceleration on curves, the distance left) and differ in how they steer along the path:
- `samson` (the default): the path-following law of Samson (1995) in its linearised form; with cross-track
  error e_y (left positive) and heading error e_theta against the path's tangent and curvature kappa,
      omega = v kappa - k_y v e_y - k_theta v sin(e_theta),
  which makes e_y obey e_y'' + k_theta e_y' + k_y e_y = 0 per metre travelled;
- `pure_pursuit` (sim/control/pure_pursuit.py): the arc through the path point `lookahead_m` ahead.
Each is a controller as the contract's protocol has it: `reset(path, goal)`, `step(estimate, t) -> (v, omega)`, `done`.
"""

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from planner.bounds import bounded, check_bounds
from planner.geometry import wrap_angle
from sim.control.path import PathGeometry, path_errors, path_geometry


class Phase(Enum):
    ALIGN = "align"
    TRACK = "track"
    TURN = "turn"
    DONE = "done"


@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    """Speeds in m/s and rad/s, accelerations per second, gains per metre; tolerances in m and degrees.

    kind: "samson" (the default), "pure_pursuit", or "module:attr", a user's controller.
    lookahead_m: pure pursuit's look-ahead distance along the path.
    """

    kind: str = "samson"
    cruise_speed: float = bounded(0.35, 0.01, 1.2, "m/s; the wheels' speed limit is about 1.3 m/s")
    acceleration: float = bounded(0.6, 0.05, 5.0, "m/s^2; the tyres slip past about 2")
    lateral_acceleration: float = bounded(0.5, 0.05, 5.0, "m/s^2 on curves")
    turn_rate: float = bounded(2.0, 0.1, 15.0, "rad/s turning in place")
    turn_acceleration: float = bounded(6.0, 0.1, 50.0, "rad/s^2")
    k_y: float = bounded(64.0, 0.1, 1e4, "1/m^2: 8 per metre natural spatial frequency")
    k_theta: float = bounded(14.0, 0.1, 1e3, "1/m: damping ratio 0.9")
    align_tolerance_deg: float = bounded(3.0, 0.1, 45.0, "heading error that ends the first turn")
    goal_tolerance_m: float = bounded(0.003, 1e-4, 0.1, "where the controller stops following")
    heading_tolerance_deg: float = bounded(0.3, 0.01, 10.0, "where the final turn stops")
    rate_hz: float = bounded(100.0, 1.0, 1000.0, "a whole number of physics steps per period")
    lookahead_m: float = bounded(0.15, 0.02, 2.0, "pure pursuit's look-ahead along the path")

    def __post_init__(self) -> None:
        check_bounds(self)


# A replan's path that leaves the robot's course by more than this is turned onto in place (deg): at rest at once; at
# speed once the robot has braked, along the path it was on, to where the new one starts.
FOLLOW_TURN_DEG = 45.0
# That stop brakes at this many times the controller's acceleration: at 2 (1.2 m/s^2 by default) the robot pitches
# under 1 deg (a fleet's measured limit, sim/loop/guard.py's SLEW_FACTOR), and it comes to rest in a quarter of a
# second from cruise, which a mover coming at it leaves it little more than.
BRAKE_FACTOR = 2.0


class PathController:
    """Samson's path-following law in the align / track / turn sequence; stepped at the controller's rate."""

    def __init__(self, config: ControllerConfig) -> None:
        self.config = config
        self.path: PathGeometry | None = None

    def reset(self, path: np.ndarray, goal: np.ndarray) -> None:
        """A new path (n, 2) to follow and the goal pose (x, y, theta) to stop in."""
        self.path = path_geometry(np.asarray(path, dtype=float))
        self.goal = self.path.points[-1]
        self.goal_heading = float(goal[2])
        self.phase = Phase.ALIGN if self.path.length > 0 else Phase.TURN
        self.index = 0
        self.pending: tuple[PathGeometry, float] | None = None  # a path to turn onto once stopped at s (m) on this
        self.v = 0.0
        self.omega = 0.0
        self.cross_track = 0.0
        self.last_t: float | None = None

    def follow(self, path: np.ndarray) -> None:
        """A new path from where the robot is, mid-run (a replan): tracking goes on at the speed it has, unless the
        new path leaves at more than FOLLOW_TURN_DEG from the path's heading here, when it turns onto it first."""
        tracking = self.phase is Phase.TRACK and self.path is not None
        heading = self.path.heading[min(self.index, len(self.path.heading) - 1)] if tracking else 0.0
        new = path_geometry(np.asarray(path, dtype=float))
        sharp = abs(wrap_angle(new.heading[0] - heading)) > math.radians(FOLLOW_TURN_DEG)
        if tracking and sharp and self.v > 0.0 and new.length > self.config.goal_tolerance_m:
            # Brake along the path in force to the new one's start, then turn onto it: stopping at once from cruise
            # pitches the robot onto its nose.
            start = np.array([*new.points[0], 0.0])
            self.pending = new, path_errors(self.path, start, self.index)[1]
            return
        self.path, self.pending = new, None
        self.goal = self.path.points[-1]
        self.index = 0
        if self.path.length <= self.config.goal_tolerance_m:  # on the goal already: only the final turn is left
            self.phase = Phase.TURN
        elif not tracking or sharp:
            self.phase, self.v = Phase.ALIGN, 0.0

    @property
    def done(self) -> bool:
        return self.path is not None and self.phase is Phase.DONE

    def step(self, estimate: np.ndarray, t: float) -> tuple[float, float]:
        """Command (v m/s, omega rad/s) from the pose estimate (x, y, theta) at time t (s)."""
        dt = 1.0 / self.config.rate_hz if self.last_t is None else max(t - self.last_t, 0.0)
        self.last_t = t
        return self.command(np.asarray(estimate, dtype=float), dt)

    def command(self, pose: np.ndarray, dt: float) -> tuple[float, float]:
        """Command (v m/s, omega rad/s) for the next period of dt seconds."""
        c = self.config
        if self.phase is Phase.ALIGN:
            error = wrap_angle(self.path.heading[0] - pose[2])
            if abs(error) < math.radians(c.align_tolerance_deg) and abs(self.omega) < 0.2:
                self.phase = Phase.TRACK
            else:
                return self._turn(error, dt)
        if self.phase is Phase.TRACK:
            self.index, s, e_y, e_theta, kappa = path_errors(self.path, pose, self.index)
            self.cross_track = e_y
            to_goal = math.hypot(*(self.goal - pose[:2]))
            remaining = max(self.path.length - s, 0.0)
            braking = c.acceleration
            if self.pending is not None:  # braking to where the path it turns onto starts
                remaining, braking = min(remaining, max(self.pending[1] - s, 0.0)), BRAKE_FACTOR * c.acceleration
                if remaining < c.goal_tolerance_m:
                    self.path, self.pending, self.index, self.phase, self.v = self.pending[0], None, 0, Phase.ALIGN, 0.0
                    self.goal = self.path.points[-1]
                    return self._turn(wrap_angle(self.path.heading[0] - pose[2]), dt)
            if remaining < c.goal_tolerance_m or (remaining < 0.02 and to_goal < c.goal_tolerance_m):
                self.phase = Phase.TURN
                self.v = 0.0
            else:
                v_target = min(
                    c.cruise_speed,
                    math.sqrt(2 * braking * remaining),
                    math.sqrt(c.lateral_acceleration / max(abs(kappa), 1e-6)),
                )
                self.v = min(v_target, self.v + c.acceleration * dt) if v_target > self.v else v_target
                self.omega = self.steer(pose, s, e_y, e_theta, kappa)
                return self.v, self.omega
        if self.phase is Phase.TURN:
            error = wrap_angle(self.goal_heading - pose[2])
            if abs(error) < math.radians(c.heading_tolerance_deg) and abs(self.omega) < 0.05:
                self.phase = Phase.DONE
            else:
                return self._turn(error, dt)
        self.v = self.omega = 0.0
        return 0.0, 0.0

    def steer(self, pose: np.ndarray, s: float, e_y: float, e_theta: float, kappa: float) -> float:
        """Yaw rate (rad/s) at the current speed self.v: Samson's law."""
        c = self.config
        return self.v * (kappa - c.k_y * e_y - c.k_theta * math.sin(e_theta))

    def _turn(self, error: float, dt: float) -> tuple[float, float]:
        """Turn in place toward error (rad) with a trapezoidal rate profile that stops on it."""
        c = self.config
        # Cruise, then brake to stop on the target; the last few degrees close linearly so it settles.
        target = math.copysign(
            min(c.turn_rate, math.sqrt(2 * c.turn_acceleration * abs(error)), 4.0 * abs(error)), error
        )
        step = c.turn_acceleration * dt
        self.omega = min(max(target, self.omega - step), self.omega + step)
        self.v = 0.0
        return 0.0, self.omega
