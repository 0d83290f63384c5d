"""How close a robot comes to the obstacles: the smallest true gap over a run between its footprint (the convex
outline of its geoms seen from above) and any obstacle there, sampled every control step and at a contact
(summary.json's min_clearance_m)."""

import math

import numpy as np

from sim.world.motion import there as mocap_there


class Clearance:
    """The smallest gap yet for one robot among a scenario's obstacles (fixed, and those that move or appear)."""

    def __init__(self, obstacles, footprint: np.ndarray, circumscribed_radius: float) -> None:
        """obstacles: the scenario's; footprint: the robot's (k, 2) about its axle centre, heading +x."""
        # The obstacles' true centres (n, 2) and radii; the rows of those that move (their mocap bodies, in order).
        self.centres = np.array([[o.x, o.y] for o in obstacles], dtype=float).reshape(-1, 2)
        self.radii = np.array([o.radius for o in obstacles], dtype=float)
        self.mover_rows = np.flatnonzero([o.dynamic for o in obstacles])
        self.moving = bool(len(self.mover_rows))
        self.footprint, self.reach = footprint, circumscribed_radius
        self.reset()

    def reset(self) -> None:
        self.smallest = math.inf
        # Where the last look at the fixed obstacles' circle bounds was, and by how much they all exceeded the gap
        # then.
        self._from: tuple = ((0.0, 0.0), -math.inf)

    def look(self, truth: np.ndarray, mocap: np.ndarray) -> None:
        """The robot at its true pose (3,), the movers where MuJoCo has them (mocap positions (k, 3)): a bound from
        the footprint's circumscribed circle first, the footprint itself only where it could be smaller."""
        centres, radii = self.centres, self.radii
        if not len(radii):
            return
        if not self.moving:
            # Fixed obstacles: each one's circle bound falls by at most what the robot moves, so none can come under
            # the smallest gap yet before the robot has moved the slack the last look left.
            (x, y), slack = self._from
            if math.hypot(truth[0] - x, truth[1] - y) < slack - 1e-9:
                return
        else:
            centres = centres.copy()
            centres[self.mover_rows] = mocap[:, :2]
            there = np.ones(len(radii), dtype=bool)
            there[self.mover_rows] = mocap_there(mocap[:, 2])
            centres, radii = centres[there], radii[there]
        bound = np.hypot(centres[:, 0] - truth[0], centres[:, 1] - truth[1]) - radii - self.reach
        near = bound < self.smallest
        if near.any():
            gap = footprint_clearance(self.footprint, truth, centres[near], radii[near])
            self.smallest = min(self.smallest, gap)
        elif not self.moving:
            self._from = (truth[0], truth[1]), float(bound.min()) - self.smallest

    def touched(self, truth: np.ndarray, mocap: np.ndarray) -> None:
        """A contact: the gap is at most zero."""
        self.look(truth, mocap)
        self.smallest = min(self.smallest, 0.0)


def footprint_clearance(footprint: np.ndarray, pose: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> float:
    """The smallest distance (m) between the robot's footprint, a convex polygon (k, 2) in its own frame, at pose (3,)
    and the circles (centres (n, 2), radii (n,)); negative by how deep they overlap; inf for none.

    Worked out in Python floats, edge by edge: planner/geometry.py's segment_point_distance's arithmetic in its
    order, bit for bit, at a quarter of its cost for the one or two circles a control step asks about."""
    if not len(centres):
        return math.inf
    c, s = math.cos(pose[2]), math.sin(pose[2])
    x0, y0 = float(pose[0]), float(pose[1])
    corners = footprint.tolist()
    edges = list(zip(corners, corners[1:] + corners[:1]))
    smallest = math.inf
    for (cx, cy), radius in zip(centres.tolist(), radii.tolist()):
        rx, ry = cx - x0, cy - y0
        px, py = c * rx + s * ry, -s * rx + c * ry  # the circle's centre in the robot's frame
        edge, inside = math.inf, True
        for (ax, ay), (bx, by) in edges:
            abx, aby = bx - ax, by - ay
            length2 = abx * abx + aby * aby
            t = ((px - ax) * abx + (py - ay) * aby) / (length2 if length2 > 0.0 else 1.0)
            t = min(max(t, 0.0), 1.0)
            ox, oy = px - (ax + t * abx), py - (ay + t * aby)
            edge = min(edge, math.sqrt(ox * ox + oy * oy))
            # Inside a counter-clockwise polygon: on the left of every edge.
            inside = inside and abx * (py - ay) - aby * (px - ax) >= 0
        smallest = min(smallest, (-edge if inside else edge) - radius)
    return smallest
