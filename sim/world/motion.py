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

    Fixed obstacles are in it too (they never move), so an index is the scenario's `obstacles[i]`."""

    def __init__(self, obstacles: tuple[Obstacle, ...], height: float) -> None:
        """height: the obstacles' height (m), which sets how deep an absent one waits."""
        self.obstacles = obstacles
        self.absent_z = absent_z(height)
        self.radii = np.array([o.radius for o in obstacles], dtype=float).reshape(-1)
        self.dynamic = np.array([o.dynamic for o in obstacles], dtype=bool).reshape(-1)
        self.indices = np.flatnonzero(self.dynamic)  # the obstacles MuJoCo holds as mocap bodies, in mocap order
        self._fixed = np.array([[o.x, o.y] for o in obstacles], dtype=float).reshape(-1, 2)

    @property
    def any(self) -> bool:
        """Whether anything in this world moves or appears."""
        return bool(self.dynamic.any())

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(centres (n, 2), velocities (n, 2), present (n,)) at sim time t."""
        centres, velocities = self._fixed.copy(), np.zeros_like(self._fixed)
        here = np.ones(len(self.obstacles), dtype=bool)
        for i in self.indices:
            obstacle = self.obstacles[i]
            centres[i] = position(obstacle, t)
            velocities[i] = velocity(obstacle, t)
            here[i] = present(obstacle, t)
        return centres, velocities, here

    def mocap(self, t: float) -> np.ndarray:
        """The mocap bodies' positions (k, 3) at sim time t, in mocap order: an absent obstacle waits under the floor
        (absent_z)."""
        out = np.empty((len(self.indices), 3))
        for row, i in enumerate(self.indices):
            obstacle = self.obstacles[i]
            out[row] = (*position(obstacle, t), 0.0 if present(obstacle, t) else self.absent_z)
        return out
