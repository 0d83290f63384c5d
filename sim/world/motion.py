"""Obstacles that move or appear: `[t, x, y]` keyframes, linear between them, repeated by `hold`, `loop` or
`pingpong`; present from `appears_s`. What physics, the camera, the planner and the scoring all read."""

import math

import numpy as np

from sim.world.config import Obstacle

# How far under the floor an absent obstacle's top waits (m): its whole height goes under with it, so however tall it
# is, nothing of it reaches the robot or shows over the floor, and the model's extent (which sets the renderer's
# clipping planes) grows by no more than the obstacles' own height.
ABSENT_GAP = 0.05


def absent_z(height: float) -> float:
    """Where an absent obstacle of this height (m) waits: its base's height (m), its top ABSENT_GAP under the floor."""
    return -(height + ABSENT_GAP)


def there(z: np.ndarray) -> np.ndarray:
    """Which mocap heights (m) are an obstacle that is there: present ones stand at 0, absent ones at absent_z."""
    return z > -ABSENT_GAP / 2


def phase(obstacle: Obstacle, t: float) -> tuple[float, float]:
    """The time along the keyframes (s, from the first keyframe's) at sim time t, and the direction it runs
    (+1 forward, -1 back in a pingpong's return leg; 0 when held at an end)."""
    times = obstacle.motion
    first, last = times[0][0], times[-1][0]
    span = last - first
    u = t - first
    if u <= 0.0:
        return first, 0.0
    if obstacle.repeat == "hold" or span <= 0.0:
        return (last, 0.0) if u >= span else (first + u, 1.0)
    if obstacle.repeat == "loop":
        return first + math.fmod(u, span), 1.0
    u = math.fmod(u, 2.0 * span)
    return (first + u, 1.0) if u <= span else (first + 2.0 * span - u, -1.0)


def position(obstacle: Obstacle, t: float) -> tuple[float, float]:
    """The obstacle's centre (m) at sim time t, whether or not it has appeared."""
    if not obstacle.moves:
        return obstacle.x, obstacle.y
    s, _ = phase(obstacle, t)
    times = [k[0] for k in obstacle.motion]
    return (
        float(np.interp(s, times, [k[1] for k in obstacle.motion])),
        float(np.interp(s, times, [k[2] for k in obstacle.motion])),
    )


def velocity(obstacle: Obstacle, t: float) -> tuple[float, float]:
    """The obstacle's velocity (m/s) at sim time t: its keyframe segment's, signed by the direction it runs."""
    if not obstacle.moves:
        return 0.0, 0.0
    s, direction = phase(obstacle, t)
    if direction == 0.0:
        return 0.0, 0.0
    motion = obstacle.motion
    k = min(max(int(np.searchsorted([m[0] for m in motion], s, side="right")) - 1, 0), len(motion) - 2)
    (t0, x0, y0), (t1, x1, y1) = motion[k], motion[k + 1]
    dt = t1 - t0
    return (direction * (x1 - x0) / dt, direction * (y1 - y0) / dt) if dt > 0 else (0.0, 0.0)


def present(obstacle: Obstacle, t: float) -> bool:
    """Whether the obstacle is there at sim time t."""
    return t + 1e-12 >= obstacle.appears_s


class Movers:
    """The world's obstacles over time, as arrays: centres (n, 2), velocities (n, 2), radii (n,), presence (n,).

    Fixed obstacles are in it too (they never move), so an index is the scenario's `obstacles[i]`. The moving ones'
    keyframes are held as padded arrays (m, k) and worked out for all of them at once: the same numbers as
    position() and velocity() one by one (np.interp's formula), at a cost that does not grow with the keyframes'
    count in Python (50 movers of 1000 keyframes each cost the loop 0.4x real time one by one)."""

    def __init__(self, obstacles: tuple[Obstacle, ...], height: float) -> None:
        """height: the obstacles' height (m), which sets how deep an absent one waits."""
        self.obstacles = obstacles
        self.absent_z = absent_z(height)
        self.radii = np.array([o.radius for o in obstacles], dtype=float).reshape(-1)
        self.dynamic = np.array([o.dynamic for o in obstacles], dtype=bool).reshape(-1)
        self.indices = np.flatnonzero(self.dynamic)  # the obstacles MuJoCo holds as mocap bodies, in mocap order
        self._fixed = np.array([[o.x, o.y] for o in obstacles], dtype=float).reshape(-1, 2)
        self._appears = np.array([o.appears_s for o in obstacles], dtype=float).reshape(-1)
        self._moving = np.array([i for i, o in enumerate(obstacles) if o.moves], dtype=int)
        frames = [np.array(obstacles[i].motion, dtype=float) for i in self._moving]
        width = max((len(f) for f in frames), default=2)
        self._keys = np.full((len(frames), width, 3), np.inf)  # (t, x, y) keyframes, padded with t = inf
        for row, f in enumerate(frames):
            self._keys[row, : len(f)] = f
        self._count = np.array([len(f) for f in frames], dtype=int)
        rows = np.arange(len(frames))
        self._first = self._keys[:, 0, 0]
        self._last = self._keys[rows, self._count - 1, 0] if len(frames) else np.zeros(0)
        repeats = [obstacles[i].repeat for i in self._moving]
        self._loop = np.array([r == "loop" for r in repeats], dtype=bool)
        self._pingpong = np.array([r == "pingpong" for r in repeats], dtype=bool)

    @property
    def any(self) -> bool:
        """Whether anything in this world moves or appears."""
        return bool(self.dynamic.any())

    def _phases(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """phase() of every moving obstacle at sim time t: (times along the keyframes (m,), directions (m,))."""
        first, span = self._first, self._last - self._first
        u = t - first
        s, direction = first + u, np.ones_like(u)
        held = ~(self._loop | self._pingpong) | (span <= 0.0)
        done = held & (u >= span)
        s[done], direction[done] = self._last[done], 0.0
        loop = self._loop & ~held
        s[loop] = first[loop] + np.fmod(u[loop], span[loop])
        pong = self._pingpong & ~held
        w = np.fmod(u[pong], 2.0 * span[pong])
        back = w > span[pong]
        s[pong] = np.where(back, first[pong] + 2.0 * span[pong] - w, first[pong] + w)
        direction[pong] = np.where(back, -1.0, 1.0)
        before = u <= 0.0
        s[before], direction[before] = first[before], 0.0
        return s, direction

    def _tracks(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The moving obstacles' centres (m, 2) and velocities (m, 2) at sim time t."""
        s, direction = self._phases(t)
        keys, rows = self._keys, np.arange(len(s))
        k = (keys[:, :, 0] <= s[:, None]).sum(axis=1) - 1  # np.interp's segment: t_k <= s < t_k+1
        segment = np.clip(k, 0, self._count - 2)
        a, b = keys[rows, segment], keys[rows, segment + 1]
        slope = (b[:, 1:] - a[:, 1:]) / (b[:, :1] - a[:, :1])
        centres = slope * (s - a[:, 0])[:, None] + a[:, 1:]
        end = k >= self._count - 1
        centres[end] = keys[rows[end], self._count[end] - 1, 1:]  # at (or past) the last keyframe: it, exactly
        velocities = np.where(direction[:, None] == 0.0, 0.0, direction[:, None] * slope)
        return centres, velocities

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(centres (n, 2), velocities (n, 2), present (n,)) at sim time t."""
        centres, velocities = self._fixed.copy(), np.zeros_like(self._fixed)
        if len(self._moving):
            centres[self._moving], velocities[self._moving] = self._tracks(t)
        here = ~self.dynamic | (t + 1e-12 >= self._appears)
        return centres, velocities, here

    def mocap(self, t: float) -> np.ndarray:
        """The mocap bodies' positions (k, 3) at sim time t, in mocap order: an absent obstacle waits under the floor
        (absent_z)."""
        centres, _, here = self.at(t)
        out = np.empty((len(self.indices), 3))
        out[:, :2] = centres[self.indices]
        out[:, 2] = np.where(here[self.indices], 0.0, self.absent_z)
        return out
