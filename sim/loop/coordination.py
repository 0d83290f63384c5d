"""How a fleet's robots keep out of one another's way ([fleet] coordination), with the machinery of a world that moves
(sim/loop/replanning.py): each robot's planner, path checks and safety layer see the others as moving obstacles, as
the camera sees them (each one's estimate and its speed), their footprints' circumscribed circles.

- "prioritized": the robots plan in turn, in the file's order, each around the space-time paths of those before it
  (where each will be along its path, at cruise speed, over the prediction horizon) and around those after it only
  where they stand still; it yields to those before it (its safety layer stops it for them), and they do not yield
  to it while it moves.
- "replan": every robot plans around every other, each swept at its velocity, and replans when one cuts its path.

Ties: a robot stops for another listed before it, and for any robot that stands still (done, held, or slower than
STATIONARY_SPEED); never for one listed after it that is moving, which must stop for it. So of two robots in each
other's way the later one waits, and the earlier plans round it when it stands: no two robots hold for each other.
"""

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planner.geometry import segment_point_distance
from sim.control.path import path_errors
from sim.loop.lane import Lane
from sim.loop.replanning import PREDICTION_HORIZON_S, Others

# A robot slower than this (m/s, its estimate's) stands still: the others plan round where it is, and stop for it.
STATIONARY_SPEED = 0.02
# Points along a robot's track (where its path takes it over the prediction horizon) that the others plan round.
TRACK_POINTS = 8


@dataclass(frozen=True)
class Seen:
    """A robot as the camera sees it at an instant: its pose (3,), its velocity (2,), whether it stands still, and
    whether its run is done."""

    pose: np.ndarray
    velocity: tuple[float, float]
    still: bool
    done: bool


class Coordination:
    """The other robots as each robot knows them, by the fleet's coordination (module doc): made once an instant
    for all the robots that ask."""

    def __init__(self, lanes: Sequence[Lane], starts: Sequence[np.ndarray], prioritized: bool, radius: float) -> None:
        """lanes: the fleet's, in its order; starts: each robot's start pose (3,); radius: the robots' footprints'
        circumscribed circle (m)."""
        self.lanes, self.starts, self.prioritized, self.radius = lanes, starts, prioritized, radius
        self.reset()

    def reset(self) -> None:
        self.ready = 0  # robots reset for this run, in order (those after plan from the ones before)
        self.hints: dict[int, tuple] = {}  # each robot's (path in force, nearest point on it), as others track it
        self.seen: tuple[float, list[Seen]] | None = None  # (sim time, every robot as the camera sees it then)
        self.tracks: dict[int, np.ndarray] = {}  # the tracks made at that time, by robot

    def others(self, i: int, t: float) -> Others:
        """The other robots as robot i knows them at sim time t (sim/loop/replanning.py's Others)."""
        seen = self.seen_at(t)
        rows = [j for j in range(len(self.lanes)) if j != i]
        # Those before it in a prioritized fleet are planned round where their paths take them.
        tracks = tuple(
            self.track(j, seen[j].pose) if self.prioritized and j < i and not seen[j].done and j < self.ready else None
            for j in rows
        )
        return Others(
            centres=np.array([seen[j].pose[:2] for j in rows], dtype=float).reshape(-1, 2),
            velocities=np.array([seen[j].velocity for j in rows], dtype=float).reshape(-1, 2),
            radii=np.full(len(rows), self.radius),
            tracks=tracks,
            planned=np.array([j < i or seen[j].still or not self.prioritized for j in rows], dtype=bool),
            guarded=np.array([j < i or seen[j].still for j in rows], dtype=bool),
        )

    def seen_at(self, t: float) -> list[Seen]:
        """Every robot as the camera sees it at sim time t: its estimate and speed, or its start before it is first
        seen."""
        if self.seen is not None and self.seen[0] == t:
            return self.seen[1]
        seen = []
        for j, lane in enumerate(self.lanes):
            ready = j < self.ready
            pose = lane.estimator.pose if ready else None
            if pose is None:
                pose, v = self.starts[j], 0.0
            else:
                v = lane.estimator.twist[0]
            done = ready and not lane.running
            still = not ready or done or lane.guard.hold is not None or abs(v) < STATIONARY_SPEED
            velocity = (0.0, 0.0) if still else (v * math.cos(pose[2]), v * math.sin(pose[2]))
            seen.append(Seen(pose, velocity, still, done))
        self.seen = t, seen
        self.tracks = {}
        return seen

    def track(self, j: int, pose: np.ndarray) -> np.ndarray:
        """Where robot j's path takes it from `pose` over the prediction horizon at its cruise speed (TRACK_POINTS
        points, held at its goal): made once an instant (seen_at starts each instant's afresh)."""
        if j in self.tracks:
            return self.tracks[j]
        lane = self.lanes[j]
        path = lane.scoring_path
        known, hint = self.hints.get(j, (None, 0))
        hint, s_now, *_ = path_errors(path, pose, hint if known is path else 0)
        self.hints[j] = path, hint
        horizon = PREDICTION_HORIZON_S + lane.scenario.camera.latency_s
        along = np.clip(
            s_now + lane.scenario.controller.cruise_speed * np.linspace(0.0, horizon, TRACK_POINTS), 0.0, path.length
        )
        track = np.column_stack(
            [np.interp(along, path.s, path.points[:, 0]), np.interp(along, path.s, path.points[:, 1])]
        )
        self.tracks[j] = track
        return track


def footprint_gap(footprint: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """The distance (m) between two robots' footprints, a convex polygon (k, 2) in the robot's frame, at poses a and
    b (3,): the nearest a corner of one comes to a side of the other; negative, by as much, when they overlap."""
    placed = []
    for pose in (a, b):
        c, s = math.cos(pose[2]), math.sin(pose[2])
        placed.append(footprint @ np.array([[c, s], [-s, c]]) + pose[:2])
    # Each polygon's corners (2, k, 1, 2) against the other's sides (2, 1, k, 2), both ways in one go.
    corners = np.stack(placed)[:, :, None, :]
    starts = np.stack(placed[::-1])[:, None, :, :]
    ends = np.roll(starts, -1, axis=2)
    distance = segment_point_distance(starts, ends, corners).min(axis=2)
    step = ends - starts
    cross = step[..., 0] * (corners[..., 1] - starts[..., 1]) - step[..., 1] * (corners[..., 0] - starts[..., 0])
    inside = (cross >= 0).all(axis=2)  # counter-clockwise: inside is on the left of every side
    return float(np.where(inside, -distance, distance).min())
