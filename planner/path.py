"""The one path type every planner shares: straight pieces and arcs of circles, and their polyline."""

from dataclasses import dataclass

import numpy as np

from planner.geometry import arc_points


@dataclass(frozen=True)
class Line:
    """A straight piece from start to end (2,) (m)."""

    start: np.ndarray
    end: np.ndarray

    @property
    def length(self) -> float:
        return float(np.hypot(*(self.end - self.start)))


@dataclass(frozen=True)
class Arc:
    """A piece of the circle (centre (2,), radius m) from start_angle (rad) through a signed sweep (rad, + counter-clockwise)."""

    centre: np.ndarray
    radius: float
    start_angle: float
    sweep: float

    @property
    def length(self) -> float:
        return self.radius * abs(self.sweep)

    @property
    def start(self) -> np.ndarray:
        return self.point(self.start_angle)

    @property
    def end(self) -> np.ndarray:
        return self.point(self.start_angle + self.sweep)

    def point(self, angle: float) -> np.ndarray:
        return self.centre + self.radius * np.array([np.cos(angle), np.sin(angle)])


Piece = Line | Arc


def arc_from(centre: np.ndarray, radius: float, entry: np.ndarray, sweep: float) -> Arc:
    """The arc of a circle that starts at the rim point entry (2,) and sweeps the signed angle sweep (rad)."""
    offset = entry - centre
    angle = float(np.arctan2(offset[1], offset[0]))
    return Arc(centre=np.asarray(centre, dtype=float), radius=float(radius), start_angle=angle, sweep=float(sweep))


def pieces_polyline(pieces: list[Piece] | tuple[Piece, ...], spacing: float) -> np.ndarray:
    """The pieces as a polyline (n, 2) no more than spacing between points, its arcs never cutting inside their circles."""
    points = [pieces[0].start[None]]
    for piece in pieces:
        if piece.length == 0.0:
            continue
        if isinstance(piece, Line):
            points.append(densify(np.stack([piece.start, piece.end]), spacing)[1:])
        else:
            turn = 1 if piece.sweep >= 0 else -1
            polygon = arc_points(piece.centre, piece.radius, piece.start, abs(piece.sweep), turn, spacing)
            points.append(densify(polygon, spacing)[1:])
    if len(points) == 1:
        # Start on the goal: a path of no length is still its two ends.
        points.append(pieces[-1].end[None])
    return np.concatenate(points)


def densify(points: np.ndarray, spacing: float) -> np.ndarray:
    """The same polyline with extra points so that no two consecutive ones are more than spacing apart: each
    segment a -> b cut into n = ceil(|b - a| / spacing) equal steps, a + (b - a) * k / n for k = 1..n."""
    steps = np.diff(points, axis=0)
    counts = np.maximum(1, np.ceil(np.hypot(steps[:, 0], steps[:, 1]) / spacing).astype(int))
    segment = np.repeat(np.arange(len(steps)), counts)
    k = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts) + 1
    fraction = k / np.repeat(counts, counts)
    return np.concatenate([points[:1], points[segment] + steps[segment] * fraction[:, None]])
