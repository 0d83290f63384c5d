"""A world that moves, as the loop plans in it: what the planner knows of each obstacle, the circles it plans around,
when the path in force no longer holds, and the safety layer that stops the robot whatever the planner does.

What the planner knows of an obstacle is what a tracker on the overhead camera would give: its true position and
velocity `camera.latency_s` ago. A moving obstacle is planned around as its motion would sweep it from then over the
next PREDICTION_HORIZON_S, a capsule covered by a chain of circles; so a path that keeps the clearance from them keeps
it from where the obstacle will be while the robot passes, as long as it keeps its course.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planner.geometry import segment_point_distance
from planner.problem import Problem, make_problem
from sim.control.path import PathGeometry
from sim.scenario.model import Scenario
from sim.world.motion import Movers
from sim.world.robot import RobotParams

# How far ahead (s) a moving obstacle's known motion is swept for planning, and the most circles that cover it.
PREDICTION_HORIZON_S = 2.0
SWEEP_CIRCLES_MAX = 10
# A replan starts no sooner than this after the last (s): the world as known moves on by a camera frame or two.
MIN_REPLAN_INTERVAL_S = 0.2
# Within this of the goal (m) the robot is stopping on it: what is left of the path is not planned again.
NO_REPLAN_M = 0.1
# How often (s) "on_change" checks the path in force against the world as known, and how much of it (m) ahead.
CHECK_PERIOD_S = 0.1
CHECK_AHEAD_M = 3.0
# A known velocity that differs by more than this (m/s) from the one the path was planned with is a change.
VELOCITY_CHANGE = 0.05
# The safety layer: the deceleration it counts on (m/s^2), the reaction it allows (s, beyond a control period and the
# camera's latency), and the gap it keeps and the larger one a replan's path must leave before the robot goes again,
# as shares of the planner's safety margin (a path at the full clearance leaves the whole margin).
SAFETY_DECELERATION = 0.6
SAFETY_REACTION_S = 0.1
SAFETY_PERIOD_S = 0.03  # how often it looks
SAFETY_GAP_SHARE, SAFETY_RELEASE_SHARE = 1 / 3, 2 / 3
# A start the robot already occupies is let out of a clearance it has entered by this much (m).
START_RELIEF_M = 1e-3


@dataclass(frozen=True)
class Others:
    """A fleet's other robots as one of them knows them at an instant (sim/loop/fleet.py): centres (m, 2),
    velocities (m, 2) and radii (m,) from their estimates; for each, where it is going over the horizon (a track
    (k, 2) of points PREDICTION_HORIZON_S / (k - 1) apart, from its path; None: swept at its velocity); whether it is
    planned around (m,) and whether the safety layer stops for it (m,)."""

    centres: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray
    tracks: tuple[np.ndarray | None, ...]
    planned: np.ndarray
    guarded: np.ndarray


@dataclass(frozen=True)
class Known:
    """The obstacles as the planner knows them at a sim time: centres (n, 2), velocities (n, 2), radii (n,), and
    which are there (n,) bool; all as the truth was camera.latency_s before. In a fleet, the other robots follow the
    scenario's obstacles (rows n and on): `guarded` (rows,) says which the safety layer stops for (the obstacles that
    move), `tracks` where each robot is going (None: swept at its velocity) and `robots` how many rows are robots."""

    centres: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray
    present: np.ndarray
    guarded: np.ndarray
    tracks: tuple[np.ndarray | None, ...] = ()
    robots: int = 0
    obstacles: int = 0


class MovingWorld:
    """One scenario's moving obstacles as the loop plans, checks and guards against them."""

    def __init__(
        self, scenario: Scenario, robot: RobotParams, inflation: float, others: Callable[[float], Others] | None = None
    ) -> None:
        """others: a fleet's other robots as this one knows them at a sim time (None: a robot alone)."""
        self.scenario, self.robot, self.others = scenario, robot, others
        self.movers = Movers(scenario.obstacles, scenario.sim.obstacle_height)
        self.latency = scenario.camera.latency_s
        self.inflation = inflation
        self.horizon = self.latency + PREDICTION_HORIZON_S
        self._known: tuple[float, Known] | None = None
        margin = scenario.planner.safety_margin_m
        self.stop_gap, self.release_gap = SAFETY_GAP_SHARE * margin, SAFETY_RELEASE_SHARE * margin

    def known(self, t: float) -> Known:
        """The obstacles as known at sim time t: the truth at t - latency (held at the run's start before it). The
        last answer is kept: a control step asks several times at one instant."""
        if self._known is None or self._known[0] != t:
            centres, velocities, present = self.movers.at(max(t - self.latency, 0.0))
            n = len(present)
            known = Known(
                centres=centres,
                velocities=velocities,
                radii=self.movers.radii,
                present=present,
                guarded=self.movers.dynamic,
                tracks=(None,) * n,
                robots=0,
                obstacles=n,
            )
            if self.others is not None:
                o = self.others(t)
                known = Known(
                    centres=np.vstack([centres, o.centres]),
                    velocities=np.vstack([velocities, o.velocities]),
                    radii=np.concatenate([self.movers.radii, o.radii]),
                    present=np.concatenate([present, o.planned]),
                    guarded=np.concatenate([self.movers.dynamic, o.guarded]),
                    tracks=(None,) * n + o.tracks,
                    robots=len(o.radii),
                    obstacles=n,
                )
            self._known = t, known
        return self._known[1]

    def forget(self) -> None:
        """Drop the last answer of known(): the other robots it holds have moved on (a fleet's new run)."""
        self._known = None

    def circles(self, known: Known, start: np.ndarray) -> np.ndarray:
        """The circles (m, 3) the planner keeps its clearance from, the robot at `start` (2,): every obstacle there,
        each moving one as the chain of circles its known motion sweeps over the horizon.

        A swept circle (one ahead of where the obstacle is known to be) that holds the goal within the clearance is
        left out: the robot will wait for the goal to clear. A circle the robot is already within the clearance of
        is shrunk so that it is just out of it (left out, if nothing is left): the path may not bring it closer
        than it is, so a robot in a mover's way leaves it the way that keeps furthest from where it is going."""
        goal = np.array([self.scenario.goal.x, self.scenario.goal.y])
        rows = []
        for i in np.flatnonzero(known.present):
            centre, velocity, radius = known.centres[i], known.velocities[i], float(known.radii[i])
            robot = i >= known.obstacles
            track = known.tracks[i] if robot else None
            if track is not None:  # a robot of the fleet: along where its path takes it
                rows += _track_circles(centre, track, radius)
                continue
            speed = math.hypot(*velocity)
            if speed == 0.0:
                rows.append((centre[0], centre[1], radius, -1.0 if robot else 0.0))
                continue
            travel = speed * self.horizon
            count = min(SWEEP_CIRCLES_MAX, max(2, math.ceil(travel / radius) + 1))
            spacing = travel / (count - 1)
            # Circles `spacing` apart cover the capsule of `radius` round their line when grown to this.
            grown = math.sqrt(radius**2 + (0.5 * spacing) ** 2)
            for k in range(count):
                c = centre + velocity * (self.horizon * k / (count - 1))
                rows.append((c[0], c[1], radius if k == 0 else grown, -(k + 1.0) if robot else float(k)))
        if not rows:
            return np.zeros((0, 3))
        table = np.array(rows)
        reach = table[:, 2] + self.inflation
        to_start = np.hypot(*(table[:, :2] - start).T)
        to_goal = np.hypot(*(table[:, :2] - goal).T)
        swept = table[:, 3] > 0
        # A robot of the fleet (marked negative) on the goal is left out too: the robot waits for it to go.
        keep = ~((swept | (table[:, 3] < 0)) & (to_goal < reach))
        table = table[keep]
        to_start = to_start[keep]
        inside = to_start < table[:, 2] + self.inflation
        table[inside, 2] = to_start[inside] - self.inflation - START_RELIEF_M
        return table[table[:, 2] > 0, :3]

    def problem(self, t: float, pose: np.ndarray) -> Problem:
        """The planning problem at sim time t from the robot's pose (3,) as the controller estimates it."""
        size_x, size_y = self.scenario.arena_size
        margin = self.robot.circumscribed_radius
        start = np.array(pose, dtype=float)
        start[:2] = np.clip(start[:2], margin, [size_x - margin, size_y - margin])
        goal = self.scenario.goal
        return make_problem(
            start,
            (goal.x, goal.y, goal.theta),
            self.circles(self.known(t), start[:2]),
            (size_x, size_y),
            self.inflation,
            margin,
        )

    def path_blocked(self, t: float, position: np.ndarray, path: np.ndarray, hint: int) -> bool:
        """Whether the path in force (n, 2), from the point `hint` near the robot at `position` (2,) and for
        CHECK_AHEAD_M, cuts the clearance of the circles the planner would plan around now."""
        circles = self.circles(self.known(t), position)
        if not len(circles):
            return False
        ahead = path[max(hint - 1, 0) :]
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(ahead, axis=0).T))])
        ahead = ahead[: max(int(np.searchsorted(s, CHECK_AHEAD_M)) + 1, 2)]
        d = segment_point_distance(ahead[:-1, None, :], ahead[1:, None, :], circles[None, :, :2])
        return bool((d < circles[:, 2] + self.inflation - 1e-6).any())

    def velocities_changed(self, t: float, planned_with: np.ndarray) -> bool:
        """Whether a known velocity now differs by more than VELOCITY_CHANGE from those the path was planned with
        (an obstacle turned, stopped or set off), or an obstacle appeared or went."""
        now = self.planned_velocities(t)
        if (np.isnan(now[:, 0]) != np.isnan(planned_with[:, 0])).any():
            return True
        both = ~np.isnan(now[:, 0])
        return bool((np.hypot(*(now[both] - planned_with[both]).T) > VELOCITY_CHANGE).any())

    def planned_velocities(self, t: float) -> np.ndarray:
        """The known velocities (n, 2) a plan made now is made with; NaN rows for obstacles not there. A fleet's
        other robots follow, each (1, 0) moving or (0, 0) standing (NaN: not planned round): one that stops, parks
        on its goal or sets off is a change; its speed is not (where it goes is path_blocked's)."""
        known = self.known(t)
        rows = np.where(known.present[:, None], known.velocities, np.nan)
        n = known.obstacles
        if known.robots:
            moving = (np.hypot(*known.velocities[n:].T) > 0.0).astype(float)  # the fleet gives a standing robot 0
            rows[n:] = np.where(known.present[n:, None], np.column_stack([moving, np.zeros(known.robots)]), np.nan)
        return rows

    def danger(
        self, t: float, path: PathGeometry, s_now: float, speed: float, period_s: float, look_s: float = 0.0
    ) -> tuple[float, int] | None:
        """The safety layer's look: (predicted gap m, obstacle index) of the nearest an obstacle that moves or has
        appeared comes to the robot's circumscribed circle while the robot, at arc length s_now on the path in force
        and going `speed` m/s along it, reacts and brakes to rest (a lower bound on it, when every mover is out of
        reach); None when no moving obstacle is known. look_s: how far ahead (s) it looks at least (a robot at rest
        looks only as long as it would react, unless told to look further)."""
        known = self.known(t)
        moving = np.flatnonzero(known.present & known.guarded)
        if not len(moving):
            return None
        speed = max(speed, 0.0)
        reaction = period_s + self.latency + SAFETY_REACTION_S
        stopping = max(reaction + speed / SAFETY_DECELERATION, look_s)
        # Where every mover is out of reach over the whole look, a lower bound on the gap does (no stop, or a release).
        here = np.array([np.interp(s_now, path.s, path.points[:, 0]), np.interp(s_now, path.s, path.points[:, 1])])
        reach = speed * stopping + np.hypot(*known.velocities[moving].T) * (self.latency + stopping)
        bound = np.hypot(*(known.centres[moving] - here).T) - known.radii[moving] - self.robot.circumscribed_radius
        if (bound - reach > self.release_gap).all():
            k = int(np.argmin(bound - reach))
            return float(bound[k] - reach[k]), int(moving[k])
        tau = np.linspace(0.0, stopping, 16)
        braking = np.clip(tau - reaction, 0.0, speed / SAFETY_DECELERATION)
        tau = np.maximum(tau, 0.0)
        travel = speed * np.minimum(tau, reaction) + speed * braking - 0.5 * SAFETY_DECELERATION * braking**2
        along = np.clip(s_now + travel, 0.0, path.length)
        robot = np.column_stack(
            [np.interp(along, path.s, path.points[:, 0]), np.interp(along, path.s, path.points[:, 1])]
        )
        # Each obstacle from where it is known to be, on at its known velocity (its motion since included).
        ahead = self.latency + tau
        obstacles = known.centres[moving, None, :] + known.velocities[moving, None, :] * ahead[None, :, None]
        gaps = np.hypot(*(obstacles - robot[None]).transpose(2, 0, 1)) - known.radii[moving, None]
        gaps -= self.robot.circumscribed_radius
        k = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
        return float(gaps[k]), int(moving[k[0]])


def _track_circles(centre: np.ndarray, track: np.ndarray, radius: float) -> list[tuple]:
    """A fleet robot's circles: where it is, and along its track (k, 2), each circle grown to cover the way to the
    next; marked -1, -2, ... (robot rows, the first where it is)."""
    rows = [(centre[0], centre[1], radius, -1.0)]
    if len(track) < 2:
        return rows
    steps = np.hypot(*np.diff(track, axis=0).T)
    grown = math.sqrt(radius**2 + (0.5 * float(steps.max())) ** 2)
    rows += [(x, y, grown, -(k + 2.0)) for k, (x, y) in enumerate(track.tolist())]
    return rows


def look_s(speed: float, period_s: float, latency_s: float) -> float:
    """How long (s) the safety layer's look lasts for a robot going `speed` (m/s): its reaction and braking."""
    return period_s + latency_s + SAFETY_REACTION_S + max(speed, 0.0) / SAFETY_DECELERATION
