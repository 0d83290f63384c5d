"""Pure pursuit (Coulter 1992): steer along the arc that meets the path `lookahead_m` ahead of the robot.

The look-ahead point lies at arc length s + L_d on the path (s: the robot's nearest point); with alpha the
bearing of that point from the robot's heading and d its distance, the arc's curvature is 2 sin(alpha) / d.
It shares the align / track / turn sequence and the speed profile of the default controller.
"""

import math

import numpy as np

from sim.control.samson import PathController


class PurePursuitController(PathController):
    """The geometric path tracker most mobile-robot stacks ship (Nav2's Regulated Pure Pursuit is its descendant)."""

    def steer(self, pose: np.ndarray, s: float, e_y: float, e_theta: float, kappa: float) -> float:
        target = self.point_at(s + self.config.lookahead_m)
        dx, dy = target - pose[:2]
        distance = math.hypot(dx, dy)
        if distance < 1e-9:
            return 0.0
        alpha = math.atan2(dy, dx) - pose[2]
        return self.v * 2.0 * math.sin(alpha) / distance

    def point_at(self, s: float) -> np.ndarray:
        """The path's point (2,) at arc length s, clamped to its ends."""
        path = self.path
        s = min(max(s, 0.0), path.length)
        i = min(int(np.searchsorted(path.s, s, side="right")) - 1, len(path.s) - 2)
        span = path.s[i + 1] - path.s[i]
        t = (s - path.s[i]) / span if span > 0 else 0.0
        return path.points[i] + t * (path.points[i + 1] - path.points[i])
